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

/// Eigenpairs of the symmetric pencil (H, G) with G positive definite, λ ascending and
/// UᵀGU = I: with G = LLᵀ, the eigenvectors W of L⁻¹HL⁻ᵀ give U = L⁻ᵀW. None when G is not
/// positive definite.
pub fn generalized_symmetric(h: &Mat<f64>, g: &Mat<f64>) -> Option<(Vec<f64>, Mat<f64>)> {
    let n = h.nrows();
    let l = g.llt(Side::Lower).ok()?;
    let lf = l.L();
    // C = L⁻¹ H L⁻ᵀ
    let mut c = h.clone();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, c.as_mut(), faer::Par::Seq);
    let mut c = c.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, c.as_mut(), faer::Par::Seq);
    symmetrize(&mut c);
    let evd = c.self_adjoint_eigen(Side::Lower).ok()?;
    let s = evd.S().column_vector();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| s[a].total_cmp(&s[b]));
    let lambda: Vec<f64> = order.iter().map(|&i| s[i]).collect();
    let mut u = Mat::from_fn(n, n, |i, j| evd.U()[(i, order[j])]);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(lf.transpose(), u.as_mut(), faer::Par::Seq);
    Some((lambda, u))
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

    /// H u = λ G u with UᵀGU = I, ascending, on a small pencil with a non-diagonal G.
    #[test]
    fn generalized_pencil() {
        let g = Mat::from_fn(3, 3, |i, j| if i == j { 2.0 } else { 0.3 });
        let h = Mat::from_fn(3, 3, |i, j| if i == j { [4.0, -1.0, 7.0][i] } else { 0.5 });
        let (lam, u) = generalized_symmetric(&h, &g).unwrap();
        assert!(lam.windows(2).all(|w| w[0] <= w[1]));
        let utgu = u.transpose() * &g * &u;
        let uthu = u.transpose() * &h * &u;
        for i in 0..3 {
            for j in 0..3 {
                let id = if i == j { 1.0 } else { 0.0 };
                assert!((utgu[(i, j)] - id).abs() < 1e-14);
                assert!((uthu[(i, j)] - id * lam[i]).abs() < 1e-13);
            }
        }
        let not_pd = Mat::from_fn(3, 3, |i, j| if i == j { [1.0, -1.0, 1.0][i] } else { 0.0 });
        assert!(generalized_symmetric(&h, &not_pd).is_none());
    }
}
