//! The entry point for the pairs nearest a shift: one Krylov–Schur run at the factor's
//! shift ([`crate::driver`]) or, for more than [`PLAN_SLICES_ABOVE`] pairs above a shift
//! below the spectrum, planned windows ([`crate::windows`]).

use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_multifrontal::{Analysis, Factor};

use crate::driver::{nearest_direct, DriverOptions, DriverResult};
use crate::st::ShiftedMatrix;
use crate::windows::{lowest_by_windows, PLAN_SLICES_ABOVE};
use crate::EigenError;

/// The n_EV eigenvalues of (K, M) nearest σ on both sides (|λ − σ| smallest; below the
/// spectrum, e.g. the default negative shift, the n_EV lowest), from the factor of K − σM
/// (σ here is the factor's shift). The window proven by the inertia counts is (σ − r, σ + r)
/// with r between the n_EV-th distance and the next ([`crate::target`]); a cluster cut by
/// n_EV is returned whole (more than n_EV pairs, said in `notes`). `shifted` is refilled
/// for the checks (the caller's `factor` stays valid). Collective.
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
    let below_spectrum = factor.stats().static_pivots == 0 && factor.inertia().negative == 0;
    if opts.check && opts.ks.nev > PLAN_SLICES_ABOVE && below_spectrum {
        return lowest_by_windows(comm, k, m, analysis, shifted, factor, sigma, deflate, opts);
    }
    nearest_direct(comm, k, m, analysis, shifted, factor, sigma, deflate, opts)
}
