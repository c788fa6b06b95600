//! Dense work on reduced models: eigenfrequencies and transfer functions.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};

use crate::MorError;

/// C = L⁻¹ Kr L⁻ᵀ (symmetrized) with L Lᵀ = Mr, and L.
fn cholesky_reduced(kr: MatRef<'_, f64>, mr: MatRef<'_, f64>) -> Result<(Mat<f64>, Mat<f64>), MorError> {
    let n = kr.nrows();
    let l = mr.llt(Side::Lower).map_err(|_| MorError::Invalid("the reduced mass matrix is not positive definite".into()))?;
    let lf = l.L();
    let mut x = kr.to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, x.as_mut(), faer::Par::Seq);
    let mut xt = x.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, xt.as_mut(), faer::Par::Seq);
    Ok((Mat::from_fn(n, n, |i, j| 0.5 * (xt[(i, j)] + xt[(j, i)])), lf.to_owned()))
}

/// Eigenvalues of (Kr, Mr), ascending (Mr symmetric positive definite).
pub fn reduced_eigenvalues(kr: MatRef<'_, f64>, mr: MatRef<'_, f64>) -> Result<Vec<f64>, MorError> {
    if kr.nrows() == 0 {
        return Ok(vec![]);
    }
    let (c, _) = cholesky_reduced(kr, mr)?;
    c.self_adjoint_eigenvalues(Side::Lower).map_err(|e| MorError::Invalid(format!("reduced eigenproblem: {e:?}")))
}

/// Eigenpairs of (Kr, Mr), ascending, with Mr-orthonormal eigenvectors X (XᵀMrX = I).
pub fn reduced_eigenpairs(kr: MatRef<'_, f64>, mr: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>), MorError> {
    let n = kr.nrows();
    if n == 0 {
        return Ok((vec![], Mat::zeros(0, 0)));
    }
    // C = L⁻¹ Kr L⁻ᵀ = Y Λ Yᵀ, X = L⁻ᵀ Y
    let (c, lf) = cholesky_reduced(kr, mr)?;
    let evd = c.self_adjoint_eigen(Side::Lower).map_err(|e| MorError::Invalid(format!("reduced eigenproblem: {e:?}")))?;
    let lambda: Vec<f64> = (0..n).map(|i| evd.S().column_vector()[i]).collect();
    let mut y = evd.U().to_owned();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(lf.transpose(), y.as_mut(), faer::Par::Seq);
    Ok((lambda, y))
}

/// G̃(s) = Cr (Kr − s Mr)⁻¹ Br.
pub fn reduced_transfer(kr: MatRef<'_, f64>, mr: MatRef<'_, f64>, br: MatRef<'_, f64>, cr: MatRef<'_, f64>, s: f64) -> Mat<f64> {
    let n = kr.nrows();
    let a = Mat::from_fn(n, n, |i, j| kr[(i, j)] - s * mr[(i, j)]);
    let x = a.partial_piv_lu().solve(br);
    cr * &x
}

/// ‖A − B‖_F / ‖A‖_F.
pub fn relative_error(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let d = a - b;
    let na = a.norm_l2();
    if na > 0.0 {
        d.as_ref().norm_l2() / na
    } else {
        d.as_ref().norm_l2()
    }
}

/// f = √λ / 2π (0 for negative round-off).
pub fn hz(lambda: f64) -> f64 {
    lambda.max(0.0).sqrt() / (2.0 * std::f64::consts::PI)
}
