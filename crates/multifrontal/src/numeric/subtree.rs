//! The factorization of one subtree of the assembly tree, children first: each front
//! assembled, partially factored and its panel stored, its contribution block handed up.

use std::sync::atomic::Ordering as AtomicOrdering;
use std::time::Instant;

use super::options::Par;
use rayon::prelude::*;

use super::assemble::{assemble_rows, extend_add_in_order, packed_len, run_ends, ContributionBlock};
use super::context::{Ctx, FrontOutcome, Values};
use crate::error::FactorError;
use crate::front_ldlt::factor_front;
use crate::pages::huge_vec;
use crate::panel::trapezoid_entries;
use crate::store::{narrow, BlockDiagonal, FrontFactor};
use crate::symbolic::front_flops;

/// Subtrees with less work than this are factored sequentially.
const PARALLEL_SUBTREE_FLOPS: f64 = 2e7;
/// Fronts of at least this order use parallel dense kernels.
pub(crate) const PARALLEL_FRONT: usize = 384;

/// Factors the subtree under front `s`, children first (independent subtrees in parallel
/// when the options allow it): its contribution block (None at a root) and what its
/// fronts report.
pub(crate) fn factor_subtree(ctx: &Ctx<'_>, s: usize) -> Result<(Option<ContributionBlock>, FrontOutcome), FactorError> {
    let f = &ctx.sym.fronts[s];
    let kids: Vec<Result<(Option<ContributionBlock>, FrontOutcome), FactorError>> =
        if ctx.opts.par != Par::Seq && ctx.subtree_flops[s] > PARALLEL_SUBTREE_FLOPS && f.children.len() > 1 {
            f.children.par_iter().map(|&c| factor_subtree(ctx, c)).collect()
        } else {
            f.children.iter().map(|&c| factor_subtree(ctx, c)).collect()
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
        // a separator kept in order), each added as one slice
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
    let par = if m >= PARALLEL_FRONT { ctx.opts.par.dense() } else { faer::Par::Seq };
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
    // (an inertia-only factorization keeps none)
    if ctx.store.keeps_panels() {
        let len = crate::panel::panel_len(m, ne);
        let mut panel = if ctx.opts.ooc.is_some() { ctx.buffers.take_block(len) } else { huge_vec(len) };
        crate::store::pack_panel(&mut panel, &fm, m, ne);
        if let Some(spent) =
            ctx.store.put(s, FrontFactor { index: narrow(&findex), ne, l: panel, d: BlockDiagonal::from_pivots(&r.pivots) })?
        {
            ctx.buffers.give_block(spent);
        }
    }
    ctx.buffers.give_front(fm);
    ctx.free(front_bytes);
    ctx.t_copy.fetch_add(t_copy.elapsed().as_nanos() as u64, AtomicOrdering::Relaxed);
    Ok((cb, outcome))
}
