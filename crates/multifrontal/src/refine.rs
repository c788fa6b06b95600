//! Iterative refinement on the distributed residual: [`Factor::solve_refined`].

use femor_distmat::{Comm, DistCsr, DistMultiVec, ReduceOp, SpmmWorkspace};

use crate::error::FactorError;
use crate::factor::Factor;

/// Per-column outcome of [`Factor::solve_refined`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RefinementReport {
    /// normwise backward error ‖b − Ax‖∞ / (‖A‖∞‖x‖∞ + ‖b‖∞) before refinement, per column
    pub initial_backward_error: Vec<f64>,
    /// after refinement, per column
    pub backward_error: Vec<f64>,
    /// refinement steps taken, per column
    pub steps: Vec<usize>,
}

/// Options of iterative refinement.
#[derive(Clone, Debug, PartialEq)]
pub struct RefineOptions {
    /// stop when every column's normwise backward error is at most this
    pub tol: f64,
    /// at most this many correction steps
    pub max_steps: usize,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions { tol: 1e-15, max_steps: 10 }
    }
}

impl Factor {
    /// Solves with iterative refinement on the distributed residual until the normwise
    /// backward error reaches `opts.tol` or stops improving. Collective.
    pub fn solve_refined(
        &self,
        comm: &Comm,
        a: &DistCsr,
        b: &DistMultiVec,
        opts: &RefineOptions,
    ) -> Result<(DistMultiVec, RefinementReport), FactorError> {
        let k = b.ncols();
        let anorm = a.norm_inf(comm);
        let mut x = self.solve(comm, b)?;
        let mut ws = SpmmWorkspace::default();
        let bnorm = col_inf_norms(comm, b);
        let all: Vec<usize> = (0..k).collect();
        let mut report = RefinementReport { steps: vec![0; k], ..Default::default() };
        let mut err = Vec::new();
        for step in 0..=opts.max_steps {
            // the residuals' norms a few columns at a time: no n × k residual block unless
            // some column needs a correction
            let mut rn = vec![0.0; k];
            residual_columns(comm, a, &x, b, &all, &mut ws, |j, r| {
                rn[j] = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            })?;
            comm.allreduce_slice(&mut rn, ReduceOp::Max);
            let xn = col_inf_norms(comm, &x);
            let new_err: Vec<f64> = (0..k)
                .map(|c| {
                    let den = anorm * xn[c] + bnorm[c];
                    if den == 0.0 {
                        0.0
                    } else {
                        rn[c] / den
                    }
                })
                .collect();
            if step == 0 {
                report.initial_backward_error = new_err.clone();
            }
            // stop when every column is converged or none improved by half
            let improved = step == 0 || (0..k).any(|c| new_err[c] < 0.5 * err[c] && err[c] > opts.tol);
            if !improved {
                break;
            }
            err = new_err;
            if err.iter().all(|&e| e <= opts.tol) || step == opts.max_steps {
                break;
            }
            // columns already converged keep their solution; the others' residuals are
            // formed again (one more product with A for those columns, instead of keeping
            // all of them from the norms above: a block of n × k) and solved in place into
            // their corrections
            let open: Vec<usize> = (0..k).filter(|&c| err[c] > opts.tol).collect();
            let mut r = DistMultiVec::zeros(comm, b.map().clone(), open.len());
            residual_columns(comm, a, &x, b, &open, &mut ws, |j, res| r.col_mut(j).copy_from_slice(res))?;
            self.solve_into(comm, &mut r)?;
            for (j, &c) in open.iter().enumerate() {
                for (xv, dv) in x.col_mut(c).iter_mut().zip(r.col(j)) {
                    *xv += dv;
                }
                report.steps[c] += 1;
            }
        }
        report.backward_error = err;
        Ok((x, report))
    }
}

/// Columns of the residual at a time in [`residual_columns`].
const RESIDUAL_CHUNK: usize = 4;

/// Calls `f(j, r)` with this rank's rows of the residual r = b_c − A x_c of every column
/// c = `cols[j]`, computed [`RESIDUAL_CHUNK`] columns at a time. Collective.
fn residual_columns(
    comm: &Comm,
    a: &DistCsr,
    x: &DistMultiVec,
    b: &DistMultiVec,
    cols: &[usize],
    ws: &mut SpmmWorkspace,
    mut f: impl FnMut(usize, &[f64]),
) -> Result<(), FactorError> {
    let mut y = DistMultiVec::zeros(comm, b.map().clone(), 0);
    for (ci, chunk) in cols.chunks(RESIDUAL_CHUNK).enumerate() {
        if y.ncols() != chunk.len() {
            y = DistMultiVec::zeros(comm, b.map().clone(), chunk.len());
        }
        if chunk.windows(2).all(|w| w[1] == w[0] + 1) {
            a.spmm_columns(comm, x, chunk[0]..chunk[0] + chunk.len(), &mut y, ws)?;
        } else {
            a.spmm_with(comm, &x.select_columns(chunk), &mut y, ws)?;
        }
        for (t, &c) in chunk.iter().enumerate() {
            let yc = y.col_mut(t);
            for (yi, bi) in yc.iter_mut().zip(b.col(c)) {
                *yi = bi - *yi;
            }
            f(ci * RESIDUAL_CHUNK + t, yc);
        }
    }
    Ok(())
}

fn col_inf_norms(comm: &Comm, x: &DistMultiVec) -> Vec<f64> {
    let mut v: Vec<f64> = (0..x.ncols()).map(|c| x.col(c).iter().fold(0.0f64, |m, a| m.max(a.abs()))).collect();
    comm.allreduce_slice(&mut v, ReduceOp::Max);
    v
}
