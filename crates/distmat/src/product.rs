//! Sparse matrix–matrix products of row-distributed matrices (C = A B).
//!
//! ```
//! use femor_distmat::{Comm, RowMap, DistCsr};
//! let comm = Comm::single();
//! let map = RowMap::uniform(2, 1);
//! // A = [1 2; 0 3], B = [1 0; 1 1]  ⇒  A B = [3 2; 3 3]
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &[0, 0, 1], &[0, 1, 1], &[1.0, 2.0, 3.0]).unwrap();
//! let b = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &[0, 1, 1], &[0, 0, 1], &[1.0, 1.0, 1.0]).unwrap();
//! let c = a.matmul(&comm, &b).unwrap();
//! let row0: Vec<(usize, f64)> = c.row(0).collect();
//! assert_eq!(row0, vec![(0, 3.0), (1, 2.0)]);
//! ```
//!
//! Row i of C is the combination of the rows of B that A's row i selects (Gustavson's
//! algorithm). A rank owns its rows of A and of B, so the rows of B that A's ghost columns
//! name are fetched from their owners first — one exchange of row requests and one of
//! row contents. The algebraic multigrid setup forms A·P and Pᵀ(A P) this way.

use rayon::prelude::*;

use crate::comm::Comm;
use crate::csr::DistCsr;
use crate::error::DistError;

/// Rows of B held by other ranks, as fetched for one product.
struct RemoteRows {
    /// `ptr[g]..ptr[g + 1]`: the entries of ghost row g (ghost numbering of A)
    ptr: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

/// Fetches the rows of `b` whose global indices are `a`'s ghost columns. Collective.
fn fetch_ghost_rows(comm: &Comm, a: &DistCsr, b: &DistCsr) -> RemoteRows {
    let p = comm.size();
    let ghosts = a.ghosts();
    let mut requests: Vec<Vec<u64>> = vec![Vec::new(); p];
    for &g in ghosts {
        requests[b.row_map().owner(g)].push(g as u64);
    }
    let asked = comm.alltoallv(&requests);
    let start = b.row_map().start(comm.rank());
    let mut lens: Vec<Vec<u64>> = vec![Vec::new(); p];
    let mut cols: Vec<Vec<u64>> = vec![Vec::new(); p];
    let mut vals: Vec<Vec<f64>> = vec![Vec::new(); p];
    for (q, rows) in asked.iter().enumerate() {
        for &g in rows {
            let li = g as usize - start;
            let (s, e) = (b.indptr()[li], b.indptr()[li + 1]);
            lens[q].push((e - s) as u64);
            cols[q].extend(b.local_cols()[s..e].iter().map(|&l| b.global_col(l) as u64));
            vals[q].extend_from_slice(&b.values()[s..e]);
        }
    }
    let lens = comm.alltoallv(&lens);
    let cols = comm.alltoallv(&cols);
    let vals = comm.alltoallv(&vals);
    // answers arrive grouped by owner, in the order asked; ghosts are sorted by global
    // index and owners hold ascending blocks, so owner order is ghost order
    let mut ptr = Vec::with_capacity(ghosts.len() + 1);
    ptr.push(0);
    for l in lens.iter().flatten() {
        ptr.push(ptr.last().unwrap() + *l as usize);
    }
    RemoteRows { ptr, cols: cols.into_iter().flatten().map(|c| c as usize).collect(), vals: vals.into_iter().flatten().collect() }
}

/// Rows per rayon task in the product.
const PRODUCT_CHUNK: usize = 256;

impl DistCsr {
    /// C = A B with C distributed like A's rows and B's columns; `self.col_map()` must be
    /// `b.row_map()`. Explicit zeros from cancellation are kept (the pattern is the
    /// structural one). Collective.
    pub fn matmul(&self, comm: &Comm, b: &DistCsr) -> Result<DistCsr, DistError> {
        if self.col_map() != b.row_map() {
            return Err(DistError::MapMismatch { what: "A·B needs A's columns distributed like B's rows".into() });
        }
        let remote = fetch_ghost_rows(comm, self, b);
        let n_own = self.col_map().local_len(comm.rank()) as u32;
        let ncols = b.ncols();
        let nloc = self.local_nrows();
        // each task: its rows' (columns, values) with a dense accumulator over B's columns
        let chunks: Vec<(Vec<usize>, Vec<usize>, Vec<f64>)> = (0..nloc.div_ceil(PRODUCT_CHUNK))
            .into_par_iter()
            .map(|chunk| {
                let r0 = chunk * PRODUCT_CHUNK;
                let r1 = (r0 + PRODUCT_CHUNK).min(nloc);
                let mut acc = vec![0.0; ncols];
                let mut seen = vec![false; ncols];
                let mut row_cols: Vec<usize> = Vec::new();
                let mut lens = Vec::with_capacity(r1 - r0);
                let mut out_cols = Vec::new();
                let mut out_vals = Vec::new();
                for i in r0..r1 {
                    row_cols.clear();
                    for k in self.indptr()[i]..self.indptr()[i + 1] {
                        let l = self.local_cols()[k];
                        let aik = self.values()[k];
                        let mut add = |c: usize, v: f64| {
                            if !seen[c] {
                                seen[c] = true;
                                row_cols.push(c);
                            }
                            acc[c] += aik * v;
                        };
                        if l < n_own {
                            let li = l as usize;
                            for t in b.indptr()[li]..b.indptr()[li + 1] {
                                add(b.global_col(b.local_cols()[t]), b.values()[t]);
                            }
                        } else {
                            let g = (l - n_own) as usize;
                            for t in remote.ptr[g]..remote.ptr[g + 1] {
                                add(remote.cols[t], remote.vals[t]);
                            }
                        }
                    }
                    row_cols.sort_unstable();
                    lens.push(row_cols.len());
                    for &c in &row_cols {
                        out_cols.push(c);
                        out_vals.push(acc[c]);
                        acc[c] = 0.0;
                        seen[c] = false;
                    }
                }
                (lens, out_cols, out_vals)
            })
            .collect();
        let mut indptr = Vec::with_capacity(nloc + 1);
        indptr.push(0);
        let total: usize = chunks.iter().map(|c| c.1.len()).sum();
        let mut gcols = Vec::with_capacity(total);
        let mut vals = Vec::with_capacity(total);
        for (lens, c, v) in chunks {
            for l in lens {
                indptr.push(indptr.last().unwrap() + l);
            }
            gcols.extend(c);
            vals.extend(v);
        }
        DistCsr::from_local_rows(comm, self.row_map().clone(), b.col_map().clone(), indptr, gcols, vals)
    }

    /// Multiplies local row i's values by `s[i]` (row scaling D A). Local only.
    pub fn scale_rows(&mut self, s: &[f64]) {
        let ptr = self.indptr().to_vec();
        let vals = self.values_mut();
        for (i, &si) in s.iter().enumerate() {
            for v in &mut vals[ptr[i]..ptr[i + 1]] {
                *v *= si;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RowMap;

    /// Dense product of two small dense matrices given as row-major vectors.
    fn dense_mul(a: &[f64], b: &[f64], n: usize, m: usize, k: usize) -> Vec<f64> {
        let mut c = vec![0.0; n * k];
        for i in 0..n {
            for j in 0..m {
                for l in 0..k {
                    c[i * k + l] += a[i * m + j] * b[j * k + l];
                }
            }
        }
        c
    }

    #[test]
    fn product_equals_dense_product() {
        let comm = Comm::single();
        let (n, m, k) = (7, 5, 4);
        let a: Vec<f64> = (0..n * m).map(|t| if t % 3 == 0 { (t as f64).sin() } else { 0.0 }).collect();
        let b: Vec<f64> = (0..m * k).map(|t| if t % 2 == 1 { (t as f64).cos() } else { 0.0 }).collect();
        let trip = |d: &[f64], cols: usize| {
            let mut r = vec![];
            let mut c = vec![];
            let mut v = vec![];
            for (t, &x) in d.iter().enumerate() {
                if x != 0.0 {
                    r.push(t / cols);
                    c.push(t % cols);
                    v.push(x);
                }
            }
            (r, c, v)
        };
        let (ra, ca, va) = trip(&a, m);
        let (rb, cb, vb) = trip(&b, k);
        let am = DistCsr::from_triplets(&comm, RowMap::uniform(n, 1), RowMap::uniform(m, 1), &ra, &ca, &va).unwrap();
        let bm = DistCsr::from_triplets(&comm, RowMap::uniform(m, 1), RowMap::uniform(k, 1), &rb, &cb, &vb).unwrap();
        let c = am.matmul(&comm, &bm).unwrap();
        let want = dense_mul(&a, &b, n, m, k);
        let mut got = vec![0.0; n * k];
        for i in 0..n {
            for (j, v) in c.row(i) {
                got[i * k + j] = v;
            }
        }
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-14, "{g} vs {w}");
        }
        assert!(bm.matmul(&comm, &am).is_err());
    }
}
