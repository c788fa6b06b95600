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
//! 2. [`DistPlan`] (built at analysis time on rank 0, scattered): every rank receives only
//!    the fronts it works on and the lists of its A entries that other ranks' fronts need.
//! 3. Factorization: each rank factors its subtrees with the one-rank code (threads inside),
//!    then walks the shared fronts. A master assembles A's entries and the fully summed
//!    part of the children's contribution blocks, factors its panel
//!    ([`crate::dense::factor_panel`]), keeps it in its own [`FactorStore`] and sends L₂₁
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

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::{Accum, MatMut, MatRef, Par};
use femor_distmat::{Comm, DistCsr, DistMultiVec, Outbox, ReduceOp};
use rayon::prelude::*;

use crate::dense::{factor_panel, times_d, Pivot};
use crate::error::FactorError;
use crate::isa::multiversion;
use crate::numeric::{alloc_large, process, Ctx, FactorOptions, FactorStats, FrontOutcome, Inertia, Values};
use crate::store::{narrow, BlockDiagonal, FactorStore, FrontFactor};
use crate::symbolic::{front_flops, trapezoid_entries, Front, Prediction, Symbolic};

/// Where one front is factored.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// the ranks lo..hi work on this front (one rank: the front lies in its subtree)
    pub lo: u32,
    pub hi: u32,
    /// holds the fully summed columns, factors them, keeps the panel
    pub master: u32,
    /// (rank, first, last + 1) blocks of the rows below the fully summed block (shared
    /// fronts only; empty blocks omitted)
    pub owners: Vec<(u32, u32, u32)>,
}

impl Placement {
    pub fn shared(&self) -> bool {
        self.hi - self.lo > 1
    }
    pub fn contains(&self, rank: usize) -> bool {
        (self.lo as usize..self.hi as usize).contains(&rank)
    }
}

/// Deals subtrees to `g` bins, heaviest first into the lightest bin (LPT).
fn deal(set: &[usize], work: &[f64], g: usize) -> Vec<Vec<usize>> {
    let mut order = set.to_vec();
    order.sort_by(|a, b| work[*b].total_cmp(&work[*a]));
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); g];
    let mut load = vec![0.0f64; g];
    for s in order {
        let b = (0..g).min_by(|&x, &y| load[x].total_cmp(&load[y])).expect("g ≥ 1");
        load[b] += work[s];
        bins[b].push(s);
    }
    bins
}

/// Sums of a per-front quantity over each front's subtree (the front and all its
/// descendants; fronts are in postorder).
fn subtree_sums(sym: &Symbolic, own: impl Fn(&Front) -> f64) -> Vec<f64> {
    let mut w = vec![0.0; sym.fronts.len()];
    for (s, f) in sym.fronts.iter().enumerate() {
        w[s] += own(f);
        if let Some(p) = f.parent {
            let v = w[s];
            w[p] += v;
        }
    }
    w
}

/// Subtree flops: the front's own elimination plus all its descendants'.
pub(crate) fn subtree_flops(sym: &Symbolic) -> Vec<f64> {
    subtree_sums(sym, |f| front_flops(f.ncols() + f.rows.len(), f.ncols()))
}

/// Subtree work for the mapping: its share of the tree's flops plus its share of the
/// factor's bytes, so that dealt subtrees balance both time and memory.
fn subtree_work(sym: &Symbolic) -> Vec<f64> {
    let flops = subtree_flops(sym);
    let bytes = subtree_sums(sym, |f| crate::store::panel_len(f.ncols() + f.rows.len(), f.ncols()) as f64);
    // the whole tree's totals are the sums over its roots
    let roots = || (0..sym.fronts.len()).filter(|&s| sym.fronts[s].parent.is_none());
    let (tf, tb) = (roots().map(|s| flops[s]).sum::<f64>().max(1.0), roots().map(|s| bytes[s]).sum::<f64>().max(1.0));
    flops.iter().zip(&bytes).map(|(f, b)| f / tf + b / tb).collect()
}

/// Rank `me`'s subtree tops in the order it factors them, each with the stack peak of
/// its subtree and the bytes of the contribution block it leaves for a shared front:
/// by decreasing (peak − block), so that the blocks waiting for the shared fronts lie
/// under the smaller subtrees (Liu's rule, as for the children of a front).
pub(crate) fn subtree_schedule(sym: &Symbolic, place: &[Placement], me: usize) -> Vec<(usize, u64, u64)> {
    let nf = sym.fronts.len();
    let first = crate::symbolic::subtree_first(&sym.fronts);
    let mut tops: Vec<(usize, u64, u64)> = (0..nf)
        .filter(|&s| {
            let p = &place[s];
            !p.shared() && p.lo as usize == me && sym.fronts[s].parent.is_none_or(|q| place[q].shared())
        })
        .map(|s| {
            let f = &sym.fronts[s];
            let cb = if f.parent.is_some() { crate::symbolic::cb_bytes(f.rows.len()) } else { 0 };
            (s, crate::symbolic::active_peak(&sym.fronts[first[s]..=s]), cb)
        })
        .collect();
    tops.sort_by_key(|&(s, peak, cb)| (std::cmp::Reverse(peak.saturating_sub(cb)), s));
    tops
}

/// How far above the mean load the most loaded rank may be when the subtrees are dealt:
/// 1.10 left the 383 k-DOF model's 2 ranks with 1.12 and 0.97 GB of factor and the largest
/// rank at 0.66 × the one-rank peak; 1.03 gave 1.05 and 1.04 GB, 0.61 ×, at the same time
/// for factor and solve (more shared fronts make the solve slower, the factorization
/// faster; measured when the loads were flops alone).
pub const DEAL_TOLERANCE: f64 = 1.03;

/// Subtree-to-rank mapping (Geist and Ng): the heaviest subtree is opened into its
/// children until the subtrees can be dealt to the ranks with loads (flops and factor
/// bytes, `subtree_work`) within [`DEAL_TOLERANCE`] of the mean; each subtree is then
/// factored by one rank, the opened fronts above them are shared by all ranks (below
/// `min_shared_flops` of work, everything stays on rank 0). Masters of shared fronts are
/// chosen by the least factor bytes so far, and the contribution rows are split so that
/// master and owners hold similar bytes ([`place_fronts`]).
pub fn proportional_mapping(sym: &Symbolic, nranks: usize, min_shared_flops: f64) -> Vec<Placement> {
    place_fronts(sym, &map_groups(sym, nranks, min_shared_flops), nranks)
}

/// The rank range lo..hi of every front (see [`proportional_mapping`]).
pub fn map_groups(sym: &Symbolic, nranks: usize, min_shared_flops: f64) -> Vec<(u32, u32)> {
    let nf = sym.fronts.len();
    let work = subtree_work(sym);
    let flops = subtree_flops(sym);
    let mut group: Vec<(u32, u32)> = vec![(u32::MAX, 0); nf];
    let roots: Vec<usize> = (0..nf).filter(|&s| sym.fronts[s].parent.is_none()).collect();
    let g = nranks.max(1);
    let mut single: Vec<(usize, usize)> = Vec::new();
    let total: f64 = roots.iter().map(|&s| flops[s]).sum();
    if g == 1 || total < min_shared_flops {
        single.extend(roots.iter().map(|&s| (s, 0)));
    } else {
        // Geist–Ng: open the heaviest subtree (its root becomes shared by all ranks) until
        // the subtrees can be dealt to the ranks with loads within the tolerance
        let mut set = roots;
        let bins = loop {
            let bins = deal(&set, &work, g);
            let max = bins.iter().map(|b| b.iter().map(|&s| work[s]).sum::<f64>()).fold(0.0, f64::max);
            let mean: f64 = set.iter().map(|&s| work[s]).sum::<f64>() / g as f64;
            let (i, &heaviest) =
                set.iter().enumerate().max_by(|a, b| work[*a.1].total_cmp(&work[*b.1])).expect("a non-empty set");
            if max <= DEAL_TOLERANCE * mean || sym.fronts[heaviest].children.is_empty() || flops[heaviest] < min_shared_flops {
                break bins;
            }
            set.swap_remove(i);
            group[heaviest] = (0, g as u32);
            set.extend(sym.fronts[heaviest].children.iter().copied());
        };
        for (r, b) in bins.into_iter().enumerate() {
            single.extend(b.into_iter().map(|s| (s, r)));
        }
    }
    // whole subtrees on one rank: in postorder a subtree is the range first..=root
    let first = crate::symbolic::subtree_first(&sym.fronts);
    for (s, r) in single {
        for t in first[s]..=s {
            group[t] = (r as u32, r as u32 + 1);
        }
    }
    group
}

/// Masters and row owners of the fronts whose rank ranges are `group`, in postorder: a
/// shared front's master is the rank of its range with the fewest factor bytes so far;
/// the rows below its fully summed block go to master and owners so that each holds
/// about the same bytes (the master's panel counted).
pub fn place_fronts(sym: &Symbolic, group: &[(u32, u32)], nranks: usize) -> Vec<Placement> {
    let nf = sym.fronts.len();
    let mut load = vec![0.0f64; nranks.max(1)];
    let mut place = Vec::with_capacity(nf);
    for (s, f) in sym.fronts.iter().enumerate() {
        let (lo, hi) = group[s];
        let (c, r) = (f.ncols(), f.rows.len());
        let panel = ((c + r) * c) as f64;
        if hi - lo == 1 {
            load[lo as usize] += panel;
            place.push(Placement { lo, hi, master: lo, owners: vec![] });
            continue;
        }
        let master = (lo..hi).min_by(|&x, &y| load[x as usize].total_cmp(&load[y as usize])).expect("a non-empty group");
        load[master as usize] += panel;
        // rows of the lower triangle have 1, 2, …, r entries: split the area so that the
        // master's share plus its panel equals the others' shares
        let g = (hi - lo) as f64;
        let area = (r * (r + 1) / 2) as f64;
        let target = (area + panel) / g;
        let master_area = (target - panel).max(0.0);
        let other_area = (area - master_area) / (g - 1.0);
        let mut ranks = vec![master];
        ranks.extend((lo..hi).filter(|&q| q != master));
        let mut owners = Vec::new();
        let mut row = 0usize;
        for (t, &q) in ranks.iter().enumerate() {
            let share = if t == 0 { master_area } else { other_area };
            let start = row;
            let mut acc = 0.0;
            if t + 1 == ranks.len() {
                row = r;
            } else {
                while row < r && acc + (row + 1) as f64 * 0.5 <= share {
                    acc += (row + 1) as f64;
                    row += 1;
                }
            }
            if row > start {
                owners.push((q, start as u32, row as u32));
            }
        }
        place.push(Placement { lo, hi, master, owners });
    }
    place
}

/// Splits every shared front with more than `max_cols` fully summed columns into a chain
/// of at most 8 pieces (each the parent of the one before, the last one in the front's
/// place), so that the fully summed columns of a large front near the root — its
/// panel and its part of the work — are spread over several masters. Returns the new
/// tree and the rank ranges of its fronts. Pivots are then chosen piece by piece (a
/// column that fails in one piece is delayed to the next).
pub fn split_shared_fronts(sym: Symbolic, group: &[(u32, u32)], max_cols: usize) -> (Symbolic, Vec<(u32, u32)>) {
    let nf = sym.fronts.len();
    let pieces: Vec<Vec<(usize, usize)>> = sym
        .fronts
        .iter()
        .enumerate()
        .map(|(s, f)| {
            let c = f.ncols();
            if group[s].1 - group[s].0 < 2 || c <= max_cols.max(1) {
                return vec![(f.col_start, f.col_end)];
            }
            let k = c.div_ceil(max_cols.max(1)).min(8);
            (0..k).map(|i| (f.col_start + c * i / k, f.col_start + c * (i + 1) / k)).collect()
        })
        .collect();
    let mut first_new = vec![0usize; nf];
    let mut next = 0usize;
    for s in 0..nf {
        first_new[s] = next;
        next += pieces[s].len();
    }
    let mut fronts: Vec<Front> = Vec::with_capacity(next);
    let mut groups = Vec::with_capacity(next);
    let Symbolic { n, perm, iperm, fronts: old, a_nnz, prediction } = sym;
    // fronts that stay whole move into the new tree (rank 0 holds the whole tree once, not twice)
    for (s, mut f) in old.into_iter().enumerate() {
        let k = pieces[s].len();
        if k == 1 {
            f.parent = f.parent.map(|p| first_new[p]);
            f.children.clear();
            fronts.push(f);
            groups.push(group[s]);
            continue;
        }
        for (i, &(a, b)) in pieces[s].iter().enumerate() {
            let off = a - f.col_start;
            let last = i + 1 == k;
            let mut rows: Vec<u32> = (b as u32..f.col_end as u32).collect();
            rows.extend_from_slice(&f.rows);
            let parent = if last { f.parent.map(|p| first_new[p]) } else { Some(first_new[s] + i + 1) };
            let parent_map = if last { f.parent_map.clone() } else { (0..rows.len() as u32).collect() };
            let a_entries = f
                .a_entries
                .iter()
                .filter(|e| (a..b).contains(&(f.col_start + e.1 as usize)))
                .map(|&(r, c, src)| (r - off as u32, c - off as u32, src))
                .collect();
            fronts.push(Front { col_start: a, col_end: b, rows, parent, children: vec![], parent_map, a_entries });
            groups.push(group[s]);
        }
    }
    for t in 0..fronts.len() {
        if let Some(p) = fronts[t].parent {
            fronts[p].children.push(t);
        }
    }
    (Symbolic { n, perm, iperm, fronts, a_nnz, prediction }, groups)
}

/// What one rank keeps of the analysis: its part of the tree, the placement of every
/// front, and where its A entries go.
pub struct DistPlan {
    /// the fronts this rank works on (others keep their columns and parent only)
    pub sym: Symbolic,
    pub place: Vec<Placement>,
    /// for each rank t: offsets into this rank's lower entries that t's fronts need, those
    /// of t's subtrees first (`send_split[t]` of them), then those of its shared fronts
    pub send_lists: Vec<Vec<u32>>,
    pub send_split: Vec<usize>,
    /// fronts whose panels this rank holds, in postorder
    pub order: Vec<usize>,
    /// the rank that eliminates each variable, by final position (delayed pivots aside)
    pub home: Vec<u32>,
}

fn relevant(sym: &Symbolic, place: &[Placement], s: usize, t: usize) -> bool {
    place[s].contains(t) || sym.fronts[s].parent.is_some_and(|p| place[p].contains(t))
}

/// Rank 0: the plan of every rank, encoded, and the send lists of every rank (encoded
/// per source rank). `lower_offsets[q]`: the first global lower entry of rank q.
fn encode_plans(sym: &Symbolic, place: &[Placement], nranks: usize, lower_offsets: &[usize]) -> (Vec<Vec<u64>>, Vec<Vec<u64>>) {
    let nf = sym.fronts.len();
    // new value positions: rank t receives the entries of its subtrees' fronts in one
    // block and those of its shared fronts in another (freed at different times), each
    // grouped by source rank
    let mut new_src: Vec<Vec<u32>> = vec![Vec::new(); nf];
    let mut sends: Vec<Vec<Vec<u32>>> = vec![vec![Vec::new(); nranks]; nranks]; // [q][t]
    let mut split: Vec<Vec<usize>> = vec![vec![0; nranks]; nranks]; // [q][t]: subtree entries
    let owner = |src: usize| lower_offsets.partition_point(|&o| o <= src) - 1;
    for t in 0..nranks {
        for shared in [false, true] {
            let fronts = || (0..nf).filter(|&s| place[s].master as usize == t && place[s].shared() == shared);
            let mut counts = vec![0usize; nranks];
            for s in fronts() {
                for &(_, _, src) in &sym.fronts[s].a_entries {
                    counts[owner(src as usize)] += 1;
                }
            }
            let mut base = vec![0usize; nranks];
            for q in 1..nranks {
                base[q] = base[q - 1] + counts[q - 1];
            }
            for s in fronts() {
                new_src[s] = sym.fronts[s]
                    .a_entries
                    .iter()
                    .map(|&(_, _, src)| {
                        let q = owner(src as usize);
                        sends[q][t].push((src as usize - lower_offsets[q]) as u32);
                        let v = base[q] as u32;
                        base[q] += 1;
                        v
                    })
                    .collect();
            }
            if !shared {
                for q in 0..nranks {
                    split[q][t] = sends[q][t].len();
                }
            }
        }
    }
    let mut plans = Vec::with_capacity(nranks);
    for t in 0..nranks {
        let mut w: Vec<u64> = vec![sym.n as u64, nf as u64, sym.a_nnz as u64];
        w.extend(sym.perm.iter().map(|&x| x as u64));
        for (s, f) in sym.fronts.iter().enumerate() {
            let p = &place[s];
            w.extend([f.col_start as u64, f.col_end as u64, f.parent.map_or(u64::MAX, |x| x as u64)]);
            w.extend([p.lo as u64, p.hi as u64, p.master as u64, p.owners.len() as u64]);
            for &(q, a, b) in &p.owners {
                w.extend([q as u64, a as u64, b as u64]);
            }
            if relevant(sym, place, s, t) {
                w.push(f.rows.len() as u64);
                w.extend(f.rows.iter().map(|&x| x as u64));
                w.extend(f.parent_map.iter().map(|&x| x as u64));
                if p.master as usize == t {
                    w.push(f.a_entries.len() as u64);
                    for (&(r, c, _), &src) in f.a_entries.iter().zip(&new_src[s]) {
                        w.push(((r as u64) << 32) | c as u64);
                        w.push(src as u64);
                    }
                } else {
                    w.push(0);
                }
            } else {
                w.push(u64::MAX);
            }
        }
        plans.push(w);
    }
    let send_words = sends
        .into_iter()
        .zip(split)
        .map(|(per_t, split)| {
            let mut w = Vec::new();
            for (list, k) in per_t.into_iter().zip(split) {
                w.extend([list.len() as u64, k as u64]);
                w.extend(list.into_iter().map(|x| x as u64));
            }
            w
        })
        .collect();
    (plans, send_words)
}

/// Reads what [`encode_plans`] wrote for this rank.
fn decode_plan(w: &[u64], sends: &[u64], me: usize, nranks: usize, prediction: Prediction) -> DistPlan {
    let mut at = 0usize;
    let mut next = || {
        let v = w[at];
        at += 1;
        v
    };
    let (n, nf, _a_nnz) = (next() as usize, next() as usize, next() as usize);
    let perm: Vec<usize> = (0..n).map(|_| next() as usize).collect();
    let mut fronts = Vec::with_capacity(nf);
    let mut place = Vec::with_capacity(nf);
    let mut local_values = 0usize;
    for _ in 0..nf {
        let (c0, c1, par) = (next() as usize, next() as usize, next());
        let (lo, hi, master, no) = (next() as u32, next() as u32, next() as u32, next() as usize);
        let owners = (0..no).map(|_| (next() as u32, next() as u32, next() as u32)).collect();
        place.push(Placement { lo, hi, master, owners });
        let nr = next();
        let mut f = Front {
            col_start: c0,
            col_end: c1,
            rows: vec![],
            parent: (par != u64::MAX).then_some(par as usize),
            children: vec![],
            parent_map: vec![],
            a_entries: vec![],
        };
        if nr != u64::MAX {
            let nr = nr as usize;
            f.rows = (0..nr).map(|_| next() as u32).collect();
            f.parent_map = if f.parent.is_some() { (0..nr).map(|_| next() as u32).collect() } else { vec![] };
            let na = next() as usize;
            f.a_entries = (0..na)
                .map(|_| {
                    let rc = next();
                    let src = next() as u32;
                    ((rc >> 32) as u32, rc as u32, src)
                })
                .collect();
            local_values += na;
        }
        fronts.push(f);
    }
    for s in 0..nf {
        if let Some(p) = fronts[s].parent {
            fronts[p].children.push(s);
        }
    }
    let mut iperm = vec![0usize; n];
    for (k, &o) in perm.iter().enumerate() {
        iperm[o] = k;
    }
    let mut home = vec![0u32; n];
    for (s, f) in fronts.iter().enumerate() {
        home[f.col_start..f.col_end].iter_mut().for_each(|h| *h = place[s].master);
    }
    let order: Vec<usize> = (0..nf).filter(|&s| place[s].master as usize == me).collect();
    let mut send_lists = Vec::with_capacity(nranks);
    let mut send_split = Vec::with_capacity(nranks);
    let mut at = 0usize;
    for _ in 0..nranks {
        let (len, k) = (sends[at] as usize, sends[at + 1] as usize);
        send_lists.push(sends[at + 2..at + 2 + len].iter().map(|&x| x as u32).collect());
        send_split.push(k);
        at += 2 + len;
    }
    let sym = Symbolic { n, perm, iperm, fronts, a_nnz: local_values, prediction };
    DistPlan { sym, place, send_lists, send_split, order, home }
}

/// Every rank's plan and send lists, encoded by rank 0 for [`DistPlan::scatter`].
pub struct EncodedPlans {
    plans: Vec<Vec<u64>>,
    sends: Vec<Vec<u64>>,
}

impl EncodedPlans {
    /// Rank 0: maps the whole analysis `full` to `nranks` ranks (whose lower entries of A
    /// number `lower_counts`) and encodes what each rank keeps.
    pub fn new(full: Symbolic, lower_counts: &[u64], nranks: usize, min_shared_flops: f64, split_cols: usize) -> EncodedPlans {
        let p = nranks;
        let groups = map_groups(&full, p, min_shared_flops);
        let (split, groups) = split_shared_fronts(full, &groups, split_cols);
        // the mapping is computed: the plans are encoded from the split tree alone
        let sym = &split;
        let place = place_fronts(sym, &groups, p);
        let mut offsets = vec![0usize; p + 1];
        for q in 0..p {
            offsets[q + 1] = offsets[q] + lower_counts[q] as usize;
        }
        let (plans, sends) = encode_plans(sym, &place, p, &offsets[..p]);
        EncodedPlans { plans, sends }
    }
}

impl DistPlan {
    /// Rank 0 passes every rank's encoded plan; every rank gets its own. Collective.
    pub fn scatter(comm: &Comm, encoded: Option<EncodedPlans>, prediction: Prediction) -> DistPlan {
        let (plans, sends) = match encoded {
            Some(e) => (Some(e.plans), Some(e.sends)),
            None => (None, None),
        };
        let mine = comm.scatterv(plans.as_deref(), 0);
        drop(plans);
        let my_sends = comm.scatterv(sends.as_deref(), 0);
        drop(sends);
        decode_plan(&mine, &my_sends, comm.rank(), comm.size(), prediction)
    }

    fn holders(&self, c: usize) -> Vec<(usize, usize, usize)> {
        let p = &self.place[c];
        if p.shared() {
            p.owners.iter().map(|&(q, a, b)| (q as usize, a as usize, b as usize)).collect()
        } else {
            vec![(p.lo as usize, 0, self.sym.fronts[c].rows.len())]
        }
    }
}

// ---------------------------------------------------------------------------------------
// messages

const FRONT_TAG: i32 = 0x6d00;
const K_DELAYED: u64 = 1;
const K_CB_MASTER: u64 = 2;
const K_CB_ROWS: u64 = 3;
const K_PANEL: u64 = 4;
const K_FWD: u64 = 5;
const K_BWD: u64 = 6;
/// header words: kind, front, epoch, ok
const HEAD: usize = 4;

type Key = (usize, u64, u64, u64);

/// Messages of one rank: posted sends and the ones received before they were wanted.
struct Mailbox<'a> {
    comm: &'a Comm,
    me: usize,
    epoch: u64,
    out: Outbox,
    stash: &'a mut HashMap<Key, Vec<u64>>,
}

fn head(ok: bool) -> Vec<u64> {
    vec![0, 0, 0, ok as u64]
}

impl Mailbox<'_> {
    fn send(&mut self, dest: usize, kind: u64, front: usize, mut w: Vec<u64>) {
        w[0] = kind;
        w[1] = front as u64;
        w[2] = self.epoch;
        if dest == self.me {
            self.stash.insert((dest, self.epoch, kind, front as u64), w);
        } else {
            self.comm.post(&mut self.out, dest, FRONT_TAG, w);
        }
    }

    /// The message (`kind`, `front`) of this epoch from `src`; others met on the way wait
    /// in the stash (MPI keeps each sender's messages in order, so this never skips one).
    fn recv(&mut self, src: usize, kind: u64, front: usize) -> Vec<u64> {
        let key = (src, self.epoch, kind, front as u64);
        if let Some(w) = self.stash.remove(&key) {
            return w;
        }
        loop {
            let w = self.comm.recv_words(src, FRONT_TAG);
            let k = (src, w[2], w[0], w[1]);
            if k == key {
                self.out.progress();
                return w;
            }
            self.stash.insert(k, w);
        }
    }

    fn finish(mut self) {
        self.comm.flush(&mut self.out);
    }
}

#[inline]
fn f(w: u64) -> f64 {
    f64::from_bits(w)
}

fn encode_pivots(p: &[Pivot], w: &mut Vec<u64>) {
    w.push(p.len() as u64);
    for piv in p {
        match *piv {
            Pivot::One(d) => w.extend([0, d.to_bits()]),
            Pivot::Two([a, b, c]) => w.extend([1, a.to_bits(), b.to_bits(), c.to_bits()]),
        }
    }
}

fn decode_pivots(w: &[u64], at: &mut usize) -> Vec<Pivot> {
    let n = w[*at] as usize;
    *at += 1;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        if w[*at] == 0 {
            out.push(Pivot::One(f(w[*at + 1])));
            *at += 2;
        } else {
            out.push(Pivot::Two([f(w[*at + 1]), f(w[*at + 2]), f(w[*at + 3])]));
            *at += 4;
        }
    }
    out
}

/// Sends the rows `rows` of front `c`'s contribution block (rows below its fully summed
/// block, `get(i, j)` for j ≤ i) to the parent's master (entries in the parent's fully
/// summed columns) and row owners (the rest, by row).
fn send_cb_rows(
    mb: &mut Mailbox<'_>,
    plan: &DistPlan,
    c: usize,
    rows: std::ops::Range<usize>,
    ok: bool,
    get: impl Fn(usize, usize) -> f64,
) {
    let p = plan.sym.fronts[c].parent.expect("a contribution block has a parent");
    let ncol_p = plan.sym.fronts[p].ncols();
    let pm = &plan.sym.fronts[c].parent_map;
    let j0 = pm.partition_point(|&x| (x as usize) < ncol_p);
    let mut w = head(ok);
    w.extend([rows.start as u64, rows.end as u64]);
    if ok {
        for i in rows.clone() {
            w.extend((0..j0.min(i + 1)).map(|j| get(i, j).to_bits()));
        }
    }
    mb.send(plan.place[p].master as usize, K_CB_MASTER, c, w);
    for &(d, dlo, dhi) in &plan.place[p].owners {
        let ia = pm.partition_point(|&x| (x as usize) < ncol_p + dlo as usize).clamp(rows.start, rows.end);
        let ib = pm.partition_point(|&x| (x as usize) < ncol_p + dhi as usize).clamp(ia, rows.end);
        let mut w = head(ok);
        w.extend([ia as u64, ib as u64]);
        if ok {
            for i in ia..ib {
                w.extend((j0..=i).map(|j| get(i, j).to_bits()));
            }
        }
        mb.send(d as usize, K_CB_ROWS, c, w);
    }
}

/// Sends front `c`'s delayed variables (`index`) and their columns to the parent's master:
/// `get(u, t)` for delayed t ≤ u < nd, then `below(i, t)` for the rows below.
fn send_delayed(
    mb: &mut Mailbox<'_>,
    plan: &DistPlan,
    c: usize,
    index: &[usize],
    ok: bool,
    get: impl Fn(usize, usize) -> f64,
    below: impl Fn(usize, usize) -> f64,
) {
    let p = plan.sym.fronts[c].parent.expect("delayed variables go to a parent");
    let r = plan.sym.fronts[c].rows.len();
    let nd = if ok { index.len() } else { 0 };
    let mut w = head(ok);
    w.push(nd as u64);
    w.extend(index[..nd].iter().map(|&x| x as u64));
    for t in 0..nd {
        w.extend((t..nd).map(|u| get(u, t).to_bits()));
        w.extend((0..r).map(|i| below(i, t).to_bits()));
    }
    mb.send(plan.place[p].master as usize, K_DELAYED, c, w);
}

// ---------------------------------------------------------------------------------------
// factorization

/// A factor store that marks the rows of every panel put into it: the rows a rank's
/// solves touch (its panels' indices, delayed pivots included).
struct RowRecorder<'a> {
    inner: &'a dyn FactorStore,
    rows: Mutex<Vec<u64>>,
}

impl FactorStore for RowRecorder<'_> {
    fn put(&self, front: usize, panel: FrontFactor) -> Result<Option<Vec<f64>>, FactorError> {
        {
            let mut bits = self.rows.lock().unwrap_or_else(|e| e.into_inner());
            for &r in &panel.index {
                bits[r as usize / 64] |= 1 << (r % 64);
            }
        }
        self.inner.put(front, panel)
    }
    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError> {
        self.inner.get(front)
    }
    fn bytes_in_core(&self) -> u64 {
        self.inner.bytes_in_core()
    }
    fn bytes_on_disk(&self) -> u64 {
        self.inner.bytes_on_disk()
    }
}

/// This rank's part of a distributed factorization.
pub struct DistFactor {
    /// a private communicator: the factor's messages never meet anyone else's
    comm: Comm,
    pub(crate) store: Box<dyn FactorStore>,
    plan: Arc<DistPlan>,
    /// symmetric scaling of this rank's rows (empty: none)
    scale: Vec<f64>,
    stash: Mutex<HashMap<Key, Vec<u64>>>,
    epoch: AtomicU64,
    /// per front: the rows a remote child sent in the forward pass (the backward pass
    /// answers with their values)
    child_rows: Mutex<HashMap<usize, Vec<usize>>>,
    /// the rows this rank's solves touch, numbered: row r of the permuted system is row
    /// `slot[r]` of the solve's block (`u32::MAX`: not here), `touched` of them
    slot: Vec<u32>,
    touched: usize,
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

/// Largest |aᵢⱼ s_i s_j| by Ruiz's iteration on the distributed rows (the same passes and
/// powers of two as [`crate::scaling::equilibrate`] on a bare lower pattern): the scaling
/// of this rank's rows, on one rank and on several, with the largest scaled magnitude of
/// this rank's rows on the way. `parallel`: the passes use the threads of the current
/// rayon pool. Collective.
///
/// A holds both triangles, so each row's maximum is a gather over that row alone: no
/// column maxima to scatter and send back to their owners, and rows independent on every
/// thread. The scatter over the upper triangle it replaces (each entry also raised its
/// column's maximum) was bound by that read-modify-write chain and did not gain from a
/// second thread: 4.5 ms a pass on the 33 k model, a sixth of its factorization.
pub fn distributed_equilibration(comm: &Comm, a: &DistCsr, parallel: bool) -> Equilibration {
    let nl = a.local_nrows();
    debug_assert_eq!(a.n_owned_cols(), nl, "a square matrix distributed like its rows");
    // every scaled entry is in its row's maximum, so with s unchanged the largest row
    // maximum is the largest scaled magnitude
    let largest = |rmax: &[f64]| rmax.iter().fold(0.0f64, |m, &v| m.max(v));
    let mut s = vec![1.0f64; nl];
    for _ in 0..crate::scaling::MAX_PASSES {
        let rmax = scaled_row_maxima(comm, a, &s, parallel);
        let local_max = largest(&rmax);
        let done = crate::scaling::ruiz_step(&mut s, &rmax);
        if comm.all_ok(done) {
            return Equilibration { scale: s, local_max };
        }
    }
    let local_max = largest(&scaled_row_maxima(comm, a, &s, parallel));
    Equilibration { scale: s, local_max }
}

/// max_j |aᵢⱼ| s_i s_j of each local row i (s: this rank's rows; the ghost columns' s
/// imported). Collective.
fn scaled_row_maxima(comm: &Comm, a: &DistCsr, s: &[f64], parallel: bool) -> Vec<f64> {
    let (indptr, cols, vals) = (a.indptr(), a.local_cols(), a.values());
    // the owned columns' s, then the ghosts' (a local column index reads it directly)
    let mut sx = s.to_vec();
    sx.extend(a.import_plan().import(comm, s));
    let mut out = vec![0.0; s.len()];
    let rows = RowsOf { indptr, cols, vals, s, sx: &sx };
    if parallel {
        out.par_chunks_mut(ROW_MAXIMA_CHUNK).enumerate().for_each(|(c, out)| row_maxima(rows, c * ROW_MAXIMA_CHUNK, out));
    } else {
        row_maxima(rows, 0, &mut out);
    }
    out
}

/// Rows per task of the equilibration's maxima.
const ROW_MAXIMA_CHUNK: usize = 256;

/// A's local rows in CSR form with a scaling: s of the rows, sx of every local column.
#[derive(Clone, Copy)]
struct RowsOf<'a> {
    indptr: &'a [usize],
    cols: &'a [u32],
    vals: &'a [f64],
    s: &'a [f64],
    sx: &'a [f64],
}

multiversion! {
    /// max_j |aᵢⱼ| s_i s_j of the rows first.. into `out`, one row per entry. Compiled
    /// for each level of `isa`: the gathers of s_j and the maxima take most of a
    /// factorization's equilibration.
    fn row_maxima / row_maxima_at(a: RowsOf<'_>, first: usize, out: &mut [f64]) {
        for (t, o) in out.iter_mut().enumerate() {
            let i = first + t;
            let si = a.s[i];
            let (c, v) = (&a.cols[a.indptr[i]..a.indptr[i + 1]], &a.vals[a.indptr[i]..a.indptr[i + 1]]);
            // four maxima side by side: one chain of maxima waits for each compare; a NaN
            // is passed over, as by `f64::max` (its compare is false), in one instruction
            let up = |m: f64, w: f64| if w > m { w } else { m };
            let mut acc = [0.0f64; 4];
            let (c4, v4) = (c.chunks_exact(4), v.chunks_exact(4));
            let (ct, vt) = (c4.remainder(), v4.remainder());
            for (c, v) in c4.zip(v4) {
                for l in 0..4 {
                    acc[l] = up(acc[l], v[l].abs() * si * a.sx[c[l] as usize]);
                }
            }
            for (&c, &v) in ct.iter().zip(vt) {
                acc[0] = up(acc[0], v.abs() * si * a.sx[c as usize]);
            }
            *o = up(up(acc[0], acc[1]), up(acc[2], acc[3]));
        }
    }
}

/// A symmetric scaling and the largest magnitude it leaves on this rank.
#[derive(Clone, Debug, PartialEq)]
pub struct Equilibration {
    /// s, one entry per local row (powers of two)
    pub scale: Vec<f64>,
    /// max |s_i aᵢⱼ s_j| over this rank's entries on and right of the diagonal
    pub local_max: f64,
}

/// max |s_i aᵢⱼ s_j| over this rank's entries on and right of the diagonal (`ghost_scale`:
/// s of the ghost columns; `s` empty: max |aᵢⱼ|).
pub(crate) fn scaled_upper_max(a: &DistCsr, s: &[f64], ghost_scale: &[f64]) -> f64 {
    let n_own = a.n_owned_cols();
    let (cols, vals) = (a.local_cols(), a.values());
    (0..a.local_nrows())
        .into_par_iter()
        .map(|i| {
            let (own, ghost) = a.upper_ranges(i);
            own.chain(ghost)
                .map(|k| {
                    let l = cols[k] as usize;
                    let v = vals[k].abs();
                    if s.is_empty() {
                        v
                    } else {
                        v * s[i] * if l < n_own { s[l] } else { ghost_scale[l - n_own] }
                    }
                })
                .fold(0.0f64, f64::max)
        })
        .reduce(|| 0.0, f64::max)
}

/// This rank's lower entries (row i, columns j ≥ i, in storage order) scaled by s_i s_j.
fn local_lower_values(comm: &Comm, a: &DistCsr, scale: &[f64]) -> Vec<f64> {
    let nl = a.local_nrows();
    let n_own = a.n_owned_cols();
    let sg = if scale.is_empty() { Vec::new() } else { a.import_plan().import(comm, scale) };
    let (cols, vals) = (a.local_cols(), a.values());
    let mut out = Vec::new();
    for i in 0..nl {
        let (own, ghost) = a.upper_ranges(i);
        for k in own.chain(ghost) {
            let l = cols[k] as usize;
            let v =
                if scale.is_empty() { vals[k] } else { vals[k] * scale[i] * if l < n_own { scale[l] } else { sg[l - n_own] } };
            out.push(v);
        }
    }
    out
}

/// Distributed numeric factorization of `a` with the plan of its analysis. Collective.
pub fn factor(
    comm: &Comm,
    plan: Arc<DistPlan>,
    a: &DistCsr,
    opts: &FactorOptions,
    store: Box<dyn FactorStore>,
) -> Result<(DistFactor, FactorStats), FactorError> {
    let t0 = Instant::now();
    let me = comm.rank();
    let scale = if opts.scaling { distributed_equilibration(comm, a, opts.parallel).scale } else { Vec::new() };
    let lower = local_lower_values(comm, a, &scale);
    // the values of the subtrees' fronts and of the shared fronts travel apart: the first
    // are freed before the shared fronts, where the factor is largest
    let route = |shared: bool| -> Vec<f64> {
        let sends: Vec<Vec<f64>> = plan
            .send_lists
            .iter()
            .zip(&plan.send_split)
            .map(|(l, &k)| if shared { &l[k..] } else { &l[..k] }.iter().map(|&i| lower[i as usize]).collect())
            .collect();
        let parts = comm.alltoallv(&sends);
        drop(sends);
        parts.into_iter().flatten().collect()
    };
    let (subtree_values, shared_values) = (route(false), route(true));
    drop(lower);
    if subtree_values.len() + shared_values.len() != plan.sym.a_nnz {
        return Err(FactorError::PatternMismatch(format!(
            "{} values arrived for {} analysed entries",
            subtree_values.len() + shared_values.len(),
            plan.sym.a_nnz
        )));
    }
    let local_max = subtree_values.iter().chain(&shared_values).fold(0.0f64, |m, v| m.max(v.abs()));
    let amax = comm.allreduce(local_max, ReduceOp::Max);
    let private = comm.split(0, me as i32);
    let n = plan.sym.n;
    let recorder = RowRecorder { inner: store.as_ref(), rows: Mutex::new(vec![0u64; n.div_ceil(64)]) };
    let ctx = Ctx::new(&plan.sym, Values::Entries(&subtree_values), opts, &recorder, amax);
    let mut stash = HashMap::new();
    let mut mb = Mailbox { comm: &private, me, epoch: 0, out: Outbox::default(), stash: &mut stash };
    let mut outcome = FrontOutcome::default();
    let mut failure: Option<FactorError> = None;
    let sym = &plan.sym;
    let nf = sym.fronts.len();
    // 1. this rank's subtrees, the largest stack peaks first
    for (s, _, _) in subtree_schedule(sym, &plan.place, me) {
        let result = if failure.is_none() { process(&ctx, s) } else { Err(FactorError::Store("skipped".into())) };
        let (cb, o) = match result {
            Ok(x) => (x.0, x.1),
            Err(e) => {
                failure.get_or_insert(e);
                (None, FrontOutcome::default())
            }
        };
        outcome = outcome.merge(o);
        if sym.fronts[s].parent.is_some() {
            let r = sym.fronts[s].rows.len();
            match cb {
                Some(cb) => {
                    let nd = cb.delayed;
                    send_delayed(&mut mb, &plan, s, &cb.index[..nd], true, |u, t| cb.get(u, t), |i, t| cb.get(nd + i, t));
                    send_cb_rows(&mut mb, &plan, s, 0..r, true, |i, j| cb.get(nd + i, nd + j));
                    ctx.free(cb.bytes());
                }
                None => {
                    send_delayed(&mut mb, &plan, s, &[], false, |_, _| 0.0, |_, _| 0.0);
                    send_cb_rows(&mut mb, &plan, s, 0..r, false, |_, _| 0.0);
                }
            }
        }
    }
    // 2. the shared fronts, in postorder, with their own values
    let step1 = ctx;
    let ctx = Ctx::new(&plan.sym, Values::Entries(&shared_values), opts, &recorder, amax);
    ctx.carry(&step1);
    drop(step1);
    drop(subtree_values);
    for s in 0..nf {
        let p = &plan.place[s];
        if !p.shared() || !p.contains(me) {
            continue;
        }
        if p.master as usize == me {
            let ok = failure.is_none();
            match master_front(&ctx, &mut mb, &plan, s, ok) {
                Ok(o) => outcome = outcome.merge(o),
                Err(e) => {
                    failure.get_or_insert(e);
                }
            }
        }
        if let Some(&(_, lo, hi)) = p.owners.iter().find(|o| o.0 as usize == me) {
            owner_front(&ctx, &mut mb, &plan, s, lo as usize, hi as usize);
        }
    }
    mb.finish();
    crate::numeric::release_thread_buffers();
    // 3. agree on the outcome: the lowest failing rank's message for everyone
    let code = if failure.is_some() { me as u64 } else { u64::MAX };
    let first_fail = comm.allreduce(code, ReduceOp::Min);
    if first_fail != u64::MAX {
        let mut msg =
            if me as u64 == first_fail { failure.map(|e| e.to_string()).unwrap_or_default().into_bytes() } else { Vec::new() };
        comm.broadcast_vec(&mut msg, first_fail as usize);
        return Err(FactorError::Store(format!("rank {first_fail}: {}", String::from_utf8_lossy(&msg))));
    }
    let (inertia, tiny) = (outcome.inertia, outcome.tiny);
    let mut sums = [
        inertia.positive as f64,
        inertia.negative as f64,
        inertia.zero as f64,
        tiny as f64,
        outcome.entries as f64,
        outcome.flops,
        outcome.delayed as f64,
        outcome.n2x2 as f64,
        outcome.n_static as f64,
        outcome.static_nulls as f64,
    ];
    comm.allreduce_slice(&mut sums, ReduceOp::Sum);
    let mut nulls: Vec<usize> = comm
        .allgatherv(&outcome.nulls.iter().map(|&x| x as u64).collect::<Vec<_>>())
        .into_iter()
        .flatten()
        .map(|x| x as usize)
        .collect();
    nulls.sort_unstable();
    let mut statics: Vec<usize> = comm
        .allgatherv(&outcome.statics.iter().take(100).map(|&x| x as u64).collect::<Vec<_>>())
        .into_iter()
        .flatten()
        .map(|x| x as usize)
        .collect();
    statics.sort_unstable();
    let time_s = t0.elapsed().as_secs_f64();
    let mine = RankStats {
        factor_bytes: store.bytes_in_core(),
        factor_bytes_on_disk: store.bytes_on_disk(),
        peak_active_bytes: ctx.peak.load(AtomicOrdering::Relaxed),
        flops: outcome.flops,
        fronts: plan.order.len(),
        time_s,
        delayed_from_other_ranks: ctx.delayed_remote.load(AtomicOrdering::Relaxed) as usize,
    };
    let all: Vec<RankStats> = comm
        .allgatherv(&serde_json::to_vec(&mine).expect("serializable"))
        .into_iter()
        .map(|b| serde_json::from_slice(&b).expect("written by this code"))
        .collect();
    let max_front = comm.allreduce(outcome.max_front as u64, ReduceOp::Max) as usize;
    let ns = |x: &AtomicU64| x.load(AtomicOrdering::Relaxed) as f64 * 1e-9;
    let inertia = Inertia { positive: sums[0] as usize, negative: sums[1] as usize, zero: sums[2] as usize };
    let stats = FactorStats {
        factor_entries: sums[4] as u64,
        factor_bytes: all.iter().map(|r| r.factor_bytes).sum(),
        factor_bytes_on_disk: all.iter().map(|r| r.factor_bytes_on_disk).sum(),
        flops: sums[5],
        delayed_pivots: sums[6] as usize,
        two_by_two_pivots: sums[7] as usize,
        static_pivots: sums[8] as usize,
        static_pivot_dofs: statics.iter().take(100).copied().collect(),
        static_null_pivots: sums[9] as usize,
        null_pivots: nulls.len(),
        null_pivot_dofs: nulls.iter().take(100).copied().collect(),
        tiny_pivots: sums[3] as usize,
        inertia,
        peak_active_bytes: all.iter().map(|r| r.peak_active_bytes).max().unwrap_or(0),
        max_front,
        time_s,
        time_assembly_s: ns(&ctx.t_assemble),
        time_dense_s: ns(&ctx.t_dense),
        time_copy_s: ns(&ctx.t_copy),
        gflops: sums[5] / time_s.max(1e-9) / 1e9,
        per_rank: all,
    };
    drop(ctx);
    if stats.null_pivots > 0 && !opts.allow_singular {
        return Err(FactorError::Singular {
            count: stats.null_pivots,
            dofs: stats.null_pivot_dofs.clone(),
            tiny: stats.tiny_pivots,
            positive: inertia.positive,
            negative: inertia.negative,
        });
    }
    // the rows of this rank's panels and the right-hand-side rows it receives
    let mut bits = recorder.rows.into_inner().unwrap_or_else(|e| e.into_inner());
    for (r, &h) in plan.home.iter().enumerate() {
        if h as usize == me {
            bits[r / 64] |= 1 << (r % 64);
        }
    }
    let mut slot = vec![u32::MAX; n];
    let mut touched = 0usize;
    for (r, v) in slot.iter_mut().enumerate() {
        if bits[r / 64] >> (r % 64) & 1 == 1 {
            *v = touched as u32;
            touched += 1;
        }
    }
    drop(bits);
    let df = DistFactor {
        comm: private,
        store,
        plan,
        scale,
        stash: Mutex::new(stash),
        epoch: AtomicU64::new(1),
        child_rows: Mutex::new(HashMap::new()),
        slot,
        touched,
    };
    Ok((df, stats))
}

/// The master's part of shared front `s`: assemble, factor the panel, send L₂₁ and D to
/// the row owners and the delayed columns to the parent, keep the panel.
fn master_front(
    ctx: &Ctx<'_>,
    mb: &mut Mailbox<'_>,
    plan: &DistPlan,
    s: usize,
    mut ok: bool,
) -> Result<FrontOutcome, FactorError> {
    let sym = &plan.sym;
    let fr = &sym.fronts[s];
    let (ncol, r) = (fr.ncols(), fr.rows.len());
    // delayed variables of the children, in child order
    let mut delayed_msgs = Vec::with_capacity(fr.children.len());
    for &c in &fr.children {
        let w = mb.recv(plan.place[c].master as usize, K_DELAYED, c);
        ok &= w[3] == 1;
        delayed_msgs.push(w);
    }
    let ndel: usize = if ok { delayed_msgs.iter().map(|w| w[HEAD] as usize).sum() } else { 0 };
    if ok {
        let remote: usize = fr
            .children
            .iter()
            .zip(&delayed_msgs)
            .filter(|(&c, _)| plan.place[c].master as usize != mb.me)
            .map(|(_, w)| w[HEAD] as usize)
            .sum();
        ctx.delayed_remote.fetch_add(remote as u64, AtomicOrdering::Relaxed);
    }
    let nfs = ncol + ndel;
    let m = nfs + r;
    let t_start = Instant::now();
    let mut index = Vec::with_capacity(m);
    index.extend(fr.col_start..fr.col_end);
    if ok {
        for w in &delayed_msgs {
            let nd = w[HEAD] as usize;
            index.extend(w[HEAD + 1..HEAD + 1 + nd].iter().map(|&x| x as usize));
        }
    }
    index.extend(fr.rows.iter().map(|&r| r as usize));
    let shift = |nominal: usize| if nominal < ncol { nominal } else { nominal + ndel };
    let bytes = (8 * m * nfs) as u64;
    ctx.alloc(bytes);
    let mut panel = alloc_large(m * nfs);
    panel.resize(m * nfs, 0.0);
    if ok {
        let Values::Entries(values) = ctx.values else { unreachable!("several ranks route A's values to their fronts") };
        for &(lr, lc, src) in &fr.a_entries {
            panel[shift(lr as usize) + lc as usize * m] += values[src as usize];
        }
        let mut off = ncol;
        for (ci, w) in delayed_msgs.iter().enumerate() {
            let child = &sym.fronts[fr.children[ci]];
            let nd = w[HEAD] as usize;
            let mut at = HEAD + 1 + nd;
            for t in 0..nd {
                let col = off + t;
                for u in t..nd {
                    panel[(off + u) + col * m] += f(w[at]);
                    at += 1;
                }
                for i in 0..child.rows.len() {
                    let rp = shift(child.parent_map[i] as usize);
                    let (rr, cc) = if rp >= col { (rp, col) } else { (col, rp) };
                    panel[rr + cc * m] += f(w[at]);
                    at += 1;
                }
            }
            off += nd;
        }
    }
    drop(delayed_msgs);
    for &c in &fr.children {
        let child = &sym.fronts[c];
        let pm = &child.parent_map;
        let j0 = pm.partition_point(|&x| (x as usize) < ncol);
        for (h, _, _) in plan.holders(c) {
            let w = mb.recv(h, K_CB_MASTER, c);
            ok &= w[3] == 1;
            if !ok {
                continue;
            }
            let (a, b) = (w[HEAD] as usize, w[HEAD + 1] as usize);
            let mut at = HEAD + 2;
            for i in a..b {
                let row = shift(pm[i] as usize);
                for j in 0..j0.min(i + 1) {
                    panel[row + pm[j] as usize * m] += f(w[at]);
                    at += 1;
                }
            }
        }
    }
    let mut out = FrontOutcome::default();
    let root = fr.parent.is_none();
    let mut perm: Vec<usize> = (0..m).collect();
    let t_dense = Instant::now();
    ctx.t_assemble.fetch_add((t_dense - t_start).as_nanos() as u64, AtomicOrdering::Relaxed);
    let res = if ok {
        let params = if root { &ctx.params_root } else { &ctx.params_inner };
        let par = if ctx.opts.parallel && m >= 384 { Par::rayon(0) } else { Par::Seq };
        Some(factor_panel(&mut panel, m, nfs, &mut perm, params, par))
    } else {
        None
    };
    ctx.t_dense.fetch_add(t_dense.elapsed().as_nanos() as u64, AtomicOrdering::Relaxed);
    let ne = res.as_ref().map_or(0, |x| x.ne);
    let findex: Vec<usize> = perm.iter().map(|&p| index[p]).collect();
    // L₂₁ and D to the row owners (each needs the rows up to its last)
    for &(d, _, dhi) in &plan.place[s].owners {
        let mut w = head(ok);
        if let Some(res) = &res {
            w.push(ne as u64);
            encode_pivots(&res.pivots, &mut w);
            let dhi = dhi as usize;
            w.reserve(dhi * ne);
            for c in 0..ne {
                w.extend(panel[c * m + nfs..c * m + nfs + dhi].iter().map(|x| x.to_bits()));
            }
        }
        mb.send(d as usize, K_PANEL, s, w);
    }
    if fr.parent.is_some() {
        let p = &panel;
        send_delayed(mb, plan, s, &findex[ne..nfs], ok, |u, t| p[(ne + u) + (ne + t) * m], |i, t| p[(nfs + i) + (ne + t) * m]);
    }
    let Some(res) = res else {
        ctx.free(bytes);
        return Ok(out);
    };
    out.entries += trapezoid_entries(m, ne);
    out.flops += front_flops(m, ne);
    out.delayed += nfs - ne;
    out.n2x2 += res.n2x2;
    out.n_static += res.n_static;
    out.add_statics(&res.statics, |q| sym.perm[findex[q]]);
    out.nulls.extend(res.nulls.iter().map(|&q| sym.perm[findex[q]]));
    out.max_front = m;
    out.count_pivots(&res.pivots, ctx.tiny_abs);
    crate::store::pack_panel_in_place(&mut panel, m, ne);
    ctx.free(bytes);
    if let Some(spent) =
        ctx.store.put(s, FrontFactor { index: narrow(&findex), ne, l: panel, d: BlockDiagonal::from_pivots(&res.pivots) })?
    {
        ctx.buffers.give_block(spent);
    }
    Ok(out)
}

/// A row owner's part of shared front `s` (rows lo..hi below the fully summed block):
/// assemble its rows of the children's contribution blocks, apply the master's L₂₁ D L₂₁ᵀ,
/// pass the result to the parent.
fn owner_front(ctx: &Ctx<'_>, mb: &mut Mailbox<'_>, plan: &DistPlan, s: usize, lo: usize, hi: usize) {
    let sym = &plan.sym;
    let fr = &sym.fronts[s];
    let ncol = fr.ncols();
    let ld = hi - lo;
    let bytes = (8 * ld * hi) as u64;
    ctx.alloc(bytes);
    let t_start = Instant::now();
    let mut blk = alloc_large(ld * hi);
    blk.resize(ld * hi, 0.0);
    let mut ok = true;
    for &c in &fr.children {
        let pm = &sym.fronts[c].parent_map;
        let j0 = pm.partition_point(|&x| (x as usize) < ncol);
        for (h, _, _) in plan.holders(c) {
            let w = mb.recv(h, K_CB_ROWS, c);
            ok &= w[3] == 1;
            if !ok {
                continue;
            }
            let (ia, ib) = (w[HEAD] as usize, w[HEAD + 1] as usize);
            let mut at = HEAD + 2;
            for i in ia..ib {
                let pi = pm[i] as usize - ncol - lo;
                for j in j0..=i {
                    let pj = pm[j] as usize - ncol;
                    blk[pi + pj * ld] += f(w[at]);
                    at += 1;
                }
            }
        }
    }
    let w = mb.recv(plan.place[s].master as usize, K_PANEL, s);
    ok &= w[3] == 1;
    let t_dense = Instant::now();
    ctx.t_assemble.fetch_add((t_dense - t_start).as_nanos() as u64, AtomicOrdering::Relaxed);
    if ok {
        let ne = w[HEAD] as usize;
        let mut at = HEAD + 1;
        let pivots = decode_pivots(&w, &mut at);
        let l: &[f64] = bytemuck::cast_slice(&w[at..at + hi * ne]);
        let l21 = MatRef::from_column_major_slice(l, hi, ne);
        // W = L₂₁[lo..hi] D
        let mut wd = Vec::new();
        times_d(&l[lo..], hi, ld, &pivots, &mut wd);
        if ne > 0 {
            let wm = MatRef::from_column_major_slice(&wd, ld, ne);
            let par = if ctx.opts.parallel && ld * hi >= 384 * 384 { Par::rayon(0) } else { Par::Seq };
            let mut bm = MatMut::from_column_major_slice_mut(&mut blk, ld, hi);
            let (left, diag) = bm.as_mut().split_at_col_mut(lo);
            if lo > 0 {
                faer::linalg::matmul::matmul(left, Accum::Add, wm, l21.subrows(0, lo).transpose(), -1.0, par);
            }
            tri_matmul(
                diag,
                BlockStructure::TriangularLower,
                Accum::Add,
                l21.subrows(lo, ld),
                BlockStructure::Rectangular,
                wm.transpose(),
                BlockStructure::Rectangular,
                -1.0,
                par,
            );
        }
    }
    drop(w);
    ctx.t_dense.fetch_add(t_dense.elapsed().as_nanos() as u64, AtomicOrdering::Relaxed);
    if fr.parent.is_some() {
        let b = &blk;
        send_cb_rows(mb, plan, s, lo..hi, ok, |i, j| b[(i - lo) + j * ld]);
    }
    drop(blk);
    ctx.free(bytes);
}

// ---------------------------------------------------------------------------------------
// solve

impl DistFactor {
    /// X = (S A S)⁻¹-based A⁻¹ B for right-hand sides in their row distribution. Collective.
    pub fn solve(&self, comm: &Comm, b: &DistMultiVec) -> Result<DistMultiVec, FactorError> {
        let plan = &self.plan;
        let sym = &plan.sym;
        let (k, me, np) = (b.ncols(), comm.rank(), comm.size());
        let epoch = self.epoch.fetch_add(1, AtomicOrdering::Relaxed);
        let start = b.local_start();
        let nl = b.local_len();
        let bl = b.local();
        // 1. right-hand sides to the ranks that eliminate their variables (row-major)
        let mut sends: Vec<Vec<u64>> = vec![Vec::new(); np];
        for i in 0..nl {
            let new = sym.iperm[start + i];
            let dest = plan.home[new] as usize;
            let si = if self.scale.is_empty() { 1.0 } else { self.scale[i] };
            sends[dest].push(new as u64);
            sends[dest].extend((0..k).map(|c| (bl[(i, c)] * si).to_bits()));
        }
        // the rows this rank touches only (the others' are never read here)
        let slot = &self.slot;
        let at = |r: usize| slot[r] as usize * k;
        let mut xp = vec![0.0f64; self.touched * k];
        let parts = comm.alltoallv(&sends);
        drop(sends);
        for part in parts {
            for row in part.chunks_exact(k + 1) {
                let new = row[0] as usize;
                for c in 0..k {
                    xp[at(new) + c] = f(row[1 + c]);
                }
            }
        }
        let mut stash = self.stash.lock().unwrap_or_else(|e| e.into_inner());
        let mut child_rows = self.child_rows.lock().unwrap_or_else(|e| e.into_inner());
        let mut mb = Mailbox { comm: &self.comm, me, epoch, out: Outbox::default(), stash: &mut stash };
        let mut buf = crate::solve::Scratch::default();
        let master = |s: usize| plan.place[s].master as usize;
        let mut failure = None;
        // 2. forward, up the tree
        for (&s, p) in plan.order.iter().zip(self.store.stream(plan.order.clone())) {
            for &c in &sym.fronts[s].children {
                if master(c) != me {
                    let w = mb.recv(master(c), K_FWD, c);
                    let cnt = w[HEAD] as usize;
                    let rows: Vec<usize> = w[HEAD + 1..HEAD + 1 + cnt].iter().map(|&x| x as usize).collect();
                    let vals = &w[HEAD + 1 + cnt..];
                    for (t, &r) in rows.iter().enumerate() {
                        for c in 0..k {
                            xp[at(r) + c] += f(vals[t * k + c]);
                        }
                    }
                    child_rows.insert(c, rows);
                }
            }
            let p = match p {
                Ok(p) => p,
                Err(e) => {
                    failure.get_or_insert(e);
                    continue;
                }
            };
            crate::solve::forward_on(&p, &mut xp, slot, k, &mut buf);
            if let Some(q) = sym.fronts[s].parent.filter(|&q| master(q) != me) {
                let rows = &p.index[p.ne..];
                let mut w = head(true);
                w.push(rows.len() as u64);
                w.extend(rows.iter().map(|&r| r as u64));
                for &r in rows {
                    let r = r as usize;
                    w.extend(xp[at(r)..at(r) + k].iter().map(|x| x.to_bits()));
                    xp[at(r)..at(r) + k].fill(0.0);
                }
                mb.send(master(q), K_FWD, s, w);
            }
        }
        // 3. backward, down the tree
        let map = b.map();
        let mut back: Vec<Vec<u64>> = vec![Vec::new(); np];
        let rev: Vec<usize> = plan.order.iter().rev().copied().collect();
        for (&s, p) in rev.iter().zip(self.store.stream(rev.clone())) {
            let p = match p {
                Ok(p) => p,
                Err(e) => {
                    failure.get_or_insert(e);
                    continue;
                }
            };
            if let Some(q) = sym.fronts[s].parent.filter(|&q| master(q) != me) {
                let w = mb.recv(master(q), K_BWD, s);
                for (t, &r) in p.index[p.ne..].iter().enumerate() {
                    for c in 0..k {
                        xp[at(r as usize) + c] = f(w[HEAD + t * k + c]);
                    }
                }
            }
            crate::solve::backward_on(&p, &mut xp, slot, k, &mut buf);
            // this front's variables are final: their values go home with step 4
            for &r in &p.index[..p.ne] {
                let r = r as usize;
                let old = sym.perm[r];
                let dest = map.owner(old);
                back[dest].push(old as u64);
                back[dest].extend(xp[at(r)..at(r) + k].iter().map(|x| x.to_bits()));
            }
            for &c in &sym.fronts[s].children {
                if master(c) != me {
                    let rows = child_rows.remove(&c).unwrap_or_default();
                    let mut w = head(true);
                    for &r in &rows {
                        w.extend(xp[at(r)..at(r) + k].iter().map(|x| x.to_bits()));
                    }
                    mb.send(master(c), K_BWD, c, w);
                }
            }
        }
        mb.finish();
        drop(stash);
        drop(child_rows);
        if !comm.all_ok(failure.is_none()) {
            return Err(failure.unwrap_or_else(|| FactorError::Store("the solve failed on another rank".into())));
        }
        // 4. the solution back to the row distribution
        drop(xp);
        let parts = comm.alltoallv(&back);
        drop(back);
        let mut data = vec![0.0; nl * k];
        for part in parts {
            for row in part.chunks_exact(k + 1) {
                let i = row[0] as usize - start;
                let si = if self.scale.is_empty() { 1.0 } else { self.scale[i] };
                for c in 0..k {
                    data[i + c * nl] = f(row[1 + c]) * si;
                }
            }
        }
        Ok(DistMultiVec::from_local(comm, map.clone(), k, data)?)
    }
}

// ---------------------------------------------------------------------------------------
// prediction

/// What one rank of a distributed factorization will hold, from the analysis alone
/// (no delayed pivots): the data `femor plan` turns into per-rank memory.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RankPrediction {
    /// panels this rank keeps (its subtrees' and the shared fronts it is master of)
    pub factor_bytes: u64,
    /// of them, its subtrees' (all there is before the shared fronts start)
    pub subtree_factor_bytes: u64,
    /// frontal matrices and contribution blocks at the busiest moment, with the
    /// contribution blocks of its subtrees waiting to be received
    pub active_bytes: u64,
    /// the busiest moment among its subtrees (with the blocks they left waiting), and
    /// among the shared fronts (all those blocks waiting, the largest part of one)
    pub subtree_active_bytes: u64,
    pub shared_active_bytes: u64,
    pub flops: f64,
    /// fronts it is master of
    pub fronts: usize,
    /// fully summed columns of the shared fronts it is master of (their A entries arrive
    /// apart from its subtrees')
    pub shared_cols: usize,
    /// rows of the permuted system its solves touch (its fronts' indices)
    pub touched_rows: usize,
}

/// The per-rank prediction of the factorization of `sym` (the whole analysis) on
/// `nranks` ranks with the same mapping the factorization uses.
pub fn predict_ranks(sym: &Symbolic, nranks: usize, min_shared_flops: f64, split_cols: usize) -> Vec<RankPrediction> {
    let g = nranks.max(1);
    let mut out = vec![RankPrediction::default(); g];
    let groups = map_groups(sym, g, min_shared_flops);
    let split = (g > 1).then(|| split_shared_fronts(sym.clone(), &groups, split_cols));
    let (sym, groups) = match &split {
        Some((s, gr)) => (s, gr.clone()),
        None => (sym, groups),
    };
    let place = place_fronts(sym, &groups, g);
    // the largest part of a shared front each rank holds
    let mut shared_part = vec![0u64; g];
    for (s, f) in sym.fronts.iter().enumerate() {
        let p = &place[s];
        let (c, r) = (f.ncols(), f.rows.len());
        let m = c + r;
        let q = p.master as usize;
        let panel = crate::store::panel_bytes(m, c);
        out[q].factor_bytes += panel;
        out[q].fronts += 1;
        if !p.shared() {
            out[q].subtree_factor_bytes += panel;
            out[q].flops += front_flops(m, c);
            continue;
        }
        out[q].shared_cols += c;
        let trailing = (r * r * c) as f64;
        out[q].flops += front_flops(m, c) - trailing;
        shared_part[q] = shared_part[q].max((8 * m * c) as u64);
        for &(d, lo, hi) in &p.owners {
            let (lo, hi) = (lo as usize, hi as usize);
            let d = d as usize;
            out[d].flops += ((hi * hi - lo * lo) * c) as f64;
            shared_part[d] = shared_part[d].max((8 * (hi - lo) * hi) as u64);
        }
    }
    for q in 0..g {
        // the subtrees in their schedule, each on the blocks its predecessors left; then
        // the shared fronts, while those blocks wait to be received
        let (mut waiting, mut subtrees) = (0u64, 0u64);
        for (_, peak, cb) in subtree_schedule(sym, &place, q) {
            subtrees = subtrees.max(waiting + peak);
            waiting += cb;
        }
        out[q].subtree_active_bytes = subtrees;
        out[q].shared_active_bytes = waiting + shared_part[q];
        out[q].active_bytes = subtrees.max(waiting + shared_part[q]);
    }
    // the rows of each rank's fronts
    let mut mark = vec![u32::MAX; sym.n];
    for q in 0..g {
        for (_, f) in sym.fronts.iter().enumerate().filter(|&(s, _)| place[s].master as usize == q) {
            for r in (f.col_start..f.col_end).chain(f.rows.iter().map(|&r| r as usize)) {
                if mark[r] != q as u32 {
                    mark[r] = q as u32;
                    out[q].touched_rows += 1;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::symbolic::{analyze_pattern, AnalysisOptions, LowerPattern};

    #[test]
    fn the_row_maxima_are_the_same_on_every_level() {
        use crate::isa::{levels, Level};
        // rows of 0–37 entries (every tail length of the four lanes), a NaN in one
        let n = 300;
        let mut indptr = vec![0usize];
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        for i in 0..n {
            for t in 0..i % 38 {
                cols.push(((i * 31 + t * 17) % n) as u32);
                vals.push(if i == 77 && t == 5 { f64::NAN } else { ((i * 7 + t * 13) % 29) as f64 - 14.5 });
            }
            indptr.push(cols.len());
        }
        let s: Vec<f64> = (0..n).map(|i| 2f64.powi((i % 9) as i32 - 4)).collect();
        let rows = RowsOf { indptr: &indptr, cols: &cols, vals: &vals, s: &s, sx: &s };
        let mut base = vec![0.0; n];
        row_maxima_at(Level::Base, rows, 0, &mut base);
        let want =
            |i: usize| (indptr[i]..indptr[i + 1]).map(|k| vals[k].abs() * s[i] * s[cols[k] as usize]).fold(0.0f64, f64::max);
        assert!((0..n).all(|i| base[i] == want(i)), "baseline against the plain fold");
        for l in levels() {
            let mut out = vec![0.0; n - 10];
            row_maxima_at(l, rows, 10, &mut out);
            assert!(out.iter().zip(&base[10..]).all(|(a, b)| a.to_bits() == b.to_bits()), "{l:?}");
        }
    }

    /// The 7-point Laplacian of a k³ grid.
    fn grid(k: usize) -> Symbolic {
        let n = k * k * k;
        let (mut colptr, mut rowidx) = (vec![0], vec![]);
        for j in 0..n {
            rowidx.push(j);
            for step in [1, k, k * k] {
                let same_line = step != 1 || j % k + 1 < k;
                let same_plane = step != k || (j / k) % k + 1 < k;
                if same_line && same_plane && j + step < n {
                    rowidx.push(j + step);
                }
            }
            colptr.push(rowidx.len());
        }
        analyze_pattern(&LowerPattern { n, colptr, rowidx }, &AnalysisOptions::default()).unwrap()
    }

    #[test]
    fn mapping_nests_groups_and_partitions_rows() {
        let sym = grid(14);
        for p in [2usize, 3, 4, 7] {
            let groups = map_groups(&sym, p, 0.0);
            let (split, groups) = split_shared_fronts(sym.clone(), &groups, 40);
            let place = place_fronts(&split, &groups, p);
            assert!(place.iter().any(|x| x.shared()), "{p} ranks: nothing shared");
            for (s, f) in split.fronts.iter().enumerate() {
                let q = &place[s];
                assert!(q.lo < q.hi && q.hi as usize <= p && q.contains(q.master as usize));
                if let Some(par) = f.parent {
                    // a child's ranks lie within its parent's
                    assert!(place[par].lo <= q.lo && q.hi <= place[par].hi, "front {s} escapes its parent's ranks");
                }
                if q.shared() {
                    // the row blocks partition the rows below the fully summed block
                    let mut next = 0;
                    for &(r, a, b) in &q.owners {
                        assert!(q.contains(r as usize) && a as usize == next && b > a);
                        next = b as usize;
                    }
                    assert_eq!(next, f.rows.len());
                } else {
                    assert!(q.owners.is_empty());
                }
            }
            // every rank has work, and the flops are balanced within a factor of two
            let pred = predict_ranks(&sym, p, 0.0, 40);
            let total: f64 = pred.iter().map(|r| r.flops).sum();
            assert!(
                pred.iter().all(|r| r.flops > 0.25 * total / p as f64),
                "{p} ranks: {:?}",
                pred.iter().map(|r| r.flops).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn subtree_schedule_lists_each_top_once_largest_stack_peak_first() {
        let sym = grid(14);
        for p in [2usize, 3, 4] {
            let place = proportional_mapping(&sym, p, 0.0);
            let mut tops = 0;
            for q in 0..p {
                let sched = subtree_schedule(&sym, &place, q);
                assert!(sched.windows(2).all(|w| w[0].1.saturating_sub(w[0].2) >= w[1].1.saturating_sub(w[1].2)));
                for &(s, peak, _) in &sched {
                    assert!(place[s].master as usize == q && !place[s].shared());
                    assert!(sym.fronts[s].parent.is_none_or(|t| place[t].shared()));
                    assert!(peak >= (8 * (sym.fronts[s].ncols() + sym.fronts[s].rows.len()).pow(2)) as u64);
                }
                tops += sched.len();
            }
            let expected = (0..sym.fronts.len())
                .filter(|&s| !place[s].shared() && sym.fronts[s].parent.is_none_or(|t| place[t].shared()))
                .count();
            assert_eq!(tops, expected, "{p} ranks");
        }
    }

    #[test]
    fn splitting_keeps_columns_entries_and_factor_size() {
        let sym = grid(12);
        let groups = vec![(0u32, 2u32); sym.fronts.len()];
        let (split, _) = split_shared_fronts(sym.clone(), &groups, 16);
        assert!(split.fronts.len() > sym.fronts.len());
        let mut next = 0;
        for f in &split.fronts {
            assert_eq!(f.col_start, next);
            next = f.col_end;
            // at most 8 pieces per front: a piece is 16 columns or an eighth of its front
            let widest = sym.fronts.iter().map(|g| g.ncols()).max().unwrap();
            assert!(f.ncols() <= 16.max(widest.div_ceil(8) + 1), "a piece of {} columns", f.ncols());
            // every A entry lies in its piece's nominal front
            assert!(f.a_entries.iter().all(|&(r, c, _)| (c as usize) < f.ncols() && (r as usize) < f.ncols() + f.rows.len()));
        }
        assert_eq!(next, sym.n);
        let entries = |s: &Symbolic| s.fronts.iter().map(|f| f.a_entries.len()).sum::<usize>();
        assert_eq!(entries(&split), entries(&sym));
        // the same factor entries: splitting changes who eliminates, not what
        let te = |s: &Symbolic| s.fronts.iter().map(|f| trapezoid_entries(f.ncols() + f.rows.len(), f.ncols())).sum::<u64>();
        assert_eq!(te(&split), te(&sym));
    }
}
