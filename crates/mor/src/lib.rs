//! Model order reduction of elastic bodies for multibody simulation: modal reduction,
//! Craig–Bampton component mode synthesis and moment matching, the Galerkin projection,
//! and the transfer-function error of the reduced model against the full one.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::config::RunConfig;
//! use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! let config = RunConfig::from_toml_str(r#"
//!     model = "bar.h5"
//!     [[methods]]
//!     kind = "modal"
//!     n = 12
//!     [tfc]
//!     points = 20
//!     reference_modes = 12
//! "#, "run.toml").unwrap();
//! let report = femor_mor::pipeline::run(&comm, &model, &config, |_| {}).unwrap();
//! let modal = &report.methods[0];
//! // the reduced model's eigenfrequencies are the computed ones
//! for (f, r) in modal.frequencies_hz.iter().zip(&report.reference_hz).skip(6) {
//!     assert!((f - r).abs() <= 1e-6 * r);
//! }
//! ```
//!
//! The steps a reader follows: [`problem`] (K, M, the clamped variant, input sets),
//! [`session`] (the shared analysis, factorizations and modes), one module per method
//! ([`modal`], [`cms`], [`krylov`]), [`project`], [`tfc`] (transfer functions and their
//! error; [`damped`] for Rayleigh damping), [`pipeline`] (a whole configured run).

pub mod adaptive;
pub mod cms;
pub mod damped;
pub mod error;
pub mod export;
pub mod exudyn;
pub mod invariants;
pub mod krylov;
pub mod modal;
pub mod pipeline;
pub mod problem;
pub mod project;
pub mod reduced;
pub mod session;
pub mod tfc;

pub use error::MorError;

/// The README's library example, compiled and run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeExample;
pub use problem::Problem;
