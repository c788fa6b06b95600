//! The independent dense references: eigenvalues of (K, M), null(M), sparse LU solves.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec};

/// Lowest reference eigenvalues refined by Rayleigh quotients.
pub(super) const REFINED: usize = 80;

pub(super) fn dense(a: &DistCsr) -> Mat<f64> {
    let n = a.nrows();
    let mut d = Mat::zeros(n, n);
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            d[(i, j)] += v;
        }
    }
    d
}

pub(super) fn sym_eigen(a: &Mat<f64>) -> Result<(Vec<f64>, Mat<f64>), String> {
    let s = Mat::from_fn(a.nrows(), a.ncols(), |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let e = s.self_adjoint_eigen(Side::Lower).map_err(|e| format!("{e:?}"))?;
    Ok(((0..a.nrows()).map(|i| e.S().column_vector()[i]).collect(), e.U().to_owned()))
}

/// The finite eigenvalues of (K, M), ascending, from dense matrices by dense shift-invert:
/// θ = eigenvalues of L⁻¹ M L⁻ᵀ with L Lᵀ = K − σ₀M, σ₀ = −1e-6·‖K‖₁/‖M‖₁ (positive definite
/// for K, M semi-definite without a common null vector), λ = σ₀ + 1/θ for θ > 0 (θ = 0:
/// the infinite eigenvalues of a singular M). This keeps the low end of the spectrum
/// accurate to round-off relative to itself, where M⁻¹-based reductions lose digits to M's
/// conditioning. With `multipliers` > 0 the last rows are a constraint C u = 0 and the
/// problem is solved on null(C). The lowest `REFINED` are Rayleigh quotients of their
/// dense eigenvectors.
pub fn reference_eigenvalues(k: &Mat<f64>, m: &Mat<f64>, multipliers: usize) -> Result<Vec<f64>, String> {
    let n = k.nrows() - multipliers;
    let (k, m) = if multipliers > 0 {
        // Y: orthonormal basis of null(C), C = rows n.. of K (columns ..n)
        let c = Mat::from_fn(multipliers, n, |i, j| k[(n + i, j)]);
        let (s, v) = sym_eigen(&(c.transpose() * &c))?;
        let smax = s.iter().fold(0.0f64, |a, &b| a.max(b));
        let y: Vec<usize> = (0..n).filter(|&j| s[j] <= 1e-12 * smax).collect();
        let yb = Mat::from_fn(n, y.len(), |i, j| v[(i, y[j])]);
        let kk = Mat::from_fn(n, n, |i, j| k[(i, j)]);
        let mm = Mat::from_fn(n, n, |i, j| m[(i, j)]);
        (yb.transpose() * &kk * &yb, yb.transpose() * &mm * &yb)
    } else {
        (k.clone(), m.clone())
    };
    let norm1 = |a: &Mat<f64>| (0..a.ncols()).map(|j| (0..a.nrows()).map(|i| a[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max);
    let scale = norm1(&k) / norm1(&m).max(f64::MIN_POSITIVE);
    // the smallest shift whose Cholesky succeeds (a larger |σ₀| costs digits only far below it)
    let (sigma0, l) = [1e-6, 1e-3, 1e-1]
        .iter()
        .find_map(|&f| {
            let s0 = -f * scale;
            Mat::from_fn(k.nrows(), k.ncols(), |i, j| k[(i, j)] - s0 * m[(i, j)]).llt(Side::Lower).ok().map(|l| (s0, l))
        })
        .ok_or_else(|| "K − σ₀M is not positive definite (a DOF without stiffness and mass?)".to_string())?;
    let lf = l.L();
    let mut x = m.clone();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, x.as_mut(), faer::Par::Seq);
    let mut xt = x.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, xt.as_mut(), faer::Par::Seq);
    let (theta, w) = sym_eigen(&xt)?;
    let tmax = theta.iter().fold(0.0f64, |a, &b| a.max(b));
    // λ = σ₀ + 1/θ cancels digits near 0 (rigid-body modes) and where K − σ₀M is badly
    // conditioned (penalty ties): the lowest REFINED pairs take the Rayleigh quotient
    // xᵀKx / xᵀMx of their eigenvector x = L⁻ᵀw instead, whose error is the square of the
    // vector's (an absolute ε‖K‖/‖M‖ at λ ≈ 0)
    let mut order: Vec<usize> = (0..theta.len()).filter(|&j| theta[j] > 1e-13 * tmax).collect();
    order.sort_by(|&a, &b| theta[b].total_cmp(&theta[a]));
    let refined = order.len().min(REFINED);
    let mut x = Mat::from_fn(w.nrows(), refined, |i, j| w[(i, order[j])]);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(lf.transpose(), x.as_mut(), faer::Par::Seq);
    let (kx, mx) = (&k * &x, &m * &x);
    let mut lam: Vec<f64> = (0..refined)
        .map(|j| {
            let (xkx, xmx) = (x.col(j).transpose() * kx.col(j), x.col(j).transpose() * mx.col(j));
            xkx / xmx
        })
        .collect();
    lam.extend(order[refined..].iter().map(|&j| sigma0 + 1.0 / theta[j]));
    lam.sort_by(f64::total_cmp);
    Ok(lam)
}

/// The lower triangle of A (plus `shift` on the diagonal) as faer triplets.
pub(super) fn lower_triplets(a: &DistCsr, shift: f64) -> Vec<faer::sparse::Triplet<usize, usize, f64>> {
    let mut t = Vec::with_capacity(a.local_nnz() / 2 + a.nrows());
    for i in 0..a.local_nrows() {
        t.push(faer::sparse::Triplet::new(i, i, shift));
        for (j, v) in a.row(i) {
            if j <= i {
                t.push(faer::sparse::Triplet::new(i, j, v));
            }
        }
    }
    t
}

/// X = A⁻¹B with faer's sparse LU (partial pivoting, its own COLAMD ordering): a solve that
/// shares nothing with femor's multifrontal code, for cases too large for a dense LU.
pub(super) fn sparse_lu_solve(a: &DistCsr, b: &Mat<f64>) -> Result<Mat<f64>, String> {
    let n = a.nrows();
    let mut t = Vec::with_capacity(a.local_nnz());
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            t.push(faer::sparse::Triplet::new(i, j, v));
        }
    }
    let s = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).map_err(|e| format!("faer: {e:?}"))?;
    let lu = s.sp_lu().map_err(|e| format!("faer sparse LU: {e:?}"))?;
    Ok(lu.solve(b))
}

/// An orthonormal basis Z of null(M), computed without femor: from a dense symmetric
/// eigendecomposition (`dense`), else by block inverse iteration on M + δI (δ = 1e-10·max Mᵢᵢ,
/// faer's sparse Cholesky, 8 vectors, 3 steps) and a Rayleigh–Ritz step. A vector belongs to
/// the null space when its Rayleigh quotient is ≤ 1e-12·‖M‖₁; the largest residual ‖Mz‖₂/‖M‖₁
/// is returned with Z.
pub fn mass_null_basis(comm: &Comm, m: &DistCsr, dense_eigen: bool) -> Result<(Mat<f64>, f64), String> {
    let n = m.nrows();
    let norm1 = (0..m.local_nrows()).map(|i| m.row(i).map(|(_, v)| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    let (values, vectors) = if dense_eigen {
        sym_eigen(&dense(m))?
    } else {
        let dmax = (0..m.local_nrows()).flat_map(|i| m.row(i).filter(move |&(j, _)| j == i).map(|(_, v)| v)).fold(0.0, f64::max);
        let t = lower_triplets(m, 1e-10 * dmax);
        let s = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).map_err(|e| format!("faer: {e:?}"))?;
        let llt = s.sp_cholesky(Side::Lower).map_err(|e| format!("faer sparse Cholesky of M + δI: {e:?}"))?;
        let mut x = Mat::from_fn(n, 8, |i, c| ((((i + 1) * 2654435761 + c * 40503) % 1000003) as f64) / 1000003.0 - 0.5);
        for _ in 0..3 {
            x = llt.solve(&x);
            x = x.qr().compute_thin_Q();
        }
        let mx = spmm_local(comm, m, &x)?;
        let g = x.transpose() * &mx;
        let (mu, u) = sym_eigen(&g)?;
        (mu, &x * &u)
    };
    let keep: Vec<usize> = (0..values.len()).filter(|&j| values[j] <= 1e-12 * norm1).collect();
    let z = Mat::from_fn(n, keep.len(), |i, j| vectors[(i, keep[j])]);
    let mz = spmm_local(comm, m, &z)?;
    let res = (0..z.ncols()).map(|j| mz.col(j).norm_l2() / norm1.max(f64::MIN_POSITIVE)).fold(0.0, f64::max);
    Ok((z, res))
}

/// Per column φ of `phi`, ‖c‖/‖φ‖ for the split φ = φ_finite + Z c along null(M) = span Z
/// (Z orthonormal): finite eigenvectors are K-orthogonal to null(M) (Zᵀ K φ = λ Zᵀ M φ = 0),
/// so c = (ZᵀKZ)⁻¹ ZᵀKφ — the weight of the infinite-eigenvalue directions in φ, 0 for a
/// purified eigenvector. Single rank.
pub fn null_mass_components(comm: &Comm, k: &DistCsr, z: &Mat<f64>, phi: &DistMultiVec) -> Result<Vec<f64>, String> {
    let zd = DistMultiVec::from_fn(comm, phi.map().clone(), z.ncols(), |i, c| z[(i, c)]);
    let kzz = DistMultiVec::gram_a(comm, &zd, k, &zd).map_err(|e| e.to_string())?;
    let kzp = DistMultiVec::gram_a(comm, &zd, k, phi).map_err(|e| e.to_string())?;
    let c = kzz.partial_piv_lu().solve(&kzp);
    let norms = phi.column_norms(comm);
    Ok((0..c.ncols()).map(|j| c.col(j).norm_l2() / norms[j].max(f64::MIN_POSITIVE)).collect())
}

/// A X for a matrix held whole on this rank, through the distributed SpMM.
pub(super) fn spmm_local(comm: &Comm, a: &DistCsr, x: &Mat<f64>) -> Result<Mat<f64>, String> {
    let xd = DistMultiVec::from_fn(comm, a.row_map().clone(), x.ncols(), |i, c| x[(i, c)]);
    let mut y = DistMultiVec::zeros(comm, a.row_map().clone(), x.ncols());
    a.spmm(comm, &xd, &mut y).map_err(|e| e.to_string())?;
    Ok(y.local().to_owned())
}
