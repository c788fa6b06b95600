//! The transfer-function calculator: G(f) = Bᵀ(K − (2πf)²M)⁻¹B of the full model (one
//! numeric factorization per frequency, the analysis reused) and of a reduced model
//! (dense), and the relative error ‖G − G̃‖_F / ‖G‖_F per frequency.

use std::time::Instant;

use faer::Mat;
use femor_distmat::DistMultiVec;
use femor_multifrontal::FactorError;

use crate::dense::{reduced_transfer, relative_error};
use crate::session::Session;
use crate::MorError;

/// G at each frequency of a list.
#[derive(Clone, Debug)]
pub struct TransferFunction {
    pub frequencies_hz: Vec<f64>,
    pub g: Vec<Mat<f64>>,
    pub time_s: f64,
}

impl TransferFunction {
    /// ‖G(f)‖_F per frequency.
    pub fn norms(&self) -> Vec<f64> {
        self.g.iter().map(|g| g.as_ref().norm_l2()).collect()
    }
}

/// `points` frequencies evenly spaced in (0, f_max].
pub fn frequency_grid(f_max_hz: f64, points: usize) -> Vec<f64> {
    (1..=points).map(|i| f_max_hz * i as f64 / points as f64).collect()
}

/// The full model's transfer function at `freqs` for inputs (and collocated outputs) `b`.
/// A frequency that lands exactly on an eigenfrequency (K − ω²M singular) is moved up by
/// 1e-7 relative and the moved value is what the result lists. Collective.
pub fn full_transfer(session: &mut Session<'_>, b: &DistMultiVec, freqs: &[f64]) -> Result<TransferFunction, MorError> {
    let comm = session.comm;
    let t = Instant::now();
    let mut g = Vec::with_capacity(freqs.len());
    let mut used = Vec::with_capacity(freqs.len());
    for &f0 in freqs {
        let mut f = f0;
        let mut tries = 0;
        let factor = loop {
            let s = (2.0 * std::f64::consts::PI * f).powi(2);
            match session.factor_at(s) {
                Ok(factor) => break factor,
                Err(FactorError::Singular { count, .. }) if tries >= 3 => {
                    return Err(MorError::AtEigenfrequency {
                        f_hz: f,
                        sigma: s,
                        null_pivots: count,
                        hint: "; leave this frequency out of the transfer-function grid".into(),
                    })
                }
                Err(FactorError::Singular { .. }) => {
                    tries += 1;
                    f *= 1.0 + 1e-7;
                }
                Err(e) => return Err(MorError::Factor(e)),
            }
        };
        let x = factor.solve(comm, b)?;
        g.push(DistMultiVec::gram(comm, b, &x)?);
        used.push(f);
    }
    Ok(TransferFunction { frequencies_hz: used, g, time_s: t.elapsed().as_secs_f64() })
}

/// The reduced model's transfer function at the same frequencies.
pub fn reduced_transfer_function(kr: &Mat<f64>, mr: &Mat<f64>, br: &Mat<f64>, freqs: &[f64]) -> TransferFunction {
    let t = Instant::now();
    let g = freqs
        .iter()
        .map(|&f| reduced_transfer(kr.as_ref(), mr.as_ref(), br.as_ref(), (2.0 * std::f64::consts::PI * f).powi(2)))
        .collect();
    TransferFunction { frequencies_hz: freqs.to_vec(), g, time_s: t.elapsed().as_secs_f64() }
}

/// Relative error per frequency, and its summary over the band.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ErrorCurve {
    pub relative_error: Vec<f64>,
    /// median over all points
    pub median: f64,
    /// maximum over the points farther than `resonance_band` (relative) from every known
    /// eigenfrequency of the full model
    pub max_off_resonance: f64,
    /// maximum over all points
    pub max: f64,
    /// points within the resonance band (left out of `max_off_resonance`)
    pub near_resonance_points: usize,
}

/// Compares full and reduced transfer functions; `full_eigenfrequencies_hz` marks the
/// resonances (points within 0.5 % of one are counted apart).
pub fn error_curve(full: &TransferFunction, reduced: &TransferFunction, full_eigenfrequencies_hz: &[f64]) -> ErrorCurve {
    let e: Vec<f64> = full.g.iter().zip(&reduced.g).map(|(a, b)| relative_error(a.as_ref(), b.as_ref())).collect();
    let near: Vec<bool> = full
        .frequencies_hz
        .iter()
        .map(|&f| full_eigenfrequencies_hz.iter().any(|&fe| fe > 0.0 && (f - fe).abs() <= 0.005 * fe))
        .collect();
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let median = if sorted.is_empty() { 0.0 } else { sorted[sorted.len() / 2] };
    let max_off = e.iter().zip(&near).filter(|(_, &n)| !n).map(|(x, _)| *x).fold(0.0, f64::max);
    ErrorCurve {
        max: e.iter().cloned().fold(0.0, f64::max),
        relative_error: e,
        median,
        max_off_resonance: max_off,
        near_resonance_points: near.iter().filter(|&&n| n).count(),
    }
}
