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

use crate::block::{spmm, ProductSpace, RowBlock};
use crate::IterError;

/// M⁻¹: an SPD approximation of A⁻¹ applied to a block of residuals.
pub trait Preconditioner {
    /// Z = M⁻¹ R (z is reshaped to R's columns; its allocation is reused). Collective.
    fn apply(&mut self, comm: &Comm, r: &RowBlock, z: &mut RowBlock) -> Result<(), IterError>;
}

/// No preconditioning (M = I).
pub struct Identity;

impl Preconditioner for Identity {
    fn apply(&mut self, _comm: &Comm, r: &RowBlock, z: &mut RowBlock) -> Result<(), IterError> {
        z.set_ncols(r.ncols());
        z.data_mut().copy_from_slice(r.data());
        Ok(())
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
    let b = RowBlock::from_multivec(b);
    let bnorm = b.column_norms(comm);
    let mut ws = ProductSpace::default();
    let mut x = RowBlock::zeros(comm, map.clone(), k);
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
        r.retain_columns(&still);
        // buffers for the whole solve: the search block P and Q = A P, the new block Z
        // and A Z, and the update P α
        let mut p = RowBlock::zeros(comm, map.clone(), 0);
        let mut q = RowBlock::zeros(comm, map.clone(), 0);
        let mut z = RowBlock::zeros(comm, map.clone(), 0);
        let mut az = RowBlock::zeros(comm, map.clone(), 0);
        let mut dx = RowBlock::zeros(comm, map.clone(), 0);
        let mut first = true;
        while !active.is_empty() && block_iterations < opts.max_iterations {
            let t = Instant::now();
            precond.apply(comm, &r, &mut z)?;
            t_pre += t.elapsed().as_secs_f64();
            // new search block: Z + P β with β = −Qᵀ Z (P A-orthonormal, Q = A P)
            if !first {
                let beta = RowBlock::gram(comm, &q, &z);
                z.add_mul_small(-1.0, &p, beta.as_ref());
            }
            first = false;
            // A-orthonormalize with rank revealing
            let t = Instant::now();
            az.set_ncols(z.ncols());
            spmm(comm, a, &z, &mut az, &mut ws)?;
            t_mv += t.elapsed().as_secs_f64();
            let g = RowBlock::gram(comm, &z, &az);
            let s = z.ncols();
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
            if let Some(i) = (0..s).find(|&i| ev[i] < -1e-8 * emax) {
                return Err(IterError::NotPositiveDefinite { iteration: block_iterations, curvature: ev[i] });
            }
            let kept: Vec<usize> = (0..s).filter(|&i| ev[i] > DEPENDENT * emax).collect();
            dropped += s - kept.len();
            if kept.is_empty() {
                // nothing independent is left to search: stagnation, reported as unconverged
                break;
            }
            let w = Mat::<f64>::from_fn(s, kept.len(), |i, j| dinv[i] * u[(i, kept[j])] / ev[kept[j]].sqrt());
            z.mul_small_into(w.as_ref(), &mut p);
            az.mul_small_into(w.as_ref(), &mut q);
            // α = Pᵀ R; X += P α; R −= Q α
            let alpha = RowBlock::gram(comm, &p, &r);
            if active.len() == k {
                x.add_mul_small(1.0, &p, alpha.as_ref());
            } else {
                p.mul_small_into(alpha.as_ref(), &mut dx);
                x.add_to_columns(&active, &dx);
            }
            r.add_mul_small(-1.0, &q, alpha.as_ref());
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
                r.retain_columns(&keep);
            }
        }
        // the true residual of every column
        let t = Instant::now();
        // the true residual in the largest buffer no longer needed
        drop((p, q, dx));
        let mut res = az;
        drop(z);
        res.set_ncols(k);
        spmm(comm, a, &x, &mut res, &mut ws)?;
        t_mv += t.elapsed().as_secs_f64();
        res.rsub_from(&b);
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
        x: x.to_multivec(comm)?,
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

#[cfg(test)]
mod tests {
    use super::*;
    use femor_distmat::RowMap;

    /// The 2D Laplacian on an m × m grid (SPD).
    fn laplace2d(comm: &Comm, m: usize) -> DistCsr {
        let n = m * m;
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        for i in 0..m {
            for j in 0..m {
                let p = i * m + j;
                r.push(p);
                c.push(p);
                v.push(4.0);
                for (di, dj) in [(0i64, 1i64), (1, 0), (0, -1), (-1, 0)] {
                    let (a, b) = (i as i64 + di, j as i64 + dj);
                    if a >= 0 && b >= 0 && (a as usize) < m && (b as usize) < m {
                        r.push(p);
                        c.push(a as usize * m + b as usize);
                        v.push(-1.0);
                    }
                }
            }
        }
        let map = RowMap::uniform(n, comm.size());
        DistCsr::from_triplets(comm, map.clone(), map, &r, &c, &v).unwrap().with_symmetric(true)
    }

    /// Dependent right-hand sides (a repeated column, a combination of two others) and a
    /// zero one: the search block drops the dependent directions instead of breaking down,
    /// every column converges to its own tolerance, the zero column is solved by x = 0.
    #[test]
    fn dependent_and_zero_columns_neither_break_nor_stall_the_block() {
        let comm = Comm::single();
        let a = laplace2d(&comm, 20);
        let map = a.row_map().clone();
        let base = DistMultiVec::from_fn(&comm, map.clone(), 2, |i, c| ((i * (3 + c)) % 7) as f64 - 3.0);
        let b = DistMultiVec::from_fn(&comm, map.clone(), 5, |i, c| match c {
            0 | 1 => base.col(c)[i],
            2 => base.col(0)[i],
            3 => 2.0 * base.col(0)[i] - base.col(1)[i],
            _ => 0.0,
        });
        let r = block_pcg(&comm, &a, &b, &mut Identity, &PcgOptions { tol: 1e-10, max_iterations: 400 }).unwrap();
        assert!(r.all_converged(), "{:?}", r.true_residual);
        assert!(r.dropped_directions > 0, "the dependent columns should have been dropped");
        assert_eq!(r.iterations[4], 0);
        assert!(r.x.col(4).iter().all(|&v| v == 0.0));
        // each column's history starts at 1 and ends at or below the tolerance
        for j in 0..4 {
            assert_eq!(r.history[j][0], 1.0);
            assert!(*r.history[j].last().unwrap() <= 1e-10);
        }
        // x_2 = x_0, x_3 = 2x_0 − x_1 (to the tolerance)
        for i in 0..map.n() {
            assert!((r.x.col(2)[i] - r.x.col(0)[i]).abs() < 1e-8);
            assert!((r.x.col(3)[i] - 2.0 * r.x.col(0)[i] + r.x.col(1)[i]).abs() < 1e-8);
        }
        // an indefinite matrix is reported, not iterated on
        let mut neg = a.clone();
        neg.scale_rows(&vec![-1.0; map.n()]);
        assert!(matches!(
            block_pcg(&comm, &neg, &b, &mut Identity, &PcgOptions::default()),
            Err(IterError::NotPositiveDefinite { .. })
        ));
    }
}
