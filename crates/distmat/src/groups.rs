//! Rank groups: a communicator split into groups of consecutive ranks, each group holding
//! its own full copy of a matrix or block of vectors, distributed over the group's ranks.
//! Independent work then runs in every group at once (one factorization per frequency
//! point of a transfer function, say) with collectives only inside the group.
//!
//! ```
//! use femor_distmat::{Comm, DistCsr, RankGroups, RowMap};
//! let comm = Comm::single();
//! let map = RowMap::uniform(2, comm.size());
//! let a = DistCsr::from_triplets(&comm, map.clone(), map, &[0, 1], &[0, 1], &[2.0, 3.0]).unwrap();
//! let groups = RankGroups::new(&comm, 1);
//! let copy = groups.replicate_csr(&comm, &a).unwrap(); // lives on groups.sub()
//! assert_eq!((copy.nrows(), copy.local_nnz()), (2, 2));
//! ```

use std::ops::Range;

use crate::comm::Comm;
use crate::csr::DistCsr;
use crate::error::DistError;
use crate::multivec::DistMultiVec;
use crate::rowmap::RowMap;

/// A split of a communicator into `count` groups of consecutive ranks (sizes differ by at
/// most one) and this rank's sub-communicator.
pub struct RankGroups {
    /// first parent rank of each group, and the parent size at the end
    starts: Vec<usize>,
    index: usize,
    sub: Comm,
}

impl RankGroups {
    /// Splits `comm` into `count` groups (clamped to 1..=size). Collective.
    pub fn new(comm: &Comm, count: usize) -> RankGroups {
        let p = comm.size();
        let count = count.clamp(1, p);
        let starts: Vec<usize> = (0..=count).map(|j| j * p / count).collect();
        let index = (0..count).find(|&j| comm.rank() < starts[j + 1]).expect("every rank lies in a group");
        let sub = comm.split(index as u32, comm.rank() as i32);
        RankGroups { starts, index, sub }
    }

    /// Number of groups.
    pub fn count(&self) -> usize {
        self.starts.len() - 1
    }

    /// The group this rank belongs to.
    pub fn index(&self) -> usize {
        self.index
    }

    /// This rank's group as a communicator.
    pub fn sub(&self) -> &Comm {
        &self.sub
    }

    /// Parent ranks of group `j`.
    pub fn ranks(&self, j: usize) -> Range<usize> {
        self.starts[j]..self.starts[j + 1]
    }

    /// The row map of group `j`'s copy of an n-row object: uniform over its ranks.
    pub fn group_map(&self, j: usize, n: usize) -> RowMap {
        RowMap::uniform(n, self.ranks(j).len())
    }

    /// For every parent rank d: the global rows that d's copy owns, as a range.
    fn target_ranges(&self, n: usize) -> Vec<Range<usize>> {
        (0..self.count())
            .flat_map(|j| {
                let map = self.group_map(j, n);
                (0..self.ranks(j).len()).map(move |s| map.range(s))
            })
            .collect()
    }

    /// Every group's copy of `a`, distributed uniformly over the group's ranks; this rank
    /// gets its part of its own group's copy, as a matrix on [`RankGroups::sub`]. Each
    /// rank's rows travel once to every group. Collective over `comm`.
    pub fn replicate_csr(&self, comm: &Comm, a: &DistCsr) -> Result<DistCsr, DistError> {
        a.row_map().check_comm(comm)?;
        let n = a.nrows();
        let mine = a.row_map().range(comm.rank());
        let targets = self.target_ranges(n);
        let mut structure: Vec<Vec<u64>> = vec![Vec::new(); comm.size()];
        let mut values: Vec<Vec<f64>> = vec![Vec::new(); comm.size()];
        let (indptr, vals) = (a.indptr(), a.values());
        for (d, t) in targets.iter().enumerate() {
            let (lo, hi) = (t.start.max(mine.start), t.end.min(mine.end));
            if lo >= hi {
                continue;
            }
            // row lengths first, then the global columns of those rows
            let rows = (lo - mine.start)..(hi - mine.start);
            structure[d].extend(rows.clone().map(|i| (indptr[i + 1] - indptr[i]) as u64));
            for i in rows {
                for k in indptr[i]..indptr[i + 1] {
                    structure[d].push(a.global_col(a.local_cols()[k]) as u64);
                    values[d].push(vals[k]);
                }
            }
        }
        let got_s = comm.alltoallv(&structure);
        let got_v = comm.alltoallv(&values);
        let my_t = &targets[comm.rank()];
        let mut ptr = vec![0usize];
        let mut cols = Vec::new();
        let mut out_vals = Vec::new();
        for (src, (s, v)) in got_s.iter().zip(&got_v).enumerate() {
            let r = a.row_map().range(src);
            let rows = r.end.min(my_t.end).saturating_sub(r.start.max(my_t.start));
            if rows == 0 {
                continue;
            }
            let (lens, c) = s.split_at(rows);
            for &l in lens {
                ptr.push(ptr.last().unwrap() + l as usize);
            }
            cols.extend(c.iter().map(|&g| g as usize));
            out_vals.extend_from_slice(v);
        }
        let map = self.group_map(self.index, n);
        Ok(DistCsr::from_local_rows(&self.sub, map.clone(), map, ptr, cols, out_vals)?.with_symmetric(a.is_symmetric()))
    }

    /// Every group's copy of the block `x`, like [`RankGroups::replicate_csr`]. Collective
    /// over `comm`.
    pub fn replicate_multivec(&self, comm: &Comm, x: &DistMultiVec) -> Result<DistMultiVec, DistError> {
        x.map().check_comm(comm)?;
        let n = x.nrows();
        let k = x.ncols();
        let mine = x.map().range(comm.rank());
        let targets = self.target_ranges(n);
        let mut send: Vec<Vec<f64>> = vec![Vec::new(); comm.size()];
        for (d, t) in targets.iter().enumerate() {
            let (lo, hi) = (t.start.max(mine.start), t.end.min(mine.end));
            if lo < hi {
                for c in 0..k {
                    send[d].extend_from_slice(&x.col(c)[lo - mine.start..hi - mine.start]);
                }
            }
        }
        let got = comm.alltoallv(&send);
        let my_t = targets[comm.rank()].clone();
        let m = my_t.len();
        let mut data = vec![0.0; m * k];
        for (src, buf) in got.iter().enumerate() {
            let r = x.map().range(src);
            let (lo, hi) = (r.start.max(my_t.start), r.end.min(my_t.end));
            if lo < hi {
                let len = hi - lo;
                for c in 0..k {
                    data[c * m + lo - my_t.start..c * m + hi - my_t.start].copy_from_slice(&buf[c * len..(c + 1) * len]);
                }
            }
        }
        DistMultiVec::from_local(&self.sub, self.group_map(self.index, n), k, data)
    }
}
