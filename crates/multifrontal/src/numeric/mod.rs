//! Numeric factorization P A Pᵀ = L D Lᵀ over the assembly tree, and the solves.
//!
//! ```
//! use femor_multifrontal::symbolic::{analyze_pattern, AnalysisOptions, LowerPattern};
//! use femor_multifrontal::numeric::{factor_values, FactorOptions};
//! // [[4, 1], [1, 3]]
//! let p = LowerPattern { n: 2, colptr: vec![0, 2, 3], rowidx: vec![0, 1, 1] };
//! let sym = analyze_pattern(&p, &AnalysisOptions::default()).unwrap();
//! let f = factor_values(&sym, &[4.0, 1.0, 3.0], &FactorOptions::default()).unwrap();
//! let mut x = vec![5.0, 4.0];
//! f.solve_in_place(&sym, &mut x, 1).unwrap();
//! assert!((x[0] - 1.0).abs() < 1e-14 && (x[1] - 1.0).abs() < 1e-14);
//! ```
//!
//! Fronts are processed children first (independent subtrees in parallel with rayon):
//! a front is assembled from A's entries and the children's contribution blocks
//! (extend-add through the analysis's index maps), partially factored with threshold
//! pivoting ([`crate::front_ldlt`]); its panel goes to the [`FactorStore`], its contribution
//! block — delayed variables first — to the parent.

mod assemble;
mod buffers;
mod context;
mod options;
mod subtree;

use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};
use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;

use crate::error::FactorError;
use crate::stats::{FactorStats, Inertia};
use crate::store::{check_disk_space, DiscardStore, FactorStore, InCoreStore, OutOfCoreStore};
use crate::symbolic::Symbolic;
use femor_distmat::DistCsr;

pub(crate) use assemble::{release_thread_buffers, ContributionBlock};
pub(crate) use context::{Ctx, FrontOutcome, Values};
pub use options::{FactorOptions, Par};
pub(crate) use subtree::{factor_subtree, PARALLEL_FRONT};

/// The factor of one matrix: panels in a store plus the figures.
pub struct NumericFactor {
    pub store: Box<dyn FactorStore>,
    pub stats: FactorStats,
    /// the solves' cut of the tree, made once per thread count (it costs O(n) memory)
    split: std::sync::Mutex<Option<(usize, Arc<Option<crate::solve::SolveSplit>>)>>,
}

/// Factors A (its lower entries in the analysis's order) into the store the options ask for.
pub fn factor_values(sym: &Symbolic, values: &[f64], opts: &FactorOptions) -> Result<NumericFactor, FactorError> {
    if values.len() != sym.a_nnz {
        return Err(FactorError::PatternMismatch(format!("{} values for {} analysed entries", values.len(), sym.a_nnz)));
    }
    factor_from(sym, Values::Entries(values), opts)
}

/// Factors S A S with A read from the rows of `a` on one rank (the pattern the analysis
/// was made from, which may keep no per-entry maps) and S = diag(`scale`) in A's
/// numbering (empty: S = I).
/// `amax`: the largest |s_i aᵢⱼ s_j| of the entries on and right of the diagonal where the
/// caller knows it (the equilibration finds it); None: found here.
pub fn factor_rows(
    sym: &Symbolic,
    a: &DistCsr,
    scale: &[f64],
    amax: Option<f64>,
    opts: &FactorOptions,
) -> Result<NumericFactor, FactorError> {
    rows_into(sym, a, scale, amax, opts, None)
}

/// [`factor_rows`] for the pivots alone: every panel is dropped once made (a
/// [`DiscardStore`]), so the factorization holds only its active fronts; its figures
/// (inertia, null and static pivots) are those of the full factorization.
pub fn inertia_rows(
    sym: &Symbolic,
    a: &DistCsr,
    scale: &[f64],
    amax: Option<f64>,
    opts: &FactorOptions,
) -> Result<NumericFactor, FactorError> {
    rows_into(sym, a, scale, amax, opts, Some(Box::new(DiscardStore)))
}

/// Checks the rows' layout, then factors into `store` (None: the one `opts` asks for).
fn rows_into(
    sym: &Symbolic,
    a: &DistCsr,
    scale: &[f64],
    amax: Option<f64>,
    opts: &FactorOptions,
    store: Option<Box<dyn FactorStore>>,
) -> Result<NumericFactor, FactorError> {
    if a.nrows() != sym.n || a.local_nrows() != sym.n || !(scale.is_empty() || scale.len() == sym.n) {
        return Err(FactorError::DimMismatch(format!(
            "{} of {} rows on this rank and {} scale factors for {} unknowns",
            a.local_nrows(),
            a.nrows(),
            scale.len(),
            sym.n
        )));
    }
    let values = Values::Rows { a, scale, amax };
    match store {
        Some(store) => factor_values_into(sym, values, opts, store),
        None => factor_from(sym, values, opts),
    }
}

fn factor_from(sym: &Symbolic, values: Values<'_>, opts: &FactorOptions) -> Result<NumericFactor, FactorError> {
    let store: Box<dyn FactorStore> = match &opts.ooc {
        None => Box::new(InCoreStore::new(sym.fronts.len())),
        Some(o) => {
            check_disk_space(o, sym.prediction.factor_bytes)?;
            Box::new(OutOfCoreStore::create(o, sym.fronts.len())?)
        }
    };
    factor_values_into(sym, values, opts, store)
}

/// Factors A into the given store.
pub(crate) fn factor_values_into(
    sym: &Symbolic,
    values: Values<'_>,
    opts: &FactorOptions,
    store: Box<dyn FactorStore>,
) -> Result<NumericFactor, FactorError> {
    let t = Instant::now();
    let amax = values.max_abs();
    let ctx = Ctx::new(sym, values, opts, store.as_ref(), amax);
    let roots: Vec<usize> = (0..sym.fronts.len()).filter(|&s| sym.fronts[s].parent.is_none()).collect();
    let results: Vec<Result<(Option<ContributionBlock>, FrontOutcome), FactorError>> = if opts.par != Par::Seq {
        roots.par_iter().map(|&r| factor_subtree(&ctx, r)).collect()
    } else {
        roots.iter().map(|&r| factor_subtree(&ctx, r)).collect()
    };
    let mut total = FrontOutcome::default();
    for r in results {
        total = total.merge(r?.1);
    }
    release_thread_buffers();
    let (inertia, tiny) = (total.inertia, total.tiny);
    let time_s = t.elapsed().as_secs_f64();
    let ns = |a: &AtomicU64| a.load(AtomicOrdering::Relaxed) as f64 * 1e-9;
    let (time_assembly_s, time_dense_s, time_copy_s) = (ns(&ctx.t_assemble), ns(&ctx.t_dense), ns(&ctx.t_copy));
    let peak = ctx.peak.load(AtomicOrdering::Relaxed);
    let mut nulls = total.nulls;
    nulls.sort_unstable();
    let mut statics = total.statics;
    statics.sort_unstable();
    let stats = FactorStats {
        factor_entries: total.entries,
        factor_bytes: store.bytes_in_core(),
        factor_bytes_on_disk: store.bytes_on_disk(),
        flops: total.flops,
        delayed_pivots: total.delayed,
        two_by_two_pivots: total.n2x2,
        static_pivots: total.n_static,
        static_pivot_dofs: statics.iter().take(100).copied().collect(),
        static_null_pivots: total.static_nulls,
        null_pivots: nulls.len(),
        null_pivot_dofs: nulls.iter().take(100).copied().collect(),
        tiny_pivots: tiny,
        inertia,
        peak_active_bytes: peak,
        max_front: total.max_front,
        time_s,
        time_assembly_s,
        time_dense_s,
        time_copy_s,
        gflops: total.flops / time_s.max(1e-9) / 1e9,
        per_rank: Vec::new(),
    };
    if stats.null_pivots > 0 && !opts.allow_singular {
        return Err(FactorError::Singular {
            count: stats.null_pivots,
            dofs: stats.null_pivot_dofs.clone(),
            tiny,
            positive: inertia.positive,
            negative: inertia.negative,
        });
    }
    Ok(NumericFactor { store, stats, split: Default::default() })
}

impl NumericFactor {
    /// The tree's cut for `threads`, from the cache when it was made for as many.
    fn split_for(&self, sym: &Symbolic, threads: usize) -> Arc<Option<crate::solve::SolveSplit>> {
        let mut cache = self.split.lock().unwrap_or_else(|e| e.into_inner());
        match &*cache {
            Some((t, s)) if *t == threads => Arc::clone(s),
            _ => {
                let s = Arc::new(crate::solve::split_tree(sym, threads));
                *cache = Some((threads, Arc::clone(&s)));
                s
            }
        }
    }

    /// Solves A X = B in place for `k` right-hand sides stored column-major (n × k) in the
    /// original numbering. Null pivots give zero components (a least-norm-like choice).
    pub fn solve_in_place(&self, sym: &Symbolic, x: &mut [f64], k: usize) -> Result<(), FactorError> {
        let n = sym.n;
        if x.len() != n * k {
            return Err(FactorError::DimMismatch(format!("{} values for {n} × {k} right-hand sides", x.len())));
        }
        // each column permuted in place through one column of scratch: no second n × k block
        let mut tmp = vec![0.0; n];
        for col in x.chunks_exact_mut(n.max(1)) {
            tmp.copy_from_slice(col);
            for (xn, &old) in col.iter_mut().zip(&sym.perm) {
                *xn = tmp[old];
            }
        }
        let split = self.split_for(sym, rayon::current_num_threads());
        crate::solve::solve_permuted(sym, self.store.as_ref(), split.as_ref().as_ref(), x, k)?;
        for col in x.chunks_exact_mut(n.max(1)) {
            tmp.copy_from_slice(col);
            for (&xn, &old) in tmp.iter().zip(&sym.perm) {
                col[old] = xn;
            }
        }
        Ok(())
    }

    /// Inertia of the factored matrix.
    pub fn inertia(&self) -> Inertia {
        self.stats.inertia
    }
}

/// Shared handle for factors that outlive the analysis object they came from.
pub type SharedSymbolic = Arc<Symbolic>;
