//! The eigenvalues nearest σ with a proof of completeness: block Krylov–Schur, then the
//! inertia count; an eigenvalue the count says is missing (a copy of a multiple eigenvalue
//! that a small block did not see) is searched for with the found vectors deflated.

use std::time::Instant;

use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_multifrontal::{Analysis, Factor, FactorOptions};

use crate::check::{check_completeness, Completeness};
use crate::krylov_schur::{krylov_schur, EigenSolution, KrylovSchurOptions};
use crate::st::{ShiftInvert, ShiftedMatrix};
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
}

impl Default for DriverOptions {
    fn default() -> Self {
        DriverOptions { ks: KrylovSchurOptions::default(), check: true, max_rounds: 4, factor: FactorOptions::default() }
    }
}

/// Eigenpairs with the completeness verdict.
pub struct DriverResult {
    pub solution: EigenSolution,
    pub completeness: Option<Completeness>,
    /// Krylov–Schur runs (more than 1: eigenvalues were found missing and then found)
    pub rounds: usize,
    /// seconds in the completeness factorizations
    pub time_check_s: f64,
}

/// The n_EV eigenvalues of (K, M) above σ (σ below the wanted part of the spectrum, e.g.
/// the default negative shift), from the factor of K − σM. The window checked is (σ, b)
/// with b between the n_EV-th eigenvalue and the next; when a cluster straddles b its
/// members below b are returned too, so the result may hold more than n_EV pairs.
/// `shifted` is refilled for the checks (the caller's `factor` stays valid). Collective.
#[allow(clippy::too_many_arguments)]
pub fn nearest_eigenpairs(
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
    let nu_sigma = factor.inertia().negative;
    let mut op = ShiftInvert::new(m, factor, sigma);
    let mut sol = krylov_schur(comm, &mut op, k, m, &opts.ks, deflate)?;
    let mut rounds = 1;
    let mut time_check = 0.0;
    let mut completeness = None;
    if opts.check {
        loop {
            let lam = &sol.eigenvalues;
            let cut = lam[nev.min(lam.len()) - 1];
            let next = lam.get(nev).copied().or(sol.next_estimate).filter(|&x| x > cut);
            let scale = cut.abs().max(1e-300);
            let hi = match next {
                Some(nx) if nx - cut > 1e-6 * scale => cut + 0.25 * (nx - cut),
                _ => cut + 1e-6 * scale,
            };
            let t = Instant::now();
            let c = check_completeness(comm, shifted, k, m, analysis, &opts.factor, lam, sigma, Some(nu_sigma), hi)?;
            time_check += t.elapsed().as_secs_f64();
            let missing = c.expected.saturating_sub(c.found);
            let done = c.complete || missing == 0 || rounds >= opts.max_rounds;
            completeness = Some(c);
            if done {
                break;
            }
            tracing::info!(
                "the inertia count says {missing} eigenvalue(s) below {hi:e} were missed; searching with the found ones deflated"
            );
            rounds += 1;
            let known = sol.vectors.clone();
            let known_l = sol.eigenvalues.clone();
            let ks = KrylovSchurOptions {
                nev: known.ncols() + missing,
                seed: opts.ks.seed.wrapping_add(rounds as u64 * 7919),
                basis_size: opts.ks.basis_size.map(|b| b.max(known.ncols() + missing + 2 * opts.ks.block_size)),
                ..opts.ks.clone()
            };
            let stats_before = sol.stats.clone();
            let mut op = ShiftInvert::new(m, factor, sigma);
            sol = krylov_schur(comm, &mut op, k, m, &ks, Some((&known, &known_l)))?;
            sol.stats.n_solves += stats_before.n_solves;
            sol.stats.n_restarts += stats_before.n_restarts;
            sol.stats.time_solve_s += stats_before.time_solve_s;
            sol.stats.time_orthogonalization_s += stats_before.time_orthogonalization_s;
            sol.stats.time_dense_s += stats_before.time_dense_s;
            sol.stats.time_residual_s += stats_before.time_residual_s;
            sol.stats.time_total_s += stats_before.time_total_s;
        }
        // keep what lies in the proven window (at least n_EV when complete)
        if let Some(c) = &completeness {
            if c.complete {
                let keep = sol.eigenvalues.iter().filter(|&&l| l < c.hi).count().max(nev.min(sol.eigenvalues.len()));
                truncate(&mut sol, keep)?;
            }
        }
    } else {
        truncate(&mut sol, nev)?;
    }
    Ok(DriverResult { solution: sol, completeness, rounds, time_check_s: time_check })
}

fn truncate(sol: &mut EigenSolution, keep: usize) -> Result<(), EigenError> {
    if keep < sol.eigenvalues.len() {
        sol.next_estimate = Some(sol.eigenvalues[keep]);
        sol.eigenvalues.truncate(keep);
        sol.residuals.truncate(keep);
        sol.vectors = sol.vectors.columns(0, keep);
    }
    Ok(())
}
