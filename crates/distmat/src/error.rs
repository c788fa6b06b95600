//! Typed errors of the distributed linear-algebra layer.

use thiserror::Error;

/// Errors from the communicator layer.
#[derive(Debug, Error)]
pub enum CommError {
    #[error("MPI was already initialized in this process (only the first initialization can succeed)")]
    AlreadyInitialized,
    #[error("the MPI library provides only threading level {0}, femor needs at least Funneled")]
    ThreadingLevel(String),
}

/// Errors from distributed matrices, vectors and index sets.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DistError {
    #[error("row {row} is out of range for a matrix with {nrows} rows")]
    RowOutOfRange { row: usize, nrows: usize },
    #[error("column {col} is out of range for a matrix with {ncols} columns")]
    ColOutOfRange { col: usize, ncols: usize },
    #[error("index {index} appears twice in the index set")]
    DuplicateIndex { index: usize },
    #[error("index {index} in the index set is not owned by rank {rank} (its rows are {start}..{end})")]
    IndexNotOwned { index: usize, rank: usize, start: usize, end: usize },
    #[error("row maps do not match: {what}")]
    MapMismatch { what: String },
    #[error("dimension mismatch: {what}")]
    DimMismatch { what: String },
    #[error("value at ({row}, {col}) is not finite: {value}")]
    NotFinite { row: usize, col: usize, value: f64 },
    #[error("row map covers {got} rows, expected {expected}")]
    BadRowMap { got: usize, expected: usize },
    #[error("{0}")]
    Invalid(String),
}
