//! Row-major blocks of vectors, the working layout of the iterative solvers.
//!
//! ```
//! use femor_distmat::{Comm, DistMultiVec, RowMap};
//! use femor_iterative::RowBlock;
//! let comm = Comm::single();
//! let x = DistMultiVec::from_fn(&comm, RowMap::uniform(3, 1), 2, |i, c| (10 * i + c) as f64);
//! let b = RowBlock::from_multivec(&x);
//! assert_eq!(b.row(1), &[10.0, 11.0]);
//! assert_eq!(b.to_multivec(&comm).unwrap(), x);
//! ```
//!
//! A sparse product with k vectors reads, for every stored entry a_ij, the k values of
//! row j of X. Stored row by row they are one contiguous run (a few cache lines, one
//! vector load per 4 or 8 values); stored column by column (as `DistMultiVec`) they are k
//! scattered loads. The V-cycle and block CG do nothing but such products and row-wise
//! vector operations, so they work on row-major blocks and convert at their boundary.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use femor_distmat::{Comm, DistCsr, DistError, DistMultiVec, ReduceOp, RowMap};

/// An N × k block distributed by rows; each rank stores its rows row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct RowBlock {
    map: RowMap,
    nloc: usize,
    k: usize,
    data: Vec<f64>,
}

/// Scratch space of products with one matrix (ghost rows and the send buffer).
#[derive(Default, Debug)]
pub struct ProductSpace {
    ghost: Vec<f64>,
    send: Vec<f64>,
}

fn par(n: usize, work: usize) -> Par {
    if n * work.max(1) >= 65_536 {
        Par::rayon(0)
    } else {
        Par::Seq
    }
}

impl RowBlock {
    pub fn zeros(comm: &Comm, map: RowMap, k: usize) -> RowBlock {
        let nloc = map.local_len(comm.rank());
        RowBlock { map, nloc, k, data: vec![0.0; nloc * k] }
    }

    /// Reshapes to k columns in place, keeping the allocation (so repeated use of one
    /// buffer costs no page faults); the values are unspecified until written.
    pub fn set_ncols(&mut self, k: usize) {
        self.k = k;
        self.data.resize(self.nloc * k, 0.0);
    }

    /// A buffer shaped like `like` with k columns: `slot` reused if present.
    pub fn reuse(slot: &mut Option<RowBlock>, like: &RowBlock, k: usize) -> RowBlock {
        match slot.take() {
            Some(mut b) if b.map == like.map => {
                b.set_ncols(k);
                b
            }
            _ => RowBlock { map: like.map.clone(), nloc: like.nloc, k, data: vec![0.0; like.nloc * k] },
        }
    }

    /// The same block in row-major layout.
    pub fn from_multivec(x: &DistMultiVec) -> RowBlock {
        let (n, k) = (x.local_len(), x.ncols());
        let mut data = vec![0.0; n * k];
        let src = x.local_data();
        data.par_chunks_mut(k.max(1)).enumerate().for_each(|(i, row)| {
            for (c, v) in row.iter_mut().enumerate() {
                *v = src[i + c * n];
            }
        });
        RowBlock { map: x.map().clone(), nloc: n, k, data }
    }

    /// Back to the column-major layout of `DistMultiVec`.
    pub fn to_multivec(&self, comm: &Comm) -> Result<DistMultiVec, DistError> {
        let (n, k) = (self.nloc, self.k);
        let mut data = vec![0.0; n * k];
        if n > 0 {
            data.par_chunks_mut(n).enumerate().for_each(|(c, col)| {
                for (i, v) in col.iter_mut().enumerate() {
                    *v = self.data[i * k + c];
                }
            });
        }
        DistMultiVec::from_local(comm, self.map.clone(), k, data)
    }

    pub fn map(&self) -> &RowMap {
        &self.map
    }

    pub fn local_len(&self) -> usize {
        self.nloc
    }

    pub fn ncols(&self) -> usize {
        self.k
    }

    pub fn data(&self) -> &[f64] {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut [f64] {
        &mut self.data
    }

    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.k..(i + 1) * self.k]
    }

    fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.data, self.nloc, self.k)
    }

    fn view_mut(&mut self) -> MatMut<'_, f64> {
        MatMut::from_row_major_slice_mut(&mut self.data, self.nloc, self.k)
    }

    /// self += α x.
    pub fn axpy(&mut self, alpha: f64, x: &RowBlock) {
        debug_assert_eq!(self.data.len(), x.data.len());
        self.data.par_iter_mut().zip(x.data.par_iter()).with_min_len(4096).for_each(|(a, b)| *a += alpha * b);
    }

    /// self ← x − self (e.g. a residual b − A x from A x).
    pub fn rsub_from(&mut self, x: &RowBlock) {
        self.data.par_iter_mut().zip(x.data.par_iter()).with_min_len(4096).for_each(|(a, b)| *a = b - *a);
    }

    /// Euclidean norms of the columns. Collective.
    pub fn column_norms(&self, comm: &Comm) -> Vec<f64> {
        let k = self.k;
        let mut s = self
            .data
            .par_chunks(k.max(1) * 1024)
            .map(|chunk| {
                let mut acc = vec![0.0; k];
                for row in chunk.chunks(k.max(1)) {
                    for (a, v) in acc.iter_mut().zip(row) {
                        *a += v * v;
                    }
                }
                acc
            })
            .reduce(
                || vec![0.0; k],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(&b) {
                        *x += y;
                    }
                    a
                },
            );
        comm.allreduce_slice(&mut s, ReduceOp::Sum);
        s.iter().map(|x| x.sqrt()).collect()
    }

    /// Xᵀ Y (replicated). Collective.
    pub fn gram(comm: &Comm, x: &RowBlock, y: &RowBlock) -> Mat<f64> {
        let mut g = Mat::<f64>::zeros(x.k, y.k);
        matmul(g.as_mut(), Accum::Replace, x.view().transpose(), y.view(), 1.0, par(x.nloc, x.k * y.k));
        let mut flat: Vec<f64> = (0..y.k).flat_map(|j| (0..x.k).map(move |i| (i, j))).map(|(i, j)| g[(i, j)]).collect();
        comm.allreduce_slice(&mut flat, ReduceOp::Sum);
        Mat::from_fn(x.k, y.k, |i, j| flat[j * x.k + i])
    }

    /// X S for a small S. Local.
    pub fn mul_small(&self, s: MatRef<'_, f64>) -> RowBlock {
        let mut out = RowBlock { map: self.map.clone(), nloc: self.nloc, k: s.ncols(), data: vec![0.0; self.nloc * s.ncols()] };
        matmul(out.view_mut(), Accum::Replace, self.view(), s, 1.0, par(self.nloc, s.nrows() * s.ncols()));
        out
    }

    /// out = X S for a small S, into an existing buffer. Local.
    pub fn mul_small_into(&self, s: MatRef<'_, f64>, out: &mut RowBlock) {
        out.set_ncols(s.ncols());
        matmul(out.view_mut(), Accum::Replace, self.view(), s, 1.0, par(self.nloc, s.nrows() * s.ncols()));
    }

    /// self += α X S. Local.
    pub fn add_mul_small(&mut self, alpha: f64, x: &RowBlock, s: MatRef<'_, f64>) {
        let n = self.nloc;
        matmul(self.view_mut(), Accum::Add, x.view(), s, alpha, par(n, s.nrows() * s.ncols()));
    }

    /// The columns `idx`, in that order.
    pub fn select_columns(&self, idx: &[usize]) -> RowBlock {
        let mut out = RowBlock { map: self.map.clone(), nloc: self.nloc, k: idx.len(), data: Vec::new() };
        self.select_columns_into(idx, &mut out);
        out
    }

    /// The columns `idx` into `out` (reshaped, its allocation kept).
    pub fn select_columns_into(&self, idx: &[usize], out: &mut RowBlock) {
        let k = self.k;
        let m = idx.len();
        out.nloc = self.nloc;
        out.set_ncols(m);
        if m > 0 {
            out.data.par_chunks_mut(m).enumerate().for_each(|(i, row)| {
                for (t, &c) in idx.iter().enumerate() {
                    row[t] = self.data[i * k + c];
                }
            });
        }
    }

    /// Keeps only the columns `idx` (in place when they are a prefix-preserving subset).
    pub fn retain_columns(&mut self, idx: &[usize]) {
        let k = self.k;
        let m = idx.len();
        // row i moves to i·m ≤ i·k: a forward pass never overwrites what it still reads
        for i in 0..self.nloc {
            for (t, &c) in idx.iter().enumerate() {
                self.data[i * m + t] = self.data[i * k + c];
            }
        }
        self.set_ncols(m);
    }

    /// Column `idx[t]` of self += column t of `d`.
    pub fn add_to_columns(&mut self, idx: &[usize], d: &RowBlock) {
        let k = self.k;
        let m = d.k;
        if k == 0 || m == 0 {
            return;
        }
        self.data.par_chunks_mut(k).zip(d.data.par_chunks(m)).for_each(|(row, drow)| {
            for (t, &c) in idx.iter().enumerate() {
                row[c] += drow[t];
            }
        });
    }
}

/// y = A x for row-major blocks. Collective.
pub fn spmm(comm: &Comm, a: &DistCsr, x: &RowBlock, y: &mut RowBlock, ws: &mut ProductSpace) -> Result<(), DistError> {
    if x.map != *a.col_map() || y.map != *a.row_map() || x.k != y.k {
        return Err(DistError::MapMismatch { what: "row-major product: x, y not distributed like A's columns and rows".into() });
    }
    a.spmm_rows(comm, &x.data, x.k, &mut y.data, &mut ws.ghost, &mut ws.send)
}

/// y = Aᵀ x for row-major blocks, without forming Aᵀ. Collective.
pub fn spmm_transpose(comm: &Comm, a: &DistCsr, x: &RowBlock, y: &mut RowBlock) -> Result<(), DistError> {
    if x.map != *a.row_map() || y.map != *a.col_map() || x.k != y.k {
        return Err(DistError::MapMismatch { what: "row-major Aᵀx: x, y not distributed like A's rows and columns".into() });
    }
    a.spmm_transpose_rows(comm, &x.data, x.k, &mut y.data)
}
