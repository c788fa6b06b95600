//! The cheap side of the adaptive reduction: a reduced model evaluated at many
//! frequencies (dense work only), and the error estimate between two nested reduced
//! models on the candidate grid.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};

use crate::reduced::hz;
use crate::MorError;

/// A reduced model with M-orthonormal basis (Mr = I): its eigenvalues, and G̃(s) =
/// Cr(Kr − sI)⁻¹Br by an LU solve at each point. (The pole–residue form Ĉ diag(1/(θ − s)) B̂
/// is cheaper but loses the low frequencies: the eigendecomposition is accurate to
/// ε‖Kr‖ absolute, and ‖Kr‖ holds the stiffest direction of the basis.)
pub struct DenseModel {
    kr: Mat<f64>,
    br: Mat<f64>,
    cr: Mat<f64>,
}

impl DenseModel {
    /// From Kr (symmetric, Mr = I), Br and Cr.
    pub fn new(kr: MatRef<'_, f64>, br: MatRef<'_, f64>, cr: MatRef<'_, f64>) -> Result<DenseModel, MorError> {
        let n = kr.nrows();
        let sym = Mat::from_fn(n, n, |i, j| 0.5 * (kr[(i, j)] + kr[(j, i)]));
        Ok(DenseModel { kr: sym, br: br.to_owned(), cr: cr.to_owned() })
    }

    /// G̃ at s = ω² (q × p).
    pub fn at(&self, s: f64) -> Mat<f64> {
        let n = self.kr.nrows();
        let a = Mat::from_fn(n, n, |i, j| self.kr[(i, j)] - if i == j { s } else { 0.0 });
        &self.cr * a.partial_piv_lu().solve(&self.br)
    }

    /// The positive eigenfrequencies (Hz) above `floor_hz` (rigid-body modes left out),
    /// from the eigenvalues of Kr.
    pub fn frequencies_above(&self, floor_hz: f64) -> Result<Vec<f64>, MorError> {
        let theta = self
            .kr
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|e| MorError::Invalid(format!("reduced eigenproblem: {e:?}")))?;
        Ok(theta.into_iter().map(hz).filter(|&f| f > floor_hz).collect())
    }
}

/// s = (2πf)².
pub fn omega2(f_hz: f64) -> f64 {
    (2.0 * std::f64::consts::PI * f_hz).powi(2)
}

/// ‖A − B‖_F / ‖A‖_F (‖A − B‖_F where A = 0).
pub fn rel(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    let d = (a - b).norm_l2();
    let n = a.norm_l2();
    if n > 0.0 {
        d / n
    } else {
        d
    }
}

/// The estimate of the smaller model's error at each frequency: its relative distance
/// from the larger (nested) model, ‖G̃_W − G̃_V‖_F / ‖G̃_W‖_F.
pub fn estimate(small: &DenseModel, large: &DenseModel, freqs: &[f64]) -> Vec<f64> {
    use rayon::prelude::*;
    freqs
        .par_iter()
        .map(|&f| {
            let s = omega2(f);
            rel(&large.at(s), &small.at(s))
        })
        .collect()
}

/// Whether f lies within 0.5 % of one of the eigenfrequencies.
pub fn near_resonance(f: f64, eigenfrequencies_hz: &[f64]) -> bool {
    eigenfrequencies_hz.iter().any(|&fe| (f - fe).abs() <= 0.005 * fe)
}

/// `count` points from f₁ to f₂, both included.
pub fn linear_grid(f1: f64, f2: f64, count: usize) -> Vec<f64> {
    (0..count).map(|i| f1 + (f2 - f1) * i as f64 / (count - 1).max(1) as f64).collect()
}

/// The centres of `count` equal sub-bands of [f₁, f₂]: check points spread over the band,
/// none at its ends (where the candidate grid already looks).
pub fn check_grid(f1: f64, f2: f64, count: usize) -> Vec<f64> {
    (0..count).map(|j| f1 + (f2 - f1) * (j as f64 + 0.5) / count as f64).collect()
}

/// Index of the expansion point nearest to f (its "cell").
pub fn nearest(points: &[f64], f: f64) -> Option<usize> {
    (0..points.len()).min_by(|&a, &b| (points[a] - f).abs().total_cmp(&(points[b] - f).abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dense_model_equals_the_dense_solve() {
        let n = 6;
        let kr = Mat::from_fn(n, n, |i, j| if i == j { 10.0 * (i + 1) as f64 } else { 1.0 / (1.0 + (i + j) as f64) });
        let br = Mat::from_fn(n, 2, |i, j| (i + 2 * j) as f64 * 0.3 - 0.5);
        let cr = br.transpose().to_owned();
        let pr = DenseModel::new(kr.as_ref(), br.as_ref(), cr.as_ref()).unwrap();
        for s in [0.0, 3.3, 17.0, 42.0] {
            let a = Mat::from_fn(n, n, |i, j| kr[(i, j)] - if i == j { s } else { 0.0 });
            let g = &cr * a.partial_piv_lu().solve(&br);
            assert!(rel(&g, &pr.at(s)) < 1e-12, "s = {s}");
        }
        assert_eq!(estimate(&pr, &pr, &[1.0, 2.0]), vec![0.0, 0.0]);
    }

    #[test]
    fn grids_and_cells() {
        assert_eq!(linear_grid(0.0, 10.0, 3), vec![0.0, 5.0, 10.0]);
        assert_eq!(check_grid(0.0, 10.0, 2), vec![2.5, 7.5]);
        assert_eq!(nearest(&[0.0, 100.0, 40.0], 60.0), Some(2));
        assert!(near_resonance(100.4, &[100.0]) && !near_resonance(101.0, &[100.0]));
    }
}
