//! Typed errors of the reductions.

use thiserror::Error;

/// Errors of problem set-up, the reduction methods and the transfer-function calculator.
#[derive(Debug, Error)]
pub enum MorError {
    #[error("{0}")]
    Invalid(String),
    #[error("unknown DOF set {name:?} (the model has: {known})")]
    UnknownSet { name: String, known: String },
    #[error("the DOF set {name:?} is empty")]
    EmptySet { name: String },
    #[error("the interface set {name:?} covers all {n} DOF: nothing is left to reduce")]
    SetCoversAll { name: String, n: usize },
    #[error("Craig–Bampton: the inner part (all DOF but the interface {name:?}) is floating: K_ii is singular with {null_pivots} null pivot(s); the interface does not hold the body (add interface DOF or clamp a set)")]
    FloatingInner { name: String, null_pivots: usize },
    #[error("the expansion point f = {f_hz} Hz (σ = {sigma:e} rad²/s²) is at an eigenfrequency: K − σM is singular ({null_pivots} null pivot(s)){hint}")]
    AtEigenfrequency { f_hz: f64, sigma: f64, null_pivots: usize, hint: String },
    #[error(transparent)]
    Eigen(#[from] femor_eigen::EigenError),
    #[error(transparent)]
    Factor(#[from] femor_multifrontal::FactorError),
    #[error(transparent)]
    Dist(#[from] femor_distmat::DistError),
    #[error(transparent)]
    Io(#[from] femor_io::IoError),
}
