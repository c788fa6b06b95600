//! Typed errors of the eigensolvers.

use thiserror::Error;

/// Errors of the spectral transformation, the basis and the solver loops.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EigenError {
    #[error("invalid eigensolver parameter: {0}")]
    Invalid(String),
    #[error("the shifted matrix K − σM at σ = {sigma:e} could not be factored: {source}")]
    Factor {
        sigma: f64,
        #[source]
        source: femor_multifrontal::FactorError,
    },
    #[error("no convergence: {converged} of {wanted} eigenpairs after {restarts} restarts ({solves} solves); raise max_restarts or the basis size")]
    NoConvergence { converged: usize, wanted: usize, restarts: usize, solves: usize },
    #[error("the projected dense eigenproblem failed: {0}")]
    Dense(String),
    #[error(transparent)]
    Dist(#[from] femor_distmat::DistError),
}

impl EigenError {
    /// Wraps a factorization error at shift σ.
    pub fn factor(sigma: f64, source: femor_multifrontal::FactorError) -> EigenError {
        EigenError::Factor { sigma, source }
    }
}
