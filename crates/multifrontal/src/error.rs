//! Typed errors of the multifrontal solver.

use femor_distmat::Comm;
use thiserror::Error;

/// Errors of analysis, factorization and solve.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FactorError {
    #[error("the matrix is not square: {nrows} × {ncols}")]
    NotSquare { nrows: usize, ncols: usize },
    #[error("the user permutation is not a permutation of 0..{n}: {why}")]
    BadPermutation { n: usize, why: String },
    #[error("METIS failed with status {0}")]
    Metis(i32),
    #[error("the graph has {0} vertices or edges, more than METIS's 32-bit indices allow")]
    TooLargeForMetis(usize),
    #[error("the matrix is singular: {count} null pivot(s) at DOF {dofs:?}{more}{tiny_note} (inertia +{positive}/−{negative}/0:{count}); a free body at σ = 0, an orphan DOF or a shift at an eigenvalue", more = if *count > dofs.len() { " …" } else { "" }, tiny_note = if *tiny > 0 { format!(" and {tiny} more pivot(s) below 1e-7 of max|aᵢⱼ|") } else { String::new() })]
    Singular { count: usize, dofs: Vec<usize>, tiny: usize, positive: usize, negative: usize },
    #[error("matrix values do not match the analysed pattern: {0}")]
    PatternMismatch(String),
    #[error("dimension mismatch: {0}")]
    DimMismatch(String),
    #[error("{rows} rows: the factor keeps row positions as 32-bit indices, at most 2^32 − 1 rows")]
    TooManyRows { rows: usize },
    #[error("factor store: {0}")]
    Store(String),
    #[error("cannot start {0}")]
    Thread(String),
    #[error("a message between ranks: {0}")]
    Protocol(String),
    #[error("rank {rank} failed: {message}")]
    OnOtherRank { rank: usize, message: String },
    #[error(transparent)]
    Dist(#[from] femor_distmat::DistError),
}

/// `r` on every rank that has it, unless another rank failed: then that rank's error as
/// [`FactorError::OnOtherRank`] (the lowest failed rank's, with its message). Every rank
/// returns an error when one does, so none goes on into a collective the others skip.
/// Collective.
pub(crate) fn agree<T>(comm: &Comm, r: Result<T, FactorError>) -> Result<T, FactorError> {
    let mine = r.as_ref().err().map(|e| e.to_string());
    match comm.first_failure(mine.as_deref()) {
        Some((rank, message)) if r.is_ok() => Err(FactorError::OnOtherRank { rank, message }),
        _ => r,
    }
}
