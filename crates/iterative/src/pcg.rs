//! Block preconditioned conjugate gradients for A X = B with many right-hand sides.
//!
//! All active columns share one search space: the search block P is built from the
//! preconditioned residuals of every active column, so each column profits from the
//! directions the others found (fewer iterations than column-by-column CG), and one
//! product A P serves all columns. Two things make the block method robust (as in the
//! breakdown-free block CG of Ji and Li):
//! - P is made A-orthonormal with a rank-revealing step (eigen-decomposition of the
//!   scaled PᵀAP; directions below 1e-12 of the largest are dropped), so dependent or
//!   nearly dependent columns — e.g. right-hand sides that are combinations of others —
//!   shrink the block instead of breaking the iteration;
//! - a column whose relative residual ‖r_j‖/‖b_j‖ meets the tolerance leaves the active
//!   block (its solution is final), so converged columns cost nothing further.
//!
//! When all columns have converged on the recursive residual, the true residual B − AX
//! is formed; columns that drifted above the tolerance restart (at most three times).

use std::time::Instant;

use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec};

use crate::IterError;

/// M⁻¹: an SPD approximation of A⁻¹ applied to a block of residuals.
pub trait Preconditioner {
    /// Z = M⁻¹ R. Collective.
    fn apply(&mut self, comm: &Comm, r: &DistMultiVec) -> Result<DistMultiVec, IterError>;
}

/// No preconditioning (M = I).
pub struct Identity;

impl Preconditioner for Identity {
    fn apply(&mut self, _comm: &Comm, r: &DistMultiVec) -> Result<DistMultiVec, IterError> {
        Ok(r.clone())
    }
}

/// Parameters of block CG.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PcgOptions {
    /// per column: stop when ‖b_j − A x_j‖ ≤ tol ‖b_j‖
    pub tol: f64,
    pub max_iterations: usize,
}

impl Default for PcgOptions {
    fn default() -> Self {
        PcgOptions { tol: 1e-8, max_iterations: 1000 }
    }
}

/// The solution and how each column got there.
#[derive(Clone, Debug)]
pub struct PcgResult {
    pub x: DistMultiVec,
    /// per column: ‖r_j‖/‖b_j‖ at the start and after every iteration it was active
    pub history: Vec<Vec<f64>>,
    /// per column: iterations until it converged (or the maximum)
    pub iterations: Vec<usize>,
    pub converged: Vec<bool>,
    /// per column: the true relative residual ‖b_j − A x_j‖/‖b_j‖ at the end
    pub true_residual: Vec<f64>,
    /// block iterations (products with A and preconditioner applications)
    pub block_iterations: usize,
    /// search directions dropped as dependent, over all iterations
    pub dropped_directions: usize,
    /// columns that restarted because their true residual drifted above the tolerance
    pub restarts: usize,
    pub time_s: f64,
    pub time_precond_s: f64,
    pub time_matvec_s: f64,
}

impl PcgResult {
    pub fn all_converged(&self) -> bool {
        self.converged.iter().all(|&c| c)
    }

    pub fn max_iterations(&self) -> usize {
        self.iterations.iter().copied().max().unwrap_or(0)
    }
}

/// Relative eigenvalue of PᵀAP (scaled) below which a direction counts as dependent.
const DEPENDENT: f64 = 1e-12;

/// Restarts of columns whose true residual drifted.
const MAX_RESTARTS: usize = 3;

/// Solves A X = B (A SPD) by block PCG from X = 0. Collective.
pub fn block_pcg(
    comm: &Comm,
    a: &DistCsr,
    b: &DistMultiVec,
    precond: &mut dyn Preconditioner,
    opts: &PcgOptions,
) -> Result<PcgResult, IterError> {
    let t0 = Instant::now();
    if b.map() != a.row_map() || a.row_map() != a.col_map() {
        return Err(IterError::Invalid("block CG needs a square A and B distributed like its rows".into()));
    }
    if !(opts.tol > 0.0 && opts.tol < 1.0) {
        return Err(IterError::Invalid(format!("the CG tolerance must lie in (0, 1), got {}", opts.tol)));
    }
    let k = b.ncols();
    let map = a.row_map().clone();
    let bnorm = b.column_norms(comm);
    let mut x = DistMultiVec::zeros(comm, map.clone(), k);
    let mut history: Vec<Vec<f64>> = (0..k).map(|_| Vec::new()).collect();
    let mut iterations = vec![0usize; k];
    let mut converged = vec![false; k];
    let mut true_residual = vec![0.0; k];
    let (mut t_pre, mut t_mv) = (0.0, 0.0);
    let mut block_iterations = 0usize;
    let mut dropped = 0usize;
    let mut restarts = 0usize;
    // zero right-hand sides are solved by x = 0
    let mut active: Vec<usize> = (0..k).filter(|&j| bnorm[j] > 0.0).collect();
    for j in 0..k {
        if bnorm[j] == 0.0 {
            converged[j] = true;
            history[j].push(0.0);
        }
    }
    let mut r = b.select_columns(&active);
    let mut round = 0;
    while !active.is_empty() {
        let norms = r.column_norms(comm);
        for (c, &j) in active.iter().enumerate() {
            history[j].push(norms[c] / bnorm[j]);
        }
        // columns already meeting the tolerance (e.g. after a restart) stay done
        let still: Vec<usize> = (0..active.len()).filter(|&c| norms[c] > opts.tol * bnorm[active[c]]).collect();
        for c in 0..active.len() {
            if !still.contains(&c) {
                converged[active[c]] = true;
            }
        }
        active = still.iter().map(|&c| active[c]).collect();
        r = r.select_columns(&still);
        let mut p: Option<DistMultiVec> = None;
        let mut q_prev: Option<DistMultiVec> = None;
        let mut z;
        while !active.is_empty() && block_iterations < opts.max_iterations {
            let t = Instant::now();
            z = precond.apply(comm, &r)?;
            t_pre += t.elapsed().as_secs_f64();
            // new search block: Z + P β with β = −Qᵀ Z (P A-orthonormal, Q = A P)
            let mut pz = z;
            if let (Some(pp), Some(qq)) = (&p, &q_prev) {
                let beta = DistMultiVec::gram(comm, qq, &pz)?;
                pz.add_mul_small(-1.0, pp, beta.as_ref())?;
            }
            // A-orthonormalize with rank revealing
            let t = Instant::now();
            let mut qz = DistMultiVec::zeros(comm, map.clone(), pz.ncols());
            a.spmm(comm, &pz, &mut qz)?;
            t_mv += t.elapsed().as_secs_f64();
            let g = DistMultiVec::gram(comm, &pz, &qz)?;
            let s = pz.ncols();
            let d: Vec<f64> = (0..s).map(|i| g[(i, i)]).collect();
            if let Some(i) = d.iter().position(|&x| x.is_nan() || x < 0.0) {
                return Err(IterError::NotPositiveDefinite { iteration: block_iterations, curvature: d[i] });
            }
            let dmax = d.iter().copied().fold(0.0, f64::max);
            let dinv: Vec<f64> = d.iter().map(|&x| if x > DEPENDENT * dmax && x > 0.0 { 1.0 / x.sqrt() } else { 0.0 }).collect();
            let gs = Mat::<f64>::from_fn(s, s, |i, j| g[(i, j)] * dinv[i] * dinv[j]);
            let evd = gs.self_adjoint_eigen(Side::Lower).map_err(|e| IterError::Dense(format!("{e:?}")))?;
            let ev = evd.S().column_vector();
            let u = evd.U();
            let emax = (0..s).map(|i| ev[i]).fold(0.0, f64::max);
            if emax <= 0.0 {
                return Err(IterError::NotPositiveDefinite { iteration: block_iterations, curvature: emax });
            }
            let kept: Vec<usize> = (0..s).filter(|&i| ev[i] > DEPENDENT * emax).collect();
            if let Some(&i) = (0..s).find(|&i| ev[i] < -1e-8 * emax).as_ref() {
                return Err(IterError::NotPositiveDefinite { iteration: block_iterations, curvature: ev[i] });
            }
            dropped += s - kept.len();
            if kept.is_empty() {
                // nothing independent is left to search: stagnation, reported as unconverged
                break;
            }
            let w = Mat::<f64>::from_fn(s, kept.len(), |i, j| dinv[i] * u[(i, kept[j])] / ev[kept[j]].sqrt());
            let pn = pz.mul_small(w.as_ref())?;
            let qn = qz.mul_small(w.as_ref())?;
            drop((pz, qz));
            // α = Pᵀ R; X += P α; R −= Q α
            let alpha = DistMultiVec::gram(comm, &pn, &r)?;
            let dx = pn.mul_small(alpha.as_ref())?;
            for (c, &j) in active.iter().enumerate() {
                for (xi, di) in x.col_mut(j).iter_mut().zip(dx.col(c)) {
                    *xi += di;
                }
            }
            r.add_mul_small(-1.0, &qn, alpha.as_ref())?;
            block_iterations += 1;
            let norms = r.column_norms(comm);
            let mut keep = Vec::with_capacity(active.len());
            for (c, &j) in active.iter().enumerate() {
                let rel = norms[c] / bnorm[j];
                history[j].push(rel);
                iterations[j] += 1;
                if rel <= opts.tol {
                    converged[j] = true;
                } else {
                    keep.push(c);
                }
            }
            if keep.len() < active.len() {
                active = keep.iter().map(|&c| active[c]).collect();
                r = r.select_columns(&keep);
            }
            p = Some(pn);
            q_prev = Some(qn);
        }
        // the true residual of every column
        let t = Instant::now();
        let mut ax = DistMultiVec::zeros(comm, map.clone(), k);
        a.spmm(comm, &x, &mut ax)?;
        t_mv += t.elapsed().as_secs_f64();
        let mut res = b.clone();
        res.axpy(-1.0, &ax)?;
        let rn = res.column_norms(comm);
        for j in 0..k {
            true_residual[j] = if bnorm[j] > 0.0 { rn[j] / bnorm[j] } else { 0.0 };
        }
        if block_iterations >= opts.max_iterations || round >= MAX_RESTARTS {
            break;
        }
        // restart the columns that met the tolerance only on the recursive residual
        let drifted: Vec<usize> = (0..k).filter(|&j| converged[j] && true_residual[j] > opts.tol).collect();
        if drifted.is_empty() {
            break;
        }
        restarts += drifted.len();
        for &j in &drifted {
            converged[j] = false;
        }
        active = drifted;
        r = res.select_columns(&active);
        round += 1;
    }
    for j in 0..k {
        converged[j] = true_residual[j] <= opts.tol;
    }
    Ok(PcgResult {
        x,
        history,
        iterations,
        converged,
        true_residual,
        block_iterations,
        dropped_directions: dropped,
        restarts,
        time_s: t0.elapsed().as_secs_f64(),
        time_precond_s: t_pre,
        time_matvec_s: t_mv,
    })
}
