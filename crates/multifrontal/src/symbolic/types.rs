//! The types of the symbolic analysis: the input pattern, the options, the fronts of the
//! assembly tree and what the numeric phase is predicted to cost.

use crate::ordering::Ordering;

/// The pattern of the lower triangle of a symmetric matrix by columns (row ≥ column),
/// in the original numbering; entries of column j are `rowidx[colptr[j]..colptr[j+1]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LowerPattern {
    pub n: usize,
    pub colptr: Vec<usize>,
    pub rowidx: Vec<usize>,
}

/// Relaxed amalgamation: merge a child into its parent when the merged supernode has at
/// most `ncols[q]` columns and a fraction of explicit zeros at most `zeros[q]`, for the
/// first q that applies (always when it has at most `always` columns).
#[derive(Clone, Debug, PartialEq)]
pub struct Amalgamation {
    pub always: usize,
    pub ncols: [usize; 3],
    pub zeros: [f64; 3],
}

impl Default for Amalgamation {
    fn default() -> Self {
        // the fastest of the amalgamation sweep of `femor bench factor` on both benchmark
        // models, within MUMPS's factor entries (see bench/RESULTS.md and the README)
        Amalgamation { always: 16, ncols: [32, 64, 128], zeros: [0.5, 0.15, 0.05] }
    }
}

/// Options of the analysis.
#[derive(Clone, Debug, PartialEq)]
pub struct AnalysisOptions {
    pub ordering: Ordering,
    pub amalgamation: Amalgamation,
    /// several ranks: subtrees with fewer flops stay on one rank instead of being shared
    /// (sharing a small front costs more in messages than it saves)
    pub min_shared_flops: f64,
    /// several ranks: shared fronts with more fully summed columns are split into a chain
    /// of pieces factored by different masters
    pub split_cols: usize,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        AnalysisOptions {
            ordering: Ordering::default(),
            amalgamation: Amalgamation::default(),
            min_shared_flops: 5e7,
            split_cols: 512,
        }
    }
}

/// One front of the assembly tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Front {
    /// fully summed columns: final positions `col_start..col_end`
    pub col_start: usize,
    pub col_end: usize,
    /// rows below the fully summed block (final positions, ascending)
    pub rows: Vec<u32>,
    pub parent: Option<usize>,
    pub children: Vec<usize>,
    /// nominal position in the parent's front ([parent cols | parent rows]) of each row
    pub parent_map: Vec<u32>,
    /// A's lower entries assembled here: (nominal row, column, index into A's lower values)
    pub a_entries: Vec<(u32, u32, u32)>,
}

impl Front {
    pub fn ncols(&self) -> usize {
        self.col_end - self.col_start
    }
    pub fn nrows_below(&self) -> usize {
        self.rows.len()
    }
}

/// What the analysis predicts the numeric phase does (without delayed pivots).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prediction {
    /// entries of L (unit diagonal excluded) plus D, counted over the lower trapezoids
    pub factor_entries: u64,
    /// floating-point operations of the numeric factorization
    pub flops: f64,
    /// bytes of the stored factor: panels, index lists and pivots ([`crate::panel::panel_bytes`])
    pub factor_bytes: u64,
    /// peak bytes of fronts plus contribution blocks in a sequential postorder traversal
    /// (exact without delayed pivots: `FactorOptions::parallel` off)
    pub peak_active_bytes: u64,
    pub n_fronts: usize,
    pub max_front: usize,
    pub n_supervariables: usize,
}

/// The result of the analysis: permutation, assembly tree, index maps and predictions.
#[derive(Clone, Debug)]
pub struct Symbolic {
    pub n: usize,
    /// `perm[new] = old`
    pub perm: Vec<usize>,
    /// `iperm[old] = new`
    pub iperm: Vec<usize>,
    /// fronts in postorder (children before parents)
    pub fronts: Vec<Front>,
    /// number of stored lower entries of A the analysis saw
    pub a_nnz: usize,
    pub prediction: Prediction,
}

/// Floating-point operations to eliminate `ne` pivots from a front of order m (LDLᵀ, lower
/// triangle updated): Σₖ (m−k−1) divisions + (m−k−1)(m−k) for the rank-1 updates.
pub fn front_flops(m: usize, ne: usize) -> f64 {
    (0..ne).map(|k| (m - k - 1) as f64 * (1.0 + (m - k) as f64)).sum()
}
