//! The multifrontal factorization and solve on several ranks, without gathering.
//!
//! ```
//! use femor_multifrontal::dist::proportional_mapping;
//! use femor_multifrontal::symbolic::{analyze_pattern, AnalysisOptions, LowerPattern};
//! // the 5-point Laplacian of a 40 × 40 grid, lower triangle by columns
//! let k = 40;
//! let (mut colptr, mut rowidx) = (vec![0], vec![]);
//! for j in 0..k * k {
//!     rowidx.push(j);
//!     if j % k + 1 < k { rowidx.push(j + 1); }
//!     if j + k < k * k { rowidx.push(j + k); }
//!     colptr.push(rowidx.len());
//! }
//! let sym = analyze_pattern(&LowerPattern { n: k * k, colptr, rowidx }, &AnalysisOptions::default()).unwrap();
//! // two ranks: each gets whole subtrees, the top separators are shared by both
//! let place = proportional_mapping(&sym, 2, 0.0);
//! let root = sym.fronts.len() - 1;
//! assert!(place[root].shared() && place[root].contains(0) && place[root].contains(1));
//! assert!(place.iter().any(|p| !p.shared() && p.lo == 0) && place.iter().any(|p| !p.shared() && p.lo == 1));
//! ```
//!
//! The steps, as a reader follows them:
//! 1. [`proportional_mapping`]: the assembly tree is mapped to ranks by recursive bisection
//!    of the subtree flops. Whole subtrees go to single ranks; a front above them is
//!    *shared* by the ranks of its subtrees: its **master** holds the fully summed columns
//!    (all m rows × nfs columns, so the threshold pivot test sees whole columns) and its
//!    **row owners** hold blocks of rows of the contribution block F₂₂.
//! 2. `DistPlan` (built at analysis time on rank 0, scattered): every rank receives only
//!    the fronts it works on and the lists of its A entries that other ranks' fronts need.
//! 3. Factorization: each rank factors its subtrees with the one-rank code (threads inside),
//!    then walks the shared fronts. A master assembles A's entries and the fully summed
//!    part of the children's contribution blocks, factors its panel
//!    (`front_ldlt::factor_panel`), keeps it in its own factor store and sends L₂₁
//!    and D to the row owners, which update their rows F₂₂ ← F₂₂ − L₂₁ D L₂₁ᵀ with GEMMs.
//!    Contribution blocks travel from the ranks holding them straight to the parent's
//!    master and row owners (point to point, never through one rank); delayed variables
//!    go from the child's master to the parent's master, so they cross rank boundaries
//!    like any other row.
//! 4. Solve: the right-hand sides move from their row distribution to the ranks that
//!    eliminate each variable; forward updates go up the tree as messages to the parent's
//!    master, the backward values come down; the solution returns to the row distribution.
//!
//! All messages are posted without waiting ([`femor_distmat::Outbox`]), so two ranks that
//! send to each other before receiving never deadlock; a rank that fails (a full disk)
//! keeps answering with messages marked failed, so that every rank reaches the final
//! agreement and reports the error instead of hanging.

mod factor;
mod mapping;
mod messages;
mod plan;
mod predict;
mod solve;

pub(crate) use factor::{factor, DistFactor};
pub use mapping::{proportional_mapping, Placement, DEAL_TOLERANCE};
pub(crate) use plan::{DistPlan, EncodedPlans};
pub use predict::{predict_ranks, RankPrediction};
