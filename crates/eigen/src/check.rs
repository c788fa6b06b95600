//! Checks that do not trust the solver: true residuals of the original problem, the
//! inertia count that proves no eigenvalue was missed, and the null space of M.

use femor_distmat::{Comm, DistCsr, DistMultiVec, ReduceOp};
use femor_multifrontal::{Analysis, FactorError, FactorOptions};

use crate::st::ShiftedMatrix;
use crate::EigenError;

/// Rayleigh quotients λ = xᵀKx / xᵀMx and true relative residuals
/// ‖Kx − λMx‖ / (|λ|‖Mx‖ + ‖Kx‖) of the columns of `x`.
///
/// For a rigid-body mode (λ ≈ 0, ‖Kx‖ below 1e-6·‖K‖₁‖x‖) that quotient is ≈ 1 by
/// cancellation whatever the accuracy, so there the denominator is ‖K‖₁‖x‖ (the
/// backward error of the eigenvalue 0). Collective.
pub fn true_residuals(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    k_norm1: f64,
    x: &DistMultiVec,
) -> Result<(Vec<f64>, Vec<f64>), EigenError> {
    let r = rayleigh_and_residuals(comm, k, m, k_norm1, x)?;
    Ok((r.lambda, r.residuals))
}

/// [`true_residuals`] plus xᵀMx per column (all three are computed from one product with
/// K and one with M; the quotient and the relative residual do not depend on the scale
/// of x, so a caller may normalize afterwards). Collective.
pub fn rayleigh_and_residuals(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    k_norm1: f64,
    x: &DistMultiVec,
) -> Result<RayleighResiduals, EigenError> {
    residuals_at(comm, k, m, k_norm1, x, None)
}

/// Columns multiplied at a time by the checks: their products' blocks stay this narrow
/// whatever the number of pairs.
const CHECK_COLUMNS: usize = 16;

/// True relative residuals of the columns of x at the eigenvalues `lambda` (`None`: their
/// Rayleigh quotients, returned too), and xᵀMx; K·X and M·X are made
/// [`CHECK_COLUMNS`] columns at a time. Collective.
fn residuals_at(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    k_norm1: f64,
    x: &DistMultiVec,
    lambda: Option<&[f64]>,
) -> Result<RayleighResiduals, EigenError> {
    let mut out = RayleighResiduals { lambda: vec![], residuals: vec![], xmx: vec![] };
    for c0 in (0..x.ncols()).step_by(CHECK_COLUMNS) {
        let c1 = (c0 + CHECK_COLUMNS).min(x.ncols());
        let xs = x.columns(c0, c1);
        let (kx, mx) = k_and_m_products(comm, k, m, &xs)?;
        let xmx = DistMultiVec::column_dots(comm, &xs, &mx)?;
        let l = match lambda {
            Some(l) => l[c0..c1].to_vec(),
            None => quotients(&DistMultiVec::column_dots(comm, &xs, &kx)?, &xmx),
        };
        out.residuals.extend(residuals_from_products(comm, k_norm1, &xs, &kx, &mx, &l)?);
        out.lambda.extend(l);
        out.xmx.extend(xmx);
    }
    Ok(out)
}

/// KX and MX. Collective.
fn k_and_m_products(comm: &Comm, k: &DistCsr, m: &DistCsr, x: &DistMultiVec) -> Result<(DistMultiVec, DistMultiVec), EigenError> {
    let mut kx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
    let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
    k.spmm(comm, x, &mut kx)?;
    m.spmm(comm, x, &mut mx)?;
    Ok((kx, mx))
}

/// Rayleigh quotients xᵀKx / xᵀMx (∞ where xᵀMx = 0).
fn quotients(xkx: &[f64], xmx: &[f64]) -> Vec<f64> {
    xkx.iter().zip(xmx).map(|(&a, &b)| if b != 0.0 { a / b } else { f64::INFINITY }).collect()
}

/// Rayleigh quotients, true relative residuals and xᵀMx of a block's columns.
pub struct RayleighResiduals {
    pub lambda: Vec<f64>,
    pub residuals: Vec<f64>,
    pub xmx: Vec<f64>,
}

/// The eigenpairs after a Rayleigh–Ritz step on span X.
pub struct RitzPolish {
    /// X U: XᵀMX = I to round-off
    pub vectors: DistMultiVec,
    /// the Ritz values, ascending
    pub lambda: Vec<f64>,
    pub residuals: Vec<f64>,
}

/// The Rayleigh–Ritz step on span X: the dense pencil (XᵀKX, XᵀMX) = (H, G) gives
/// X U with (XU)ᵀ M (XU) = I to round-off, λ the Ritz values and their true residuals.
/// Pairs purified one restart at a time, or merged from several shifts, are M-orthogonal
/// only to the accuracy of their residuals (1e-9 where eigenvalues cluster); in the span
/// of good eigenvectors the step keeps them as good and makes the basis M-orthonormal.
/// Returns the products' figures of X as it was, and the step's result unless G is not
/// positive definite (dependent columns). One product of X with K and one with M, each
/// [`CHECK_COLUMNS`] columns at a time. With `keep_products` the products are kept whole
/// and the polished pairs' residuals come from KX·U and MX·U (four blocks of X's width
/// beside X: for a caller that has released a larger basis); otherwise X U is multiplied
/// by K and M again, so that the memory beyond X and XU is a few narrow blocks.
/// Collective.
pub fn rayleigh_ritz(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    k_norm1: f64,
    x: &DistMultiVec,
    keep_products: bool,
) -> Result<(RayleighResiduals, Option<RitzPolish>), EigenError> {
    let c = x.ncols();
    let mut h = faer::Mat::<f64>::zeros(c, c);
    let mut g = faer::Mat::<f64>::zeros(c, c);
    let mut before = RayleighResiduals { lambda: vec![], residuals: vec![], xmx: vec![] };
    let kc = if keep_products { c } else { 0 };
    let mut kept = (DistMultiVec::zeros(comm, x.map().clone(), kc), DistMultiVec::zeros(comm, x.map().clone(), kc));
    for c0 in (0..c).step_by(CHECK_COLUMNS) {
        let c1 = (c0 + CHECK_COLUMNS).min(c);
        let xs = x.columns(c0, c1);
        let (kx, mx) = k_and_m_products(comm, k, m, &xs)?;
        let hc = DistMultiVec::gram(comm, x, &kx)?;
        let gc = DistMultiVec::gram(comm, x, &mx)?;
        h.as_mut().subcols_mut(c0, c1 - c0).copy_from(&hc);
        g.as_mut().subcols_mut(c0, c1 - c0).copy_from(&gc);
        let xmx: Vec<f64> = (c0..c1).map(|j| g[(j, j)]).collect();
        let lambda = quotients(&(c0..c1).map(|j| h[(j, j)]).collect::<Vec<_>>(), &xmx);
        before.residuals.extend(residuals_from_products(comm, k_norm1, &xs, &kx, &mx, &lambda)?);
        before.lambda.extend(lambda);
        before.xmx.extend(xmx);
        if keep_products {
            kept.0.set_columns(c0, &kx)?;
            kept.1.set_columns(c0, &mx)?;
        }
    }
    // (the pencil routine reads G's lower triangle and symmetrizes the projected H)
    let Some((mu, u)) = crate::projected::generalized_symmetric(&h, &g) else {
        return Ok((before, None));
    };
    let vectors = x.mul_small(u.as_ref())?;
    let residuals = if keep_products {
        let (kx, mx) = kept;
        let kxu = kx.mul_small(u.as_ref())?;
        drop(kx);
        let mxu = mx.mul_small(u.as_ref())?;
        drop(mx);
        residuals_from_products(comm, k_norm1, &vectors, &kxu, &mxu, &mu)?
    } else {
        residuals_at(comm, k, m, k_norm1, &vectors, Some(&mu))?.residuals
    };
    Ok((before, Some(RitzPolish { vectors, lambda: mu, residuals })))
}

/// Whether a Rayleigh–Ritz step keeps the pairs' accuracy: its worst residual at most twice
/// the old worst (round-off moves residuals of 1e-16 both ways) or 1e-14, and never above τ
/// where the old ones were below.
pub fn polish_keeps_residuals(old: &[f64], new: &[f64], tol: f64) -> bool {
    let worst = |r: &[f64]| r.iter().copied().fold(0.0, f64::max);
    let (wo, wn) = (worst(old), worst(new));
    wn <= (2.0 * wo).max(1e-14).min(tol.max(wo))
}

/// The relative residuals of [`true_residuals`] from the products KX, MX and eigenvalues.
pub fn residuals_from_products(
    comm: &Comm,
    k_norm1: f64,
    x: &DistMultiVec,
    kx: &DistMultiVec,
    mx: &DistMultiVec,
    lambda: &[f64],
) -> Result<Vec<f64>, EigenError> {
    let c = x.ncols();
    let kn = kx.column_norms(comm);
    let mn = mx.column_norms(comm);
    let xn = x.column_norms(comm);
    // ‖Kx − λMx‖ without forming the residual block
    let mut rn: Vec<f64> =
        (0..c).map(|j| kx.col(j).iter().zip(mx.col(j)).map(|(&a, &b)| (a - lambda[j] * b) * (a - lambda[j] * b)).sum()).collect();
    comm.allreduce_slice(&mut rn, ReduceOp::Sum);
    let rn: Vec<f64> = rn.into_iter().map(f64::sqrt).collect();
    Ok((0..c)
        .map(|j| {
            let rigid = kn[j] < 1e-6 * k_norm1 * xn[j];
            let den = if rigid { k_norm1 * xn[j] } else { lambda[j].abs() * mn[j] + kn[j] };
            if den > 0.0 {
                rn[j] / den
            } else {
                0.0
            }
        })
        .collect())
}

/// The number of eigenvalues of (K, M) below σ: the negative inertia of K − σM
/// (Sylvester; M positive semi-definite). Refills `shifted` and factors it for the
/// inertia alone (no factor is kept: the memory is the active fronts'). Collective.
pub fn count_below(
    comm: &Comm,
    shifted: &mut ShiftedMatrix,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    sigma: f64,
    opts: &FactorOptions,
) -> Result<usize, EigenError> {
    shifted.set_shift(k, m, sigma)?;
    // a count needs the exact inertia: static pivoting (a solve strategy) perturbs it
    let opts = FactorOptions { static_pivoting: false, ..opts.clone() };
    Ok(shifted.inertia(comm, analysis, &opts)?.inertia.negative)
}

/// Outcome of the completeness check over the window (lo, hi).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Completeness {
    pub lo: f64,
    pub hi: f64,
    /// eigenvalues in (lo, hi) by the inertia counts
    pub expected: usize,
    /// computed eigenvalues in (lo, hi)
    pub found: usize,
    pub complete: bool,
    pub message: String,
}

/// Compares the computed eigenvalues in (lo, hi) with ν(K − hi·M) − ν(K − lo·M).
/// `count_lo` is ν(K − lo·M) when already known (e.g. from the factorization at the shift).
/// A bound that lands on an eigenvalue (singular factor) is moved outward by 1e-6 of
/// max(|bound|, hi − lo), then by ten times more, up to 1e-2; then (a bound near 0) by
/// 1e-10 … 1e-6 of ‖K‖₁/‖M‖₁. Collective.
#[allow(clippy::too_many_arguments)]
pub fn check_completeness(
    comm: &Comm,
    shifted: &mut ShiftedMatrix,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    opts: &FactorOptions,
    computed: &[f64],
    lo: f64,
    count_lo: Option<usize>,
    hi: f64,
) -> Result<Completeness, EigenError> {
    // steps relative to the bound or the window's width, then (a bound near 0, within the
    // null-pivot test of a cluster there) to 1e-4·‖K‖₁/‖M‖₁
    let width = (hi - lo).abs();
    let mut count = |s0: f64, up: bool| -> Result<(f64, usize), EigenError> {
        let mut bases = vec![s0.abs().max(width).max(1e-300)];
        let mut s = s0;
        for attempt in 0..10 {
            match count_below(comm, shifted, k, m, analysis, s, opts) {
                Ok(c) => return Ok((s, c)),
                Err(EigenError::Factor { source: FactorError::Singular { .. }, .. }) => {
                    if attempt == 5 {
                        let mn = m.norm_one(comm);
                        bases.push(if mn > 0.0 { 1e-4 * k.norm_one(comm) / mn } else { bases[0] });
                    }
                    let (base, p) = if attempt < 5 { (bases[0], attempt) } else { (bases[1], attempt - 5) };
                    let step = 1e-6 * 10f64.powi(p) * base;
                    s = if up { s0 + step } else { s0 - step };
                }
                Err(e) => return Err(e),
            }
        }
        Err(EigenError::Invalid(format!("K − σM stays singular near σ = {s:e}")))
    };
    let (lo, nlo) = match count_lo {
        Some(c) => (lo, c),
        None => count(lo, false)?,
    };
    let (hi, nhi) = count(hi, true)?;
    let expected = nhi.saturating_sub(nlo);
    let found = computed.iter().filter(|&&l| l > lo && l < hi).count();
    let complete = expected == found;
    let message = if complete {
        format!("no eigenvalue missed: {found} eigenvalue(s) in ({lo:.6e}, {hi:.6e}), as the inertia counts say")
    } else {
        format!(
            "eigenvalue count off: the inertia counts say {expected} in ({lo:.6e}, {hi:.6e}) (ν = {nlo} at the lower, {nhi} at the upper bound), {found} were computed"
        )
    };
    Ok(Completeness { lo, hi, expected, found, complete, message })
}

/// What the factorization of M says about it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MassCheck {
    pub null_dimension: usize,
    pub negative_eigenvalues: usize,
    /// DOF where null pivots were found (first 100)
    pub null_pivot_dofs: Vec<usize>,
}

/// The dimension of M's null space (and whether M is indefinite): M is factored on the
/// pattern of `shifted` with null pivots allowed; `shifted` is left at its shift. Collective.
pub fn mass_check(
    comm: &Comm,
    shifted: &mut ShiftedMatrix,
    k: &DistCsr,
    m: &DistCsr,
    analysis: &Analysis,
    opts: &FactorOptions,
) -> Result<MassCheck, EigenError> {
    let sigma = shifted.sigma;
    shifted.refill(k, m, 0.0, 1.0)?;
    // the null space is counted by null pivots, which static pivoting would replace
    let o = FactorOptions { allow_singular: true, static_pivoting: false, ..opts.clone() };
    shifted.factorizations.set(shifted.factorizations.get() + 1);
    let s = femor_multifrontal::Factor::inertia_only(comm, analysis, &shifted.a, &o)
        .map_err(|e| EigenError::factor(f64::INFINITY, e));
    shifted.set_shift(k, m, sigma)?;
    let s = s?;
    Ok(MassCheck {
        null_dimension: s.inertia.zero,
        negative_eigenvalues: s.inertia.negative,
        null_pivot_dofs: s.null_pivot_dofs.clone(),
    })
}

/// [`mass_check`] for a model on its own, e.g. at import, where no analysis exists yet:
/// M is factored on the pattern of K + M (every DOF keeps its diagonal, also a massless
/// one), with an analysis made here and dropped after. Collective.
pub fn mass_check_alone(comm: &Comm, k: &DistCsr, m: &DistCsr, opts: &FactorOptions) -> Result<MassCheck, EigenError> {
    let mut shifted = ShiftedMatrix::new(comm, k, m, 0.0)?;
    let analysis = Analysis::new(comm, &shifted.a, &femor_multifrontal::AnalysisOptions::default())
        .map_err(|e| EigenError::factor(f64::INFINITY, e))?;
    mass_check(comm, &mut shifted, k, m, &analysis, opts)
}
