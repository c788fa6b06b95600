//! Dense partial LDLᵀ of a frontal matrix with threshold 1×1 / 2×2 pivoting.
//!
//! ```
//! use femor_multifrontal::dense::{factor_front, PivotParams};
//! // [[0, 1], [1, 0]] needs a 2×2 pivot
//! let mut f = vec![0.0, 1.0, 1.0, 0.0];
//! let mut perm = vec![0, 1];
//! let r = factor_front(&mut f, 2, 2, &mut perm, &PivotParams::default(), faer::Par::Seq);
//! assert_eq!((r.ne, r.n2x2), (2, 1));
//! ```
//!
//! The front is an m × m column-major matrix whose lower triangle is valid; its first
//! `nfs` variables are fully summed and may be eliminated. Pivots are chosen in panels of
//! fully summed columns (restricted pivoting): a candidate 1×1 pivot a_qq is accepted when
//! |a_qq| ≥ u·max_{i≠q} |a_iq| over its *whole* column (fully summed and not), a 2×2 pivot
//! (q, r) when |D⁻¹|·(γ_q, γ_r)ᵀ ≤ (1/u, 1/u)ᵀ (Duff–Reid); a candidate that fails is
//! rotated to the back of the panel and retried with the next panel. Inside a panel a
//! column takes the updates of the few pivots just before it alone, right before its pivot
//! test (left-looking), and the panel's other columns take them a few pivots at a time as
//! one GEMM (a 2×2 pivot updates the panel at once); the other fully summed columns get
//! one GEMM per panel, and the contribution block (rows and columns beyond the fully
//! summed ones) is updated once at the end with all the pivots, a few hundred pivot columns
//! per symmetric GEMM (lower triangle only). Columns that never pass are left
//! uneliminated: the caller delays them to the parent front. With `force` (a root) they
//! are eliminated anyway, the largest available pivot first, and pivots below `null_tol`
//! are recorded as null pivots (D = 0).

use crate::isa::multiversion;
use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// One block of D.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pivot {
    One(f64),
    /// [d11, d21, d22]
    Two([f64; 3]),
}

impl Pivot {
    /// Columns this block of D eliminates (1 or 2).
    pub fn order(&self) -> usize {
        match self {
            Pivot::One(_) => 1,
            Pivot::Two(_) => 2,
        }
    }
}

/// Pivoting parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PivotParams {
    /// threshold u (0 < u ≤ 0.5)
    pub u: f64,
    /// absolute size below which a pivot counts as null (only when forced)
    pub null_tol: f64,
    /// static pivoting: never delay; pivots below this magnitude are replaced by ±it
    pub static_pivot: Option<f64>,
    /// eliminate every fully summed variable (root fronts)
    pub force: bool,
    /// roots: 1×1 candidates smaller than this are deferred to the final, rank-revealing
    /// pass (largest diagonal first), so that near-null directions are eliminated last
    pub defer_tol: f64,
    /// panel width; 0: by the front's order ([`panel_width`])
    pub block: usize,
    /// pivot columns per GEMM of the contribution block's update: wide enough for the
    /// GEMM rate (a rank-64 update runs 10–20 % below a rank-256 one here), with a scratch
    /// block L₂₁D of (m − nfs) × this many entries
    pub cb_block: usize,
}

impl Default for PivotParams {
    fn default() -> Self {
        PivotParams { u: 0.01, null_tol: 0.0, static_pivot: None, force: true, defer_tol: 0.0, block: 0, cb_block: 256 }
    }
}

/// What a partial factorization did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PartialResult {
    /// eliminated variables (the first `ne` positions of the front after `perm`)
    pub ne: usize,
    /// D in elimination order (a `Two` covers two positions)
    pub pivots: Vec<Pivot>,
    /// front positions whose pivot was null (D = 0)
    pub nulls: Vec<usize>,
    pub n2x2: usize,
    /// pivots replaced by static pivoting
    pub n_static: usize,
    /// front positions of the replaced pivots, and whether each was null (its remaining
    /// column, diagonal included, ≤ null_tol)
    pub statics: Vec<(usize, bool)>,
}

#[inline(always)]
fn at(m: usize, i: usize, j: usize) -> usize {
    i + j * m
}

/// Symmetric swap of variables a < b in the lower triangle, rows of eliminated columns
/// included.
fn swap_sym(f: &mut [f64], m: usize, a: usize, b: usize, perm: &mut [usize]) {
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
    /// took a third of a 24-column panel's own time (137 rows).
    fn col_max_excl / col_max_excl_at(f: &[f64], m: usize, q: usize, from: usize, skip: usize) -> f64 {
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
fn max_abs(x: &[f64]) -> f64 {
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
fn eliminate_1x1(f: &mut [f64], m: usize, j: usize, pend: usize) {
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
    fn scale_column / scale_column_at(f: &mut [f64], m: usize, j: usize) {
        let d = f[at(m, j, j)];
        let inv = if d != 0.0 { 1.0 / d } else { 0.0 };
        for v in &mut f[at(m, j + 1, j)..at(m, 0, j) + m] {
            *v *= inv;
        }
    }
}

/// Eliminates a 2×2 pivot at positions j, j+1, updating panel columns j+2..pend.
fn eliminate_2x2(f: &mut [f64], m: usize, j: usize, pend: usize) -> [f64; 3] {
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

/// Takes the 2×2 pivot (j, r): moves r next to j, eliminates both, records D.
fn take_2x2(
    f: &mut [f64],
    m: usize,
    j: usize,
    r: usize,
    pend: usize,
    perm: &mut [usize],
    pivots: &mut Vec<Pivot>,
    res: &mut PartialResult,
) {
    swap_sym(f, m, j + 1, r, perm);
    let d = eliminate_2x2(f, m, j, pend);
    pivots.push(Pivot::Two(d));
    res.n2x2 += 1;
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
fn trailing_update(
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
/// columns: faer's parallel GEMM on these updates of rank 64–256 ran at about half of two
/// threads' rate (3000 × 3000 front, 2 threads: 0.20–0.21 s against 0.17–0.19 s split,
/// the whole 421 k-DOF factorization 5–10 % faster), and with two pieces per thread one that
/// is busy in another subtree holds up little of the front.
const PIECES_PER_THREAD: usize = 2;

/// Boundaries 0 = b₀ < … < b_p = c of at most `parts` column ranges of the lower trapezoid
/// of an r × c block (column j holds r − j entries) with about equal entries each, none
/// narrower than about 32 columns.
fn split_columns(r: usize, c: usize, parts: usize) -> Vec<usize> {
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

/// Partial factorization of the front (see the module docs). `perm` tracks the variables
/// through the symmetric swaps.
pub fn factor_front(f: &mut [f64], m: usize, nfs: usize, perm: &mut [usize], params: &PivotParams, par: Par) -> PartialResult {
    assert!(f.len() >= m * m);
    // The panels update only the fully summed columns (all their rows); the contribution
    // block gets every pivot afterwards in a few wide GEMMs: one rank-64 update of the
    // whole trailing block per panel ran well below the GEMM rate of wide updates.
    let r = factor_columns(f, m, nfs, nfs, perm, params, par);
    update_contribution(f, m, nfs, &r.pivots, params.cb_block.max(1), par);
    r
}

/// F₂₂ ← F₂₂ − L₂₁ D L₂₁ᵀ on the contribution block (rows and columns nfs..m) with all the
/// eliminated pivots, `chunk` pivot columns per GEMM (a 2×2 pivot is never split).
fn update_contribution(f: &mut [f64], m: usize, nfs: usize, pivots: &[Pivot], chunk: usize, par: Par) {
    if nfs >= m || pivots.is_empty() {
        return;
    }
    let mut work = WORK.with(|w| std::mem::take(&mut *w.borrow_mut()));
    let (mut p0, mut first, mut width) = (0, 0, 0);
    for (i, p) in pivots.iter().enumerate() {
        width += p.order();
        if width >= chunk || i + 1 == pivots.len() {
            trailing_update(f, m, p0, &pivots[first..=i], nfs, m, &mut work, par);
            p0 += width;
            first = i + 1;
            width = 0;
        }
    }
    WORK.with(|w| *w.borrow_mut() = work);
}

/// The same partial factorization on the fully summed columns alone: `f` holds the m × nfs
/// column-major panel (all rows of the front, only its fully summed columns); the block of
/// the other rows and columns is not touched (another rank updates it with L₂₁ and D).
/// The pivots, the eliminated columns and the delayed columns equal [`factor_front`]'s.
pub fn factor_panel(f: &mut [f64], m: usize, nfs: usize, perm: &mut [usize], params: &PivotParams, par: Par) -> PartialResult {
    assert!(f.len() >= m * nfs);
    factor_columns(f, m, nfs, nfs, perm, params, par)
}

fn factor_columns(
    f: &mut [f64],
    m: usize,
    nfs: usize,
    cols_end: usize,
    perm: &mut [usize],
    params: &PivotParams,
    par: Par,
) -> PartialResult {
    assert!(nfs <= m && perm.len() == m);
    let u = params.u.clamp(1e-12, 0.5);
    let mut res = PartialResult::default();
    // the scratch of the trailing updates, reused from front to front on this thread:
    // a fresh block per front costs page faults that match a small front's arithmetic
    let mut work = WORK.with(|w| std::mem::take(&mut *w.borrow_mut()));
    let mut j = 0; // next pivot position
    let mut forced_mode = false;
    while j < nfs {
        let p0 = j;
        // a panel of candidates; when the previous panel made no progress, try them all
        let mut pend = (p0 + panel_width(params.block, m)).min(nfs);
        let mut active_end = pend;
        let mut panel_pivots: Vec<Pivot> = Vec::new();
        // Inside the panel the 1×1 pivots [sub.start, j) wait: column j takes their
        // updates alone (left-looking, one pass over its rows) just before its pivot test,
        // the other columns [j, pend) take them after SUB pivots, each column in one such
        // pass (rank-1 updates of the later panel columns ran at a fraction of the GEMM
        // rate: a store per multiply-add).
        // Any step that reads or swaps other columns (a 2×2 pivot, a rejected or deferred
        // candidate, forced mode) first brings the whole panel up to date.
        let mut sub = SubBlock::at(j, &panel_pivots);
        loop {
            while j < active_end {
                if forced_mode || j - sub.start >= SUB {
                    sub.catch_up(f, m, j, j, &panel_pivots, pend);
                } else if j > sub.start {
                    update_column(f, m, j, sub.start, &panel_pivots[sub.piv..]);
                }
                // column j is up to date from here; the columns right of it may lack the
                // pivots [sub.start, j)
                if let Some(sp) = params.static_pivot {
                    // static pivoting: 1×1 always, tiny pivots replaced by ±sp
                    let d = f[at(m, j, j)];
                    if d.abs() < sp {
                        // null: the whole remaining column is at round-off, not only its
                        // diagonal (a zero diagonal of a saddle-point block is not singular)
                        let null = d.abs() <= params.null_tol && (j + 1..m).all(|i| f[at(m, i, j)].abs() <= params.null_tol);
                        f[at(m, j, j)] = if d < 0.0 { -sp } else { sp };
                        res.n_static += 1;
                        res.statics.push((j, null));
                    }
                    panel_pivots.push(Pivot::One(f[at(m, j, j)]));
                    scale_column(f, m, j);
                    j += 1;
                    continue;
                }
                if forced_mode {
                    // the panel is up to date and stays so: every pivot updates it at once
                    // rank-revealing complete pivoting on the remaining block: the largest
                    // diagonal when it is within u of the largest entry, else a 2×2 pivot on
                    // the largest entry; everything null when the block is below null_tol
                    let (mut dmax, mut q) = (0.0f64, j);
                    let (mut omax, mut oi, mut oj) = (0.0f64, j, j);
                    for c in j..active_end {
                        let d = f[at(m, c, c)].abs();
                        if d > dmax {
                            dmax = d;
                            q = c;
                        }
                        for r in c + 1..active_end {
                            let v = f[at(m, r, c)].abs();
                            if v > omax {
                                omax = v;
                                oi = r;
                                oj = c;
                            }
                        }
                    }
                    if dmax.max(omax) <= params.null_tol {
                        for t in j..active_end {
                            for i in t + 1..m {
                                f[at(m, i, t)] = 0.0;
                            }
                            f[at(m, t, t)] = 0.0;
                            res.nulls.push(t);
                            panel_pivots.push(Pivot::One(0.0));
                        }
                        j = active_end;
                        sub = SubBlock::at(j, &panel_pivots);
                        continue;
                    }
                    if dmax >= u * omax {
                        swap_sym(f, m, j, q, perm);
                        panel_pivots.push(Pivot::One(f[at(m, j, j)]));
                        eliminate_1x1(f, m, j, pend);
                        j += 1;
                    } else {
                        swap_sym(f, m, j, oj, perm);
                        let oi = if oi == j { oj } else { oi };
                        take_2x2(f, m, j, oi, pend, perm, &mut panel_pivots, &mut res);
                        j += 2;
                    }
                    sub = SubBlock::at(j, &panel_pivots);
                    continue;
                }
                let a = f[at(m, j, j)];
                let gamma = col_max_excl(f, m, j, j, usize::MAX);
                let small = params.force && a.abs() <= params.defer_tol;
                if !small && a != 0.0 && a.abs() >= u * gamma {
                    panel_pivots.push(Pivot::One(a));
                    scale_column(f, m, j);
                    j += 1;
                    continue;
                }
                sub.catch_up(f, m, j + 1, j, &panel_pivots, pend);
                // 2×2 with the largest off-diagonal entry among the active candidates (not
                // for deferred small root candidates: they wait for the final pass)
                let mut r = usize::MAX;
                if small {
                    active_end -= 1;
                    swap_sym(f, m, j, active_end, perm);
                    continue;
                }
                let mut best = 0.0;
                for k in j + 1..active_end {
                    let v = f[at(m, k, j)].abs();
                    if v > best {
                        best = v;
                        r = k;
                    }
                }
                if r != usize::MAX {
                    let (a11, a21, a22) = (a, f[at(m, r, j)], f[at(m, r, r)]);
                    let det = a11 * a22 - a21 * a21;
                    let gq = col_max_excl(f, m, j, j, r);
                    let gr = col_max_excl(f, m, r, j, j);
                    let ok = det != 0.0 && det.is_finite() && {
                        let ad = det.abs();
                        (a22.abs() * gq + a21.abs() * gr) <= ad / u && (a21.abs() * gq + a11.abs() * gr) <= ad / u
                    };
                    if ok {
                        take_2x2(f, m, j, r, pend, perm, &mut panel_pivots, &mut res);
                        j += 2;
                        sub = SubBlock::at(j, &panel_pivots);
                        continue;
                    }
                }
                // reject: rotate to the back of the active candidates
                active_end -= 1;
                swap_sym(f, m, j, active_end, perm);
            }
            // the failed candidates [j, pend) up to date for the next panel
            sub.catch_up(f, m, j, j, &panel_pivots, pend);
            // made progress, or nothing left to try in this panel
            let e_panel = j - p0;
            if e_panel > 0 || pend == nfs {
                if e_panel == 0 && params.force && !forced_mode {
                    // a root with no acceptable pivot left: eliminate the rest anyway
                    forced_mode = true;
                    pend = nfs;
                    active_end = nfs;
                    continue;
                }
                break;
            }
            // no pivot in this panel: widen it to every remaining candidate
            pend = nfs;
            active_end = nfs;
        }
        let e_panel = j - p0;
        // rows and columns beyond the panel get the panel's pivots in one GEMM
        trailing_update(f, m, p0, &panel_pivots, pend, cols_end, &mut work, par);
        // failed candidates of the panel sit at [j, pend) and are up to date; the trailing
        // part [pend, m) too: the next panel starts at j with both
        res.pivots.extend(panel_pivots);
        if e_panel == 0 {
            break;
        }
    }
    res.ne = j;
    WORK.with(|w| *w.borrow_mut() = work);
    res
}

/// Columns per panel in a front of order m: `block` when it is set (at least 2), else 32 up
/// to 2048 rows and 48 above. The panel's own pivoting and updates run on one thread, so
/// that on two threads a narrower panel leaves the other less to wait for; with 64 the
/// front kernel alone took 3–6 % longer on 240–1000 rows on one thread and 4–9 % longer on
/// 1000–3700 rows on two, and 32 took 4–5 % longer than 48 on 3000–3700 rows on two
/// (interleaved runs; fronts beyond 2000 rows on one thread ran 2–4 % faster with 64).
pub fn panel_width(block: usize, m: usize) -> usize {
    match block {
        0 if m <= 2048 => 32,
        0 => 48,
        b => b.max(2),
    }
}

/// Pivots of a panel that wait before their updates reach its other columns: 4 was the
/// fastest of 2–32 on fronts of 120–3000 rows when those updates were one GEMM (the front
/// kernel alone, best of interleaved runs; 8–16 % less time than rank-1 sub-blocks of 16 on
/// 300–1200 rows).
const SUB: usize = 4;

/// The pivots of a panel whose updates its columns from j on still lack: positions
/// [start, j), all 1×1 (`piv` indexes the panel's pivots at `start`).
struct SubBlock {
    start: usize,
    piv: usize,
}

impl SubBlock {
    /// No pivot waiting: the next one is at position j, after the panel's `pivots`.
    fn at(j: usize, pivots: &[Pivot]) -> SubBlock {
        SubBlock { start: j, piv: pivots.len() }
    }

    /// Applies the missing updates to the columns [from, pend) (from = j + 1 when
    /// [`update_column`] gave them to column j already), each column by [`update_column`],
    /// and leaves every column of the panel up to date. These rank-[`SUB`] updates of at
    /// most a panel's columns were one sequential GEMM each (too small to split between
    /// threads); column by column they took 4–8 % less of the front kernel's time on fronts
    /// of 110–240 rows and up to 4 % on 570–2000 rows (one thread, interleaved runs), with
    /// no scratch block L₂₁D to fill.
    fn catch_up(&mut self, f: &mut [f64], m: usize, from: usize, j: usize, pivots: &[Pivot], pend: usize) {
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
    /// Compiled for each level of `isa`: AVX2 took 9–11 % less of the front kernel's time
    /// than SSE2 on fronts of 240–570 rows, 6 % on 137 (fused multiply-adds, which would
    /// change the sums, gained nothing more: the loop waits for its loads).
    fn update_column / update_column_at(f: &mut [f64], m: usize, j: usize, start: usize, pivots: &[Pivot]) {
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
    static WORK: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Frees this thread's scratch block (after a factorization).
pub(crate) fn release_work() {
    WORK.with(|w| drop(std::mem::take(&mut *w.borrow_mut())));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::isa::{levels, Level};

    /// A front of order m with entries of mixed sign and size, a NaN at `nan` (if any).
    fn mixed_front(m: usize, nan: Option<usize>) -> Vec<f64> {
        let mut f: Vec<f64> =
            (0..m * m).map(|k| (((k * 7919) % 2003) as f64 - 1001.0) * 10f64.powi((k % 7) as i32 - 3)).collect();
        if let Some(k) = nan {
            f[k] = f64::NAN;
        }
        f
    }

    #[test]
    fn the_panel_loops_give_the_same_bits_on_every_level() {
        let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let pivots = [Pivot::One(1.5), Pivot::Two([2.0, -0.5, 3.0]), Pivot::One(-0.25)];
        // orders around the vector widths: tails of every length
        for m in [1usize, 7, 8, 9, 23, 64, 101] {
            for nan in [None, Some(m * m / 2 + m / 3)] {
                let f = mixed_front(m, nan);
                for q in 0..m {
                    let skip = (q + 3) % m;
                    let base = col_max_excl_at(Level::Base, &f, m, q, q / 2, skip);
                    for l in levels() {
                        assert_eq!(col_max_excl_at(l, &f, m, q, q / 2, skip).to_bits(), base.to_bits(), "{l:?} m {m} q {q}");
                    }
                }
                let mut w0 = Vec::new();
                let rows = m.saturating_sub(4);
                if m >= 4 {
                    assert_eq!(times_d_at(Level::Base, &f, m, rows, &pivots, &mut w0), 4);
                }
                for l in levels() {
                    if m >= 4 {
                        let mut w = vec![7.0; 3];
                        times_d_at(l, &f, m, rows, &pivots, &mut w);
                        assert_eq!(bits(&w), bits(&w0), "{l:?} m {m}");
                    }
                    for j in 0..m {
                        let (mut a, mut b) = (f.clone(), f.clone());
                        scale_column_at(Level::Base, &mut a, m, j);
                        scale_column_at(l, &mut b, m, j);
                        assert_eq!(bits(&a), bits(&b), "{l:?} m {m} j {j}");
                        if j >= 4 {
                            let (mut a, mut b) = (f.clone(), f.clone());
                            update_column_at(Level::Base, &mut a, m, j, j - 4, &pivots);
                            update_column_at(l, &mut b, m, j, j - 4, &pivots);
                            assert_eq!(bits(&a), bits(&b), "{l:?} m {m} j {j}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_largest_magnitude_passes_over_nan_and_counts_every_lane() {
        for len in 0..40 {
            for at in 0..len {
                let mut x: Vec<f64> = (0..len).map(|i| -(i as f64) / 100.0).collect();
                x[at] = -5.0;
                assert_eq!(max_abs(&x), 5.0, "len {len} at {at}");
                x[(at + 1) % len] = f64::NAN;
                assert_eq!(max_abs(&x), if len == 1 { 0.0 } else { 5.0 }, "len {len} at {at}");
            }
        }
    }

    /// Reconstructs P A Pᵀ from a complete factorization and compares with A.
    fn check_full(a: &[f64], n: usize, params: &PivotParams) -> PartialResult {
        let r = check_partial(a, n, n, params);
        assert_eq!(r.ne, n);
        r
    }

    /// Reconstructs P A Pᵀ from a partial factorization of an m × m front with `nfs` fully
    /// summed columns: L D Lᵀ over the eliminated columns plus the updated trailing block
    /// left in the front (the contribution block and the delayed columns).
    fn check_partial(a: &[f64], m: usize, nfs: usize, params: &PivotParams) -> PartialResult {
        check_partial_on(a, m, nfs, params, Par::Seq)
    }

    /// [`check_partial`] with the dense kernels on `par`.
    fn check_partial_on(a: &[f64], m: usize, nfs: usize, params: &PivotParams, par: Par) -> PartialResult {
        let mut f = a.to_vec();
        let mut perm: Vec<usize> = (0..m).collect();
        let r = factor_front(&mut f, m, nfs, &mut perm, params, par);
        let ne = r.ne;
        assert!(ne <= nfs);
        // L (m × ne, unit lower) and D (ne × ne)
        let mut l = vec![0.0; m * ne];
        let mut d = vec![0.0; ne * ne];
        for j in 0..ne {
            l[at(m, j, j)] = 1.0;
            for i in j + 1..m {
                l[at(m, i, j)] = f[at(m, i, j)];
            }
        }
        let mut k = 0;
        for p in &r.pivots {
            match *p {
                Pivot::One(x) => {
                    d[at(ne, k, k)] = x;
                    k += 1;
                }
                Pivot::Two([x, y, z]) => {
                    d[at(ne, k, k)] = x;
                    d[at(ne, k + 1, k)] = y;
                    d[at(ne, k, k + 1)] = y;
                    d[at(ne, k + 1, k + 1)] = z;
                    l[at(m, k + 1, k)] = 0.0;
                    k += 2;
                }
            }
        }
        assert_eq!(k, ne);
        // L D as a dense product (not through the factorization's own kernels)
        let mut ld = vec![0.0; m * ne];
        for q in 0..ne {
            for p in 0..ne {
                let dpq = d[at(ne, p, q)];
                if dpq != 0.0 {
                    for i in 0..m {
                        ld[at(m, i, q)] += l[at(m, i, p)] * dpq;
                    }
                }
            }
        }
        let scale = a.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for j in 0..m {
            for i in j..m {
                let mut s = if j >= ne { f[at(m, i, j)] } else { 0.0 };
                for p in 0..ne {
                    s += ld[at(m, i, p)] * l[at(m, j, p)];
                }
                let (pi, pj) = (perm[i].max(perm[j]), perm[i].min(perm[j]));
                let want = a[at(m, pi, pj)];
                assert!((s - want).abs() <= 1e-12 * scale * m as f64, "({i},{j}): {s} vs {want}");
            }
        }
        r
    }

    fn sym(n: usize, f: impl Fn(usize, usize) -> f64) -> Vec<f64> {
        let mut a = vec![0.0; n * n];
        for j in 0..n {
            for i in j..n {
                a[at(n, i, j)] = f(i, j);
            }
        }
        a
    }

    #[test]
    fn spd_indefinite_and_zero_diagonal() {
        let spd = sym(7, |i, j| if i == j { 4.0 + i as f64 } else { 1.0 / (1.0 + (i + j) as f64) });
        let r = check_full(&spd, 7, &PivotParams::default());
        assert_eq!(r.n2x2, 0);
        let ind = sym(9, |i, j| {
            if i == j {
                if i % 2 == 0 {
                    -1.0
                } else {
                    2.0
                }
            } else {
                ((i * 3 + j * 5) % 7) as f64 * 0.1
            }
        });
        check_full(&ind, 9, &PivotParams { block: 2, ..Default::default() });
        // KKT: [[I, B], [Bᵀ, 0]] needs 2×2 pivots or delayed choices
        let kkt = sym(6, |i, j| match (i, j) {
            (i, j) if i == j && i < 3 => 1.0,
            (i, j) if i >= 3 && j < 3 && i - 3 == j => 1.0,
            (5, 0) => 0.5,
            _ => 0.0,
        });
        check_full(&kkt, 6, &PivotParams::default());
        let swap = sym(4, |i, j| if i == j + 1 { 1.0 } else { 0.0 });
        let r = check_full(&swap, 4, &PivotParams::default());
        assert_eq!(r.n2x2, 2);
    }

    #[test]
    fn blocked_equals_unblocked_up_to_rounding() {
        let n = 150;
        let a = sym(n, |i, j| if i == j { ((i % 5) as f64) - 2.0 } else { (((i * 7 + j * 13) % 17) as f64 - 8.0) / 40.0 });
        for block in [1, 8, 64, 200] {
            check_full(&a, n, &PivotParams { block, ..Default::default() });
        }
    }

    #[test]
    fn delayed_columns_inside_rank_one_sub_blocks_leave_a_consistent_front() {
        // candidates that fail after more than a sub-block of accepted pivots in a 64-wide
        // panel: the columns behind the sub-block must be brought up to date before they
        // are swapped, tested or handed to the parent
        // (special columns: zero inside the fully summed block, coupled to the other rows)
        let (m, nfs) = (130, 100);
        let special = |k: usize| k < nfs && (k % 23 == 19 || k % 37 == 30);
        let a = sym(m, |i, j| {
            if i == j {
                if special(i) {
                    0.0
                } else {
                    3.0 + (i % 4) as f64
                }
            } else if (special(i) || special(j)) && i < nfs {
                0.0
            } else {
                (((i * 7 + j * 13) % 17) as f64 - 8.0) / 30.0
            }
        });
        for block in [4, 16, 64, 200] {
            let r = check_partial(&a, m, nfs, &PivotParams { force: false, block, ..Default::default() });
            assert!(r.ne < nfs, "block {block}: the case needs delayed columns");
            // a root (all columns fully summed): 2×2 pivots with the coupled rows
            let r = check_full(&a, m, &PivotParams { block, ..Default::default() });
            assert!(r.n2x2 > 0, "block {block}: the root needs 2×2 pivots");
        }
    }

    #[test]
    fn panel_factorization_equals_the_front_factorization() {
        // an indefinite front with a zero diagonal: 2×2 pivots and delayed columns
        let (m, nfs) = (40, 17);
        let a = sym(m, |i, j| {
            if i == j {
                if i % 3 == 0 {
                    0.0
                } else {
                    1.0 + i as f64 * 0.1
                }
            } else {
                ((i * 7 + j * 3) % 11) as f64 * 0.05 - 0.2
            }
        });
        let params = PivotParams { force: false, block: 4, ..Default::default() };
        let mut full = a.clone();
        let mut p1: Vec<usize> = (0..m).collect();
        let r1 = factor_front(&mut full, m, nfs, &mut p1, &params, Par::Seq);
        let mut panel = a[..m * nfs].to_vec();
        let mut p2: Vec<usize> = (0..m).collect();
        let r2 = factor_panel(&mut panel, m, nfs, &mut p2, &params, Par::Seq);
        assert_eq!((r1.ne, &r1.pivots, &p1), (r2.ne, &r2.pivots, &p2));
        for (x, y) in full[..m * nfs].iter().zip(&panel) {
            assert!((x - y).abs() <= 1e-13 * (1.0 + x.abs()), "{x} vs {y}");
        }
    }

    /// The contribution block's update in several GEMMs (2×2 pivots among them, chunk
    /// boundaries next to them): the front left behind reconstructs P A Pᵀ.
    #[test]
    fn contribution_block_in_chunks() {
        let (m, nfs) = (330, 290);
        let a = sym(m, |i, j| {
            if i == j {
                if i % 5 == 0 {
                    0.0
                } else {
                    3.0 + (i % 7) as f64
                }
            } else {
                (((i * 13 + j * 5) % 17) as f64 - 8.0) * 0.02
            }
        });
        for cb_block in [1, 7, 64, 100] {
            let r = check_partial(&a, m, nfs, &PivotParams { force: false, cb_block, ..Default::default() });
            assert!(r.ne > 2 * cb_block && r.n2x2 > 0, "ne = {}, 2×2 = {}", r.ne, r.n2x2);
        }
    }

    /// The trailing updates split into column pieces on several threads (2×2 pivots and
    /// delayed columns among the pivots): the same pivots as on one thread, the front left
    /// behind reconstructs P A Pᵀ and equals the sequential one up to rounding.
    #[test]
    fn parallel_trailing_updates_equal_the_sequential_ones() {
        let (m, nfs) = (420, 300);
        let a = sym(m, |i, j| {
            if i == j {
                if i % 5 == 0 && i < nfs {
                    0.0
                } else {
                    3.0 + (i % 7) as f64
                }
            } else {
                (((i * 13 + j * 5) % 17) as f64 - 8.0) * 0.02
            }
        });
        let params = PivotParams { force: false, block: 32, cb_block: 64, ..Default::default() };
        let run = |par: Par| {
            let mut f = a.clone();
            let mut perm: Vec<usize> = (0..m).collect();
            let r = factor_front(&mut f, m, nfs, &mut perm, &params, par);
            (f, perm, r)
        };
        let (fs, ps, rs) = run(Par::Seq);
        assert!(rs.n2x2 > 0 && rs.ne > 200, "ne = {}, 2×2 = {}", rs.ne, rs.n2x2);
        for threads in [2, 3] {
            let (fp, pp, rp) = run(Par::rayon(threads));
            assert_eq!((rs.ne, &rs.pivots, &ps), (rp.ne, &rp.pivots, &pp), "{threads} threads");
            for j in 0..m {
                for i in j..m {
                    let (x, y) = (fs[at(m, i, j)], fp[at(m, i, j)]);
                    assert!((x - y).abs() <= 1e-12 * (1.0 + x.abs()), "({i}, {j}), {threads} threads: {x} vs {y}");
                }
            }
            check_partial_on(&a, m, nfs, &params, Par::rayon(threads));
        }
    }

    #[test]
    fn panel_width_by_front_order_unless_set() {
        assert_eq!((panel_width(0, 1), panel_width(0, 2048), panel_width(0, 2049)), (32, 32, 48));
        assert_eq!((panel_width(64, 100), panel_width(1, 5000)), (64, 2));
        // 40 columns: a full panel of 32, then one of 8
        let a = sym(40, |i, j| if i == j { 4.0 + i as f64 } else { 1.0 / (1.0 + i as f64 + j as f64) });
        check_full(&a, 40, &PivotParams::default());
    }

    #[test]
    fn column_search_equals_the_entry_by_entry_maximum() {
        let m = 23;
        // lower triangle of a symmetric matrix with distinct magnitudes and one NaN
        let mut a = vec![0.0; m * m];
        for j in 0..m {
            for i in j..m {
                a[at(m, i, j)] = (((i * 37 + j * 11) % 101) as f64 - 50.0) / 7.0;
            }
        }
        a[at(m, 19, 6)] = f64::NAN;
        let sym = |i: usize, j: usize| if i >= j { a[at(m, i, j)] } else { a[at(m, j, i)] };
        for q in 0..m {
            for from in 0..=q {
                for skip in [usize::MAX, from, q.saturating_sub(1), q + 1, q + 5, m - 1] {
                    let want = (from..m).filter(|&i| i != q && i != skip).map(|i| sym(i, q).abs()).fold(0.0, f64::max);
                    assert_eq!(col_max_excl(&a, m, q, from, skip), want, "q {q} from {from} skip {skip}");
                }
            }
        }
        assert_eq!(max_abs(&[]), 0.0);
        assert_eq!(max_abs(&[-3.0, 1.0, f64::NAN, 2.0, -0.5]), 3.0);
    }

    #[test]
    fn column_pieces_cover_the_trapezoid_evenly() {
        for (r, c, parts) in [(1000, 1000, 4), (3000, 600, 6), (500, 100, 8), (40, 40, 4), (2000, 1, 4)] {
            let b = split_columns(r, c, parts);
            assert_eq!((b[0], *b.last().unwrap()), (0, c));
            assert!(b.windows(2).all(|w| w[0] < w[1]), "{b:?}");
            assert!(b.len() - 1 <= parts.min(c / 32).max(1), "{b:?}");
            let entries = |a: usize, e: usize| (a..e).map(|j| r - j).sum::<usize>() as f64;
            let mean = entries(0, c) / (b.len() - 1) as f64;
            for w in b.windows(2) {
                assert!(entries(w[0], w[1]) <= mean + (r as f64) + 1.0, "{r} × {c}: {b:?}");
            }
        }
    }

    #[test]
    fn partial_factorization_delays_bad_pivots() {
        // fully summed block [[0, 0], [0, 0]] coupled to a non-fully-summed row: both
        // candidates fail the threshold test and stay uneliminated
        let a = sym(3, |i, j| {
            if i == 2 && j < 2 {
                1.0
            } else if i == 2 && j == 2 {
                5.0
            } else {
                0.0
            }
        });
        let mut f = a.clone();
        let mut perm = vec![0, 1, 2];
        let r = factor_front(&mut f, 3, 2, &mut perm, &PivotParams { force: false, ..Default::default() }, Par::Seq);
        assert_eq!(r.ne, 0);
        // a root must eliminate: zero columns become null pivots
        let z = sym(3, |i, j| if i == j && i == 0 { 2.0 } else { 0.0 });
        let mut f = z.clone();
        let mut perm = vec![0, 1, 2];
        let r = factor_front(&mut f, 3, 3, &mut perm, &PivotParams { null_tol: 1e-14, ..Default::default() }, Par::Seq);
        assert_eq!((r.ne, r.nulls.len()), (3, 2));
    }
}
