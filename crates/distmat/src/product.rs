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
        let nchunks = nloc.div_ceil(PRODUCT_CHUNK);
        // the rows of B that entry k of A selects, as (columns, values)
        let b_row = |l: u32| -> (&[u32], &[f64], bool) {
            if l < n_own {
                let li = l as usize;
                let (s, e) = (b.indptr()[li], b.indptr()[li + 1]);
                (&b.local_cols()[s..e], &b.values()[s..e], true)
            } else {
                (&[], &[], false)
            }
        };
        // pass 1 (symbolic): the length of every row of C, so that pass 2 writes the result
        // in place (no per-task copies to concatenate: the transient memory stays near
        // the result's size)
        let lens: Vec<Vec<usize>> = (0..nchunks)
            .into_par_iter()
            .map(|chunk| {
                let r0 = chunk * PRODUCT_CHUNK;
                let r1 = (r0 + PRODUCT_CHUNK).min(nloc);
                let mut seen = vec![false; ncols];
                let mut touched: Vec<usize> = Vec::new();
                let mut lens = Vec::with_capacity(r1 - r0);
                for i in r0..r1 {
                    for k in self.indptr()[i]..self.indptr()[i + 1] {
                        let l = self.local_cols()[k];
                        let (bc, _, own) = b_row(l);
                        let mut mark = |c: usize| {
                            if !seen[c] {
                                seen[c] = true;
                                touched.push(c);
                            }
                        };
                        if own {
                            bc.iter().for_each(|&t| mark(b.global_col(t)));
                        } else {
                            let g = (l - n_own) as usize;
                            remote.cols[remote.ptr[g]..remote.ptr[g + 1]].iter().for_each(|&c| mark(c));
                        }
                    }
                    lens.push(touched.len());
                    for &c in &touched {
                        seen[c] = false;
                    }
                    touched.clear();
                }
                lens
            })
            .collect();
        let mut indptr = Vec::with_capacity(nloc + 1);
        indptr.push(0usize);
        for l in lens.iter().flatten() {
            indptr.push(indptr.last().unwrap() + l);
        }
        drop(lens);
        let total = indptr[nloc];
        let mut gcols = vec![0usize; total];
        let mut vals = vec![0.0f64; total];
        // pass 2 (numeric): each task fills its rows' disjoint range of the result
        {
            let mut col_parts: Vec<&mut [usize]> = Vec::with_capacity(nchunks);
            let mut val_parts: Vec<&mut [f64]> = Vec::with_capacity(nchunks);
            let (mut rc, mut rv) = (gcols.as_mut_slice(), vals.as_mut_slice());
            for chunk in 0..nchunks {
                let r0 = chunk * PRODUCT_CHUNK;
                let r1 = (r0 + PRODUCT_CHUNK).min(nloc);
                let len = indptr[r1] - indptr[r0];
                let (hc, tc) = rc.split_at_mut(len);
                let (hv, tv) = rv.split_at_mut(len);
                col_parts.push(hc);
                val_parts.push(hv);
                rc = tc;
                rv = tv;
            }
            col_parts.into_par_iter().zip(val_parts).enumerate().for_each(|(chunk, (oc, ov))| {
                let r0 = chunk * PRODUCT_CHUNK;
                let r1 = (r0 + PRODUCT_CHUNK).min(nloc);
                let mut acc = vec![0.0; ncols];
                let mut seen = vec![false; ncols];
                let mut row_cols: Vec<usize> = Vec::new();
                let mut pos = 0;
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
                        let (bc, bv, own) = b_row(l);
                        if own {
                            for (&t, &v) in bc.iter().zip(bv) {
                                add(b.global_col(t), v);
                            }
                        } else {
                            let g = (l - n_own) as usize;
                            for t in remote.ptr[g]..remote.ptr[g + 1] {
                                add(remote.cols[t], remote.vals[t]);
                            }
                        }
                    }
                    row_cols.sort_unstable();
                    for &c in &row_cols {
                        oc[pos] = c;
                        ov[pos] = acc[c];
                        pos += 1;
                        acc[c] = 0.0;
                        seen[c] = false;
                    }
                }
            });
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
