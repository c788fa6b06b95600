//! The figures a factorization reports: its inertia, its statistics and, on several
//! ranks, each rank's share.

/// Sylvester inertia of A: numbers of positive, negative and zero eigenvalues.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Inertia {
    pub positive: usize,
    pub negative: usize,
    pub zero: usize,
}

/// Figures of one numeric factorization.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FactorStats {
    pub factor_entries: u64,
    /// panel bytes held in memory (all of them in core)
    pub factor_bytes: u64,
    /// panel bytes written to disk by an out-of-core store
    #[serde(default)]
    pub factor_bytes_on_disk: u64,
    pub flops: f64,
    pub delayed_pivots: usize,
    pub two_by_two_pivots: usize,
    pub static_pivots: usize,
    /// original indices of the DOF whose pivots static pivoting replaced (first 100)
    #[serde(default)]
    pub static_pivot_dofs: Vec<usize>,
    /// replaced pivots that were null (their whole remaining column ≤ null_pivot_tol·max|aᵢⱼ|):
    /// the matrix is singular there
    #[serde(default)]
    pub static_null_pivots: usize,
    pub null_pivots: usize,
    /// original indices of the DOF with null pivots (first 100)
    pub null_pivot_dofs: Vec<usize>,
    /// nonzero pivots with |d| ≤ tiny_pivot_tol·max|aᵢⱼ| (near-singular directions)
    pub tiny_pivots: usize,
    pub inertia: Inertia,
    pub peak_active_bytes: u64,
    pub max_front: usize,
    pub time_s: f64,
    /// thread-seconds in assembly (A entries, extend-add), dense kernels, panel copies
    pub time_assembly_s: f64,
    pub time_dense_s: f64,
    pub time_copy_s: f64,
    pub gflops: f64,
    /// several ranks: each rank's factor bytes, peak active memory, flops and time
    #[serde(default)]
    pub per_rank: Vec<RankStats>,
}

impl FactorStats {
    /// What a caller should tell the user about a factorization that succeeded: pivots
    /// that static pivoting replaced (the factor is of a perturbed matrix, its inertia may
    /// be wrong, and a replaced null pivot means the matrix is singular there).
    pub fn warnings(&self) -> Vec<String> {
        let mut w = vec![];
        if self.static_pivots > 0 {
            let more = self.static_pivots.saturating_sub(self.static_pivot_dofs.len());
            let tail = if more > 0 { format!(" and {more} more") } else { String::new() };
            let nulls = if self.static_null_pivots > 0 {
                format!(
                    "; {} of them were null pivots (pivot and its column at round-off): the matrix is singular or nearly so",
                    self.static_null_pivots
                )
            } else {
                String::new()
            };
            w.push(format!(
                "static pivoting replaced {} pivot(s) by ±√ε·max|aᵢⱼ| at DOF {:?}{tail}{nulls}; the inertia (+{}/−{}) may be wrong and solves rely on iterative refinement",
                self.static_pivots, self.static_pivot_dofs, self.inertia.positive, self.inertia.negative
            ));
        }
        w
    }
}

/// Per-rank figures gathered on every rank.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RankStats {
    pub factor_bytes: u64,
    pub factor_bytes_on_disk: u64,
    pub peak_active_bytes: u64,
    pub flops: f64,
    pub fronts: usize,
    pub time_s: f64,
    /// delayed variables this rank's shared fronts received from children on other ranks
    pub delayed_from_other_ranks: usize,
}
