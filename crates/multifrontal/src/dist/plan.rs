//! Each rank's plan: the fronts it works on and where its A entries go, encoded on
//! rank 0 at analysis time and scattered.

use femor_distmat::Comm;

use super::mapping::*;
use crate::symbolic::{Front, Prediction, Symbolic};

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

pub(super) fn relevant(sym: &Symbolic, place: &[Placement], s: usize, t: usize) -> bool {
    place[s].contains(t) || sym.fronts[s].parent.is_some_and(|p| place[p].contains(t))
}

/// Rank 0: the plan of every rank, encoded, and the send lists of every rank (encoded
/// per source rank). `lower_offsets[q]`: the first global lower entry of rank q.
pub(super) fn encode_plans(
    sym: &Symbolic,
    place: &[Placement],
    nranks: usize,
    lower_offsets: &[usize],
) -> (Vec<Vec<u64>>, Vec<Vec<u64>>) {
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
pub(super) fn decode_plan(w: &[u64], sends: &[u64], me: usize, nranks: usize, prediction: Prediction) -> DistPlan {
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
    pub(super) plans: Vec<Vec<u64>>,
    pub(super) sends: Vec<Vec<u64>>,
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

    pub(super) fn holders(&self, c: usize) -> Vec<(usize, usize, usize)> {
        let p = &self.place[c];
        if p.shared() {
            p.owners.iter().map(|&(q, a, b)| (q as usize, a as usize, b as usize)).collect()
        } else {
            vec![(p.lo as usize, 0, self.sym.fronts[c].rows.len())]
        }
    }
}
