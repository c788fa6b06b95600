//! Iterative solvers for symmetric positive definite systems: block preconditioned
//! conjugate gradients ([`block_pcg`]) with a smoothed-aggregation algebraic multigrid
//! preconditioner ([`AmgHierarchy`]) for elasticity.
//!
//! ```
//! use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
//! use femor_iterative::{block_pcg, AmgHierarchy, AmgOptions, NodeBlocks, PcgOptions};
//! let comm = Comm::single();
//! // the 1D Laplacian on 2000 nodes; its near-null space is the constant vector
//! let n = 2000;
//! let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
//! for i in 0..n {
//!     r.push(i); c.push(i); v.push(2.0);
//!     if i + 1 < n { r.extend([i, i + 1]); c.extend([i + 1, i]); v.extend([-1.0, -1.0]); }
//! }
//! let map = RowMap::uniform(n, 1);
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &r, &c, &v).unwrap().with_symmetric(true);
//! let ones = DistMultiVec::from_fn(&comm, map.clone(), 1, |_, _| 1.0);
//! let opts = AmgOptions { max_coarse: 50, ..Default::default() };
//! let mut amg = AmgHierarchy::new(&comm, &a, NodeBlocks::uniform(n, 1), ones, &opts).unwrap();
//! let b = DistMultiVec::from_fn(&comm, map, 3, |i, j| ((i * (j + 1)) % 7) as f64);
//! let sol = block_pcg(&comm, &a, &b, &mut amg, &PcgOptions { tol: 1e-8, max_iterations: 200 }).unwrap();
//! assert!(sol.all_converged() && sol.true_residual.iter().all(|&t| t <= 1e-8));
//! ```
//!
//! The pieces, in the order a reader follows them: [`nullspace`] (node blocks, rigid-body
//! modes), [`aggregate`] (strength of connection, aggregates), [`prolongator`] (tentative
//! and smoothed prolongators, the Galerkin product), [`smoother`] (symmetric Gauss–Seidel,
//! Chebyshev), [`hierarchy`] (set-up and V-cycle), [`pcg`] (the Krylov method). Everything is
//! distributed like femor's matrices: aggregates stay within a rank, products and smoothers
//! exchange halos, the coarsest level is factored by `femor-multifrontal`.

pub mod aggregate;
pub mod block;
pub mod error;
pub mod hierarchy;
pub mod nullspace;
pub mod pcg;
pub mod prolongator;
pub mod smoother;

pub use block::{ProductSpace, RowBlock};
pub use error::IterError;
pub use hierarchy::{AmgHierarchy, AmgOptions, AmgStats, LevelStats};
pub use nullspace::{rigid_body_near_null_space, NodeBlocks};
pub use pcg::{block_pcg, Identity, PcgOptions, PcgResult, Preconditioner};
pub use smoother::{Smoother, SmootherKind};

/// Small matrices shared by the unit tests.
#[cfg(test)]
pub(crate) mod testing {
    use femor_distmat::{Comm, DistCsr, RowMap};

    /// The 1D Laplacian tridiag(−1, 2, −1) on n nodes (Dirichlet ends).
    pub fn laplace(comm: &Comm, n: usize) -> DistCsr {
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        for i in 0..n {
            r.push(i);
            c.push(i);
            v.push(2.0);
            if i + 1 < n {
                r.extend([i, i + 1]);
                c.extend([i + 1, i]);
                v.extend([-1.0, -1.0]);
            }
        }
        let map = RowMap::uniform(n, comm.size());
        DistCsr::from_triplets(comm, map.clone(), map, &r, &c, &v).unwrap().with_symmetric(true)
    }
}
