//! Whole-matrix operations: transpose, symmetry check, norms, diagonal and the
//! extraction of a submatrix by index sets.

use rayon::prelude::*;

use super::matrix::{DistCsr, Triplet};
use crate::comm::{Comm, ReduceOp};
use crate::error::DistError;
use crate::rowmap::RowMap;

impl DistCsr {
    /// Aᵀ, distributed with rows by `self.col_map`. Collective.
    ///
    /// Entries whose transposed row this rank owns are placed by a counting sort; only the
    /// others travel (as triplets), so on one rank, and for the mostly local prolongators of
    /// the multigrid, the transient memory stays near the size of the result.
    pub fn transpose(&self, comm: &Comm) -> Result<DistCsr, DistError> {
        let start = self.row_map.start(self.rank);
        let n_own = self.col_map.local_len(self.rank);
        let cstart = self.col_map.start(self.rank);
        let p = comm.size();
        // remote entries: to the owner of their column
        let mut out: Vec<Vec<Triplet>> = vec![Vec::new(); p];
        let mut counts = vec![0usize; n_own + 1];
        for i in 0..self.local_nrows() {
            for k in self.indptr[i]..self.indptr[i + 1] {
                let l = self.cols[k] as usize;
                if l < n_own {
                    counts[l + 1] += 1;
                } else {
                    let g = self.ghosts[l - n_own];
                    out[self.col_map.owner(g)].push(Triplet { row: g as u64, col: (start + i) as u64, val: self.vals[k] });
                }
            }
        }
        let recv: Vec<Triplet> = comm.alltoallv(&out).into_iter().flatten().collect();
        drop(out);
        for t in &recv {
            counts[t.row as usize - cstart + 1] += 1;
        }
        for r in 0..n_own {
            counts[r + 1] += counts[r];
        }
        let nnz = counts[n_own];
        let mut gcols = vec![0usize; nnz];
        let mut vals = vec![0.0; nnz];
        let mut fill = counts.clone();
        for i in 0..self.local_nrows() {
            for k in self.indptr[i]..self.indptr[i + 1] {
                let l = self.cols[k] as usize;
                if l < n_own {
                    gcols[fill[l]] = start + i;
                    vals[fill[l]] = self.vals[k];
                    fill[l] += 1;
                }
            }
        }
        for t in recv {
            let r = t.row as usize - cstart;
            gcols[fill[r]] = t.col as usize;
            vals[fill[r]] = t.val;
            fill[r] += 1;
        }
        Ok(DistCsr::from_local_rows(comm, self.col_map.clone(), self.row_map.clone(), counts, gcols, vals)?
            .with_symmetric(self.symmetric))
    }

    /// ‖A − Aᵀ‖_max / ‖A‖_max (0 for an exactly symmetric matrix). Collective.
    pub fn symmetry_error(&self, comm: &Comm) -> Result<f64, DistError> {
        if self.row_map != self.col_map {
            return Err(DistError::DimMismatch { what: "symmetry of a non-square distribution".into() });
        }
        let t = self.transpose(comm)?;
        let (d, _) = DistCsr::linear_combination(comm, 1.0, self, -1.0, &t)?;
        let num = d.max_abs(comm);
        let den = self.max_abs(comm);
        Ok(if den == 0.0 { 0.0 } else { num / den })
    }

    /// max |a_ij|. Collective.
    pub fn max_abs(&self, comm: &Comm) -> f64 {
        let m = self.vals.par_iter().fold(|| 0.0f64, |m, v| m.max(v.abs())).reduce(|| 0.0, f64::max);
        comm.allreduce(m, ReduceOp::Max)
    }

    /// ‖A‖_∞ = max row sum of |a_ij|. Collective.
    pub fn norm_inf(&self, comm: &Comm) -> f64 {
        let m = (0..self.local_nrows())
            .into_par_iter()
            .map(|i| self.vals[self.indptr[i]..self.indptr[i + 1]].iter().map(|v| v.abs()).sum::<f64>())
            .reduce(|| 0.0, f64::max);
        comm.allreduce(m, ReduceOp::Max)
    }

    /// ‖A‖₁ = max column sum of |a_ij| (ghost column sums travel back to their owners). Collective.
    pub fn norm_one(&self, comm: &Comm) -> f64 {
        let n_own = self.col_map.local_len(self.rank);
        let mut owned = vec![0.0; n_own];
        let mut ghost = vec![0.0; self.ghosts.len()];
        for (&l, &v) in self.cols.iter().zip(&self.vals) {
            let l = l as usize;
            if l < n_own {
                owned[l] += v.abs();
            } else {
                ghost[l - n_own] += v.abs();
            }
        }
        self.plan.export_combine(comm, &ghost, &mut owned, |o, v| *o += v);
        let m = owned.iter().copied().fold(0.0, f64::max);
        comm.allreduce(m, ReduceOp::Max)
    }

    /// Frobenius norm. Collective.
    pub fn norm_fro(&self, comm: &Comm) -> f64 {
        let s: f64 = self.vals.par_iter().map(|v| v * v).sum();
        comm.allreduce(s, ReduceOp::Sum).sqrt()
    }

    /// The diagonal entries of this rank's rows (0 where not stored).
    pub fn diagonal(&self) -> Vec<f64> {
        let start = self.row_map.start(self.rank);
        (0..self.local_nrows()).map(|i| self.row(i).find(|&(c, _)| c == start + i).map(|e| e.1).unwrap_or(0.0)).collect()
    }

    /// A[rows, cols] renumbered by position in the index sets, with rows distributed by
    /// `target` (default: each rank keeps its selected rows). Collective.
    pub fn extract(&self, comm: &Comm, rows: &IndexSet, cols: &IndexSet, target: Option<RowMap>) -> Result<DistCsr, DistError> {
        if rows.parent_map() != &self.row_map || cols.parent_map() != &self.col_map {
            return Err(DistError::MapMismatch { what: "index sets must refer to the matrix's row and column maps".into() });
        }
        // new column index of every owned column (−1: not selected), then of the ghosts
        let n_own = self.col_map.local_len(self.rank);
        let cstart = self.col_map.start(self.rank);
        let mut new_owned = vec![-1i64; n_own];
        for (k, &g) in cols.local().iter().enumerate() {
            new_owned[g - cstart] = (cols.offset() + k) as i64;
        }
        let new_ghost = self.plan.import(comm, &new_owned);
        let rstart = self.row_map.start(self.rank);
        let (mut tr, mut tc, mut tv) = (Vec::new(), Vec::new(), Vec::new());
        for (k, &g) in rows.local().iter().enumerate() {
            let i = g - rstart;
            for p in self.indptr[i]..self.indptr[i + 1] {
                let l = self.cols[p] as usize;
                let nc = if l < n_own { new_owned[l] } else { new_ghost[l - n_own] };
                if nc >= 0 {
                    tr.push(rows.offset() + k);
                    tc.push(nc as usize);
                    tv.push(self.vals[p]);
                }
            }
        }
        let row_map = match target {
            Some(m) => {
                if m.n() != rows.len() {
                    return Err(DistError::BadRowMap { got: m.n(), expected: rows.len() });
                }
                m
            }
            None => rows.natural_map(comm),
        };
        let col_map = if cols == rows { row_map.clone() } else { cols.natural_map(comm) };
        let sym = self.symmetric && rows == cols;
        Ok(DistCsr::from_triplets(comm, row_map, col_map, &tr, &tc, &tv)?.with_symmetric(sym))
    }
}

/// A distributed, sorted set of global indices: each rank holds the members it owns in
/// the parent map. Position in the set gives the new numbering of extracted submatrices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IndexSet {
    pub(super) parent: RowMap,
    pub(super) local: Vec<usize>,
    pub(super) offset: usize,
    pub(super) len: usize,
}

impl IndexSet {
    /// From the members this rank owns (any order; duplicates and foreign indices are
    /// errors). Collective.
    pub fn new(comm: &Comm, parent: RowMap, mut local: Vec<usize>) -> Result<IndexSet, DistError> {
        let rank = comm.rank();
        let own = parent.range(rank);
        local.sort_unstable();
        let mut check = Ok(());
        if let Some(w) = local.windows(2).find(|w| w[0] == w[1]) {
            check = Err(DistError::DuplicateIndex { index: w[0] });
        } else if let Some(&g) = local.iter().find(|g| !own.contains(g)) {
            check = Err(if g >= parent.n() {
                DistError::RowOutOfRange { row: g, nrows: parent.n() }
            } else {
                DistError::IndexNotOwned { index: g, rank, start: own.start, end: own.end }
            });
        }
        if !comm.all_ok(check.is_ok()) {
            check?;
            return Err(DistError::Invalid("another rank was given an invalid index set".into()));
        }
        let (before, total) = comm.exscan_sum(local.len() as u64);
        Ok(IndexSet { parent, local, offset: before as usize, len: total as usize })
    }

    /// From a list known on every rank (e.g. interface DOF): each rank keeps its members.
    /// Out-of-range and duplicate entries are errors. Collective.
    pub fn from_global_list(comm: &Comm, parent: RowMap, list: &[usize]) -> Result<IndexSet, DistError> {
        let mut sorted = list.to_vec();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(DistError::DuplicateIndex { index: w[0] });
        }
        if let Some(&g) = sorted.last() {
            if g >= parent.n() {
                return Err(DistError::RowOutOfRange { row: g, nrows: parent.n() });
            }
        }
        let own = parent.range(comm.rank());
        let local = sorted.into_iter().filter(|g| own.contains(g)).collect();
        IndexSet::new(comm, parent, local)
    }

    /// Every index of the parent map not in this set. Collective.
    pub fn complement(&self, comm: &Comm) -> IndexSet {
        let own = self.parent.range(comm.rank());
        let mut k = 0;
        let mut local = Vec::with_capacity(own.len() - self.local.len());
        for g in own {
            if k < self.local.len() && self.local[k] == g {
                k += 1;
            } else {
                local.push(g);
            }
        }
        IndexSet::new(comm, self.parent.clone(), local).expect("a complement is valid by construction")
    }

    /// Members owned by this rank, ascending.
    pub fn local(&self) -> &[usize] {
        &self.local
    }

    /// Position in the set of this rank's first member.
    pub fn offset(&self) -> usize {
        self.offset
    }

    /// Global size of the set.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The map of the parent rows.
    pub fn parent_map(&self) -> &RowMap {
        &self.parent
    }

    /// The row map in which each rank keeps its own members (no data moves). Collective.
    pub fn natural_map(&self, comm: &Comm) -> RowMap {
        RowMap::from_local_lens(comm, self.local.len())
    }
}
