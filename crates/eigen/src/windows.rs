//! Spectrum slicing by planned windows: many eigenpairs above a shift as a sequence of
//! windows (lo, hi) whose bounds come from inertia counts, each solved by shift-invert at
//! its middle and proven complete on its own; a window whose search misses a pair is split
//! at its middle and each half solved at its own shift.

use std::time::Instant;

use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_multifrontal::{Analysis, Factor};

use crate::check::{check_completeness, Completeness};
use crate::driver::{nearest_direct, norm_ratio, polish, search_deflated, truncate, DriverOptions, DriverResult};
use crate::krylov_schur::{krylov_schur, EigenSolution, KrylovSchurOptions};
use crate::st::{ShiftInvert, ShiftedMatrix};
use crate::EigenError;

/// More wanted pairs than this are computed in planned windows of [`WINDOW_BATCH`].
pub const PLAN_SLICES_ABOVE: usize = 48;
/// Pairs per planned window (about; the bounds come from inertia counts).
pub const WINDOW_BATCH: usize = 40;

/// Many eigenpairs above σ as a sequence of windows planned from inertia counts instead
/// of one long run whose far pairs stall at the residual floor: the lowest
/// [`WINDOW_BATCH`] pairs from σ (proven below a bound b₁), then windows (b_i, b_{i+1})
/// whose upper bound is chosen from the eigenvalue density seen so far and corrected by
/// counting (one factorization per count) until it holds about a batch, each solved by
/// [`eigenpairs_in_window`] and proven complete on its own. Collective.
#[allow(clippy::too_many_arguments)]
pub(crate) fn lowest_by_windows(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    shifted: &mut ShiftedMatrix,
    factor: &Factor,
    sigma: f64,
    deflate: Option<(&DistMultiVec, &[f64])>,
    opts: &DriverOptions,
) -> Result<DriverResult, EigenError> {
    let nev = opts.ks.nev;
    let first_opts = DriverOptions { ks: KrylovSchurOptions { nev: WINDOW_BATCH, ..opts.ks.clone() }, ..opts.clone() };
    let first = nearest_direct(comm, k, m, analysis, shifted, factor, sigma, deflate, &first_opts)?;
    let Some(c0) = first.completeness.clone().filter(|c| c.complete) else {
        return Ok(first);
    };
    let mut sol = first.solution;
    let (mut rounds, mut slices, mut time_check) = (first.rounds, first.slices, first.time_check_s);
    let mut b_lo = c0.hi;
    let mut windows = 1;
    let mut complete = true;
    let mut message = String::new();
    // count below b_lo (σ's count plus everything proven above σ)
    let mut below_lo = if factor.stats().static_pivots == 0 {
        factor.inertia().negative + c0.expected
    } else {
        // a statically pivoted factor's inertia is perturbed: count at the bound itself
        crate::check::count_below(comm, shifted, k, m, analysis, c0.hi, &opts.factor)?
    };
    while sol.eigenvalues.len() < nev {
        if windows > MAX_WINDOWS {
            complete = false;
            message = format!("stopped after {MAX_WINDOWS} windows with {} of {nev} pairs", sol.eigenvalues.len());
            break;
        }
        let want = (nev - sol.eigenvalues.len()).min(WINDOW_BATCH);
        // density of the last pairs found: their spread per pair
        let tail = &sol.eigenvalues[sol.eigenvalues.len().saturating_sub(WINDOW_BATCH)..];
        let spread = (tail[tail.len() - 1] - tail[0]).max(1e-12 * b_lo.abs()) / tail.len().max(2) as f64;
        let mut width = spread * want as f64 * 1.1;
        let t = Instant::now();
        let mut b_hi;
        let mut count;
        let mut tries = 0;
        let mut counted;
        loop {
            b_hi = b_lo + width;
            counted = check_completeness(comm, shifted, k, m, analysis, &opts.factor, &[], b_lo, Some(below_lo), b_hi)?;
            b_hi = counted.hi;
            count = counted.expected;
            tries += 1;
            // about `want`: a last window need not hold a whole batch
            let too_many = count > (want + want / 2).max(want + 4);
            let too_few = count < (want / 2).max(1);
            if tries >= 6 || !(too_many || too_few) {
                break;
            }
            width *= if too_many { 1.1 * want as f64 / count as f64 } else { 1.5 * want as f64 / count.max(1) as f64 };
        }
        time_check += t.elapsed().as_secs_f64();
        tracing::debug!("window {windows}: ({b_lo:e}, {b_hi:e}) holds {count} eigenvalue(s) by inertia");
        let w = window_split(comm, k, m, analysis, shifted, counted, below_lo, opts, MAX_SPLITS)?;
        rounds += w.rounds;
        slices += 1;
        time_check += w.time_check_s;
        let wc = w.completeness.as_ref().expect("windows are always checked");
        let mut ws = w.solution;
        if !wc.complete {
            complete = false;
            message = format!("window ({b_lo:e}, {b_hi:e}): {}", wc.message);
        }
        ws.stats.absorb(&sol.stats);
        sol.vectors.append(&ws.vectors)?;
        sol.eigenvalues.extend_from_slice(&ws.eigenvalues);
        sol.residuals.extend_from_slice(&ws.residuals);
        sol.stats = ws.stats;
        below_lo += wc.expected;
        b_lo = b_hi;
        windows += 1;
        if !complete {
            break;
        }
    }
    // the n_EV lowest, with a cluster cut by n_EV kept whole
    let scale = crate::target::effective_scale(&sol.eigenvalues, None, norm_ratio(comm, k, m));
    let mut keep = nev.min(sol.eigenvalues.len());
    while keep < sol.eigenvalues.len() && crate::target::same_cluster(sol.eigenvalues[keep], sol.eigenvalues[keep - 1], scale) {
        keep += 1;
    }
    let hi = match sol.eigenvalues.get(keep) {
        Some(&next) => 0.5 * (sol.eigenvalues[keep - 1] + next),
        None => b_lo,
    };
    let found_total = sol.eigenvalues.len();
    truncate(&mut sol, keep)?;
    sol.unconverged.clear();
    if windows > 1 {
        polish(comm, k, m, &mut sol, opts.ks.tol)?;
    }
    if complete {
        message = format!(
            "no eigenvalue missed: {keep} eigenvalue(s) in ({:e}, {hi:e}), as the inertia counts over {windows} window(s) say ({found_total} computed)",
            c0.lo
        );
    }
    let completeness =
        Completeness { lo: c0.lo, hi, expected: if complete { keep } else { nev }, found: keep, complete, message };
    let notes = crate::target::widened_note(&sol.eigenvalues, nev, keep - nev.min(keep), scale).into_iter().collect();
    Ok(DriverResult { solution: sol, completeness: Some(completeness), rounds, slices, time_check_s: time_check, notes })
}

/// Planned windows at most (beyond: reported incomplete).
pub const MAX_WINDOWS: usize = 64;

/// Times a window whose search misses a pair is halved at most.
pub const MAX_SPLITS: usize = 3;

/// The window `counted` (its counts known, `below_lo` eigenvalues below it) solved by
/// [`window_counted`]; where the search misses a pair in two rounds, the window is split at
/// its middle (one inertia count) and each half solved at its own shift, `depth` times at
/// most: another shift changes which pairs converge first. Collective.
#[allow(clippy::too_many_arguments)]
fn window_split(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    shifted: &mut ShiftedMatrix,
    counted: Completeness,
    below_lo: usize,
    opts: &DriverOptions,
    depth: usize,
) -> Result<DriverResult, EigenError> {
    let max_rounds = if depth > 0 { opts.max_rounds.min(2) } else { opts.max_rounds };
    let wopts =
        DriverOptions { ks: KrylovSchurOptions { nev: counted.expected.max(1), ..opts.ks.clone() }, max_rounds, ..opts.clone() };
    let w = window_counted(comm, k, m, analysis, shifted, counted.clone(), 0.0, &wopts)?;
    let complete = w.completeness.as_ref().is_some_and(|c| c.complete);
    if complete || depth == 0 || counted.expected < 2 {
        return Ok(w);
    }
    let (lo, hi) = (counted.lo, counted.hi);
    tracing::info!("window ({lo:e}, {hi:e}) is short of a pair after {} round(s): split at its middle", w.rounds);
    let t = Instant::now();
    let left = check_completeness(comm, shifted, k, m, analysis, &opts.factor, &[], lo, Some(below_lo), 0.5 * (lo + hi))?;
    let right = Completeness {
        lo: left.hi,
        hi,
        expected: counted.expected.saturating_sub(left.expected),
        found: 0,
        complete: false,
        message: String::new(),
    };
    let below_right = below_lo + left.expected;
    let mut time_check = w.time_check_s + t.elapsed().as_secs_f64();
    let mut rounds = w.rounds;
    let mut stats = w.solution.stats.clone();
    drop(w);
    let l = window_split(comm, k, m, analysis, shifted, left, below_lo, opts, depth - 1)?;
    let r = window_split(comm, k, m, analysis, shifted, right, below_right, opts, depth - 1)?;
    let mut sol = l.solution;
    sol.stats.absorb(&stats);
    stats = sol.stats.clone();
    let mut rs = r.solution;
    rs.stats.absorb(&stats);
    sol.stats = rs.stats;
    sol.vectors.append(&rs.vectors)?;
    sol.eigenvalues.extend_from_slice(&rs.eigenvalues);
    sol.residuals.extend_from_slice(&rs.residuals);
    rounds += l.rounds + r.rounds;
    time_check += l.time_check_s + r.time_check_s;
    let (lc, rc) = (l.completeness.expect("windows are always checked"), r.completeness.expect("windows are always checked"));
    let found = lc.found + rc.found;
    let complete = lc.complete && rc.complete && found == counted.expected;
    let message = if complete {
        format!("no eigenvalue missed: {found} eigenvalue(s) in ({lo:e}, {hi:e}), as the inertia counts say (window split)")
    } else if !lc.complete {
        lc.message
    } else {
        rc.message
    };
    Ok(DriverResult {
        solution: sol,
        completeness: Some(Completeness { lo, hi, expected: counted.expected, found, complete, message }),
        rounds,
        slices: l.slices + r.slices + 2,
        time_check_s: time_check,
        notes: vec![],
    })
}

/// Every eigenpair with λ in the window (lo, hi), proven complete by the inertia counts
/// at both ends. Shift-invert at the midpoint σ: the pairs inside the window are exactly
/// the nearest to σ (|λ − σ| < (hi − lo)/2 for them, more for all others), so n_EV is the
/// count in the window; a copy of a multiple eigenvalue that a round missed is searched
/// for with the found vectors deflated (at most `opts.max_rounds` rounds). The number of
/// pairs (and of KS columns) is the count, so a window wide enough to hold thousands of
/// modes costs accordingly. Collective.
pub fn eigenpairs_in_window(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    shifted: &mut ShiftedMatrix,
    lo: f64,
    hi: f64,
    opts: &DriverOptions,
) -> Result<DriverResult, EigenError> {
    if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
        return Err(EigenError::Invalid(format!("the window ({lo:e}, {hi:e}) is empty: its lower end must be below the upper")));
    }
    let t = Instant::now();
    let empty = check_completeness(comm, shifted, k, m, analysis, &opts.factor, &[], lo, None, hi)?;
    window_counted(comm, k, m, analysis, shifted, empty, t.elapsed().as_secs_f64(), opts)
}

/// [`eigenpairs_in_window`] once the counts are known (`empty`: the check with nothing
/// found yet, bounds possibly moved off eigenvalues). Collective.
#[allow(clippy::too_many_arguments)]
fn window_counted(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    shifted: &mut ShiftedMatrix,
    empty: Completeness,
    mut time_check: f64,
    opts: &DriverOptions,
) -> Result<DriverResult, EigenError> {
    let expected = empty.expected;
    let (lo, hi) = (empty.lo, empty.hi);
    if expected == 0 {
        let mut c = empty;
        c.complete = true;
        c.message = format!("no eigenvalue in ({lo:e}, {hi:e}), as the inertia counts say");
        let map = k.row_map().clone();
        let solution = EigenSolution {
            eigenvalues: vec![],
            vectors: DistMultiVec::zeros(comm, map, 0),
            residuals: vec![],
            next_estimate: None,
            unconverged: vec![],
            stats: Default::default(),
        };
        return Ok(DriverResult {
            solution,
            completeness: Some(c),
            rounds: 0,
            slices: 0,
            time_check_s: time_check,
            notes: vec![],
        });
    }
    let sigma = 0.5 * (lo + hi);
    shifted.set_shift(k, m, sigma)?;
    let factor = shifted.factor(comm, analysis, &opts.factor)?;
    let inside = |sol: &EigenSolution| -> Vec<usize> {
        (0..sol.eigenvalues.len()).filter(|&j| sol.eigenvalues[j] > lo && sol.eigenvalues[j] < hi).collect()
    };
    let mut op = ShiftInvert::new(m, &factor, sigma);
    let ks = KrylovSchurOptions { nev: expected, ..opts.ks.clone() };
    let mut sol = krylov_schur(comm, &mut op, k, m, &ks, None)?;
    let mut rounds = 1;
    loop {
        let keep = inside(&sol);
        let found = keep.len();
        if found >= expected || rounds >= opts.max_rounds {
            let vectors = sol.vectors.select_columns(&keep);
            sol.eigenvalues = keep.iter().map(|&j| sol.eigenvalues[j]).collect();
            sol.residuals = keep.iter().map(|&j| sol.residuals[j]).collect();
            sol.vectors = vectors;
            break;
        }
        tracing::info!(
            "the inertia counts say {} eigenvalue(s) in the window were missed; searching with the found ones deflated",
            expected - found
        );
        rounds += 1;
        // every pair found so far is deflated, inside the window or not: a pair just outside
        // that converged before the missed one at the other end would otherwise be found
        // again in every round; a block more than missing lets the search pass such pairs
        let (known, known_l) = (sol.vectors.clone(), sol.eigenvalues.clone());
        let more = expected - found + opts.ks.block_size.max(1);
        let stats_before = sol.stats.clone();
        sol = search_deflated(comm, k, m, &factor, sigma, &known, &known_l, more, rounds, opts)?;
        sol.stats.absorb(&stats_before);
    }
    if rounds > 1 {
        polish(comm, k, m, &mut sol, opts.ks.tol)?;
    }
    let t = Instant::now();
    // the counts at both ends are known; this only compares
    let found = sol.eigenvalues.len();
    let complete = found == expected;
    let message = if complete {
        format!("no eigenvalue missed: {found} eigenvalue(s) in ({lo:e}, {hi:e}), as the inertia counts say")
    } else {
        format!("the inertia counts say {expected} eigenvalue(s) in ({lo:e}, {hi:e}), {found} were found")
    };
    time_check += t.elapsed().as_secs_f64();
    let completeness = Completeness { lo, hi, expected, found, complete, message };
    Ok(DriverResult {
        solution: sol,
        completeness: Some(completeness),
        rounds,
        slices: 0,
        time_check_s: time_check,
        notes: vec![],
    })
}
