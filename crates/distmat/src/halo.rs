//! Import plans: which off-rank vector entries ("ghosts") a rank needs, and from whom.
//!
//! ```
//! use femor_distmat::{Comm, RowMap, halo::ImportPlan};
//! let comm = Comm::single();
//! let map = RowMap::uniform(4, 1);
//! let plan = ImportPlan::build(&comm, &map, &[]).unwrap();
//! assert_eq!(plan.n_ghost(), 0);
//! ```
//!
//! A plan is built once per matrix pattern (collective) and then reused for every
//! product: each rank sends the owned entries its neighbours asked for and receives its
//! ghosts, with point-to-point messages between neighbours only.

use bytemuck::Pod;

use crate::comm::Comm;
use crate::error::DistError;
use crate::rowmap::RowMap;

/// Message tag of halo exchanges (non-overtaking order keeps consecutive exchanges apart).
const HALO_TAG: i32 = 0x4a10;

/// The communication pattern that brings ghost entries of a distributed vector to a rank.
#[derive(Clone, Debug, Default)]
pub struct ImportPlan {
    /// Ranks that send us ghosts, ascending; ghosts from `recv_ranks[q]` are
    /// `recv_offsets[q]..recv_offsets[q + 1]` of the ghost array.
    recv_ranks: Vec<usize>,
    recv_offsets: Vec<usize>,
    /// Ranks we send owned entries to; `send_local[send_offsets[q]..send_offsets[q + 1]]`
    /// are the local indices (into our owned block) they asked for.
    send_ranks: Vec<usize>,
    send_offsets: Vec<usize>,
    send_local: Vec<u32>,
}

impl ImportPlan {
    /// Builds the plan for the ghost columns `ghosts` (global indices, sorted ascending,
    /// none owned by this rank) of a vector distributed by `map`. Collective.
    pub fn build(comm: &Comm, map: &RowMap, ghosts: &[usize]) -> Result<ImportPlan, DistError> {
        map.check_comm(comm)?;
        let rank = comm.rank();
        let own = map.range(rank);
        let p = comm.size();
        let mut requests: Vec<Vec<u64>> = vec![Vec::new(); p];
        let mut recv_ranks = Vec::new();
        let mut recv_offsets = vec![0];
        for (g, &col) in ghosts.iter().enumerate() {
            if col >= map.n() {
                return Err(DistError::ColOutOfRange { col, ncols: map.n() });
            }
            if own.contains(&col) {
                return Err(DistError::Invalid(format!("ghost column {col} is owned by this rank")));
            }
            if g > 0 && ghosts[g - 1] >= col {
                return Err(DistError::Invalid("ghost columns must be sorted and unique".into()));
            }
            let o = map.owner(col);
            if recv_ranks.last() != Some(&o) {
                if !recv_ranks.is_empty() {
                    recv_offsets.push(g);
                }
                recv_ranks.push(o);
            }
            requests[o].push(col as u64);
        }
        if !recv_ranks.is_empty() {
            recv_offsets.push(ghosts.len());
        }
        let asked = comm.alltoallv(&requests);
        let mut send_ranks = Vec::new();
        let mut send_offsets = vec![0];
        let mut send_local = Vec::new();
        for (r, cols) in asked.iter().enumerate() {
            if cols.is_empty() {
                continue;
            }
            send_ranks.push(r);
            for &c in cols {
                let c = c as usize;
                debug_assert!(own.contains(&c));
                send_local.push((c - own.start) as u32);
            }
            send_offsets.push(send_local.len());
        }
        Ok(ImportPlan { recv_ranks, recv_offsets, send_ranks, send_offsets, send_local })
    }

    /// Number of ghost entries this rank receives.
    pub fn n_ghost(&self) -> usize {
        self.recv_offsets.last().copied().unwrap_or(0)
    }

    /// Number of owned entries this rank sends (counted once per destination).
    pub fn n_send(&self) -> usize {
        self.send_local.len()
    }

    /// Ranks this rank receives from.
    pub fn neighbours_in(&self) -> &[usize] {
        &self.recv_ranks
    }

    /// Imports `k` columns: `owned` is column-major with leading dimension `ld`; on
    /// return `ghost` (column-major, `n_ghost × k`) holds the ghost entries. `overlap` runs
    /// while the messages travel; its result is returned. `send_buf` and `recv_buf` are
    /// scratch space reused between calls.
    #[allow(clippy::too_many_arguments)]
    pub fn import_cols<T: Pod, R>(
        &self,
        comm: &Comm,
        owned: &[T],
        ld: usize,
        k: usize,
        ghost: &mut [T],
        send_buf: &mut Vec<T>,
        recv_buf: &mut Vec<T>,
        overlap: impl FnOnce() -> R,
    ) -> R {
        let ng = self.n_ghost();
        assert_eq!(ghost.len(), ng * k);
        // pack: message to neighbour q holds its requested rows, column after column
        send_buf.clear();
        for q in 0..self.send_ranks.len() {
            let idx = &self.send_local[self.send_offsets[q]..self.send_offsets[q + 1]];
            for c in 0..k {
                let col = &owned[c * ld..];
                send_buf.extend(idx.iter().map(|&i| col[i as usize]));
            }
        }
        recv_buf.clear();
        recv_buf.resize(ng * k, T::zeroed());
        let result = {
            let mut sends: Vec<(usize, &[T])> = Vec::with_capacity(self.send_ranks.len());
            let mut off = 0;
            for q in 0..self.send_ranks.len() {
                let len = (self.send_offsets[q + 1] - self.send_offsets[q]) * k;
                sends.push((self.send_ranks[q], &send_buf[off..off + len]));
                off += len;
            }
            let mut recvs: Vec<(usize, &mut [T])> = Vec::with_capacity(self.recv_ranks.len());
            let mut rest: &mut [T] = recv_buf.as_mut_slice();
            for q in 0..self.recv_ranks.len() {
                let len = (self.recv_offsets[q + 1] - self.recv_offsets[q]) * k;
                let (head, tail) = rest.split_at_mut(len);
                recvs.push((self.recv_ranks[q], head));
                rest = tail;
            }
            comm.exchange(&sends, &mut recvs, HALO_TAG, overlap)
        };
        // unpack neighbour blocks into the column-major ghost array
        let mut off = 0;
        for q in 0..self.recv_ranks.len() {
            let (g0, g1) = (self.recv_offsets[q], self.recv_offsets[q + 1]);
            let cnt = g1 - g0;
            for c in 0..k {
                ghost[c * ng + g0..c * ng + g1].copy_from_slice(&recv_buf[off..off + cnt]);
                off += cnt;
            }
        }
        result
    }

    /// Imports whole rows of a row-major block: `owned` holds this rank's rows, `k` values
    /// each; on return `ghost` (row-major, `n_ghost × k`) holds the ghost rows. `overlap`
    /// runs while the messages travel. Row-major blocks keep a row's k values in one cache
    /// line run, which is what sparse products with many vectors want.
    #[allow(clippy::too_many_arguments)]
    pub fn import_rows<T: Pod, R>(
        &self,
        comm: &Comm,
        owned: &[T],
        k: usize,
        ghost: &mut [T],
        send_buf: &mut Vec<T>,
        overlap: impl FnOnce() -> R,
    ) -> R {
        assert_eq!(ghost.len(), self.n_ghost() * k);
        send_buf.clear();
        for &i in &self.send_local {
            send_buf.extend_from_slice(&owned[i as usize * k..(i as usize + 1) * k]);
        }
        let sends: Vec<(usize, &[T])> = (0..self.send_ranks.len())
            .map(|q| (self.send_ranks[q], &send_buf[self.send_offsets[q] * k..self.send_offsets[q + 1] * k]))
            .collect();
        let mut recvs: Vec<(usize, &mut [T])> = Vec::with_capacity(self.recv_ranks.len());
        let mut rest: &mut [T] = ghost;
        for q in 0..self.recv_ranks.len() {
            let (head, tail) = rest.split_at_mut((self.recv_offsets[q + 1] - self.recv_offsets[q]) * k);
            recvs.push((self.recv_ranks[q], head));
            rest = tail;
        }
        comm.exchange(&sends, &mut recvs, HALO_TAG + 2, overlap)
    }

    /// The reverse of [`ImportPlan::import_rows`]: each ghost row (row-major, k values) is
    /// sent back to its owner and added to the owned row. Collective.
    pub fn export_rows_add(&self, comm: &Comm, ghost: &[f64], k: usize, owned: &mut [f64]) {
        assert_eq!(ghost.len(), self.n_ghost() * k);
        let mut back = vec![0.0; self.send_local.len() * k];
        {
            let sends: Vec<(usize, &[f64])> = (0..self.recv_ranks.len())
                .map(|q| (self.recv_ranks[q], &ghost[self.recv_offsets[q] * k..self.recv_offsets[q + 1] * k]))
                .collect();
            let mut recvs: Vec<(usize, &mut [f64])> = Vec::with_capacity(self.send_ranks.len());
            let mut rest: &mut [f64] = back.as_mut_slice();
            for q in 0..self.send_ranks.len() {
                let (head, tail) = rest.split_at_mut((self.send_offsets[q + 1] - self.send_offsets[q]) * k);
                recvs.push((self.send_ranks[q], head));
                rest = tail;
            }
            comm.exchange(&sends, &mut recvs, HALO_TAG + 3, || ());
        }
        for (t, &i) in self.send_local.iter().enumerate() {
            let i = i as usize;
            for c in 0..k {
                owned[i * k + c] += back[t * k + c];
            }
        }
    }

    /// Imports one column of any plain type (e.g. new indices of columns).
    pub fn import<T: Pod>(&self, comm: &Comm, owned: &[T]) -> Vec<T> {
        let mut ghost = vec![T::zeroed(); self.n_ghost()];
        let (mut s, mut r) = (Vec::new(), Vec::new());
        self.import_cols(comm, owned, owned.len(), 1, &mut ghost, &mut s, &mut r, || ());
        ghost
    }

    /// The reverse of an import: each ghost value is sent back to its owner and combined
    /// into `owned` with `combine` (e.g. a sum of column contributions). Collective.
    pub fn export_combine(&self, comm: &Comm, ghost: &[f64], owned: &mut [f64], combine: impl Fn(&mut f64, f64)) {
        assert_eq!(ghost.len(), self.n_ghost());
        let mut back = vec![0.0; self.send_local.len()];
        {
            let sends: Vec<(usize, &[f64])> = (0..self.recv_ranks.len())
                .map(|q| (self.recv_ranks[q], &ghost[self.recv_offsets[q]..self.recv_offsets[q + 1]]))
                .collect();
            let mut recvs: Vec<(usize, &mut [f64])> = Vec::with_capacity(self.send_ranks.len());
            let mut rest: &mut [f64] = back.as_mut_slice();
            for q in 0..self.send_ranks.len() {
                let (head, tail) = rest.split_at_mut(self.send_offsets[q + 1] - self.send_offsets[q]);
                recvs.push((self.send_ranks[q], head));
                rest = tail;
            }
            comm.exchange(&sends, &mut recvs, HALO_TAG + 1, || ());
        }
        for (v, &i) in back.iter().zip(&self.send_local) {
            combine(&mut owned[i as usize], *v);
        }
    }
}
