//! Modal reduction: V = [φ₁ … φ_n] (M-normalized), optionally with static correction
//! modes K⁻¹B orthogonalized against the modes, solved with the base factorization of
//! K − σM (σ < 0 small) and corrected until they satisfy K x = B to round-off (σ is not
//! small next to the low eigenvalues: (K − σM)⁻¹B alone is not K⁻¹B). On a free body K is singular and the
//! loads are first made self-equilibrated by inertia relief, B_e = (I − MΦ_rΦ_rᵀ)B with
//! Φ_r the M-orthonormal rigid-body modes, so that (K − σM)⁻¹B_e has no rigid-body part
//! at all (Φ_rᵀB_e = 0): the residual flexibility of the elastic modes, not a rigid motion
//! of size 1/|σ| removed afterwards by cancellation.

use femor_distmat::{Comm, DistMultiVec};
use femor_eigen::{InnerProduct, Orthogonalizer};
use femor_io::model::FeModel;

use crate::session::Session;
use crate::MorError;

/// What a modal reduction keeps.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ModalOptions {
    /// number of modes
    pub n: Option<usize>,
    /// number of elastic modes: `n` is this plus the rigid-body modes found
    pub n_elastic: Option<usize>,
    /// all modes up to this frequency (Hz) instead of `n`
    pub f_max_hz: Option<f64>,
    /// add the static correction modes of the input B
    pub static_correction: bool,
}

/// The number of rigid-body modes (eigenvalues below [`RIGID_FRACTION`] ‖K‖₁/‖M‖₁) among
/// the lowest, found with the `n_elastic` elastic ones above them. Collective.
fn rigid_count(session: &mut Session<'_>, n_elastic: usize) -> Result<usize, MorError> {
    let p = session.problem;
    let scale = p.k.norm_one(session.comm) / p.m.norm_one(session.comm).max(f64::MIN_POSITIVE);
    let mut nev = n_elastic + femor_eigen::target::MAX_RIGID;
    loop {
        if nev >= p.n() {
            return Err(MorError::Invalid(format!(
                "modal: n_elastic = {n_elastic} is not smaller than the number of DOF ({})",
                p.n()
            )));
        }
        let all = &session.lowest_modes(nev)?.solution.eigenvalues;
        let rigid = all.iter().filter(|&&l| l.abs() < RIGID_FRACTION * scale).count();
        if rigid + n_elastic <= all.len() {
            return Ok(rigid);
        }
        nev = rigid + n_elastic;
    }
}

/// The basis and what it holds.
pub struct ModalBasis {
    pub v: DistMultiVec,
    /// eigenvalues of the kept modes
    pub eigenvalues: Vec<f64>,
    /// rigid-body modes among them (replaced by exact ones where node coordinates exist)
    pub rigid: usize,
    pub exact_rigid: bool,
    /// static correction columns kept (after deflation)
    pub static_columns: usize,
    /// correction steps of the static solve K x = B_e after the first shifted solve
    pub static_steps: usize,
}

/// Correction steps of the static solve at most, and the relative change that ends them.
const MAX_STATIC_STEPS: usize = 60;
const STATIC_TOL: f64 = 1e-13;
/// Static columns below this fraction of their norm after projection are dropped.
const STATIC_DEFLATION: f64 = 1e-8;

fn fro(comm: &Comm, x: &DistMultiVec) -> f64 {
    x.column_norms(comm).iter().map(|n| n * n).sum::<f64>().sqrt()
}

/// |λ| below this fraction of ‖K‖₁/‖M‖₁ is a rigid-body mode (round-off level).
pub const RIGID_FRACTION: f64 = 1e-10;

/// Builds the modal basis. `b`: the inputs (for static correction). Collective.
pub fn modal_basis(
    session: &mut Session<'_>,
    model: Option<&FeModel>,
    opts: &ModalOptions,
    b: Option<&DistMultiVec>,
) -> Result<ModalBasis, MorError> {
    let comm: &Comm = session.comm;
    let p = session.problem;
    let n = match (opts.n.or(opts.n_elastic), opts.f_max_hz) {
        (Some(k), None) if opts.n.is_none() => k + rigid_count(session, k)?,
        (Some(n), None) => n,
        (None, Some(f)) => {
            if f <= 0.0 {
                return Err(MorError::Invalid(format!("modal: f_max_hz must be positive, got {f}")));
            }
            let count = session.count_below((2.0 * std::f64::consts::PI * f).powi(2))?;
            if count == 0 {
                return Err(MorError::Invalid(format!("modal: no eigenfrequency below f_max = {f} Hz")));
            }
            count
        }
        (Some(_), Some(_)) => return Err(MorError::Invalid("modal: give either n or f_max_hz, not both".into())),
        (None, None) => return Err(MorError::Invalid("modal: n or f_max_hz is required".into())),
    };
    if n == 0 {
        return Err(MorError::Invalid("modal: n must be at least 1".into()));
    }
    if n >= p.n() {
        return Err(MorError::Invalid(format!("modal: n = {n} is not smaller than the number of DOF ({})", p.n())));
    }
    let modes = session.lowest_modes(n)?;
    let scale = p.k.norm_one(comm) / p.m.norm_one(comm).max(f64::MIN_POSITIVE);
    let all = &modes.solution.eigenvalues;
    let mut n = n;
    // more than 6 values "at 0" means a stiff part (a penalty) dominates ‖K‖₁/‖M‖₁ and the
    // cluster floor says nothing about them: no cluster rule then
    let near_zero = all.iter().filter(|&&l| l.abs() <= femor_eigen::target::CLUSTER_FLOOR * scale).count();
    let rigid_cluster = near_zero <= femor_eigen::target::MAX_RIGID;
    if n < all.len() && rigid_cluster && femor_eigen::target::same_cluster(all[n - 1], all[n], scale) {
        let whole = (n..all.len()).find(|&j| !femor_eigen::target::same_cluster(all[j], all[n - 1], scale)).unwrap_or(all.len());
        if all[n - 1].abs() <= femor_eigen::target::CLUSTER_FLOOR * scale {
            let rigid = all.iter().filter(|&&l| l.abs() <= femor_eigen::target::CLUSTER_FLOOR * scale).count();
            return Err(MorError::Invalid(format!(
                "modal: n = {n} cuts the {rigid} rigid-body modes at 0 Hz: any {n} of them are an arbitrary choice of rigid motions; ask for n ≥ {rigid} (the rigid-body modes and n − {rigid} elastic ones) or clamp a set to remove the rigid-body motion"
            )));
        }
        tracing::warn!(
            "modal: n = {n} cuts a cluster of equal eigenvalues at {:.6} Hz (a subset would be an arbitrary choice of vectors): n = {whole} modes are kept",
            crate::reduced::hz(all[n - 1])
        );
        n = whole;
    }
    let eigenvalues: Vec<f64> = all[..n].to_vec();
    let mut v = modes.solution.vectors.columns(0, n);
    let rigid = eigenvalues.iter().filter(|&&l| l.abs() < RIGID_FRACTION * scale).count();
    let mut exact_rigid = false;
    if rigid == 6 && p.fixed.is_none() {
        if let Some(model) = model.filter(|m| m.nodes.is_some()) {
            let rb = p.rigid_body_modes(comm, model)?;
            if rb.ncols() == 6 {
                let mut nv = rb;
                nv.append(&v.columns(6, n))?;
                v = nv;
                exact_rigid = true;
            }
        }
    }
    let mut static_columns = 0;
    let mut static_steps = 0;
    if opts.static_correction {
        let b = b.ok_or_else(|| MorError::Invalid("modal: static correction needs an input set (interface)".into()))?;
        let (comm, problem) = (session.comm, session.problem);
        let base = session.base_factor()?;
        let (q, steps) = static_correction(comm, problem, base, &v, rigid, b)?;
        static_columns = q.ncols();
        static_steps = steps;
        v.append(&q)?;
    }
    Ok(ModalBasis { v, eigenvalues, rigid, exact_rigid, static_columns, static_steps })
}

/// The static correction of inputs `b` against the M-orthonormal basis `v` whose first
/// `rigid` columns are the rigid-body modes: the part of K⁻¹B_e (B_e = B after inertia
/// relief on a free body) M-orthogonal to `v`, M-orthonormalized, with the correction
/// steps the static solve took; solved with the factorization `factor` of K − σM (σ < 0
/// small next to the lowest eigenvalue not in `v`: the steps contract by |σ|/(λ − σ)).
/// Collective.
pub fn static_correction(
    comm: &Comm,
    p: &crate::problem::Problem,
    (sigma, factor): (f64, &femor_multifrontal::Factor),
    v: &DistMultiVec,
    rigid: usize,
    b: &DistMultiVec,
) -> Result<(DistMultiVec, usize), MorError> {
    let b_eq = if rigid > 0 && p.fixed.is_none() {
        // inertia relief: B − MΦ_r(Φ_rᵀB), Φ_r the first `rigid` (M-orthonormal) columns
        let phi_r = v.columns(0, rigid);
        let mut m_phi = DistMultiVec::zeros(comm, phi_r.map().clone(), rigid);
        p.m.spmm(comm, &phi_r, &mut m_phi)?;
        let c = DistMultiVec::gram(comm, &phi_r, b)?;
        let mut be = b.clone();
        be.add_mul_small(-1.0, &m_phi, c.as_ref())?;
        Some(be)
    } else {
        None
    };
    let rhs = b_eq.as_ref().unwrap_or(b);
    let mut orth = Orthogonalizer::new(InnerProduct::Matrix(&p.m));
    // K x = B_e solved with the factor of K − σM: x ← (K − σM)⁻¹(B_e − σMx), the kept
    // modes projected out each time (their part of x is not needed). Mode j's part
    // contracts by |σ|/(λ_j − σ) per step, so the slowest is λ_{n+1}'s.
    let mut x = factor.solve(comm, rhs)?;
    let (_, mut before) = orth.project_out(comm, v, &mut x)?;
    let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
    let mut steps = 0;
    for _ in 0..MAX_STATIC_STEPS {
        p.m.spmm(comm, &x, &mut mx)?;
        let mut r = rhs.clone();
        r.axpy(-sigma, &mx)?;
        let mut xn = factor.solve(comm, &r)?;
        (_, before) = orth.project_out(comm, v, &mut xn)?;
        let mut d = xn.clone();
        d.axpy(-1.0, &x)?;
        let change = fro(comm, &d) / fro(comm, &xn).max(f64::MIN_POSITIVE);
        x = xn;
        steps += 1;
        if change <= STATIC_TOL {
            break;
        }
    }
    // a column that keeps less than 1e-8 of its norm after the modes are projected out
    // is residual flexibility the modes already carry; its direction is round-off
    // amplified 1e8 times (and so differs with the rank count), so it is dropped
    orth.deflation_tol = STATIC_DEFLATION;
    let o = orth.orthonormalize(comm, &x, Some(&before))?;
    Ok((o.q, steps))
}
