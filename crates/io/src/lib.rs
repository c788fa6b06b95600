//! femor's input and output: Matrix Market, CalculiX, Nastran OP4, Harwell–Boeing and
//! Abaqus import, the HDF5 model store,
//! run configuration and the model generator.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::generate::{generate, GeneratorSpec, Shape, ElementKind};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Plate, ElementKind::Hex20, 2000)).unwrap();
//! assert!(model.total_mass(&comm).unwrap() > 0.0);
//! ```

pub mod bundle;
pub mod calculix;
pub mod certificate;
pub mod config;
pub mod couple;
pub mod fe_formats;
pub mod generate;
pub mod h5store;
pub mod import;
pub mod import_fe;
pub mod layout;
pub mod loads;
pub mod mesh;
pub mod model;
pub mod mtx;
pub mod paths;
pub mod result;
pub mod sid;
pub mod tfstore;

pub use model::{DofTable, FeModel, MassFacts, NodeTable, Provenance, SourceFile, Units};

use thiserror::Error;

/// Errors of femor's input and output. Messages name the file and line or DOF.
#[derive(Debug, Error)]
pub enum IoError {
    /// A file that cannot be read or written (the cause is in the message, not repeated
    /// as a source).
    #[error("{path}: {cause}")]
    Io { path: String, cause: std::io::Error },
    #[error("{path}:{line}: {msg}")]
    Parse { path: String, line: u64, msg: String },
    #[error("{path}: {msg}")]
    Format { path: String, msg: String },
    #[error("{0}")]
    Invalid(String),
    /// Another rank found the cause (its message); this rank stops with it. The command
    /// line prints it once, on the rank that found it.
    #[error("{message} (found by rank {rank})")]
    OnOtherRank { rank: usize, message: String },
    #[error(transparent)]
    Dist(#[from] femor_distmat::DistError),
}

/// `r` on every rank that has it, unless another rank failed: then that rank's error (the
/// lowest failed rank's message) as [`IoError::OnOtherRank`], so that every rank stops
/// with the cause and only the rank that found it prints it. Collective.
pub(crate) fn agree<T>(comm: &femor_distmat::Comm, r: Result<T, IoError>) -> Result<T, IoError> {
    let mine = r.as_ref().err().map(|e| e.to_string());
    match comm.first_failure(mine.as_deref()) {
        Some((rank, message)) if r.is_ok() || rank != comm.rank() => Err(IoError::OnOtherRank { rank, message }),
        _ => r,
    }
}

/// The current UTC time as ISO 8601 (`YYYY-MM-DDTHH:MM:SSZ`).
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil-from-days (proleptic Gregorian calendar)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}
