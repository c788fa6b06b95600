//! Moment matching: one merged basis of the block Krylov spaces
//! K_{q_j}((K − σ_jM)⁻¹M, (K − σ_jM)⁻¹B), σ_j = (2πf_j)², M-orthonormal, for a one-sided
//! Galerkin projection that keeps the second-order structure and symmetry. The reduced
//! transfer function then matches the full one and its first 2q_j − 1 derivatives in ω²
//! at every f_j (q_j block moments).

use femor_distmat::DistMultiVec;
use femor_eigen::{block_arnoldi, ArnoldiStats, EigenError, ExpansionPoint, InnerProduct, ShiftInvert};
use femor_multifrontal::FactorError;

use crate::session::Session;
use crate::MorError;

/// Expansion frequencies (Hz) and block moments per point.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MomentMatchingOptions {
    pub frequencies_hz: Vec<f64>,
    /// one value for all points, or one per point
    pub moments: Vec<usize>,
}

/// The basis and its figures.
pub struct KrylovBasis {
    pub v: DistMultiVec,
    pub stats: ArnoldiStats,
}

/// Builds the moment-matching basis for inputs `b`. Collective.
pub fn moment_matching_basis(
    session: &mut Session<'_>,
    b: &DistMultiVec,
    opts: &MomentMatchingOptions,
) -> Result<KrylovBasis, MorError> {
    let comm = session.comm;
    let p = session.problem;
    if opts.frequencies_hz.is_empty() {
        return Err(MorError::Invalid("moment matching: at least one expansion frequency is required".into()));
    }
    let q: Vec<usize> = match opts.moments.len() {
        0 => vec![1; opts.frequencies_hz.len()],
        1 => vec![opts.moments[0]; opts.frequencies_hz.len()],
        l if l == opts.frequencies_hz.len() => opts.moments.clone(),
        l => {
            return Err(MorError::Invalid(format!(
                "moment matching: {l} moment counts for {} expansion frequencies (give one, or one per frequency)",
                opts.frequencies_hz.len()
            )))
        }
    };
    if let Some(&f) = opts.frequencies_hz.iter().find(|&&f| !(f >= 0.0 && f.is_finite())) {
        return Err(MorError::Invalid(format!("moment matching: expansion frequency {f} Hz is not a non-negative number")));
    }
    if q.contains(&0) {
        return Err(MorError::Invalid("moment matching: every expansion point needs at least one moment".into()));
    }
    let mut v = DistMultiVec::zeros(comm, p.k.row_map().clone(), 0);
    let mut stats = ArnoldiStats::default();
    for (&f, &qj) in opts.frequencies_hz.iter().zip(&q) {
        let sigma = (2.0 * std::f64::consts::PI * f).powi(2);
        let factor = session.factor_at(sigma).map_err(|e| match e {
            FactorError::Singular { count, .. } => MorError::AtEigenfrequency {
                f_hz: f,
                sigma,
                null_pivots: count,
                hint: if f == 0.0 {
                    "; 0 Hz is a (rigid-body) eigenfrequency of a free body: expand at a small positive frequency instead".into()
                } else {
                    format!("; move the expansion point off the resonance, e.g. to {:.6} Hz", f * (1.0 + 1e-3))
                },
            },
            e => MorError::Eigen(EigenError::factor(sigma, e)),
        })?;
        let mut op = ShiftInvert::new(&p.m, &factor, sigma);
        let mut points = [ExpansionPoint { op: &mut op, moments: qj }];
        // each point's chain merges into the basis built so far
        let (chain, s) = block_arnoldi(comm, &mut points, b, InnerProduct::Matrix(&p.m))?;
        let mut orth = femor_eigen::Orthogonalizer::new(InnerProduct::Matrix(&p.m));
        let mut c = chain;
        let width = c.ncols();
        let (_, before) = orth.project_out(comm, &v, &mut c)?;
        let o = orth.orthonormalize(comm, &c, Some(&before))?;
        stats.n_solves += s.n_solves;
        stats.deflated.push(s.deflated[0] + width - o.q.ncols());
        stats.columns.push(o.q.ncols());
        stats.time_solve_s += s.time_solve_s;
        stats.time_orthogonalization_s += s.time_orthogonalization_s + orth.time_s;
        v.append(&o.q)?;
    }
    Ok(KrylovBasis { v, stats })
}
