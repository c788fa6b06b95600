//! Distributed blocks of vectors (N × k), stored column-major per rank.
//!
//! ```
//! use femor_distmat::{Comm, RowMap, DistMultiVec};
//! let comm = Comm::single();
//! let map = RowMap::uniform(3, 1);
//! let x = DistMultiVec::from_local(&comm, map, 2, vec![1.0, 2.0, 2.0, 0.0, 0.0, 1.0]).unwrap();
//! assert_eq!(x.column_norms(&comm), vec![3.0, 1.0]);
//! let g = DistMultiVec::gram(&comm, &x, &x).unwrap(); // XᵀX, replicated on every rank
//! assert_eq!(g[(0, 1)], 2.0);
//! ```

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::comm::{Comm, ReduceOp};
use crate::error::DistError;
use crate::rowmap::RowMap;

/// An N × k block of vectors distributed by rows like a [`RowMap`]; each rank stores its
/// rows column-major (leading dimension = number of local rows).
#[derive(Clone, Debug, PartialEq)]
pub struct DistMultiVec {
    map: RowMap,
    rank: usize,
    ncols: usize,
    data: Vec<f64>,
}

fn par_for(rows: usize, cols: usize) -> Par {
    // below ~64k entries threads cost more than they save
    if rows * cols.max(1) >= 65_536 {
        Par::rayon(0)
    } else {
        Par::Seq
    }
}

impl DistMultiVec {
    /// N × k zeros.
    pub fn zeros(comm: &Comm, map: RowMap, k: usize) -> DistMultiVec {
        let rank = comm.rank();
        let n = map.local_len(rank);
        DistMultiVec { map, rank, ncols: k, data: vec![0.0; n * k] }
    }

    /// From this rank's column-major data (`local_len × k`).
    pub fn from_local(comm: &Comm, map: RowMap, k: usize, data: Vec<f64>) -> Result<DistMultiVec, DistError> {
        map.check_comm(comm)?;
        let rank = comm.rank();
        if data.len() != map.local_len(rank) * k {
            return Err(DistError::DimMismatch {
                what: format!("{} values for {} local rows × {k} columns", data.len(), map.local_len(rank)),
            });
        }
        Ok(DistMultiVec { map, rank, ncols: k, data })
    }

    /// Fills entry (global row i, column c) with `f(i, c)`.
    pub fn from_fn(comm: &Comm, map: RowMap, k: usize, f: impl Fn(usize, usize) -> f64) -> DistMultiVec {
        let mut v = DistMultiVec::zeros(comm, map, k);
        let start = v.map.start(v.rank);
        let n = v.local_len();
        for c in 0..k {
            for i in 0..n {
                v.data[c * n + i] = f(start + i, c);
            }
        }
        v
    }

    pub fn map(&self) -> &RowMap {
        &self.map
    }

    /// Global number of rows.
    pub fn nrows(&self) -> usize {
        self.map.n()
    }

    pub fn ncols(&self) -> usize {
        self.ncols
    }

    /// Rows stored on this rank.
    pub fn local_len(&self) -> usize {
        self.map.local_len(self.rank)
    }

    /// First global row stored on this rank.
    pub fn local_start(&self) -> usize {
        self.map.start(self.rank)
    }

    /// Local column-major storage.
    pub fn local_data(&self) -> &[f64] {
        &self.data
    }

    pub fn local_data_mut(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// The local rows as a faer view.
    pub fn local(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.data, self.local_len(), self.ncols)
    }

    pub fn local_mut(&mut self) -> MatMut<'_, f64> {
        let n = self.local_len();
        MatMut::from_column_major_slice_mut(&mut self.data, n, self.ncols)
    }

    /// Local part of column c.
    pub fn col(&self, c: usize) -> &[f64] {
        let n = self.local_len();
        &self.data[c * n..(c + 1) * n]
    }

    pub fn col_mut(&mut self, c: usize) -> &mut [f64] {
        let n = self.local_len();
        &mut self.data[c * n..(c + 1) * n]
    }

    /// Columns `c0..c1` as a new block (copy).
    pub fn columns(&self, c0: usize, c1: usize) -> DistMultiVec {
        let n = self.local_len();
        DistMultiVec { map: self.map.clone(), rank: self.rank, ncols: c1 - c0, data: self.data[c0 * n..c1 * n].to_vec() }
    }

    /// The columns `idx` in that order as a new block (copy; indices may repeat).
    pub fn select_columns(&self, idx: &[usize]) -> DistMultiVec {
        let n = self.local_len();
        let mut data = Vec::with_capacity(n * idx.len());
        for &c in idx {
            data.extend_from_slice(&self.data[c * n..(c + 1) * n]);
        }
        DistMultiVec { map: self.map.clone(), rank: self.rank, ncols: idx.len(), data }
    }

    /// Keeps the first k columns and releases the memory of the others.
    pub fn truncate_columns(&mut self, k: usize) {
        let k = k.min(self.ncols);
        self.data.truncate(self.local_len() * k);
        self.data.shrink_to_fit();
        self.ncols = k;
    }

    /// Copies columns `from` to columns `to..to + from.len()` (the ranges may overlap).
    pub fn move_columns(&mut self, from: std::ops::Range<usize>, to: usize) -> Result<(), DistError> {
        let len = from.end.saturating_sub(from.start);
        if from.start > from.end || from.end > self.ncols || to + len > self.ncols {
            return Err(DistError::DimMismatch { what: format!("columns {from:?} to {to}.. of a block of {}", self.ncols) });
        }
        let n = self.local_len();
        self.data.copy_within(from.start * n..from.end * n, to * n);
        Ok(())
    }

    /// Overwrites columns `c0..c0 + src.ncols()` with the columns of `src` (same map).
    pub fn set_columns(&mut self, c0: usize, src: &DistMultiVec) -> Result<(), DistError> {
        self.same_shape_rows(src)?;
        if c0 + src.ncols > self.ncols {
            return Err(DistError::DimMismatch { what: format!("{} columns at {c0} into a block of {}", src.ncols, self.ncols) });
        }
        let n = self.local_len();
        self.data[c0 * n..(c0 + src.ncols) * n].copy_from_slice(&src.data);
        Ok(())
    }

    /// Appends the columns of `other` (same map).
    pub fn append(&mut self, other: &DistMultiVec) -> Result<(), DistError> {
        self.same_shape_rows(other)?;
        self.data.extend_from_slice(&other.data);
        self.ncols += other.ncols;
        Ok(())
    }

    fn same_shape_rows(&self, o: &DistMultiVec) -> Result<(), DistError> {
        if self.map != o.map {
            return Err(DistError::MapMismatch { what: "the two blocks are distributed differently".into() });
        }
        Ok(())
    }

    fn same_shape(&self, o: &DistMultiVec) -> Result<(), DistError> {
        self.same_shape_rows(o)?;
        if self.ncols != o.ncols {
            return Err(DistError::DimMismatch { what: format!("{} vs {} columns", self.ncols, o.ncols) });
        }
        Ok(())
    }

    /// self ← self + α x.
    pub fn axpy(&mut self, alpha: f64, x: &DistMultiVec) -> Result<(), DistError> {
        self.same_shape(x)?;
        for (s, v) in self.data.iter_mut().zip(&x.data) {
            *s += alpha * v;
        }
        Ok(())
    }

    /// self ← α self.
    pub fn scale(&mut self, alpha: f64) {
        self.data.iter_mut().for_each(|v| *v *= alpha);
    }

    /// Scales column c by `s[c]`.
    pub fn scale_columns(&mut self, s: &[f64]) {
        assert_eq!(s.len(), self.ncols);
        let n = self.local_len();
        for (c, &f) in s.iter().enumerate() {
            self.data[c * n..(c + 1) * n].iter_mut().for_each(|v| *v *= f);
        }
    }

    /// Euclidean norm of every column. Collective.
    pub fn column_norms(&self, comm: &Comm) -> Vec<f64> {
        let n = self.local_len();
        let mut s: Vec<f64> = (0..self.ncols).map(|c| self.data[c * n..(c + 1) * n].iter().map(|v| v * v).sum()).collect();
        comm.allreduce_slice(&mut s, ReduceOp::Sum);
        s.into_iter().map(f64::sqrt).collect()
    }

    /// Column-wise dot products xᵢᵀyᵢ. Collective.
    pub fn column_dots(comm: &Comm, x: &DistMultiVec, y: &DistMultiVec) -> Result<Vec<f64>, DistError> {
        x.same_shape(y)?;
        let n = x.local_len();
        let mut s: Vec<f64> = (0..x.ncols)
            .map(|c| x.data[c * n..(c + 1) * n].iter().zip(&y.data[c * n..(c + 1) * n]).map(|(a, b)| a * b).sum())
            .collect();
        comm.allreduce_slice(&mut s, ReduceOp::Sum);
        Ok(s)
    }

    /// The Gram product Xᵀ Y (k × j, replicated): one local GEMM and one all-reduce.
    pub fn gram(comm: &Comm, x: &DistMultiVec, y: &DistMultiVec) -> Result<Mat<f64>, DistError> {
        x.same_shape_rows(y)?;
        let mut g = Mat::<f64>::zeros(x.ncols, y.ncols);
        matmul(g.as_mut(), Accum::Replace, x.local().transpose(), y.local(), 1.0, par_for(x.local_len(), x.ncols * y.ncols));
        let mut flat: Vec<f64> = (0..y.ncols).flat_map(|j| (0..x.ncols).map(move |i| (i, j))).map(|(i, j)| g[(i, j)]).collect();
        comm.allreduce_slice(&mut flat, ReduceOp::Sum);
        Ok(Mat::from_fn(x.ncols, y.ncols, |i, j| flat[j * x.ncols + i]))
    }

    /// X · S for a small dense S (k × j), e.g. rotating a basis. Local only.
    pub fn mul_small(&self, s: MatRef<'_, f64>) -> Result<DistMultiVec, DistError> {
        self.columns_mul_small(0..self.ncols, s)
    }

    /// X[:, cols] · S without copying the columns. Local only.
    pub fn columns_mul_small(&self, cols: std::ops::Range<usize>, s: MatRef<'_, f64>) -> Result<DistMultiVec, DistError> {
        if cols.start > cols.end || cols.end > self.ncols || s.nrows() != cols.len() {
            return Err(DistError::DimMismatch {
                what: format!("columns {cols:?} of a block of {}, S has {} rows", self.ncols, s.nrows()),
            });
        }
        let n = self.local_len();
        let mut out = DistMultiVec { map: self.map.clone(), rank: self.rank, ncols: s.ncols(), data: vec![0.0; n * s.ncols()] };
        let (j, k) = (s.nrows(), s.ncols());
        let sr: Vec<f64> = (0..j).flat_map(|l| (0..k).map(move |c| s[(l, c)])).collect();
        crate::kernels::tall_update(&mut out.data, &self.data[cols.start * n..cols.end * n], n, j, k, &sr);
        Ok(out)
    }

    /// self ← self + X · S (accumulating form of [`DistMultiVec::mul_small`]).
    pub fn add_mul_small(&mut self, alpha: f64, x: &DistMultiVec, s: MatRef<'_, f64>) -> Result<(), DistError> {
        x.same_shape_rows(self)?;
        if s.nrows() != x.ncols || s.ncols() != self.ncols {
            return Err(DistError::DimMismatch {
                what: format!(
                    "X·S is {}×{} · {}×{}, target has {} columns",
                    x.local_len(),
                    x.ncols,
                    s.nrows(),
                    s.ncols(),
                    self.ncols
                ),
            });
        }
        let n = self.local_len();
        let j = x.ncols;
        // S scaled by α, row-major: the kernel reads a row of it per column of X
        let k = self.ncols;
        let sa: Vec<f64> = (0..j).flat_map(|l| (0..k).map(move |c| alpha * s[(l, c)])).collect();
        crate::kernels::tall_update(&mut self.data, &x.data, n, j, k, &sa);
        Ok(())
    }

    /// The whole block on `root` (N × k), `None` elsewhere. Costs O(N·k) memory on root.
    pub fn gather(&self, comm: &Comm, root: usize) -> Option<Mat<f64>> {
        let parts = comm.gatherv(&self.data, root)?;
        let n = self.map.n();
        let mut m = Mat::<f64>::zeros(n, self.ncols);
        for (r, p) in parts.iter().enumerate() {
            let range = self.map.range(r);
            let len = range.len();
            for c in 0..self.ncols {
                for i in 0..len {
                    m[(range.start + i, c)] = p[c * len + i];
                }
            }
        }
        Some(m)
    }

    /// Distributes an N × k block held on `root` (read there only). Collective.
    pub fn scatter(comm: &Comm, map: RowMap, root: usize, full: Option<MatRef<'_, f64>>) -> Result<DistMultiVec, DistError> {
        map.check_comm(comm)?;
        let mut k = [full.map(|m| m.ncols() as u64).unwrap_or(0)];
        comm.broadcast(&mut k, root);
        let k = k[0] as usize;
        let parts: Option<Vec<Vec<f64>>> = if comm.rank() == root {
            let f = full.expect("scatter: the root must pass the block");
            if f.nrows() != map.n() {
                return Err(DistError::DimMismatch { what: format!("block has {} rows, map has {}", f.nrows(), map.n()) });
            }
            Some(
                (0..map.ranks())
                    .map(|r| {
                        let range = map.range(r);
                        (0..k).flat_map(|c| range.clone().map(move |i| (i, c))).map(|(i, c)| f[(i, c)]).collect()
                    })
                    .collect(),
            )
        } else {
            None
        };
        let mine = comm.scatterv(parts.as_deref(), root);
        DistMultiVec::from_local(comm, map, k, mine)
    }

    /// The same block distributed by another map over the same rows. Collective.
    pub fn redistribute(&self, comm: &Comm, target: &RowMap) -> Result<DistMultiVec, DistError> {
        if target.n() != self.map.n() {
            return Err(DistError::BadRowMap { got: target.n(), expected: self.map.n() });
        }
        target.check_comm(comm)?;
        let p = comm.size();
        let start = self.local_start();
        let n = self.local_len();
        let mut out: Vec<Vec<f64>> = vec![Vec::new(); p];
        // for each destination: its overlap rows, all columns, column after column
        for (r, buf) in out.iter_mut().enumerate() {
            let t = target.range(r);
            let lo = t.start.max(start);
            let hi = t.end.min(start + n);
            if lo < hi {
                for c in 0..self.ncols {
                    buf.extend_from_slice(&self.data[c * n + lo - start..c * n + hi - start]);
                }
            }
        }
        let got = comm.alltoallv(&out);
        let rank = comm.rank();
        let mine = target.range(rank);
        let m = mine.len();
        let mut data = vec![0.0; m * self.ncols];
        for (r, buf) in got.iter().enumerate() {
            let s = self.map.range(r);
            let lo = s.start.max(mine.start);
            let hi = s.end.min(mine.end);
            if lo < hi {
                let len = hi - lo;
                for c in 0..self.ncols {
                    data[c * m + lo - mine.start..c * m + hi - mine.start].copy_from_slice(&buf[c * len..(c + 1) * len]);
                }
            }
        }
        DistMultiVec::from_local(comm, target.clone(), self.ncols, data)
    }
}

/// The six rigid-body motions of a solid at this rank's rows, not orthonormalized:
/// translations x, y, z, then rotations about the axes through `center`, positions scaled
/// by `scale` (1 keeps metres; 1/half-diagonal makes every column O(1)). `coords[i]` is the
/// position of local row i's node and `dirs[i]` its direction (0–2 translations x, y, z,
/// 3–5 rotations of a node with rotational DOF). Used for exact rigid-body modes (eigen) and
/// the near-null space of smoothed aggregation (iterative).
pub fn rigid_body_motions(
    comm: &Comm,
    map: &RowMap,
    coords: &[[f64; 3]],
    dirs: &[u8],
    center: [f64; 3],
    scale: f64,
) -> Result<DistMultiVec, DistError> {
    let nloc = map.local_len(comm.rank());
    if coords.len() != nloc || dirs.len() != nloc {
        return Err(DistError::DimMismatch {
            what: format!(
                "rigid-body motions need one coordinate and one direction per local row ({nloc}), got {} and {}",
                coords.len(),
                dirs.len()
            ),
        });
    }
    if let Some(i) = dirs.iter().position(|&d| d > 5) {
        return Err(DistError::Invalid(format!("row {} has direction {} (0–5 expected)", map.start(comm.rank()) + i, dirs[i])));
    }
    let mut data = vec![0.0; nloc * 6];
    for i in 0..nloc {
        let p: [f64; 3] = std::array::from_fn(|d| (coords[i][d] - center[d]) * scale);
        let d = dirs[i] as usize;
        for mode in 0..6 {
            data[i + mode * nloc] = if mode < 3 || d >= 3 {
                // a translation moves its own direction; a rotation turns its own rotational DOF
                f64::from(u8::from(mode == d))
            } else {
                // rotation about axis a: u = e_a × p
                let a = mode - 3;
                let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                if d == b {
                    -p[c]
                } else if d == c {
                    p[b]
                } else {
                    0.0
                }
            };
        }
    }
    DistMultiVec::from_local(comm, map.clone(), 6, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One node at p = (1, 2, 3) − center with x, y, z and rx DOF: translations are unit
    /// vectors, rotation about a is e_a × p (and 1 on its own rotational DOF).
    #[test]
    fn rigid_body_motions_are_translations_and_cross_products() {
        let comm = Comm::single();
        let map = RowMap::uniform(4, 1);
        let c = [[2.0, 3.0, 4.0]; 4];
        let r = rigid_body_motions(&comm, &map, &c, &[0, 1, 2, 3], [1.0, 1.0, 1.0], 1.0).unwrap();
        let p = [1.0, 2.0, 3.0];
        for t in 0..3 {
            assert_eq!(&r.col(t)[..3], &std::array::from_fn::<f64, 3, _>(|d| f64::from(u8::from(d == t))));
            assert_eq!(r.col(t)[3], 0.0);
        }
        assert_eq!(r.col(3), &[0.0, -p[2], p[1], 1.0]);
        assert_eq!(r.col(4), &[p[2], 0.0, -p[0], 0.0]);
        assert_eq!(r.col(5), &[-p[1], p[0], 0.0, 0.0]);
        assert!(rigid_body_motions(&comm, &map, &c, &[0, 1, 2, 6], [0.0; 3], 1.0)
            .unwrap_err()
            .to_string()
            .contains("direction 6"));
        assert!(rigid_body_motions(&comm, &map, &c[..3], &[0, 1, 2, 3], [0.0; 3], 1.0).is_err());
    }
}
