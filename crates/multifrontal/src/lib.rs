//! femor's multifrontal LDLᵀ for symmetric (indefinite) sparse matrices.
//!
//! ```
//! use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
//! use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions};
//! let comm = Comm::single();
//! let map = RowMap::uniform(3, 1);
//! // [[2, -1, 0], [-1, 2, -1], [0, -1, 2]]
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(),
//!     &[0, 0, 1, 1, 1, 2, 2], &[0, 1, 0, 1, 2, 1, 2], &[2., -1., -1., 2., -1., -1., 2.]).unwrap();
//! let analysis = Analysis::new(&comm, &a, &AnalysisOptions::default()).unwrap();
//! let factor = Factor::new(&comm, &analysis, &a, &FactorOptions::default()).unwrap();
//! let b = DistMultiVec::from_fn(&comm, map, 1, |i, _| [1.0, 0.0, 1.0][i]);
//! let x = factor.solve(&comm, &b).unwrap();
//! assert!((x.col(0)[1] - 1.0).abs() < 1e-14);
//! assert_eq!(factor.stats().inertia.positive, 3);
//! ```
//!
//! Phases are separate types: [`Analysis`] (ordering, assembly tree, index maps and the
//! predicted factor size, flops and memory — once per sparsity pattern) and [`Factor`]
//! (the numeric factorization for one set of values, e.g. one shift σ of K − σM, with
//! solves, iterative refinement and the inertia). The API is distributed: it takes a
//! [`DistCsr`](femor_distmat::DistCsr) and a [`Comm`](femor_distmat::Comm) and solves for
//! [`DistMultiVec`](femor_distmat::DistMultiVec)s in their row distribution.
//! On more than one rank the analysis (ordering, tree) runs on rank 0 on the gathered
//! pattern, and the factorization and solves are distributed over the ranks by
//! [`dist`]: subtrees on single ranks, the fronts above them shared, A's values and the
//! right-hand sides moved straight from their row distribution to the ranks that need
//! them. faer provides dense kernels only.

pub mod analysis;
pub mod dist;
pub mod error;
pub mod factor;
pub(crate) mod forward_kernel;
pub mod front_ldlt;
pub(crate) mod isa;
pub mod numeric;
pub mod ordering;
pub(crate) mod pages;
pub mod panel;
pub mod refine;
pub mod scaling;
pub mod solve;
pub mod stats;
pub mod store;
pub mod symbolic;

pub use analysis::Analysis;
pub use error::FactorError;
pub use factor::Factor;
pub use numeric::{FactorOptions, NumericFactor, Par};
pub use ordering::Ordering;
pub use refine::{RefineOptions, RefinementReport};
pub use stats::{FactorStats, Inertia, RankStats};
pub use store::OocOptions;
pub use symbolic::{AnalysisOptions, Prediction, Symbolic};
