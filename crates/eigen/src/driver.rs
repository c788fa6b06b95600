//! The eigenvalues nearest one shift σ with a proof of completeness: block Krylov–Schur,
//! then the inertia count; an eigenvalue the count says is missing (a copy of a multiple
//! eigenvalue that a small block did not see) is searched for with the found vectors
//! deflated, and pairs that stall far from σ are found by slicing. Many pairs above σ come
//! from planned windows instead ([`crate::windows`]); [`crate::solve`] chooses.

use std::time::Instant;

use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_multifrontal::{Analysis, Factor, FactorOptions};

use crate::check::{check_completeness, Completeness};
use crate::krylov_schur::{krylov_schur, EigenSolution, KrylovSchurOptions};
use crate::st::{ShiftInvert, ShiftedMatrix};
use crate::target::select_nearest;
use crate::EigenError;

/// Options of [`nearest_eigenpairs`].
#[derive(Clone, Debug)]
pub struct DriverOptions {
    pub ks: KrylovSchurOptions,
    /// prove completeness with the inertia count (one extra factorization per check)
    pub check: bool,
    /// Krylov–Schur runs at most (the first included)
    pub max_rounds: usize,
    pub factor: FactorOptions,
    /// the target the pairs are nearest to; `None`: the factor's shift (they differ where
    /// the target is an eigenvalue and the factor was made beside it,
    /// [`ShiftedMatrix::factor_near`])
    pub target: Option<f64>,
}

impl Default for DriverOptions {
    fn default() -> Self {
        DriverOptions {
            ks: KrylovSchurOptions::default(),
            check: true,
            max_rounds: 4,
            factor: FactorOptions::default(),
            target: None,
        }
    }
}

/// Eigenpairs with the completeness verdict.
pub struct DriverResult {
    pub solution: EigenSolution,
    pub completeness: Option<Completeness>,
    /// Krylov–Schur runs (more than 1: eigenvalues were found missing and then found)
    pub rounds: usize,
    /// extra shifts used where the solver stalled far from σ (spectrum slicing)
    pub slices: usize,
    /// seconds in the completeness factorizations
    pub time_check_s: f64,
    /// what the user should know about the result (e.g. a cut cluster returned whole)
    pub notes: Vec<String>,
}

/// [`nearest_eigenpairs`] in one Krylov–Schur run (plus completeness rounds and slicing
/// where pairs stall). Collective.
#[allow(clippy::too_many_arguments)]
pub(crate) fn nearest_direct(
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
    // a factor made with static pivoting has a perturbed inertia: count again instead
    let nu_sigma = (factor.stats().static_pivots == 0).then(|| factor.inertia().negative);
    let scale = norm_ratio(comm, k, m);
    let target = opts.target.unwrap_or(sigma);
    let mut op = ShiftInvert::new(m, factor, sigma);
    let mut sol = krylov_schur(comm, &mut op, k, m, &opts.ks, deflate)?;
    let mut slices = 0;
    sol = complete_by_slicing(comm, k, m, analysis, shifted, sol, target, nev, opts, &mut slices)?;
    let mut rounds = 1;
    let mut time_check = 0.0;
    let mut completeness = None;
    let mut notes = vec![];
    if opts.check {
        loop {
            // the window (σ − r, σ + r) around the n_EV nearest, a cut cluster whole
            let sel = select_nearest(&sol.eigenvalues, sol.next_estimate, target, nev, scale);
            let (lo, hi) = (target - sel.radius, target + sel.radius);
            // nothing lies below σ − r when nothing lies below the factor's shift
            let count_lo = nu_sigma.filter(|&nu| nu == 0 && lo <= sigma);
            let t = Instant::now();
            let c = check_completeness(comm, shifted, k, m, analysis, &opts.factor, &sol.eigenvalues, lo, count_lo, hi)?;
            time_check += t.elapsed().as_secs_f64();
            // a window proven whole can still hold fewer than n_EV (a stalled run's estimates
            // were copies of found pairs): the rest lies beyond it
            let short = nev.saturating_sub(sel.keep.len());
            let missing = c.expected.saturating_sub(c.found).max(short);
            let done = (c.complete && short == 0) || missing == 0 || rounds >= opts.max_rounds;
            completeness = Some(c);
            if done {
                break;
            }
            tracing::info!(
                "{missing} eigenvalue(s) missing ({} found in ({lo:e}, {hi:e}), n_EV = {nev}); searching with the found ones deflated",
                sel.keep.len()
            );
            rounds += 1;
            let (known, known_l) = (sol.vectors.clone(), sol.eigenvalues.clone());
            let stats_before = sol.stats.clone();
            sol = search_deflated(comm, k, m, factor, sigma, &known, &known_l, missing, rounds, opts)?;
            let nev_round = known.ncols() + missing;
            sol = complete_by_slicing(comm, k, m, analysis, shifted, sol, target, nev_round, opts, &mut slices)?;
            sol.stats.absorb(&stats_before);
        }
        // keep what lies in the proven window (the n_EV nearest, clusters whole)
        if let Some(c) = completeness.as_mut() {
            if c.complete {
                let keep: Vec<usize> =
                    (0..sol.eigenvalues.len()).filter(|&j| sol.eigenvalues[j] > c.lo && sol.eigenvalues[j] < c.hi).collect();
                select(&mut sol, &keep)?;
                let base = nev.min(keep.len());
                notes.extend(crate::target::widened_note(&sol.eigenvalues, nev, keep.len() - base, scale));
            }
            if c.complete && sol.eigenvalues.len() < nev {
                c.complete = false;
                c.message = format!("only {} of the {nev} wanted eigenpairs were found ({})", sol.eigenvalues.len(), c.message);
            }
        }
    } else {
        let sel = select_nearest(&sol.eigenvalues, sol.next_estimate, target, nev, scale);
        let mut keep: Vec<usize> = sel.keep;
        keep.truncate(nev);
        select(&mut sol, &keep)?;
    }
    if slices > 0 || rounds > 1 {
        polish(comm, k, m, &mut sol, opts.ks.tol)?;
    }
    Ok(DriverResult { solution: sol, completeness, rounds, slices, time_check_s: time_check, notes })
}

/// A new Krylov–Schur run for the `known` pairs plus `missing` more, with the known ones
/// deflated (a fresh seed per round, the basis widened to hold them). Collective.
#[allow(clippy::too_many_arguments)]
pub(crate) fn search_deflated(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    factor: &Factor,
    sigma: f64,
    known: &DistMultiVec,
    known_l: &[f64],
    missing: usize,
    round: usize,
    opts: &DriverOptions,
) -> Result<EigenSolution, EigenError> {
    let nev = known.ncols() + missing;
    let ks = KrylovSchurOptions {
        nev,
        seed: opts.ks.seed.wrapping_add(round as u64 * 7919),
        basis_size: opts.ks.basis_size.map(|b| b.max(nev + 2 * opts.ks.block_size)),
        ..opts.ks.clone()
    };
    let mut op = ShiftInvert::new(m, factor, sigma);
    krylov_schur(comm, &mut op, k, m, &ks, Some((known, known_l)))
}

/// Where Krylov–Schur stalled on eigenvalues far from σ (their residual floor is set by
/// the solves' accuracy, ε·κ(K − σM) relative to the largest θ), factors K − σ₂M inside
/// the lowest part of the unconverged range (at most [`SLICE_WIDTH`] estimates per slice)
/// and solves there afresh (no deflation, so no ghost copies of imperfect vectors); the
/// slice's pairs replace whatever lay in its window, and the next slice takes the rest.
/// Collective.
#[allow(clippy::too_many_arguments)]
fn complete_by_slicing(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    shifted: &mut ShiftedMatrix,
    mut sol: EigenSolution,
    sigma: f64,
    nev: usize,
    opts: &DriverOptions,
    slices: &mut usize,
) -> Result<EigenSolution, EigenError> {
    loop {
        // only estimates among the n_EV nearest σ of everything known are wanted
        let mut all: Vec<f64> = sol.eigenvalues.iter().chain(&sol.unconverged).map(|&l| (l - sigma).abs()).collect();
        all.sort_by(f64::total_cmp);
        if let Some(&cut) = all.get(nev.saturating_sub(1)) {
            sol.unconverged.retain(|&u| (u - sigma).abs() <= cut + 1e-9 * cut.abs());
        }
        if sol.unconverged.is_empty() {
            break;
        }
        if *slices >= MAX_SLICES {
            return Err(EigenError::NoConvergence {
                converged: sol.eigenvalues.len(),
                wanted: nev,
                restarts: sol.stats.n_restarts,
                solves: sol.stats.n_solves,
            });
        }
        *slices += 1;
        let mut unconv = sol.unconverged.clone();
        unconv.sort_by(f64::total_cmp);
        let c = unconv.len().min(SLICE_WIDTH);
        let lo = unconv[0];
        let top = unconv[c - 1];
        let split = lo - 1e-6 * lo.abs();
        // the window [split, upper) this slice owns
        let upper = unconv.get(c).map(|&nx| 0.5 * (top + nx)).unwrap_or(f64::INFINITY);
        let width = (top - split).max(1e-3 * top.abs());
        let mut sigma2 = split + 0.5 * width;
        if unconv.iter().any(|&u| (u - sigma2).abs() < 0.02 * width) {
            sigma2 -= 0.05 * width;
        }
        tracing::info!(
            "Krylov–Schur stalled on {} eigenvalue(s) in [{lo:.4e}, {:.4e}] far from the shift: slicing at σ = {sigma2:.4e} for the lowest {c}",
            unconv.len(),
            unconv[unconv.len() - 1]
        );
        // a slice shift within round-off of an eigenvalue moves by 1e-6, 1e-5, … 1e-1 of the
        // slice width (bounded: a matrix that stays singular is an error, never a hang)
        let sigma0 = sigma2;
        let mut attempt = 0;
        let f2 = loop {
            shifted.set_shift(k, m, sigma2)?;
            match shifted.factor(comm, analysis, &opts.factor) {
                Ok(f) => break f,
                Err(EigenError::Factor { source: femor_multifrontal::FactorError::Singular { .. }, .. }) if attempt < 6 => {
                    sigma2 = sigma0 + 1e-6 * 10f64.powi(attempt) * width.max(1e-300);
                    attempt += 1;
                }
                Err(EigenError::Factor { source: femor_multifrontal::FactorError::Singular { .. }, .. }) => {
                    return Err(EigenError::Invalid(format!(
                        "K − σM stays singular near the slice shift σ = {sigma0:e} (K and M nearly share a null vector, or the problem is too ill-conditioned for f64)"
                    )))
                }
                Err(e) => return Err(e),
            }
        };
        // the window around σ₂ must reach down to the split: ask for twice the count
        // (nearest σ₂ on both sides), more if it did not
        let mut want = 2 * c + 2;
        let s2 = loop {
            let ks = KrylovSchurOptions {
                nev: want,
                seed: opts.ks.seed.wrapping_add(*slices as u64 * 104_729),
                basis_size: None,
                ..opts.ks.clone()
            };
            let mut op2 = ShiftInvert::new(m, &f2, sigma2);
            let s2 = krylov_schur(comm, &mut op2, k, m, &ks, None)?;
            let reaches = s2.eigenvalues.first().map(|&l| l < split).unwrap_or(false);
            let inside = s2.eigenvalues.iter().filter(|&&l| l >= split && l < upper).count();
            if (reaches && inside >= c) || want >= 4 * c + 8 || !s2.unconverged.is_empty() {
                break s2;
            }
            want = want * 3 / 2 + 1;
        };
        // merge: what was verified outside the window, the slice inside it
        let keep: Vec<usize> =
            (0..sol.eigenvalues.len()).filter(|&j| sol.eigenvalues[j] < split || sol.eigenvalues[j] >= upper).collect();
        let from2: Vec<usize> =
            (0..s2.eigenvalues.len()).filter(|&j| s2.eigenvalues[j] >= split && s2.eigenvalues[j] < upper).collect();
        let mut vectors = sol.vectors.select_columns(&keep);
        vectors.append(&s2.vectors.select_columns(&from2))?;
        let mut pairs: Vec<(f64, f64, usize)> = keep.iter().map(|&j| (sol.eigenvalues[j], sol.residuals[j], 0)).collect();
        pairs.extend(from2.iter().map(|&j| (s2.eigenvalues[j], s2.residuals[j], 0)));
        for (i, p) in pairs.iter_mut().enumerate() {
            p.2 = i;
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let order: Vec<usize> = pairs.iter().map(|p| p.2).collect();
        let vectors = vectors.select_columns(&order);
        let mut stats = s2.stats.clone();
        stats.absorb(&sol.stats);
        let mut unconverged: Vec<f64> = sol.unconverged.iter().copied().filter(|&u| u >= upper).collect();
        unconverged.extend(s2.unconverged.iter().copied().filter(|&u| u >= split && u < upper));
        let next = if upper.is_finite() { sol.next_estimate } else { s2.next_estimate };
        sol = EigenSolution {
            eigenvalues: pairs.iter().map(|p| p.0).collect(),
            residuals: pairs.iter().map(|p| p.1).collect(),
            vectors,
            next_estimate: next,
            unconverged,
            stats,
        };
    }
    Ok(sol)
}

/// Estimates a single slice takes on.
pub const SLICE_WIDTH: usize = 24;
/// Slices at most.
pub const MAX_SLICES: usize = 16;

/// Pairs merged from several Krylov–Schur runs (slices, deflated rounds, windows) are
/// M-orthogonal across runs only to their residuals: one Rayleigh–Ritz step on the merged
/// set makes them M-orthonormal, kept only where no residual gets worse. Collective.
pub(crate) fn polish(comm: &Comm, k: &DistCsr, m: &DistCsr, sol: &mut EigenSolution, tol: f64) -> Result<(), EigenError> {
    let (rr, p) = crate::check::rayleigh_ritz(comm, k, m, k.norm_one(comm), &sol.vectors, false)?;
    if let Some(p) = p.filter(|p| crate::check::polish_keeps_residuals(&rr.residuals, &p.residuals, tol)) {
        sol.eigenvalues = p.lambda;
        sol.residuals = p.residuals;
        sol.vectors = p.vectors;
    }
    Ok(())
}

/// Keeps the pairs `keep` (ascending λ); the nearest one dropped becomes the next estimate.
fn select(sol: &mut EigenSolution, keep: &[usize]) -> Result<(), EigenError> {
    if keep.len() < sol.eigenvalues.len() {
        let dropped = (0..sol.eigenvalues.len()).find(|j| !keep.contains(j));
        sol.next_estimate = dropped.map(|j| sol.eigenvalues[j]).or(sol.next_estimate);
        sol.vectors = sol.vectors.select_columns(keep);
        sol.eigenvalues = keep.iter().map(|&j| sol.eigenvalues[j]).collect();
        sol.residuals = keep.iter().map(|&j| sol.residuals[j]).collect();
    }
    Ok(())
}

/// ‖K‖₁/‖M‖₁, the scale of the spectrum (1 where M is zero). Collective.
pub(crate) fn norm_ratio(comm: &Comm, k: &DistCsr, m: &DistCsr) -> f64 {
    let mn = m.norm_one(comm);
    if mn > 0.0 {
        k.norm_one(comm) / mn
    } else {
        1.0
    }
}

pub(crate) fn truncate(sol: &mut EigenSolution, keep: usize) -> Result<(), EigenError> {
    if keep < sol.eigenvalues.len() {
        sol.next_estimate = Some(sol.eigenvalues[keep]);
        sol.eigenvalues.truncate(keep);
        sol.residuals.truncate(keep);
        sol.vectors = sol.vectors.columns(0, keep);
    }
    Ok(())
}
