//! The numerical stability stress suite: hard cases a real FE model brings (stiffness
//! contrast, slender elements, shifts on resonances, singular and saddle-point systems,
//! badly scaled DOF, repeated eigenvalues, floating substructures, singular masses), each
//! run through factorization, refined solve, inertia, the eigensolver and the reductions
//! and checked against an independent dense reference.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! use femor_tests::stability::{hard_cases, run_case, CaseSize, SuiteOptions};
//! let comm = Comm::single();
//! for case in hard_cases(&comm, CaseSize::Small).unwrap() {
//!     let r = run_case(&comm, &case, &SuiteOptions::default());
//!     assert!(r.passed(), "{}: {}", case.name, r.verdict);
//! }
//! ```
//!
//! The acceptance bar of a case: either it meets the tolerance — normwise backward error
//! ≤ 1e-14 after at most 3 refinement steps, the inertia equal to the count of reference
//! eigenvalues below σ, every returned eigenpair's true residual ≤ τ and its frequency
//! within 1e-6 of the dense reference — or it stops with an error whose text names the
//! cause the case was built to provoke (null pivots and their DOF, a shift at an
//! eigenvalue, a floating substructure). Anything else is a failure: a plausible wrong
//! number is the one outcome the suite exists to rule out.

mod cases;
mod reference;
mod run;
#[cfg(test)]
mod tests;
mod types;

pub use cases::{calculix_case, hard_cases};
pub use reference::{mass_null_basis, null_mass_components, reference_eigenvalues};
pub use run::run_case;
pub use types::*;
