//! Per-rank prediction from the analysis alone (no delayed pivots): what `femor plan`
//! turns into memory per rank.

use super::mapping::*;
use crate::panel::panel_bytes;
use crate::symbolic::{front_flops, Symbolic};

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
        let panel = panel_bytes(m, c);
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
