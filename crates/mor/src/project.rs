//! Galerkin projection: Mr = VᵀMV, Kr = VᵀKV, Br = VᵀB and Cr = CV (Cr = Brᵀ for
//! collocated outputs), computed distributed; symmetry is enforced and the asymmetry
//! reported.

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec};

use crate::MorError;

/// The reduced matrices and how asymmetric the raw products were.
#[derive(Clone, Debug)]
pub struct Projected {
    pub mr: Mat<f64>,
    pub kr: Mat<f64>,
    pub br: Mat<f64>,
    /// C V (q × n)
    pub cr: Mat<f64>,
    /// ‖X − Xᵀ‖_F / ‖X‖_F of VᵀMV and VᵀKV before symmetrization
    pub asymmetry_m: f64,
    pub asymmetry_k: f64,
}

fn symmetrized(x: Mat<f64>) -> (Mat<f64>, f64) {
    let n = x.nrows();
    let s = Mat::from_fn(n, n, |i, j| 0.5 * (x[(i, j)] + x[(j, i)]));
    let d = Mat::from_fn(n, n, |i, j| x[(i, j)] - x[(j, i)]);
    let nx = x.as_ref().norm_l2();
    (s, if nx > 0.0 { d.as_ref().norm_l2() / nx } else { 0.0 })
}

/// Projects K, M, B and the outputs C (given as Cᵀ, N × q; `None`: C = Bᵀ) onto V.
/// Collective.
pub fn project(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    b: &DistMultiVec,
    ct: Option<&DistMultiVec>,
    v: &DistMultiVec,
) -> Result<Projected, MorError> {
    let (mr, asymmetry_m) = symmetrized(DistMultiVec::gram_a(comm, v, m, v)?);
    let (kr, asymmetry_k) = symmetrized(DistMultiVec::gram_a(comm, v, k, v)?);
    let br = DistMultiVec::gram(comm, v, b)?;
    let cr = match ct {
        Some(ct) => DistMultiVec::gram(comm, ct, v)?,
        None => br.transpose().to_owned(),
    };
    Ok(Projected { mr, kr, br, cr, asymmetry_m, asymmetry_k })
}
