//! The kernels of the partial LDLᵀ: symmetric swaps, the pivot search, the 1×1 and 2×2
//! eliminations, and the updates (one column at a time inside a panel, one GEMM for the
//! trailing columns).

use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::pivot::Pivot;
use crate::isa::multiversion;

#[inline(always)]
pub(super) fn at(m: usize, i: usize, j: usize) -> usize {
    i + j * m
}

/// Symmetric swap of variables a < b in the lower triangle, rows of eliminated columns
/// included.
pub(super) fn swap_sym(f: &mut [f64], m: usize, a: usize, b: usize, perm: &mut [usize]) {
    if a == b {
        return;
    }
    let (a, b) = if a < b { (a, b) } else { (b, a) };
    perm.swap(a, b);
    f.swap(at(m, a, a), at(m, b, b));
    for k in 0..a {
        f.swap(at(m, a, k), at(m, b, k));
    }
    for k in a + 1..b {
        f.swap(at(m, k, a), at(m, b, k));
    }
    for k in b + 1..m {
        f.swap(at(m, k, a), at(m, k, b));
    }
}

multiversion! {
    /// Largest |F(i, q)| over i ≥ from, i ≠ q, i ≠ skip, reading the lower triangle (rows left
    /// of the diagonal come from row q). The column below the diagonal is read as contiguous
    /// slices: this search of every pivot candidate's column, one compare and branch an entry,
    /// is a large part of a small panel's own time.
    pub(super) fn col_max_excl / col_max_excl_at(f: &[f64], m: usize, q: usize, from: usize, skip: usize) -> f64 {
        let mut best = 0.0f64;
        for k in from..q {
            if k != skip {
                best = best.max(f[at(m, q, k)].abs());
            }
        }
        let below = &f[at(m, q + 1, q)..at(m, m, q)];
        if skip > q && skip < m {
            let s = skip - q - 1;
            best.max(max_abs(&below[..s])).max(max_abs(&below[s + 1..]))
        } else {
            best.max(max_abs(below))
        }
    }
}

/// Largest |xᵢ| (0 for none; a NaN is passed over, as by `f64::max`), in eight lanes (one
/// AVX-512 register; a maximum of magnitudes is the same in any order).
#[inline(always)]
pub(super) fn max_abs(x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = x.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            acc[l] = acc[l].max(c[l].abs());
        }
    }
    for &v in chunks.remainder() {
        acc[0] = acc[0].max(v.abs());
    }
    acc.iter().fold(0.0f64, |b, &v| b.max(v))
}

/// Eliminates a 1×1 pivot at position j, updating panel columns j+1..pend.
pub(super) fn eliminate_1x1(f: &mut [f64], m: usize, j: usize, pend: usize) {
    let d = f[at(m, j, j)];
    let inv = if d != 0.0 { 1.0 / d } else { 0.0 };
    for c in j + 1..pend {
        let wc = f[at(m, c, j)];
        if wc == 0.0 {
            continue;
        }
        let s = wc * inv;
        let (left, right) = f.split_at_mut(at(m, 0, c));
        let colj = &left[at(m, 0, j)..at(m, 0, j) + m];
        let colc = &mut right[..m];
        for i in c..m {
            colc[i] -= s * colj[i];
        }
    }
    scale_column(f, m, j);
}

multiversion! {
    /// The 1×1 pivot d at j: column j below the diagonal becomes L's column (divided by d).
    pub(super) fn scale_column / scale_column_at(f: &mut [f64], m: usize, j: usize) {
        let d = f[at(m, j, j)];
        let inv = if d != 0.0 { 1.0 / d } else { 0.0 };
        for v in &mut f[at(m, j + 1, j)..at(m, 0, j) + m] {
            *v *= inv;
        }
    }
}

/// Eliminates a 2×2 pivot at positions j, j+1, updating panel columns j+2..pend.
pub(super) fn eliminate_2x2(f: &mut [f64], m: usize, j: usize, pend: usize) -> [f64; 3] {
    let (a, b, c) = (f[at(m, j, j)], f[at(m, j + 1, j)], f[at(m, j + 1, j + 1)]);
    let det = a * c - b * b;
    let (i11, i21, i22) = (c / det, -b / det, a / det);
    for col in j + 2..pend {
        let (w1, w2) = (f[at(m, col, j)], f[at(m, col, j + 1)]);
        let (s1, s2) = (w1 * i11 + w2 * i21, w1 * i21 + w2 * i22);
        if s1 == 0.0 && s2 == 0.0 {
            continue;
        }
        for i in col..m {
            let v = s1 * f[at(m, i, j)] + s2 * f[at(m, i, j + 1)];
            f[at(m, i, col)] -= v;
        }
    }
    for i in j + 2..m {
        let (w1, w2) = (f[at(m, i, j)], f[at(m, i, j + 1)]);
        f[at(m, i, j)] = w1 * i11 + w2 * i21;
        f[at(m, i, j + 1)] = w1 * i21 + w2 * i22;
    }
    f[at(m, j + 1, j)] = 0.0;
    [a, b, c]
}

multiversion! {
    /// W = L D into `w` (column-major, `rows` × e): the `rows` × e block L whose column c
    /// starts at `l[c · stride]`, times the block diagonal D of its 1×1/2×2 `pivots`; the
    /// left factor of every symmetric update L D Lᵀ, in a front or in another rank's rows.
    /// Returns e, the number of columns.
    pub(crate) fn times_d / times_d_at(l: &[f64], stride: usize, rows: usize, pivots: &[Pivot], w: &mut Vec<f64>) -> usize {
        // filled by extending, not zeroed first: the zeroing cost as much as the products
        // (a 137-row panel's rank-4 updates)
        w.clear();
        let col = |c: usize| &l[c * stride..c * stride + rows];
        let mut c = 0;
        for p in pivots {
            match *p {
                Pivot::One(d) => {
                    w.extend(col(c).iter().map(|li| li * d));
                    c += 1;
                }
                Pivot::Two([a, b, d]) => {
                    w.extend(col(c).iter().zip(col(c + 1)).map(|(l1, l2)| l1 * a + l2 * b));
                    w.extend(col(c).iter().zip(col(c + 1)).map(|(l1, l2)| l1 * b + l2 * d));
                    c += 2;
                }
            }
        }
        debug_assert_eq!(w.len(), rows * c);
        c
    }
}

/// Trailing update of rows/columns `pend..m` with the eliminated columns `p0..p0+e`:
/// F₂₂ ← F₂₂ − L₂₁ D L₂₁ᵀ (lower triangle), one GEMM — on several threads, pieces of
/// columns each updated by a sequential GEMM of its own.
/// Only columns below `cols_end` are updated: nfs while the fully summed columns are
/// factored (the contribution block waits for [`update_contribution`], or another rank
/// updates it), m for the contribution block itself.
#[allow(clippy::too_many_arguments)]
pub(super) fn trailing_update(
    f: &mut [f64],
    m: usize,
    p0: usize,
    pivots: &[Pivot],
    pend: usize,
    cols_end: usize,
    work: &mut Vec<f64>,
    par: Par,
) {
    let m2 = m - pend;
    if pivots.is_empty() || m2 == 0 {
        return;
    }
    let e = times_d(&f[at(m, pend, p0)..], m, m2, pivots, work);
    let c2 = cols_end.max(pend) - pend;
    if c2 == 0 {
        return;
    }
    let (head, tail) = f.split_at_mut(at(m, 0, pend));
    let l21 = MatRef::from_column_major_slice_with_stride(&head[at(m, pend, p0)..], m2, e, m);
    let w = MatRef::from_column_major_slice(&work[..], m2, e);
    let f22 = MatMut::from_column_major_slice_with_stride_mut(&mut tail[pend..], m2, c2, m);
    let threads = par.degree();
    let bounds = split_columns(m2, c2, if threads > 1 { threads * PIECES_PER_THREAD } else { 1 });
    if bounds.len() <= 2 {
        update_columns(f22, 0, l21, w, par);
        return;
    }
    let mut rest = f22;
    let mut pieces = Vec::with_capacity(bounds.len() - 1);
    for b in bounds.windows(2) {
        let (piece, right) = rest.split_at_col_mut(b[1] - b[0]);
        pieces.push((b[0], piece));
        rest = right;
    }
    pieces.into_par_iter().for_each(|(a, piece)| update_columns(piece, a, l21, w, Par::Seq));
}

/// Pieces of a parallel trailing update per thread, each one sequential GEMM on a range of
/// columns: faer's parallel GEMM on these updates of rank 64–256 falls short of the
/// threads' rate (docs/performance-notes.md), and with two pieces per thread one that is
/// busy in another subtree holds up little of the front.
const PIECES_PER_THREAD: usize = 2;

/// Boundaries 0 = b₀ < … < b_p = c of at most `parts` column ranges of the lower trapezoid
/// of an r × c block (column j holds r − j entries) with about equal entries each, none
/// narrower than about 32 columns.
pub(super) fn split_columns(r: usize, c: usize, parts: usize) -> Vec<usize> {
    let parts = parts.min(c / 32).max(1);
    let total: f64 = (0..c).map(|j| (r - j) as f64).sum();
    let mut bounds = vec![0];
    let mut acc = 0.0;
    for j in 0..c {
        acc += (r - j) as f64;
        if bounds.len() < parts && j + 1 < c && acc >= total * bounds.len() as f64 / parts as f64 {
            bounds.push(j + 1);
        }
    }
    bounds.push(c);
    bounds
}

/// C ← C − L₂₁[a.., :] W[a..a+c, :]ᵀ on columns a..a+c of the trailing block, whose view
/// `piece` holds all the block's rows of those columns: the c × c square from row a
/// (lower triangle), then the rows below it.
fn update_columns(piece: MatMut<'_, f64>, a: usize, l21: MatRef<'_, f64>, w: MatRef<'_, f64>, par: Par) {
    let (r, c) = (piece.nrows(), piece.ncols());
    let (top, bottom) = piece.subrows_mut(a, r - a).split_at_row_mut(c);
    let (l_top, l_bottom) = l21.subrows(a, r - a).split_at_row(c);
    let wt = w.subrows(a, c).transpose();
    tri_matmul(
        top,
        BlockStructure::TriangularLower,
        Accum::Add,
        l_top,
        BlockStructure::Rectangular,
        wt,
        BlockStructure::Rectangular,
        -1.0,
        par,
    );
    if r - a > c {
        faer::linalg::matmul::matmul(bottom, Accum::Add, l_bottom, wt, -1.0, par);
    }
}

/// Pivots of a panel that wait before their updates reach its other columns: few enough
/// that a column's updates stay in registers, enough to load each entry once per several
/// multiply-adds (the sweep of 2–32: docs/performance-notes.md).
pub(super) const SUB: usize = 4;

/// The pivots of a panel whose updates its columns from j on still lack: positions
/// [start, j), all 1×1 (`piv` indexes the panel's pivots at `start`).
pub(super) struct SubBlock {
    pub(super) start: usize,
    pub(super) piv: usize,
}

impl SubBlock {
    /// No pivot waiting: the next one is at position j, after the panel's `pivots`.
    pub(super) fn at(j: usize, pivots: &[Pivot]) -> SubBlock {
        SubBlock { start: j, piv: pivots.len() }
    }

    /// Applies the missing updates to the columns [from, pend) (from = j + 1 when
    /// [`update_column`] gave them to column j already), each column by [`update_column`],
    /// and leaves every column of the panel up to date. These rank-[`SUB`] updates of at
    /// most a panel's columns are too small to split between threads or to pay for a GEMM
    /// call: column by column they need no scratch block L₂₁D to fill
    /// (docs/performance-notes.md).
    pub(super) fn catch_up(&mut self, f: &mut [f64], m: usize, from: usize, j: usize, pivots: &[Pivot], pend: usize) {
        if j > self.start {
            for c in from..pend {
                update_column(f, m, c, self.start, &pivots[self.piv..]);
            }
        }
        *self = SubBlock::at(j, pivots);
    }
}

multiversion! {
    /// Column j (rows j..m) ← itself − L[:, start..start+e] D L[j, start..start+e]ᵀ: the
    /// updates of the panel's waiting `pivots` (positions start..start+e ≤ j, e at most
    /// [`SUB`]) on column j alone, four columns of L per pass so that each entry of column j is
    /// loaded and stored once per four multiply-adds.
    ///
    /// Compiled for each level of `isa`: wider vectors pay here; fused multiply-adds, which
    /// would change the sums, would gain nothing more, since the loop waits for its loads.
    pub(super) fn update_column / update_column_at(f: &mut [f64], m: usize, j: usize, start: usize, pivots: &[Pivot]) {
        let e: usize = pivots.iter().map(Pivot::order).sum();
        debug_assert!(start + e <= j && e <= SUB + 1);
        let mut s = [0.0f64; SUB + 1];
        let mut c = 0;
        for p in pivots {
            match *p {
                Pivot::One(d) => {
                    s[c] = d * f[at(m, j, start + c)];
                    c += 1;
                }
                Pivot::Two([a, b, d]) => {
                    let (x, y) = (f[at(m, j, start + c)], f[at(m, j, start + c + 1)]);
                    s[c] = a * x + b * y;
                    s[c + 1] = b * x + d * y;
                    c += 2;
                }
            }
        }
        let (left, right) = f.split_at_mut(at(m, 0, j));
        let col = &mut right[j..m];
        let n = col.len();
        let l = |k: usize| &left[at(m, j, start + k)..at(m, j, start + k) + n];
        let mut k = 0;
        while k < e {
            match e - k {
                1 => {
                    let (l0, s0) = (l(k), s[k]);
                    for i in 0..n {
                        col[i] -= s0 * l0[i];
                    }
                    k += 1;
                }
                2 => {
                    let (l0, l1, s0, s1) = (l(k), l(k + 1), s[k], s[k + 1]);
                    for i in 0..n {
                        col[i] -= s0 * l0[i] + s1 * l1[i];
                    }
                    k += 2;
                }
                3 => {
                    let (l0, l1, l2) = (l(k), l(k + 1), l(k + 2));
                    let (s0, s1, s2) = (s[k], s[k + 1], s[k + 2]);
                    for i in 0..n {
                        col[i] -= s0 * l0[i] + s1 * l1[i] + s2 * l2[i];
                    }
                    k += 3;
                }
                _ => {
                    let (l0, l1, l2, l3) = (l(k), l(k + 1), l(k + 2), l(k + 3));
                    let (s0, s1, s2, s3) = (s[k], s[k + 1], s[k + 2], s[k + 3]);
                    for i in 0..n {
                        col[i] -= s0 * l0[i] + s1 * l1[i] + s2 * l2[i] + s3 * l3[i];
                    }
                    k += 4;
                }
            }
        }
    }
}

thread_local! {
    /// The trailing updates' scratch block L₂₁D of this thread (see `factor_columns`).
    pub(super) static WORK: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Frees this thread's scratch block (after a factorization).
pub(crate) fn release_work() {
    WORK.with(|w| drop(std::mem::take(&mut *w.borrow_mut())));
}
