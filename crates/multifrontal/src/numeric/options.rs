//! The options of the numeric phase.

/// The parallelism of a factorization, a value like faer's `Par`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Par {
    /// one thread
    Seq,
    /// the caller's rayon pool: independent subtrees in parallel, and the dense kernels of
    /// large fronts on this many threads (0: as many as the pool has, counted when the
    /// factorization runs)
    Rayon(usize),
}

impl Par {
    /// The dense kernels' parallelism (resolved now, inside the caller's pool).
    pub(crate) fn dense(self) -> faer::Par {
        match self {
            Par::Seq => faer::Par::Seq,
            Par::Rayon(n) => faer::Par::rayon(n),
        }
    }
}

use crate::store::OocOptions;

/// Options of the numeric phase.
#[derive(Clone, Debug, PartialEq)]
pub struct FactorOptions {
    /// pivot threshold u
    pub threshold: f64,
    /// static pivoting instead of delayed pivots: tiny pivots replaced by ±√ε‖A‖
    pub static_pivoting: bool,
    /// a pivot is null when |d| ≤ tol·max|aᵢⱼ| (roots only, after every other choice)
    pub null_pivot_tol: f64,
    /// return a factor with null pivots (D = 0) instead of an error
    pub allow_singular: bool,
    /// pivots below tol·max|aᵢⱼ| are counted as tiny (reported with a singular matrix)
    pub tiny_pivot_tol: f64,
    /// roots: 1×1 pivots below tol·max|aᵢⱼ| wait for the rank-revealing final pass
    pub root_defer_tol: f64,
    /// panel width of the dense kernel; 0: by the front's order
    /// ([`crate::front_ldlt::panel_width`]: 32 up to 2048 rows, 48 above)
    pub block: usize,
    /// pivot columns per GEMM of the contribution block's update (after the panels)
    pub cb_block: usize,
    /// [`Par::Seq`]: one thread; [`Par::Rayon`]: independent subtrees in parallel on the
    /// caller's rayon pool (run the factorization inside `ThreadPool::install` to bound
    /// it) and the dense kernels of large fronts on that many threads. The default,
    /// `Par::Rayon(0)`, touches no thread pool until a factorization runs.
    pub par: Par,
    /// keep at most this many panel bytes in memory and write the rest to disk
    pub ooc: Option<OocOptions>,
    /// factor S A S with S the symmetric equilibration of A (every row's largest entry ≈ 1,
    /// powers of two), so that the pivot tests (null, tiny, deferred, static) are relative
    /// to each DOF's own scale rather than to max|aᵢⱼ| of the whole matrix
    pub scaling: bool,
}

impl Default for FactorOptions {
    fn default() -> Self {
        FactorOptions {
            threshold: 0.01,
            static_pivoting: false,
            null_pivot_tol: 1e-11,
            allow_singular: false,
            tiny_pivot_tol: 1e-7,
            root_defer_tol: 1e-5,
            block: 0,
            cb_block: 256,
            par: Par::Rayon(0),
            ooc: None,
            scaling: true,
        }
    }
}
