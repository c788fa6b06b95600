//! Block Arnoldi for moment matching: an orthonormal basis of
//! K_q((K − σM)⁻¹M, (K − σM)⁻¹B) for a block B, for several expansion points merged.
//!
//! Each point builds its own chain (so that deflation inside a chain is exact: a column
//! that depends on the chain's earlier blocks adds nothing, and neither do its images);
//! the chains are then merged into one basis with a rank-revealing orthogonalization.

use std::time::Instant;

use femor_distmat::{Comm, DistMultiVec};

use crate::basis::{InnerProduct, Orthogonalizer};
use crate::st::{Operator, ShiftInvert};
use crate::EigenError;

/// Figures of a block Arnoldi run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ArnoldiStats {
    pub n_solves: usize,
    /// columns dropped as (nearly) dependent, per expansion point
    pub deflated: Vec<usize>,
    /// basis columns contributed by each point
    pub columns: Vec<usize>,
    pub time_solve_s: f64,
    pub time_orthogonalization_s: f64,
}

/// One expansion point: the operator at σ_j and the number of block moments q_j.
pub struct ExpansionPoint<'o, 'a> {
    pub op: &'o mut ShiftInvert<'a>,
    pub moments: usize,
}

/// The merged basis (orthonormal in `ip`) of the block Krylov spaces of all points. Collective.
pub fn block_arnoldi(
    comm: &Comm,
    points: &mut [ExpansionPoint<'_, '_>],
    b: &DistMultiVec,
    ip: InnerProduct<'_>,
) -> Result<(DistMultiVec, ArnoldiStats), EigenError> {
    let mut orth = Orthogonalizer::new(ip);
    let mut stats = ArnoldiStats::default();
    let mut basis = DistMultiVec::zeros(comm, b.map().clone(), 0);
    let bnorm: Vec<f64> = b.column_norms(comm);
    if bnorm.iter().all(|&x| x == 0.0) {
        return Err(EigenError::Invalid("the input block B is zero".into()));
    }
    for p in points.iter_mut() {
        if p.moments == 0 {
            return Err(EigenError::Invalid(format!("expansion point σ = {:e} with 0 moments", p.op.sigma())));
        }
        let t = Instant::now();
        let solves0 = p.op.stats().n_solves;
        let time0 = p.op.stats().time_solve_s;
        let mut chain = DistMultiVec::zeros(comm, b.map().clone(), 0);
        let mut deflated = 0;
        let mut w = p.op.solve(comm, b)?;
        for moment in 0..p.moments {
            if moment > 0 {
                let last = chain.ncols();
                let prev = w.ncols();
                w = p.op.apply(comm, &chain.columns(last - prev, last))?;
            }
            let width = w.ncols();
            let (_, before) = orth.project_out(comm, &chain, &mut w)?;
            let o = orth.orthonormalize(comm, &w, Some(&before))?;
            deflated += width - o.q.ncols();
            if o.q.ncols() == 0 {
                break;
            }
            chain.append(&o.q)?;
            w = o.q;
        }
        // merge into the global basis
        let mut c = chain;
        let width = c.ncols();
        let (_, before) = orth.project_out(comm, &basis, &mut c)?;
        let o = orth.orthonormalize(comm, &c, Some(&before))?;
        deflated += width - o.q.ncols();
        stats.columns.push(o.q.ncols());
        basis.append(&o.q)?;
        stats.deflated.push(deflated);
        stats.n_solves += p.op.stats().n_solves - solves0;
        stats.time_solve_s += p.op.stats().time_solve_s - time0;
        tracing::debug!("block Arnoldi at σ = {:e}: {} columns in {:.2} s", p.op.sigma(), o.q.ncols(), t.elapsed().as_secs_f64());
    }
    stats.time_orthogonalization_s = orth.time_s;
    Ok((basis, stats))
}
