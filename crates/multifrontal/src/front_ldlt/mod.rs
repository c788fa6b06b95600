//! Dense partial LDLᵀ of a frontal matrix with threshold 1×1 / 2×2 pivoting.
//!
//! ```
//! use femor_multifrontal::front_ldlt::{factor_front, PivotParams};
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

mod kernels;
mod pivot;
#[cfg(test)]
mod tests;

use faer::Par;

use kernels::{
    at, col_max_excl, eliminate_1x1, eliminate_2x2, scale_column, swap_sym, trailing_update, update_column, SubBlock, SUB, WORK,
};
pub(crate) use kernels::{release_work, times_d};
pub use pivot::{PartialResult, Pivot, PivotParams};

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
/// that on two threads a narrower panel leaves the other less to wait for, while large
/// fronts want wider panels for the GEMM rate (the sweep of widths:
/// docs/performance-notes.md; `examples/front_ldlt.rs` times one front).
pub fn panel_width(block: usize, m: usize) -> usize {
    match block {
        0 if m <= 2048 => 32,
        0 => 48,
        b => b.max(2),
    }
}
