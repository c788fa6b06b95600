//! Typed errors of the iterative solvers.

use thiserror::Error;

/// Errors of the multigrid set-up and of the conjugate-gradient iteration.
#[derive(Debug, Error)]
pub enum IterError {
    #[error("{0}")]
    Invalid(String),
    #[error("row {row} has a non-positive diagonal entry {value:e}: the matrix is not positive definite (CG and the smoothers need A = Aᵀ > 0)")]
    NotPositiveDiagonal { row: usize, value: f64 },
    #[error("block CG broke down at iteration {iteration}: the search block has a direction of non-positive curvature (pᵀAp = {curvature:e}); the matrix or the preconditioner is not positive definite")]
    NotPositiveDefinite { iteration: usize, curvature: f64 },
    #[error("the coarsest multigrid level could not be factored: {0}")]
    Coarse(#[from] femor_multifrontal::FactorError),
    #[error(transparent)]
    Dist(#[from] femor_distmat::DistError),
    #[error("dense kernel: {0}")]
    Dense(String),
}
