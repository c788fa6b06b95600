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
//! pivoting ([`crate::dense`]); its panel goes to the [`FactorStore`], its contribution
//! block — delayed variables first — to the parent.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use faer::Par;
use rayon::prelude::*;

use crate::dense::{factor_front, Pivot, PivotParams};
use crate::error::FactorError;
use crate::isa::multiversion;
use crate::pages::{PageBuffer, HUGE};
use crate::store::{narrow, BlockDiagonal, FactorStore, FrontFactor, InCoreStore, OocOptions, OutOfCoreStore};
use femor_distmat::DistCsr;

use crate::panel::trapezoid_entries;
use crate::stats::{FactorStats, Inertia};
use crate::symbolic::{front_flops, Front, Symbolic};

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
    /// ([`crate::dense::panel_width`]: 32 up to 2048 rows, 48 above)
    pub block: usize,
    /// pivot columns per GEMM of the contribution block's update (after the panels)
    pub cb_block: usize,
    /// factor independent subtrees in parallel and use parallel dense kernels
    pub parallel: bool,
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
            parallel: true,
            ooc: None,
            scaling: true,
        }
    }
}

/// The factor of one matrix: panels in a store plus the figures.
pub struct NumericFactor {
    pub store: Box<dyn FactorStore>,
    pub stats: FactorStats,
    /// the solves' cut of the tree, made once per thread count (it costs O(n) memory)
    split: std::sync::Mutex<Option<(usize, Arc<Option<crate::solve::SolveSplit>>)>>,
}

/// A front's Schur complement waiting for its parent: index list (final positions,
/// delayed variables first) and the lower triangle packed by columns (column j holds rows
/// j..k): half the memory of a square block, and no page is touched that is never read.
pub(crate) struct ContributionBlock {
    pub(crate) index: Vec<usize>,
    pub(crate) delayed: usize,
    pub(crate) data: Vec<f64>,
}

/// Entries of a packed lower triangle of order k.
pub(crate) fn packed_len(k: usize) -> usize {
    k * (k + 1) / 2
}

/// Offset of column j in a packed lower triangle of order k.
#[inline(always)]
pub(crate) fn packed_col(k: usize, j: usize) -> usize {
    j * (2 * k - j + 1) / 2
}

impl ContributionBlock {
    /// Entry (i, j), i ≥ j.
    #[inline]
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        self.data[packed_col(self.index.len(), j) + (i - j)]
    }

    /// Column j, rows j..k.
    #[inline(always)]
    pub(crate) fn col(&self, j: usize) -> &[f64] {
        let k = self.index.len();
        &self.data[packed_col(k, j)..packed_col(k, j) + (k - j)]
    }

    pub(crate) fn bytes(&self) -> u64 {
        (8 * packed_len(self.index.len())) as u64
    }
}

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
    fn max_abs(&self) -> f64 {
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

/// A vector of `len` copies of nothing yet, with transparent huge pages requested for
/// large sizes: first-touch page faults on 4 KiB pages cost more than copying a panel.
pub(crate) fn alloc_large(len: usize) -> Vec<f64> {
    let v: Vec<f64> = Vec::with_capacity(len);
    advise_huge(&v);
    v
}

/// Asks for transparent huge pages over the whole 2 MiB pages of `v`'s allocation (from
/// two on).
fn advise_huge(v: &Vec<f64>) {
    let bytes = v.capacity() * 8;
    if bytes >= 2 * HUGE {
        let start = v.as_ptr() as usize;
        let aligned = (start + HUGE - 1) & !(HUGE - 1);
        let end = (start + bytes) & !(HUGE - 1);
        crate::pages::advise_huge(aligned as *mut libc::c_void, end.saturating_sub(aligned));
    }
}

/// The frontal-matrix and contribution-block buffers of one factorization, shared by its
/// threads for reuse: fresh pages cost this machine more (page faults, zeroing by the
/// kernel) than the arithmetic of most fronts, and a buffer left with a thread that has
/// gone idle near the root would only add to the peak.
pub(crate) struct Buffers {
    /// idle frontal-matrix buffers, each with the moment it was given back
    fronts: Mutex<Vec<(PageBuffer, Instant)>>,
    blocks: Mutex<Vec<Vec<f64>>>,
    /// fronts being worked on now
    busy: AtomicUsize,
    /// bytes the block pool may keep
    block_bytes: usize,
    /// how long the front buffers must have been idle for a front alone to let them go
    idle: Duration,
}

impl Buffers {
    pub(crate) fn new(threads: usize) -> Buffers {
        Buffers {
            fronts: Mutex::new(Vec::new()),
            blocks: Mutex::new(Vec::new()),
            busy: AtomicUsize::new(0),
            block_bytes: POOL_BYTES * threads.max(1),
            idle: IDLE,
        }
    }

    /// A buffer with room for a frontal matrix of `len` entries (its contents are
    /// whatever was there): the smallest that fits, else the largest, grown in place of
    /// its mapping (the pages it has keep their place, no copy). A front that starts while
    /// no other is being worked on and no buffer has come back for [`IDLE`] (the top of
    /// the tree) lets the other idle buffers go. Without the second condition a thread
    /// that was merely between two fronts lost its buffer (421 k model: 1.3 GB of buffers
    /// let go in 25 such moments and faulted in again, against one 0.1 GB buffer with it).
    pub(crate) fn take_front(&self, len: usize) -> PageBuffer {
        let alone = self.busy.fetch_add(1, AtomicOrdering::SeqCst) == 0;
        let mut pool = lock(&self.fronts);
        let fit = pool.iter().enumerate().filter(|(_, (b, _))| b.len() >= len).min_by_key(|(_, (b, _))| b.len());
        let pick = fit.or_else(|| pool.iter().enumerate().max_by_key(|(_, (b, _))| b.len())).map(|(i, _)| i);
        let mut v = pick.map(|i| pool.swap_remove(i).0).unwrap_or_default();
        // another thread that gave a buffer back just now is between two fronts of its
        // subtree, not idle: letting its buffer go would only make it fault in a new one
        let settled = alone && {
            let now = Instant::now();
            pool.iter().all(|(_, given)| now - *given >= self.idle)
        };
        if settled {
            pool.clear();
        }
        drop(pool);
        if settled {
            self.trim_blocks(POOL_BYTES);
        }
        v.grow(len);
        v
    }

    /// Gives back a frontal-matrix buffer from [`Buffers::take_front`].
    pub(crate) fn give_front(&self, v: PageBuffer) {
        let given = Instant::now();
        lock(&self.fronts).push((v, given));
        self.busy.fetch_sub(1, AtomicOrdering::SeqCst);
    }

    /// An empty buffer with room for `len` entries from the block pool, or a new one.
    pub(crate) fn take_block(&self, len: usize) -> Vec<f64> {
        let found = {
            let mut p = lock(&self.blocks);
            let best =
                p.iter().enumerate().filter(|(_, b)| b.capacity() >= len).min_by_key(|(_, b)| b.capacity()).map(|(i, _)| i);
            best.map(|i| p.swap_remove(i))
        };
        let mut v = found.unwrap_or_else(|| alloc_large(len));
        v.clear();
        v
    }

    /// Returns a buffer to the block pool (bounded, so the pool never hoards memory).
    pub(crate) fn give_block(&self, v: Vec<f64>) {
        let mut p = lock(&self.blocks);
        let held: usize = p.iter().map(|b| b.capacity()).sum();
        if p.len() < 64 && (held + v.capacity()) * 8 <= self.block_bytes {
            p.push(v);
        }
    }

    /// Lets the smallest pooled blocks go until the pool holds at most `bytes`.
    fn trim_blocks(&self, bytes: usize) {
        let mut p = lock(&self.blocks);
        p.sort_unstable_by_key(|b| std::cmp::Reverse(b.capacity()));
        let mut held = 0;
        p.retain(|b| {
            held += b.capacity() * 8;
            held <= bytes
        });
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// How long a frontal-matrix buffer must have been idle before a front that starts alone
/// lets it go: far longer than a thread takes from one front to the next, far shorter than
/// a front at the top of the tree takes.
const IDLE: Duration = Duration::from_millis(1);

/// Bytes of contribution-block buffers kept for reuse, per thread.
const POOL_BYTES: usize = 64 << 20;

/// Frees every thread's scratch (after a factorization: the solves and everything after
/// them should not carry it).
pub(crate) fn release_thread_buffers() {
    let clear = || {
        SLOTS.with(|p| drop(std::mem::take(&mut *p.borrow_mut())));
        crate::dense::release_work();
    };
    rayon::broadcast(|_| clear());
    clear();
}

/// Subtrees with less work than this are factored sequentially.
const PARALLEL_SUBTREE_FLOPS: f64 = 2e7;
/// Fronts of at least this order use parallel dense kernels.
const PARALLEL_FRONT: usize = 384;

pub(crate) fn process(ctx: &Ctx<'_>, s: usize) -> Result<(Option<ContributionBlock>, FrontOutcome), FactorError> {
    let f = &ctx.sym.fronts[s];
    let kids: Vec<Result<(Option<ContributionBlock>, FrontOutcome), FactorError>> =
        if ctx.opts.parallel && ctx.subtree_flops[s] > PARALLEL_SUBTREE_FLOPS && f.children.len() > 1 {
            f.children.par_iter().map(|&c| process(ctx, c)).collect()
        } else {
            f.children.iter().map(|&c| process(ctx, c)).collect()
        };
    let mut outcome = FrontOutcome::default();
    let mut cbs = Vec::with_capacity(kids.len());
    for k in kids {
        let (cb, o) = k?;
        outcome = outcome.merge(o);
        cbs.push(cb.expect("children always pass a contribution block"));
    }
    let ncol = f.ncols();
    let ndel: usize = cbs.iter().map(|c| c.delayed).sum();
    let nfs = ncol + ndel;
    let m = nfs + f.rows.len();
    // index list: own columns, children's delayed variables, rows below
    let mut index = Vec::with_capacity(m);
    index.extend(f.col_start..f.col_end);
    for cb in &cbs {
        index.extend_from_slice(&cb.index[..cb.delayed]);
    }
    index.extend(f.rows.iter().map(|&r| r as usize));
    let t_start = Instant::now();
    let front_bytes = (8 * m * m) as u64;
    ctx.alloc(front_bytes);
    let mut fm = ctx.buffers.take_front(m * m);
    let shift = |nominal: u32| -> usize {
        let p = nominal as usize;
        if p < ncol {
            p
        } else {
            p + ndel
        }
    };
    // extend-add: the position in this front of each row of each child's contribution block
    let mut del_off = ncol;
    let maps: Vec<Vec<usize>> = cbs
        .iter()
        .zip(&f.children)
        .map(|(cb, &c)| {
            let child = &ctx.sym.fronts[c];
            let pos = (0..cb.index.len())
                .map(|t| if t < cb.delayed { del_off + t } else { shift(child.parent_map[t - cb.delayed]) })
                .collect();
            del_off += cb.delayed;
            pos
        })
        .collect();
    // Only the lower triangle is ever read: zero just that. The own columns come first,
    // zeroed, with A's entries (all of A's entries lie in them); then the children's blocks,
    // in order — each entry's sum in the same order as the distributed factorization's. In
    // the usual case positions increase, so the lower triangle of a block maps into the
    // lower triangle and each of its columns lands on one column of the front: the rest is
    // built column by column, zeroed and summed while the column is in cache (zeroing all
    // of a large front first and scattering into it afterwards missed the cache on every
    // entry).
    for c in 0..ncol {
        fm[c * m + c..(c + 1) * m].fill(0.0);
    }
    match ctx.values {
        Values::Entries(values) => {
            for &(lr, lc, src) in &f.a_entries {
                let (r, c) = (shift(lr), lc as usize);
                fm[r + c * m] += values[src as usize];
            }
        }
        Values::Rows { a, scale, .. } => assemble_rows(ctx.sym, f, a, scale, &index, ndel, &mut fm, m),
    }
    if maps.iter().all(|pos| pos.windows(2).all(|w| w[0] < w[1])) {
        // a child's rows land in runs of consecutive rows of the front (the DOF of a node,
        // a separator kept in order: about 15 rows on average on the 33 k model), each
        // added as one slice
        let run_ends: Vec<Vec<usize>> = maps.iter().map(|pos| run_ends(pos)).collect();
        extend_add_in_order(&mut fm, m, ncol, &cbs, &maps, &run_ends);
    } else {
        for c in ncol..m {
            fm[c * m + c..(c + 1) * m].fill(0.0);
        }
        for (cb, pos) in cbs.iter().zip(&maps) {
            for (b, &pb) in pos.iter().enumerate() {
                for (&pa, &v) in pos[b..].iter().zip(cb.col(b)) {
                    let (r, c) = if pa >= pb { (pa, pb) } else { (pb, pa) };
                    fm[r + c * m] += v;
                }
            }
        }
    }
    for cb in &cbs {
        ctx.free(cb.bytes());
    }
    for cb in cbs {
        ctx.buffers.give_block(cb.data);
    }
    let root = f.parent.is_none();
    let params = if root { &ctx.params_root } else { &ctx.params_inner };
    let par = if ctx.opts.parallel && m >= PARALLEL_FRONT { Par::rayon(0) } else { Par::Seq };
    let mut perm: Vec<usize> = (0..m).collect();
    let t_dense = Instant::now();
    ctx.t_assemble.fetch_add((t_dense - t_start).as_nanos() as u64, AtomicOrdering::Relaxed);
    let r = factor_front(&mut fm, m, nfs, &mut perm, params, par);
    let t_copy = Instant::now();
    ctx.t_dense.fetch_add((t_copy - t_dense).as_nanos() as u64, AtomicOrdering::Relaxed);
    let ne = r.ne;
    let findex: Vec<usize> = perm.iter().map(|&p| index[p]).collect();
    outcome.entries += trapezoid_entries(m, ne);
    outcome.flops += front_flops(m, ne);
    outcome.delayed += nfs - ne;
    outcome.n2x2 += r.n2x2;
    outcome.n_static += r.n_static;
    outcome.add_statics(&r.statics, |q| ctx.sym.perm[findex[q]]);
    outcome.nulls.extend(r.nulls.iter().map(|&p| ctx.sym.perm[findex[p]]));
    outcome.max_front = outcome.max_front.max(m);
    outcome.count_pivots(&r.pivots, ctx.tiny_abs);
    // contribution block: rows and columns ne..m
    let k = m - ne;
    let cb = if root {
        None
    } else {
        let mut data = ctx.buffers.take_block(packed_len(k));
        for b in 0..k {
            data.extend_from_slice(&fm[(ne + b) + (ne + b) * m..(ne + b) * m + m]);
        }
        let cb = ContributionBlock { index: findex[ne..].to_vec(), delayed: nfs - ne, data };
        ctx.alloc(cb.bytes());
        Some(cb)
    };
    // the panel: the first ne columns
    // out of core the panel is on its way to disk: its buffer comes back from the store
    // into this thread's pool; in core it stays, so it gets its own pages
    let len = crate::panel::panel_len(m, ne);
    let mut panel = if ctx.opts.ooc.is_some() { ctx.buffers.take_block(len) } else { alloc_large(len) };
    crate::store::pack_panel(&mut panel, &fm, m, ne);
    ctx.buffers.give_front(fm);
    if let Some(spent) =
        ctx.store.put(s, FrontFactor { index: narrow(&findex), ne, l: panel, d: BlockDiagonal::from_pivots(&r.pivots) })?
    {
        ctx.buffers.give_block(spent);
    }
    ctx.free(front_bytes);
    ctx.t_copy.fetch_add(t_copy.elapsed().as_nanos() as u64, AtomicOrdering::Relaxed);
    Ok((cb, outcome))
}

multiversion! {
    /// Builds the front's columns from ncol on and adds every child's contribution block
    /// into them, column by column: column c zeroed (beyond the own columns, which hold
    /// A's entries already) and then each block's column that lands on c added, run by run
    /// (`pos`: the front's row of each of a block's rows, increasing; `ends`: its runs).
    /// Compiled for each level of `isa`: most runs are short (about 15 rows).
    fn extend_add_in_order / extend_add_in_order_at(
        fm: &mut [f64],
        m: usize,
        ncol: usize,
        cbs: &[ContributionBlock],
        maps: &[Vec<usize>],
        run_ends: &[Vec<usize>],
    ) {
        let mut next = vec![0usize; cbs.len()];
        for c in 0..m {
            let col = &mut fm[c * m..(c + 1) * m];
            if c >= ncol {
                col[c..].fill(0.0);
            }
            for (((cb, pos), ends), b) in cbs.iter().zip(maps).zip(run_ends).zip(next.iter_mut()) {
                if *b < pos.len() && pos[*b] == c {
                    let src = cb.col(*b);
                    let mut t = *b;
                    while t < pos.len() {
                        let e = ends[t];
                        let dst = &mut col[pos[t]..pos[t] + (e - t)];
                        for (d, &v) in dst.iter_mut().zip(&src[t - *b..e - *b]) {
                            *d += v;
                        }
                        t = e;
                    }
                    *b += 1;
                }
            }
        }
    }
}

/// For each t, the end of the run of consecutive positions that holds `pos[t]`: `pos[t..e]`
/// is `pos[t]`, `pos[t] + 1`, … for e = `ends[t]`.
fn run_ends(pos: &[usize]) -> Vec<usize> {
    let mut ends = vec![pos.len(); pos.len()];
    for t in (0..pos.len().saturating_sub(1)).rev() {
        ends[t] = if pos[t + 1] == pos[t] + 1 { ends[t + 1] } else { t + 1 };
    }
    ends
}

multiversion! {
    /// Adds A's entries of the front's own columns, read from A's rows (column c of the
    /// permuted lower triangle is row perm[c] of A from position c on), into the front `fm`
    /// of order m whose variables are `index` (`ndel` of them, after the own columns, are
    /// children's delayed ones). Compiled for each level of `isa`.
    ///
    /// Each entry costs one lookup: A's column j (original numbering, one rank: no ghosts)
    /// reads j's [`Slot`], whose key says at once whether j is a variable of this front at
    /// or below the column and where. Going through the final numbering instead (j's
    /// number, compared with c, then its position) took three dependent loads an entry.
    #[allow(clippy::too_many_arguments)]
    fn assemble_rows / assemble_rows_at(
        sym: &Symbolic,
        f: &Front,
        a: &DistCsr,
        scale: &[f64],
        index: &[usize],
        ndel: usize,
        fm: &mut [f64],
        m: usize,
    ) {
        debug_assert!(a.ghosts().is_empty(), "A's rows are all on this rank");
        let (indptr, cols, vals) = (a.indptr(), a.local_cols(), a.values());
        let ncol = f.ncols();
        SLOTS.with(|t| {
            let mut t = t.borrow_mut();
            let hi = u64::from(t.next_front(sym.n)) << 32;
            let slots = &mut t.slots;
            // the own columns and the rows below; the delayed variables' entries were
            // added in the fronts where they were own columns, so they get no slot
            for (t, &v) in index.iter().enumerate() {
                if t < ncol || t >= ncol + ndel {
                    let o = sym.perm[v];
                    slots[o] = Slot { key: hi | t as u64, scale: if scale.is_empty() { 1.0 } else { scale[o] } };
                }
            }
            // a plain slice from here: through the RefCell its pointer and length would be
            // loaded again after every store into the front
            let slots: &[Slot] = slots;
            for c in 0..ncol {
                let o = sym.perm[f.col_start + c];
                let dst = &mut fm[c * m..][..m];
                let so = if scale.is_empty() { 1.0 } else { scale[o] };
                // positions c..m of this front: keys lo..lo + span
                let (lo, span) = (hi | c as u64, (m - c) as u64);
                for k in indptr[o]..indptr[o + 1] {
                    let sl = slots[cols[k] as usize];
                    let d = sl.key.wrapping_sub(lo);
                    if d < span {
                        dst[c + d as usize] += vals[k] * so * sl.scale;
                    }
                }
            }
        });
    }
}

/// A variable's place in the front being assembled on this thread: `key` holds the
/// front's stamp (high 32 bits) and the variable's position in it (low 32); `scale` its
/// equilibration factor (1 without), read with the key.
#[derive(Clone, Copy, Default)]
struct Slot {
    key: u64,
    scale: f64,
}

/// This thread's slots, one per variable (original numbering), and the stamp of its
/// current front.
#[derive(Default)]
struct Slots {
    stamp: u32,
    slots: Vec<Slot>,
}

impl Slots {
    /// The stamp of the next front, with a slot for each of n variables: a key of an
    /// earlier front never matches it (after 2³² fronts every key is cleared; the
    /// cleared key 0 matches none).
    fn next_front(&mut self, n: usize) -> u32 {
        if self.slots.len() < n {
            self.slots.resize(n, Slot::default());
        }
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.slots.fill(Slot::default());
            self.stamp = 1;
        }
        self.stamp
    }
}

thread_local! {
    /// This thread's [`Slots`].
    static SLOTS: std::cell::RefCell<Slots> = std::cell::RefCell::new(Slots::default());
}

/// Inertia of D.
pub(crate) fn inertia_of(pivots: &[Pivot], out: &mut Inertia) {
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
    if a.nrows() != sym.n || a.local_nrows() != sym.n || !(scale.is_empty() || scale.len() == sym.n) {
        return Err(FactorError::DimMismatch(format!(
            "{} of {} rows on this rank and {} scale factors for {} unknowns",
            a.local_nrows(),
            a.nrows(),
            scale.len(),
            sym.n
        )));
    }
    factor_from(sym, Values::Rows { a, scale, amax }, opts)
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

/// Refuses to start when the directory cannot hold what the budget leaves for the disk
/// (the predicted factor bytes plus a quarter for delayed pivots and encoding).
pub(crate) fn check_disk_space(o: &OocOptions, factor_bytes: u64) -> Result<(), FactorError> {
    let need = (factor_bytes.saturating_sub(o.budget_bytes) as f64 * 1.25) as u64;
    let c = std::ffi::CString::new(o.dir.as_os_str().as_encoded_bytes())
        .map_err(|_| FactorError::Store(format!("out-of-core directory {}: invalid path", o.dir.display())))?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `st` a valid out-parameter
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(FactorError::Store(format!(
            "out-of-core directory {}: {}",
            o.dir.display(),
            std::io::Error::last_os_error()
        )));
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    if free < need {
        return Err(FactorError::Store(format!(
            "out-of-core directory {} has {free} bytes free; the factor needs about {need} bytes on disk beyond the {}-byte budget",
            o.dir.display(),
            o.budget_bytes
        )));
    }
    Ok(())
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
    let results: Vec<Result<(Option<ContributionBlock>, FrontOutcome), FactorError>> = if opts.parallel {
        roots.par_iter().map(|&r| process(&ctx, r)).collect()
    } else {
        roots.iter().map(|&r| process(&ctx, r)).collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn pooled(b: &Buffers) -> Vec<usize> {
        let mut v: Vec<usize> = lock(&b.fronts).iter().map(|(p, _)| p.len()).collect();
        v.sort_unstable();
        v
    }

    /// Two fronts' buffers, a big and a small one, given back to the pool, and their lengths.
    fn two_given_back(b: &Buffers) -> (usize, usize) {
        let (big, small) = (b.take_front(1 << 16), b.take_front(1 << 10));
        let lens = (big.len(), small.len());
        b.give_front(big);
        b.give_front(small);
        lens
    }

    #[test]
    fn a_front_stamp_never_meets_an_earlier_key_even_after_wrapping() {
        let mut t = Slots::default();
        assert_eq!(t.next_front(3), 1);
        t.slots[1].key = (1 << 32) | 2;
        assert_eq!((t.next_front(5), t.slots.len()), (2, 5));
        // the last stamp before the counter wraps, then a key that the first stamp after
        // it would match if it were not cleared
        t.stamp = u32::MAX - 1;
        assert_eq!(t.next_front(5), u32::MAX);
        t.slots[4].key = (1 << 32) | 3;
        assert_eq!(t.next_front(5), 1);
        assert!(t.slots.iter().all(|s| s.key == 0), "cleared at the wrap");
    }

    #[test]
    fn a_front_alone_lets_the_buffers_go_only_once_none_came_back_lately() {
        // alone, and the big buffer counts as just given back (its thread may be between
        // two fronts): it stays; the small front takes the smallest buffer that fits
        let b = Buffers { idle: Duration::from_secs(3600), ..Buffers::new(2) };
        let (big, small) = two_given_back(&b);
        let f = b.take_front(1 << 10);
        assert_eq!((f.len(), pooled(&b)), (small, vec![big]));
        // alone, and nothing came back lately: the idle buffers go
        let b = Buffers { idle: Duration::ZERO, ..Buffers::new(2) };
        let (_, small) = two_given_back(&b);
        let f = b.take_front(1 << 10);
        assert_eq!((f.len(), pooled(&b)), (small, vec![]));
        // another front being worked on: nothing goes, however long idle
        let b = Buffers { idle: Duration::ZERO, ..Buffers::new(2) };
        let busy = b.take_front(1);
        let (big, small) = two_given_back(&b);
        let f = b.take_front(1 << 10);
        assert_eq!((f.len(), pooled(&b)), (small, vec![big]));
        drop(busy);
    }
}
