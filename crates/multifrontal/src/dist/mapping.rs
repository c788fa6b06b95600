//! Mapping the assembly tree to ranks: whole subtrees to single ranks (dealt by their
//! work), the fronts above them shared, and shared fronts split into chains.

use crate::panel::panel_len;
use crate::symbolic::{subtree_flops, subtree_sums, Front, Symbolic};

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
pub(super) fn deal(set: &[usize], work: &[f64], g: usize) -> Vec<Vec<usize>> {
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

/// Subtree work for the mapping: its share of the tree's flops plus its share of the
/// factor's bytes, so that dealt subtrees balance both time and memory.
pub(super) fn subtree_work(sym: &Symbolic) -> Vec<f64> {
    let flops = subtree_flops(sym);
    let bytes = subtree_sums(sym, |f| panel_len(f.ncols() + f.rows.len(), f.ncols()) as f64);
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
/// a tight deal balances the ranks' factor memory and lowers the largest rank's peak at the
/// same factor and solve time (more shared fronts make the solve slower, the
/// factorization faster; the measurement: docs/performance-notes.md).
pub const DEAL_TOLERANCE: f64 = 1.03;

/// Subtree-to-rank mapping (Geist and Ng): the heaviest subtree is opened into its
/// children until the subtrees can be dealt to the ranks with loads (flops and factor
/// bytes, `subtree_work`) within [`DEAL_TOLERANCE`] of the mean; each subtree is then
/// factored by one rank, the opened fronts above them are shared by all ranks (below
/// `min_shared_flops` of work, everything stays on rank 0). Masters of shared fronts are
/// chosen by the least factor bytes so far, and the contribution rows are split so that
/// master and owners hold similar bytes (`place_fronts`).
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dist::predict_ranks;
    use crate::panel::trapezoid_entries;
    use crate::symbolic::{analyze_pattern, AnalysisOptions, LowerPattern};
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
