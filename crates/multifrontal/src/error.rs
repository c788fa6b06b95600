//! Typed errors of the multifrontal solver.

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
    #[error("factor store: {0}")]
    Store(String),
    #[error(transparent)]
    Dist(#[from] femor_distmat::DistError),
}
