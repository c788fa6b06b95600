//! Eigensolvers for K φ = λ M φ over femor's distributed factorization: block
//! Krylov–Schur (eigenvalues nearest a shift, with locking and restarts) and block Arnoldi
//! (Krylov bases for moment matching).
//!
//! ```
//! use femor_distmat::{Comm, DistCsr, RowMap};
//! use femor_eigen::{krylov_schur, KrylovSchurOptions, ShiftInvert, ShiftedMatrix};
//! use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};
//! let comm = Comm::single();
//! let n = 40;
//! let map = RowMap::uniform(n, 1);
//! // K = tridiag(−1, 2, −1), M = I: λ_j = 2 − 2 cos(jπ/(n+1))
//! let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
//! for i in 0..n {
//!     r.push(i); c.push(i); v.push(2.0);
//!     if i > 0 { r.extend([i, i - 1]); c.extend([i - 1, i]); v.extend([-1.0, -1.0]); }
//! }
//! let k = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &r, &c, &v).unwrap();
//! let ids: Vec<usize> = (0..n).collect();
//! let m = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &ids, &ids, &vec![1.0; n]).unwrap();
//! let sigma = -0.01;
//! let a = ShiftedMatrix::new(&comm, &k, &m, sigma).unwrap();
//! let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
//! let factor = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
//! let mut op = ShiftInvert::new(&m, &factor, sigma);
//! let opts = KrylovSchurOptions { nev: 4, ..Default::default() };
//! let sol = krylov_schur(&comm, &mut op, &k, &m, &opts, None).unwrap();
//! let exact = 2.0 - 2.0 * (std::f64::consts::PI / (n as f64 + 1.0)).cos();
//! assert!((sol.eigenvalues[0] - exact).abs() < 1e-10 * exact);
//! assert!(sol.residuals.iter().all(|&r| r <= 1e-8));
//! ```
//!
//! Layered like SLEPc, each layer testable alone: [`st`] (the spectral transformation
//! S = (K − σM)⁻¹M through the multifrontal factor, λ = σ + 1/θ), [`basis`] (block
//! Gram–Schmidt with DGKS re-orthogonalization and SVQB with deflation in the M-inner
//! product), [`projected`] (the small projected problem), [`krylov_schur`](mod@krylov_schur) and [`arnoldi`]
//! (the solver loops), [`check`] (true residuals, the inertia count that proves no
//! eigenvalue was missed, the null space of M).

pub mod arnoldi;
pub mod basis;
pub mod check;
pub mod driver;
pub mod error;
pub mod krylov_schur;
pub mod projected;
pub mod rigid;
pub mod solve;
pub mod st;
pub mod target;
pub mod windows;

pub use arnoldi::{block_arnoldi, ArnoldiStats, ExpansionPoint};
pub use basis::{InnerProduct, Orthogonalizer};
pub use check::{check_completeness, mass_check, mass_check_alone, true_residuals, Completeness, MassCheck};
pub use driver::{DriverOptions, DriverResult};
pub use error::EigenError;
pub use krylov_schur::{auto_block_size, krylov_schur, EigenSolution, EigenStats, KrylovSchurOptions};
pub use solve::nearest_eigenpairs;
pub use st::{LinearSolve, Operator, ShiftInvert, ShiftedMatrix};
pub use windows::eigenpairs_in_window;

/// A default shift for the lowest eigenvalues: σ = −10⁻⁶ ‖K‖₁/‖M‖₁, below the spectrum
/// (K − σM is positive definite for any σ < 0 with K ⪰ 0, M ⪰ 0) and small against the
/// first flexible eigenvalue of a solid mesh, yet large enough that free-free bodies
/// (K singular) factor without tiny pivots.
pub fn default_shift(comm: &femor_distmat::Comm, k: &femor_distmat::DistCsr, m: &femor_distmat::DistCsr) -> f64 {
    let kn = k.norm_one(comm);
    let mn = m.norm_one(comm);
    if mn > 0.0 {
        -1e-6 * kn / mn
    } else {
        -1.0
    }
}
