//! The pivots of a partial LDLᵀ, its parameters and what it reports.

/// One block of D.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pivot {
    One(f64),
    /// [d11, d21, d22]
    Two([f64; 3]),
}

impl Pivot {
    /// Columns this block of D eliminates (1 or 2).
    pub fn order(&self) -> usize {
        match self {
            Pivot::One(_) => 1,
            Pivot::Two(_) => 2,
        }
    }
}

/// Pivoting parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PivotParams {
    /// threshold u (0 < u ≤ 0.5)
    pub u: f64,
    /// absolute size below which a pivot counts as null (only when forced)
    pub null_tol: f64,
    /// static pivoting: never delay; pivots below this magnitude are replaced by ±it
    pub static_pivot: Option<f64>,
    /// eliminate every fully summed variable (root fronts)
    pub force: bool,
    /// roots: 1×1 candidates smaller than this are deferred to the final, rank-revealing
    /// pass (largest diagonal first), so that near-null directions are eliminated last
    pub defer_tol: f64,
    /// panel width; 0: by the front's order ([`panel_width`](super::panel_width))
    pub block: usize,
    /// pivot columns per GEMM of the contribution block's update: wide enough for the
    /// GEMM rate (a low-rank update runs well below a rank-256 one), with a scratch
    /// block L₂₁D of (m − nfs) × this many entries
    pub cb_block: usize,
}

impl Default for PivotParams {
    fn default() -> Self {
        PivotParams { u: 0.01, null_tol: 0.0, static_pivot: None, force: true, defer_tol: 0.0, block: 0, cb_block: 256 }
    }
}

/// What a partial factorization did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PartialResult {
    /// eliminated variables (the first `ne` positions of the front after `perm`)
    pub ne: usize,
    /// D in elimination order (a `Two` covers two positions)
    pub pivots: Vec<Pivot>,
    /// front positions whose pivot was null (D = 0)
    pub nulls: Vec<usize>,
    pub n2x2: usize,
    /// pivots replaced by static pivoting
    pub n_static: usize,
    /// front positions of the replaced pivots, and whether each was null (its remaining
    /// column, diagonal included, ≤ null_tol)
    pub statics: Vec<(usize, bool)>,
}
