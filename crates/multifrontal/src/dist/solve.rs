//! The distributed solve: right-hand sides to the ranks that eliminate their variables,
//! forward updates up the tree, backward values down, the solution back in the row
//! distribution.

use std::sync::atomic::Ordering as AtomicOrdering;

use femor_distmat::{Comm, DistMultiVec, Outbox};

use super::factor::*;
use super::messages::*;
use crate::error::{agree, FactorError};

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
                    xp[at(new) + c] = word_to_f64(row[1 + c]);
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
                            xp[at(r) + c] += word_to_f64(vals[t * k + c]);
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
                        xp[at(r as usize) + c] = word_to_f64(w[HEAD + t * k + c]);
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
        agree(comm, failure.map_or(Ok(()), Err))?;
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
                    data[i + c * nl] = word_to_f64(row[1 + c]) * si;
                }
            }
        }
        Ok(DistMultiVec::from_local(comm, map.clone(), k, data)?)
    }
}
