//! Modal reduction: V = [φ₁ … φ_n] (M-normalized), optionally with static correction
//! modes (K − σM)⁻¹B, σ the small negative base shift, orthogonalized against the modes
//! (on a free body this removes their rigid-body part).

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
    /// all modes up to this frequency (Hz) instead of `n`
    pub f_max_hz: Option<f64>,
    /// add the static correction modes of the input B
    pub static_correction: bool,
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
    let n = match (opts.n, opts.f_max_hz) {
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
    let eigenvalues: Vec<f64> = modes.solution.eigenvalues[..n].to_vec();
    let mut v = modes.solution.vectors.columns(0, n);
    let scale = p.k.norm_one(comm) / p.m.norm_one(comm).max(f64::MIN_POSITIVE);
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
    if opts.static_correction {
        let b = b.ok_or_else(|| MorError::Invalid("modal: static correction needs an input set (interface)".into()))?;
        let (_, factor) = session.base_factor()?;
        let mut x = factor.solve(comm, b)?;
        let mut orth = Orthogonalizer::new(InnerProduct::Matrix(&p.m));
        let (_, before) = orth.project_out(comm, &v, &mut x)?;
        let o = orth.orthonormalize(comm, &x, Some(&before))?;
        static_columns = o.q.ncols();
        v.append(&o.q)?;
    }
    Ok(ModalBasis { v, eigenvalues, rigid, exact_rigid, static_columns })
}
