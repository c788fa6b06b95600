//! The state one factorization shares between its threads: where A's values are read,
//! the pivot parameters, the memory and time counters, and what each front reports.

use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};

use femor_distmat::DistCsr;

use super::buffers::Buffers;
use super::options::FactorOptions;
use crate::front_ldlt::{Pivot, PivotParams};
use crate::stats::Inertia;
use crate::store::FactorStore;
use crate::symbolic::Symbolic;

/// Where a factorization reads A's values.
#[derive(Clone, Copy)]
pub(crate) enum Values<'a> {
    /// indexed by the fronts' `a_entries` (already scaled)
    Entries(&'a [f64]),
    /// one rank: A's CSR rows (both triangles) where they are, scaled by `scale` (original
    /// numbering; empty: not scaled) on their way into the fronts — no copy of A's values
    /// and no per-entry index map (12 bytes per lower entry) beside them
    /// `amax`: max |s_i aᵢⱼ s_j| over the entries that are factored where the caller knows it
    Rows { a: &'a DistCsr, scale: &'a [f64], amax: Option<f64> },
}

impl Values<'_> {
    /// The largest magnitude of the (scaled) values.
    pub(crate) fn max_abs(&self) -> f64 {
        match *self {
            Values::Entries(v) => v.iter().fold(0.0f64, |m, x| m.max(x.abs())),
            // the entries that are factored, those on and right of the diagonal; one rank
            // holds every row, so A's columns are its local columns and there are no ghosts
            Values::Rows { amax: Some(m), .. } => m,
            Values::Rows { a, scale, amax: None } => crate::scaling::scaled_upper_max(a, scale, &[]),
        }
    }
}

/// Shared state of one factorization.
pub(crate) struct Ctx<'a> {
    pub(crate) sym: &'a Symbolic,
    pub(crate) values: Values<'a>,
    pub(crate) opts: &'a FactorOptions,
    pub(crate) params_inner: PivotParams,
    pub(crate) params_root: PivotParams,
    pub(crate) store: &'a dyn FactorStore,
    pub(crate) subtree_flops: Vec<f64>,
    pub(crate) active: AtomicU64,
    pub(crate) peak: AtomicU64,
    /// nanoseconds in assembly, dense factorization, and copying panels and blocks out
    pub(crate) t_assemble: AtomicU64,
    pub(crate) t_dense: AtomicU64,
    pub(crate) t_copy: AtomicU64,
    /// several ranks: delayed variables that arrived from another rank's child
    pub(crate) delayed_remote: AtomicU64,
    /// pivots at most this large (and nonzero) are counted as tiny
    pub(crate) tiny_abs: f64,
    pub(crate) buffers: Buffers,
}

impl<'a> Ctx<'a> {
    /// The state of one factorization of `values`, whose largest magnitude (over all
    /// ranks) is `amax`: the pivot tests are relative to it.
    pub(crate) fn new(
        sym: &'a Symbolic,
        values: Values<'a>,
        opts: &'a FactorOptions,
        store: &'a dyn FactorStore,
        amax: f64,
    ) -> Ctx<'a> {
        let base = PivotParams {
            u: opts.threshold,
            null_tol: opts.null_pivot_tol * amax,
            static_pivot: opts.static_pivoting.then(|| f64::EPSILON.sqrt() * amax),
            force: false,
            defer_tol: opts.root_defer_tol * amax,
            block: opts.block,
            cb_block: opts.cb_block,
        };
        let subtree_flops = crate::symbolic::subtree_flops(sym);
        Ctx {
            sym,
            values,
            opts,
            params_inner: base.clone(),
            params_root: PivotParams { force: true, ..base },
            store,
            subtree_flops,
            active: AtomicU64::new(0),
            peak: AtomicU64::new(0),
            t_assemble: AtomicU64::new(0),
            t_dense: AtomicU64::new(0),
            t_copy: AtomicU64::new(0),
            delayed_remote: AtomicU64::new(0),
            tiny_abs: opts.tiny_pivot_tol * amax,
            buffers: Buffers::new(rayon::current_num_threads()),
        }
    }
}

impl Ctx<'_> {
    /// Continues the counters of `before`, a context of the same factorization that
    /// worked on other values (several ranks: the subtrees' before the shared fronts').
    pub(crate) fn carry(&self, before: &Ctx<'_>) {
        let take = |a: &AtomicU64, b: &AtomicU64| a.fetch_add(b.load(AtomicOrdering::Relaxed), AtomicOrdering::Relaxed);
        take(&self.active, &before.active);
        take(&self.t_assemble, &before.t_assemble);
        take(&self.t_dense, &before.t_dense);
        take(&self.t_copy, &before.t_copy);
        take(&self.delayed_remote, &before.delayed_remote);
        self.peak.fetch_max(before.peak.load(AtomicOrdering::Relaxed), AtomicOrdering::Relaxed);
    }
    pub(crate) fn alloc(&self, bytes: u64) {
        let now = self.active.fetch_add(bytes, AtomicOrdering::Relaxed) + bytes;
        self.peak.fetch_max(now, AtomicOrdering::Relaxed);
    }
    pub(crate) fn free(&self, bytes: u64) {
        self.active.fetch_sub(bytes, AtomicOrdering::Relaxed);
    }
}

/// Per-front outcome folded into the statistics.
#[derive(Default)]
pub(crate) struct FrontOutcome {
    pub(crate) entries: u64,
    pub(crate) flops: f64,
    pub(crate) delayed: usize,
    pub(crate) n2x2: usize,
    pub(crate) n_static: usize,
    /// original DOF of the pivots static pivoting replaced, and how many were null
    pub(crate) statics: Vec<usize>,
    pub(crate) static_nulls: usize,
    pub(crate) nulls: Vec<usize>,
    pub(crate) max_front: usize,
    /// Sylvester inertia of the pivots and the count of tiny ones, counted as the panels
    /// leave (an out-of-core store would otherwise read the whole factor back)
    pub(crate) inertia: Inertia,
    pub(crate) tiny: usize,
}

impl FrontOutcome {
    pub(crate) fn merge(mut self, o: FrontOutcome) -> FrontOutcome {
        self.entries += o.entries;
        self.flops += o.flops;
        self.delayed += o.delayed;
        self.n2x2 += o.n2x2;
        self.n_static += o.n_static;
        self.statics.extend(o.statics);
        self.static_nulls += o.static_nulls;
        self.nulls.extend(o.nulls);
        self.max_front = self.max_front.max(o.max_front);
        self.inertia.positive += o.inertia.positive;
        self.inertia.negative += o.inertia.negative;
        self.inertia.zero += o.inertia.zero;
        self.tiny += o.tiny;
        self
    }

    /// Records the pivots static pivoting replaced in one front (positions → original DOF).
    pub(crate) fn add_statics(&mut self, statics: &[(usize, bool)], dof: impl Fn(usize) -> usize) {
        for &(q, null) in statics {
            self.statics.push(dof(q));
            self.static_nulls += null as usize;
        }
    }

    /// Counts the pivots of one finished front.
    pub(crate) fn count_pivots(&mut self, pivots: &[Pivot], tiny_abs: f64) {
        inertia_of(pivots, &mut self.inertia);
        self.tiny += pivots.iter().filter(|p| matches!(p, Pivot::One(d) if *d != 0.0 && d.abs() <= tiny_abs)).count();
    }
}

/// Inertia of D.
fn inertia_of(pivots: &[Pivot], out: &mut Inertia) {
    for p in pivots {
        match *p {
            Pivot::One(d) => {
                if d > 0.0 {
                    out.positive += 1;
                } else if d < 0.0 {
                    out.negative += 1;
                } else {
                    out.zero += 1;
                }
            }
            Pivot::Two([a, b, c]) => {
                let det = a * c - b * b;
                if det < 0.0 {
                    out.positive += 1;
                    out.negative += 1;
                } else if a + c > 0.0 {
                    out.positive += 2;
                } else {
                    out.negative += 2;
                }
            }
        }
    }
}
