//! Products with blocks of vectors: y = A x (owned part overlapping the halo exchange),
//! row ranges, the transpose product, and XᵀAY.

use rayon::prelude::*;

use super::matrix::DistCsr;
use crate::comm::Comm;
use crate::error::DistError;
use crate::kernels::SharedRows;
use crate::multivec::DistMultiVec;

/// Scratch space for repeated products with one matrix (ghost values and message buffers).
#[derive(Default, Debug)]
pub struct SpmmWorkspace {
    pub(super) ghost: Vec<f64>,
    pub(super) send: Vec<f64>,
    pub(super) recv: Vec<f64>,
    /// row-major copies of up to [`ROWS_CHUNK_COLS`] columns of x and y
    pub(super) xr: Vec<f64>,
    pub(super) yr: Vec<f64>,
}

/// Rows per rayon task in the product kernels.
const ROW_CHUNK: usize = 512;
/// From this many columns a column-major block is multiplied through row-major copies.
const ROWS_FROM_COLS: usize = 4;
/// Columns per row-major pass of [`DistCsr::spmm_columns`].
const ROWS_CHUNK_COLS: usize = 16;

impl DistCsr {
    /// y = A x for a block of vectors (SpMM); the halo exchange overlaps the owned part.
    pub fn spmm(&self, comm: &Comm, x: &DistMultiVec, y: &mut DistMultiVec) -> Result<(), DistError> {
        let mut ws = SpmmWorkspace::default();
        self.spmm_with(comm, x, y, &mut ws)
    }

    /// y = A x reusing `ws` between calls (no allocation after the first).
    pub fn spmm_with(
        &self,
        comm: &Comm,
        x: &DistMultiVec,
        y: &mut DistMultiVec,
        ws: &mut SpmmWorkspace,
    ) -> Result<(), DistError> {
        self.check_vec(x, y)?;
        self.spmm_columns(comm, x, 0..x.ncols(), y, ws)
    }

    /// y = A x[:, c0..c1], the product with a range of x's columns without copying them
    /// (y has c1 − c0 columns).
    pub fn spmm_columns(
        &self,
        comm: &Comm,
        x: &DistMultiVec,
        cols: std::ops::Range<usize>,
        y: &mut DistMultiVec,
        ws: &mut SpmmWorkspace,
    ) -> Result<(), DistError> {
        if x.map() != &self.col_map || y.map() != &self.row_map {
            return Err(DistError::MapMismatch { what: "x or y is not distributed like the matrix".into() });
        }
        if cols.start > cols.end || cols.end > x.ncols() || y.ncols() != cols.len() {
            return Err(DistError::DimMismatch {
                what: format!("columns {cols:?} of {} into a block of {}", x.ncols(), y.ncols()),
            });
        }
        let k = cols.len();
        let ldx = x.local_len();
        let xl = &x.local_data()[cols.start * ldx..cols.end * ldx];
        if k >= ROWS_FROM_COLS {
            return self.spmm_columns_by_rows(comm, xl, ldx, k, y, ws);
        }
        let ng = self.ghosts.len();
        ws.ghost.resize(ng * k, 0.0);
        let ldy = y.local_len();
        let yptr = SharedRows(y.local_data_mut().as_mut_ptr());
        let SpmmWorkspace { ghost, send, recv, .. } = ws;
        self.plan.import_cols(comm, xl, ldx, k, ghost, send, recv, || {
            self.kernel(xl, ldx, k, yptr, ldy, false, xl, 0);
        });
        if ng > 0 {
            self.kernel(xl, ldx, k, yptr, ldy, true, ghost, ng);
        }
        Ok(())
    }

    /// y = A x for a column-major block of k ≥ [`ROWS_FROM_COLS`] columns through row-major
    /// copies, [`ROWS_CHUNK_COLS`] columns at a time: a gathered row of x is then one or two
    /// cache lines instead of one line per column, which the transposes (x and y streamed
    /// once more each) repay many times.
    fn spmm_columns_by_rows(
        &self,
        comm: &Comm,
        xl: &[f64],
        ldx: usize,
        k: usize,
        y: &mut DistMultiVec,
        ws: &mut SpmmWorkspace,
    ) -> Result<(), DistError> {
        let nloc = y.local_len();
        let SpmmWorkspace { ghost, send, xr, yr, .. } = ws;
        let mut c0 = 0;
        while c0 < k {
            let w = (k - c0).min(ROWS_CHUNK_COLS);
            xr.resize(ldx * w, 0.0);
            yr.resize(nloc * w, 0.0);
            crate::kernels::columns_to_rows(&xl[c0 * ldx..(c0 + w) * ldx], ldx, w, xr);
            self.spmm_rows(comm, xr, w, yr, ghost, send)?;
            crate::kernels::rows_to_columns(yr, nloc, w, &mut y.local_data_mut()[c0 * nloc..(c0 + w) * nloc]);
            c0 += w;
        }
        Ok(())
    }

    /// y = A x for row-major local blocks (`x`: owned rows × k, `y`: local rows × k); the
    /// ghost rows travel while the owned part is computed. `ghost` and `send` are scratch
    /// space kept between calls.
    pub fn spmm_rows(
        &self,
        comm: &Comm,
        x: &[f64],
        k: usize,
        y: &mut [f64],
        ghost: &mut Vec<f64>,
        send: &mut Vec<f64>,
    ) -> Result<(), DistError> {
        let n_own = self.col_map.local_len(self.rank);
        if x.len() != n_own * k || y.len() != self.local_nrows() * k {
            return Err(DistError::DimMismatch {
                what: format!(
                    "row-major product: x has {} values for {n_own} rows × {k}, y {} for {} rows",
                    x.len(),
                    y.len(),
                    self.local_nrows()
                ),
            });
        }
        let ng = self.ghosts.len();
        ghost.resize(ng * k, 0.0);
        let yp = SharedRows(y.as_mut_ptr());
        self.plan.import_rows(comm, x, k, ghost, send, || self.rows_kernel(x, k, yp, false, &[]));
        if ng > 0 {
            self.rows_kernel(x, k, yp, true, ghost);
        }
        Ok(())
    }

    /// y = Aᵀ x for row-major local blocks (`x`: local rows × k, `y`: owned columns × k)
    /// without forming Aᵀ: each row scatters into the columns it holds, per-thread
    /// accumulators are summed, and the ghost columns' sums travel to their owners.
    /// Collective.
    pub fn spmm_transpose_rows(&self, comm: &Comm, x: &[f64], k: usize, y: &mut [f64]) -> Result<(), DistError> {
        let n_own = self.col_map.local_len(self.rank);
        let nloc = self.local_nrows();
        if x.len() != nloc * k || y.len() != n_own * k {
            return Err(DistError::DimMismatch {
                what: format!("row-major Aᵀx: x has {} values for {nloc} rows × {k}, y {} for {n_own} columns", x.len(), y.len()),
            });
        }
        let m = (n_own + self.ghosts.len()) * k;
        let chunks = nloc.div_ceil(ROW_CHUNK);
        let threads = rayon::current_num_threads().max(1);
        let acc = (0..chunks)
            .into_par_iter()
            .with_min_len(chunks.div_ceil(threads).max(1))
            .fold(
                || vec![0.0f64; m],
                |mut acc, chunk| {
                    let r0 = chunk * ROW_CHUNK;
                    let r1 = (r0 + ROW_CHUNK).min(nloc);
                    for i in r0..r1 {
                        let xi = &x[i * k..(i + 1) * k];
                        for e in self.indptr[i]..self.indptr[i + 1] {
                            let v = self.vals[e];
                            let dst = &mut acc[self.cols[e] as usize * k..(self.cols[e] as usize + 1) * k];
                            for (d, s) in dst.iter_mut().zip(xi) {
                                *d += v * s;
                            }
                        }
                    }
                    acc
                },
            )
            .reduce(
                || vec![0.0f64; m],
                |mut a, b| {
                    for (p, q) in a.iter_mut().zip(&b) {
                        *p += q;
                    }
                    a
                },
            );
        y.copy_from_slice(&acc[..n_own * k]);
        self.plan.export_rows_add(comm, &acc[n_own * k..], k, y);
        Ok(())
    }

    /// Row-major product kernel: owned part (y = A_own x) or ghost part (y += A_ghost g).
    pub(super) fn rows_kernel(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64]) {
        let nloc = self.local_nrows();
        let level = crate::kernels::simd_level();
        (0..nloc.div_ceil(ROW_CHUNK)).into_par_iter().for_each(|chunk| {
            let r0 = chunk * ROW_CHUNK;
            let r1 = (r0 + ROW_CHUNK).min(nloc);
            // SAFETY: the instruction set was detected; rows r0..r1 belong to this task
            unsafe {
                match level {
                    #[cfg(target_arch = "x86_64")]
                    crate::kernels::SimdLevel::Avx512 => self.rows_avx512(x, k, y, ghost_pass, g, r0, r1),
                    #[cfg(target_arch = "x86_64")]
                    crate::kernels::SimdLevel::Avx2 => self.rows_avx2(x, k, y, ghost_pass, g, r0, r1),
                    _ => self.rows_body(x, k, y, ghost_pass, g, r0, r1),
                }
            }
        });
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn rows_avx512(
        &self,
        x: &[f64],
        k: usize,
        y: SharedRows,
        ghost_pass: bool,
        g: &[f64],
        r0: usize,
        r1: usize,
    ) {
        self.rows_body(x, k, y, ghost_pass, g, r0, r1)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn rows_avx2(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64], r0: usize, r1: usize) {
        self.rows_body(x, k, y, ghost_pass, g, r0, r1)
    }

    /// Rows r0..r1 of the row-major product, 16, 8, 4 or 1 columns at a time.
    #[inline(always)]
    pub(super) fn rows_body(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64], r0: usize, r1: usize) {
        use crate::kernels::accumulate_rows;
        let n_own = self.col_map.local_len(self.rank);
        let (src, shift) = if ghost_pass { (g, n_own) } else { (x, 0) };
        for i in r0..r1 {
            // SAFETY: row i belongs to the calling task only; y has nloc·k entries.
            let yi = unsafe { std::slice::from_raw_parts_mut(y.get().add(i * k), k) };
            let (a, b) =
                if ghost_pass { (self.ghost_start[i], self.indptr[i + 1]) } else { (self.indptr[i], self.ghost_start[i]) };
            if ghost_pass && a == b {
                continue;
            }
            let (cols, vals) = (&self.cols[a..b], &self.vals[a..b]);
            let mut c0 = 0;
            while c0 < k {
                let w = crate::kernels::block_width(k - c0);
                let dst = &mut yi[c0..c0 + w];
                macro_rules! put {
                    ($w:literal) => {{
                        let acc = accumulate_rows::<$w>(cols, vals, src, k, c0, shift);
                        for (d, s) in dst.iter_mut().zip(&acc) {
                            if ghost_pass {
                                *d += s;
                            } else {
                                *d = *s;
                            }
                        }
                    }};
                }
                match w {
                    16 => put!(16),
                    8 => put!(8),
                    4 => put!(4),
                    _ => put!(1),
                }
                c0 += w;
            }
        }
    }

    /// The product kernel over row chunks. `ghost_pass == false`: y = (owned part) x;
    /// `true`: y += (ghost part) g, with g column-major of leading dimension `ldg`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn kernel(
        &self,
        x: &[f64],
        ldx: usize,
        k: usize,
        y: SharedRows,
        ldy: usize,
        ghost_pass: bool,
        g: &[f64],
        ldg: usize,
    ) {
        let nloc = self.local_nrows();
        let n_own = self.col_map.local_len(self.rank) as u32;
        (0..nloc.div_ceil(ROW_CHUNK)).into_par_iter().for_each(|chunk| {
            let r0 = chunk * ROW_CHUNK;
            let r1 = (r0 + ROW_CHUNK).min(nloc);
            let mut c0 = 0;
            while c0 < k {
                let w = if k - c0 >= 8 {
                    8
                } else if k - c0 >= 4 {
                    4
                } else {
                    1
                };
                for i in r0..r1 {
                    let (a, b, src, ld, shift) = if ghost_pass {
                        (self.ghost_start[i], self.indptr[i + 1], g, ldg, n_own)
                    } else {
                        (self.indptr[i], self.ghost_start[i], x, ldx, 0)
                    };
                    if ghost_pass && a == b {
                        continue;
                    }
                    let cols = &self.cols[a..b];
                    let vals = &self.vals[a..b];
                    // SAFETY: row i belongs to this task only; y has ldy·k entries.
                    unsafe {
                        match w {
                            8 => row_dot::<8>(cols, vals, src, ld, c0, shift, y.get(), ldy, i, ghost_pass),
                            4 => row_dot::<4>(cols, vals, src, ld, c0, shift, y.get(), ldy, i, ghost_pass),
                            _ => row_dot::<1>(cols, vals, src, ld, c0, shift, y.get(), ldy, i, ghost_pass),
                        }
                    }
                }
                c0 += w;
            }
        });
    }
}

/// # Safety
/// `y` must point to a column-major array of leading dimension `ldy` with at least
/// `c0 + W` columns, row `i` written by this caller only.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn row_dot<const W: usize>(
    cols: &[u32],
    vals: &[f64],
    x: &[f64],
    ldx: usize,
    c0: usize,
    shift: u32,
    y: *mut f64,
    ldy: usize,
    i: usize,
    add: bool,
) {
    if W == 1 {
        // one column: four independent partial sums, so the loop is bound by memory
        // traffic rather than by the latency of one chain of dependent additions
        let xc = &x[c0 * ldx..];
        let mut s = [0.0f64; 4];
        let n4 = cols.len() / 4 * 4;
        let mut p = 0;
        while p < n4 {
            for q in 0..4 {
                s[q] += *vals.get_unchecked(p + q) * *xc.get_unchecked((*cols.get_unchecked(p + q) - shift) as usize);
            }
            p += 4;
        }
        for p in n4..cols.len() {
            s[0] += *vals.get_unchecked(p) * *xc.get_unchecked((*cols.get_unchecked(p) - shift) as usize);
        }
        let sum = (s[0] + s[1]) + (s[2] + s[3]);
        let dst = y.add(i + c0 * ldy);
        if add {
            *dst += sum;
        } else {
            *dst = sum;
        }
        return;
    }
    let mut acc = [0.0f64; W];
    for (&j, &a) in cols.iter().zip(vals) {
        let j = (j - shift) as usize;
        for (q, s) in acc.iter_mut().enumerate() {
            *s += a * *x.get_unchecked(j + (c0 + q) * ldx);
        }
    }
    for (q, s) in acc.iter().enumerate() {
        let p = y.add(i + (c0 + q) * ldy);
        if add {
            *p += *s;
        } else {
            *p = *s;
        }
    }
}

impl DistMultiVec {
    /// Xᵀ A Y (k × j, replicated). Collective.
    pub fn gram_a(comm: &Comm, x: &DistMultiVec, a: &DistCsr, y: &DistMultiVec) -> Result<faer::Mat<f64>, DistError> {
        let mut ay = DistMultiVec::zeros(comm, a.row_map().clone(), y.ncols());
        a.spmm(comm, y, &mut ay)?;
        DistMultiVec::gram(comm, x, &ay)
    }
}
