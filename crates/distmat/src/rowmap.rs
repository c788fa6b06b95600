//! Contiguous partitions of global rows over ranks.
//!
//! ```
//! use femor_distmat::RowMap;
//! let m = RowMap::uniform(10, 3);
//! assert_eq!(m.range(0), 0..4);
//! assert_eq!(m.owner(9), 2);
//! ```

use std::ops::Range;

use crate::comm::Comm;
use crate::error::DistError;

/// A partition of global rows `0..n` into one contiguous block per rank.
///
/// The table of block offsets (one per rank) is replicated; it is O(ranks), never O(n).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowMap {
    /// `offsets[r]..offsets[r + 1]` are the rows of rank r; `offsets.len() == ranks + 1`.
    offsets: Vec<usize>,
}

impl RowMap {
    /// Splits `n` rows into `ranks` blocks whose sizes differ by at most one.
    pub fn uniform(n: usize, ranks: usize) -> RowMap {
        assert!(ranks > 0, "a row map needs at least one rank");
        let base = n / ranks;
        let extra = n % ranks;
        let mut offsets = Vec::with_capacity(ranks + 1);
        offsets.push(0);
        for r in 0..ranks {
            let len = base + usize::from(r < extra);
            offsets.push(offsets[r] + len);
        }
        RowMap { offsets }
    }

    /// A map from explicit block offsets (`offsets[0] == 0`, non-decreasing).
    pub fn from_offsets(offsets: Vec<usize>) -> Result<RowMap, DistError> {
        if offsets.is_empty() || offsets[0] != 0 || offsets.windows(2).any(|w| w[0] > w[1]) {
            return Err(DistError::Invalid(format!("row map offsets must start at 0 and not decrease: {offsets:?}")));
        }
        Ok(RowMap { offsets })
    }

    /// The map in which rank r owns `local_len` rows as given by each rank (collective).
    pub fn from_local_lens(comm: &Comm, local_len: usize) -> RowMap {
        let lens = comm.allgatherv(&[local_len as u64]);
        let mut offsets = vec![0usize];
        for l in lens {
            offsets.push(offsets.last().unwrap() + l[0] as usize);
        }
        RowMap { offsets }
    }

    /// A map over the same rows with blocks of (nearly) equal total weight; `local_weights`
    /// are this rank's weights for its rows in `self` (e.g. nonzeros per row). Collective.
    pub fn balanced_by_weight(&self, comm: &Comm, local_weights: &[f64]) -> Result<RowMap, DistError> {
        let rank = comm.rank();
        if local_weights.len() != self.local_len(rank) {
            return Err(DistError::DimMismatch {
                what: format!("{} weights for {} local rows", local_weights.len(), self.local_len(rank)),
            });
        }
        let ranks = self.ranks();
        let mine: f64 = local_weights.iter().sum();
        let all = comm.allgatherv(&[mine]);
        let before: f64 = all[..rank].iter().map(|v| v[0]).sum();
        let total: f64 = all.iter().map(|v| v[0]).sum();
        // boundary k (1..ranks) is the first row whose cumulative weight reaches k·W/ranks;
        // the rank holding that row reports it, the others report 0, and a max combines them.
        let mut bounds = vec![0u64; ranks + 1];
        let start = self.start(rank);
        let mut acc = before;
        let mut k = 1;
        while k < ranks && (k as f64) * total / (ranks as f64) <= before {
            k += 1;
        }
        for (i, w) in local_weights.iter().enumerate() {
            acc += w;
            while k < ranks && acc >= (k as f64) * total / (ranks as f64) {
                bounds[k] = (start + i + 1) as u64;
                k += 1;
            }
        }
        comm.allreduce_slice(&mut bounds, crate::comm::ReduceOp::Max);
        let n = self.n();
        let mut offsets: Vec<usize> = bounds.iter().map(|&b| b as usize).collect();
        offsets[ranks] = n;
        for k in 1..ranks {
            // a boundary nobody reported (zero weights at the end) stays at the previous one
            offsets[k] = offsets[k].max(offsets[k - 1]).min(n);
        }
        RowMap::from_offsets(offsets)
    }

    /// Total number of rows.
    pub fn n(&self) -> usize {
        *self.offsets.last().unwrap()
    }

    /// Number of ranks the map is defined for.
    pub fn ranks(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Rows of rank `r`.
    pub fn range(&self, r: usize) -> Range<usize> {
        self.offsets[r]..self.offsets[r + 1]
    }

    /// First row of rank `r`.
    pub fn start(&self, r: usize) -> usize {
        self.offsets[r]
    }

    /// Number of rows of rank `r`.
    pub fn local_len(&self, r: usize) -> usize {
        self.offsets[r + 1] - self.offsets[r]
    }

    /// The block offsets (length ranks + 1).
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// The rank that owns global row `row` (binary search; empty ranks are skipped).
    pub fn owner(&self, row: usize) -> usize {
        debug_assert!(row < self.n());
        // the last r with offsets[r] <= row, among ranks that own rows
        self.offsets.partition_point(|&o| o <= row) - 1
    }

    /// Checks that the map fits a communicator.
    pub fn check_comm(&self, comm: &Comm) -> Result<(), DistError> {
        if self.ranks() != comm.size() {
            return Err(DistError::MapMismatch {
                what: format!("row map for {} ranks used on a communicator of {}", self.ranks(), comm.size()),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_and_owner() {
        let m = RowMap::uniform(10, 4);
        assert_eq!(m.offsets(), &[0, 3, 6, 8, 10]);
        for r in 0..4 {
            for i in m.range(r) {
                assert_eq!(m.owner(i), r);
            }
        }
    }

    #[test]
    fn owner_skips_empty_ranks() {
        let m = RowMap::from_offsets(vec![0, 0, 5, 5, 7]).unwrap();
        assert_eq!(m.owner(0), 1);
        assert_eq!(m.owner(4), 1);
        assert_eq!(m.owner(5), 3);
        assert_eq!(m.owner(6), 3);
    }

    #[test]
    fn bad_offsets_rejected() {
        assert!(RowMap::from_offsets(vec![1, 2]).is_err());
        assert!(RowMap::from_offsets(vec![0, 3, 2]).is_err());
    }

    #[test]
    fn weighted_single() {
        let c = Comm::single();
        let m = RowMap::uniform(5, 1);
        let w = m.balanced_by_weight(&c, &[1.0, 1.0, 5.0, 1.0, 1.0]).unwrap();
        assert_eq!(w.offsets(), &[0, 5]);
    }
}
