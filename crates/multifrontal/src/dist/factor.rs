//! The distributed numeric factorization: each rank's subtrees with the one-rank code,
//! then the shared fronts (a master factors the panel, the row owners update their rows
//! of the contribution block).

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::{Accum, MatMut, MatRef, Par};
use femor_distmat::{Comm, DistCsr, Outbox, ReduceOp};

use super::mapping::subtree_schedule;
use super::messages::*;
use super::plan::*;
use crate::error::{agree, FactorError};
use crate::front_ldlt::{factor_panel, times_d};
use crate::numeric::{factor_subtree, Ctx, FactorOptions, FrontOutcome, Values, PARALLEL_FRONT};
use crate::pages::huge_vec;
use crate::panel::trapezoid_entries;
use crate::scaling::distributed_equilibration;
use crate::stats::RankStats;
use crate::stats::{FactorStats, Inertia};
use crate::store::{narrow, BlockDiagonal, FactorStore, FrontFactor};
use crate::symbolic::front_flops;

/// A factor store that marks the rows of every panel put into it: the rows a rank's
/// solves touch (its panels' indices, delayed pivots included).
pub(super) struct RowRecorder<'a> {
    pub(super) inner: &'a dyn FactorStore,
    pub(super) rows: Mutex<Vec<u64>>,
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
    pub(super) comm: Comm,
    pub(crate) store: Box<dyn FactorStore>,
    pub(super) plan: Arc<DistPlan>,
    /// symmetric scaling of this rank's rows (empty: none)
    pub(super) scale: Vec<f64>,
    pub(super) stash: Mutex<HashMap<Key, Vec<u64>>>,
    pub(super) epoch: AtomicU64,
    /// per front: the rows a remote child sent in the forward pass (the backward pass
    /// answers with their values)
    pub(super) child_rows: Mutex<HashMap<usize, Vec<usize>>>,
    /// the rows this rank's solves touch, numbered: row r of the permuted system is row
    /// `slot[r]` of the solve's block (`u32::MAX`: not here), `touched` of them
    pub(super) slot: Vec<u32>,
    pub(super) touched: usize,
}

/// This rank's lower entries (row i, columns j ≥ i, in storage order) scaled by s_i s_j.
pub(super) fn local_lower_values(comm: &Comm, a: &DistCsr, scale: &[f64]) -> Vec<f64> {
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
    let scale = if opts.scaling { distributed_equilibration(comm, a, opts.par).scale } else { Vec::new() };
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
        let result = if failure.is_none() {
            factor_subtree(&ctx, s)
        } else {
            Err(FactorError::Protocol("skipped after an earlier subtree failed".into()))
        };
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
    // 3. agree on the outcome: a failed rank's own error, the lowest failed rank's for the others
    agree(comm, failure.map_or(Ok(()), Err))?;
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
pub(super) fn master_front(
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
    let mut panel = huge_vec(m * nfs);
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
                    panel[(off + u) + col * m] += word_to_f64(w[at]);
                    at += 1;
                }
                for i in 0..child.rows.len() {
                    let rp = shift(child.parent_map[i] as usize);
                    let (rr, cc) = if rp >= col { (rp, col) } else { (col, rp) };
                    panel[rr + cc * m] += word_to_f64(w[at]);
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
                    panel[row + pm[j] as usize * m] += word_to_f64(w[at]);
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
        let par = if m >= PARALLEL_FRONT { ctx.opts.par.dense() } else { Par::Seq };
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
    ctx.free(bytes);
    // (an inertia-only factorization keeps none)
    if ctx.store.keeps_panels() {
        crate::store::pack_panel_in_place(&mut panel, m, ne);
        if let Some(spent) =
            ctx.store.put(s, FrontFactor { index: narrow(&findex), ne, l: panel, d: BlockDiagonal::from_pivots(&res.pivots) })?
        {
            ctx.buffers.give_block(spent);
        }
    }
    Ok(out)
}

/// A row owner's part of shared front `s` (rows lo..hi below the fully summed block):
/// assemble its rows of the children's contribution blocks, apply the master's L₂₁ D L₂₁ᵀ,
/// pass the result to the parent.
pub(super) fn owner_front(ctx: &Ctx<'_>, mb: &mut Mailbox<'_>, plan: &DistPlan, s: usize, lo: usize, hi: usize) {
    let sym = &plan.sym;
    let fr = &sym.fronts[s];
    let ncol = fr.ncols();
    let ld = hi - lo;
    let bytes = (8 * ld * hi) as u64;
    ctx.alloc(bytes);
    let t_start = Instant::now();
    let mut blk = huge_vec(ld * hi);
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
                    blk[pi + pj * ld] += word_to_f64(w[at]);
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
            let par = if ld * hi >= PARALLEL_FRONT * PARALLEL_FRONT { ctx.opts.par.dense() } else { Par::Seq };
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
