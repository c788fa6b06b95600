//! The projected dense problem: small, replicated on every rank.
//!
//! With full orthogonalization in the M-inner product the Rayleigh quotient T = VᵀM S V of
//! the M-self-adjoint S is symmetric, so its Schur form is an eigendecomposition; the
//! Krylov–Schur restart keeps a subset of its eigenvectors (a reordered, truncated Schur
//! form).

use faer::{Mat, MatRef, Side};

use crate::basis::symmetrize;
use crate::EigenError;

/// Eigenpairs of the projected matrix, sorted by decreasing |θ| (nearest σ first).
pub struct RitzPairs {
    pub theta: Vec<f64>,
    /// columns: eigenvectors in the basis coordinates
    pub y: Mat<f64>,
}

/// Eigen-decomposes the symmetric part of `t`, wanted end (largest |θ|) first.
pub fn ritz_pairs(t: MatRef<'_, f64>) -> Result<RitzPairs, EigenError> {
    let n = t.nrows();
    let mut ts = t.to_owned();
    symmetrize(&mut ts);
    if n == 0 {
        return Ok(RitzPairs { theta: vec![], y: Mat::zeros(0, 0) });
    }
    let evd = ts.self_adjoint_eigen(Side::Lower).map_err(|e| EigenError::Dense(format!("{e:?}")))?;
    let s = evd.S().column_vector();
    let u = evd.U();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| s[b].abs().total_cmp(&s[a].abs()));
    let theta = order.iter().map(|&i| s[i]).collect();
    let y = Mat::from_fn(n, n, |i, j| u[(i, order[j])]);
    Ok(RitzPairs { theta, y })
}

/// Norms of the columns of `b · y` (the residual estimates of Ritz pairs).
pub fn residual_estimates(b: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Vec<f64> {
    let r = b * y;
    (0..r.ncols()).map(|j| (0..r.nrows()).map(|i| r[(i, j)] * r[(i, j)]).sum::<f64>().sqrt()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorted_by_magnitude() {
        let t = Mat::from_fn(3, 3, |i, j| if i == j { [1.0, -5.0, 3.0][i] } else { 0.0 });
        let r = ritz_pairs(t.as_ref()).unwrap();
        for (a, b) in r.theta.iter().zip([-5.0, 3.0, 1.0]) {
            assert!((a - b).abs() < 1e-14);
        }
        assert!((r.y[(1, 0)].abs() - 1.0).abs() < 1e-15);
    }
}
