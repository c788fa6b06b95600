//! The messages of the distributed factorization and solve: tags, the mailbox that
//! stashes early arrivals, and the encodings of pivots, contribution blocks and delayed
//! variables.

use std::collections::HashMap;

use femor_distmat::{Comm, Outbox};

use super::plan::*;
use crate::front_ldlt::Pivot;

pub(super) const FRONT_TAG: i32 = 0x6d00;
pub(super) const K_DELAYED: u64 = 1;
pub(super) const K_CB_MASTER: u64 = 2;
pub(super) const K_CB_ROWS: u64 = 3;
pub(super) const K_PANEL: u64 = 4;
pub(super) const K_FWD: u64 = 5;
pub(super) const K_BWD: u64 = 6;
/// header words: kind, front, epoch, ok
pub(super) const HEAD: usize = 4;

pub(super) type Key = (usize, u64, u64, u64);

/// Messages of one rank: posted sends and the ones received before they were wanted.
pub(super) struct Mailbox<'a> {
    pub(super) comm: &'a Comm,
    pub(super) me: usize,
    pub(super) epoch: u64,
    pub(super) out: Outbox,
    pub(super) stash: &'a mut HashMap<Key, Vec<u64>>,
}

pub(super) fn head(ok: bool) -> Vec<u64> {
    vec![0, 0, 0, ok as u64]
}

impl Mailbox<'_> {
    pub(super) fn send(&mut self, dest: usize, kind: u64, front: usize, mut w: Vec<u64>) {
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
    pub(super) fn recv(&mut self, src: usize, kind: u64, front: usize) -> Vec<u64> {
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

    pub(super) fn finish(mut self) {
        self.comm.flush(&mut self.out);
    }
}

#[inline]
/// The f64 a message word carries (its bits).
pub(super) fn word_to_f64(w: u64) -> f64 {
    f64::from_bits(w)
}

pub(super) fn encode_pivots(p: &[Pivot], w: &mut Vec<u64>) {
    w.push(p.len() as u64);
    for piv in p {
        match *piv {
            Pivot::One(d) => w.extend([0, d.to_bits()]),
            Pivot::Two([a, b, c]) => w.extend([1, a.to_bits(), b.to_bits(), c.to_bits()]),
        }
    }
}

pub(super) fn decode_pivots(w: &[u64], at: &mut usize) -> Vec<Pivot> {
    let n = w[*at] as usize;
    *at += 1;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        if w[*at] == 0 {
            out.push(Pivot::One(word_to_f64(w[*at + 1])));
            *at += 2;
        } else {
            out.push(Pivot::Two([word_to_f64(w[*at + 1]), word_to_f64(w[*at + 2]), word_to_f64(w[*at + 3])]));
            *at += 4;
        }
    }
    out
}

/// Sends the rows `rows` of front `c`'s contribution block (rows below its fully summed
/// block, `get(i, j)` for j ≤ i) to the parent's master (entries in the parent's fully
/// summed columns) and row owners (the rest, by row).
pub(super) fn send_cb_rows(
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
pub(super) fn send_delayed(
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
