//! The row-distributed CSR matrix: its storage, assembly from triplets and rows, and
//! accessors.

use rayon::prelude::*;

use crate::comm::{Comm, ReduceOp};
use crate::error::DistError;
use crate::halo::ImportPlan;
use crate::multivec::DistMultiVec;
use crate::rowmap::RowMap;

/// A sparse matrix distributed by rows.
#[derive(Clone, Debug)]
pub struct DistCsr {
    pub(super) row_map: RowMap,
    pub(super) col_map: RowMap,
    pub(super) rank: usize,
    pub(super) indptr: Vec<usize>,
    /// per local row: index of its first ghost entry (`indptr[i] ≤ ghost_start[i] ≤ indptr[i+1]`)
    pub(super) ghost_start: Vec<usize>,
    pub(super) cols: Vec<u32>,
    pub(super) vals: Vec<f64>,
    pub(super) ghosts: Vec<usize>,
    pub(super) plan: ImportPlan,
    pub(super) symmetric: bool,
}

/// One triplet as it travels between ranks during assembly.
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(super) struct Triplet {
    pub(super) row: u64,
    pub(super) col: u64,
    pub(super) val: f64,
}

impl DistCsr {
    /// Assembles a matrix from (row, col, value) triplets that may sit on any rank:
    /// each triplet travels to the owner of its row, duplicates are summed. Collective.
    pub fn from_triplets(
        comm: &Comm,
        row_map: RowMap,
        col_map: RowMap,
        rows: &[usize],
        cols: &[usize],
        vals: &[f64],
    ) -> Result<DistCsr, DistError> {
        let local = check_triplets(&row_map, &col_map, rows, cols, vals);
        // every rank must agree before the collective exchange starts
        if !comm.all_ok(local.is_ok()) {
            local?;
            return Err(DistError::Invalid("another rank was given invalid triplets".into()));
        }
        row_map.check_comm(comm)?;
        col_map.check_comm(comm)?;
        let p = comm.size();
        let mut out: Vec<Vec<Triplet>> = vec![Vec::new(); p];
        for ((&r, &c), &v) in rows.iter().zip(cols).zip(vals) {
            out[row_map.owner(r)].push(Triplet { row: r as u64, col: c as u64, val: v });
        }
        let mut mine: Vec<Triplet> = comm.alltoallv(&out).into_iter().flatten().collect();
        drop(out);
        mine.par_sort_unstable_by_key(|t| (t.row, t.col));
        let rank = comm.rank();
        let start = row_map.start(rank);
        let nloc = row_map.local_len(rank);
        let mut indptr = vec![0usize; nloc + 1];
        let mut gcols = Vec::with_capacity(mine.len());
        let mut gvals = Vec::with_capacity(mine.len());
        let mut last: Option<(u64, u64)> = None;
        for t in &mine {
            if last == Some((t.row, t.col)) {
                *gvals.last_mut().unwrap() += t.val;
                continue;
            }
            last = Some((t.row, t.col));
            indptr[t.row as usize - start + 1] += 1;
            gcols.push(t.col as usize);
            gvals.push(t.val);
        }
        for i in 0..nloc {
            indptr[i + 1] += indptr[i];
        }
        DistCsr::from_local_rows(comm, row_map, col_map, indptr, gcols, gvals)
    }

    /// Builds a symmetric matrix (both triangles stored) from this rank's rows of its lower
    /// triangle (global columns j ≤ i): the mirrored entries stay on this rank where it owns
    /// their row and travel to the owner otherwise. Memory stays near the size of the
    /// result (no triplet list, no global sort). Collective.
    pub fn from_lower_rows(
        comm: &Comm,
        row_map: RowMap,
        indptr: &[usize],
        cols: &[usize],
        vals: &[f64],
    ) -> Result<DistCsr, DistError> {
        row_map.check_comm(comm)?;
        let rank = comm.rank();
        let start = row_map.start(rank);
        let nloc = row_map.local_len(rank);
        let mut check = Ok(());
        if indptr.len() != nloc + 1 || cols.len() != vals.len() || indptr[nloc] != cols.len() {
            check = Err(DistError::DimMismatch { what: format!("lower CSR arrays for {nloc} rows") });
        }
        let mut count = vec![0usize; nloc];
        let mut out: Vec<Vec<Triplet>> = vec![Vec::new(); comm.size()];
        if check.is_ok() {
            'rows: for li in 0..nloc {
                let i = start + li;
                for k in indptr[li]..indptr[li + 1] {
                    let j = cols[k];
                    if j > i {
                        check = Err(DistError::Invalid(format!("entry ({i}, {j}) is above the diagonal of a lower triangle")));
                        break 'rows;
                    }
                    if !vals[k].is_finite() {
                        check = Err(DistError::NotFinite { row: i, col: j, value: vals[k] });
                        break 'rows;
                    }
                    count[li] += 1;
                    if j < i {
                        let o = row_map.owner(j);
                        if o == rank {
                            count[j - start] += 1;
                        } else {
                            out[o].push(Triplet { row: j as u64, col: i as u64, val: vals[k] });
                        }
                    }
                }
            }
        }
        if !comm.all_ok(check.is_ok()) {
            check?;
            return Err(DistError::Invalid("another rank was given an invalid lower triangle".into()));
        }
        let recv = comm.alltoallv(&out);
        drop(out);
        for t in recv.iter().flatten() {
            count[t.row as usize - start] += 1;
        }
        let mut full_ptr = vec![0usize; nloc + 1];
        for li in 0..nloc {
            full_ptr[li + 1] = full_ptr[li] + count[li];
        }
        let nnz = full_ptr[nloc];
        let mut gcols = vec![0usize; nnz];
        let mut gvals = vec![0.0f64; nnz];
        let mut cursor: Vec<usize> = full_ptr[..nloc].to_vec();
        let mut put = |r: usize, c: usize, v: f64, cursor: &mut Vec<usize>| {
            let p = cursor[r];
            gcols[p] = c;
            gvals[p] = v;
            cursor[r] += 1;
        };
        for li in 0..nloc {
            let i = start + li;
            for k in indptr[li]..indptr[li + 1] {
                let j = cols[k];
                put(li, j, vals[k], &mut cursor);
                if j < i && row_map.owner(j) == rank {
                    put(j - start, i, vals[k], &mut cursor);
                }
            }
        }
        for t in recv.into_iter().flatten() {
            put(t.row as usize - start, t.col as usize, t.val, &mut cursor);
        }
        Ok(DistCsr::from_local_rows(comm, row_map.clone(), row_map, full_ptr, gcols, gvals)?.with_symmetric(true))
    }

    /// Builds a matrix from this rank's rows given with global column indices (each row's
    /// columns unique, in any order) and builds the import plan. Collective.
    pub fn from_local_rows(
        comm: &Comm,
        row_map: RowMap,
        col_map: RowMap,
        indptr: Vec<usize>,
        global_cols: Vec<usize>,
        vals: Vec<f64>,
    ) -> Result<DistCsr, DistError> {
        row_map.check_comm(comm)?;
        col_map.check_comm(comm)?;
        let rank = comm.rank();
        let nloc = row_map.local_len(rank);
        if indptr.len() != nloc + 1 || *indptr.last().unwrap() != global_cols.len() || vals.len() != global_cols.len() {
            return Err(DistError::DimMismatch {
                what: format!(
                    "CSR arrays: {} row pointers for {nloc} rows, {} columns, {} values",
                    indptr.len(),
                    global_cols.len(),
                    vals.len()
                ),
            });
        }
        let own = col_map.range(rank);
        let n_own = own.len();
        let mut ghosts: Vec<usize> = global_cols.iter().copied().filter(|c| !own.contains(c)).collect();
        ghosts.par_sort_unstable();
        ghosts.dedup();
        if n_own + ghosts.len() > u32::MAX as usize {
            return Err(DistError::Invalid("more than 2^32 local columns on one rank".into()));
        }
        let plan_res = ImportPlan::build(comm, &col_map, &ghosts);
        let plan = plan_res?;
        // local column indices, owned first in every row, each part ascending
        let mut cols = vec![0u32; global_cols.len()];
        let mut svals = vec![0.0; vals.len()];
        let mut ghost_start = vec![0usize; nloc];
        let mut scratch: Vec<(u32, f64)> = Vec::new();
        for i in 0..nloc {
            let (a, b) = (indptr[i], indptr[i + 1]);
            scratch.clear();
            for k in a..b {
                let g = global_cols[k];
                let l = if own.contains(&g) { g - own.start } else { n_own + ghosts.binary_search(&g).unwrap() };
                scratch.push((l as u32, vals[k]));
            }
            scratch.sort_unstable_by_key(|e| e.0);
            if scratch.windows(2).any(|w| w[0].0 == w[1].0) {
                return Err(DistError::Invalid(format!("row {} has a repeated column", row_map.start(rank) + i)));
            }
            let mut gs = b;
            for (k, &(l, v)) in scratch.iter().enumerate() {
                cols[a + k] = l;
                svals[a + k] = v;
                if (l as usize) >= n_own && gs == b {
                    gs = a + k;
                }
            }
            ghost_start[i] = gs;
        }
        Ok(DistCsr { row_map, col_map, rank, indptr, ghost_start, cols, vals: svals, ghosts, plan, symmetric: false })
    }

    /// Declares the matrix symmetric (checked with [`DistCsr::symmetry_error`] by callers
    /// that import data; structural code trusts the flag).
    pub fn with_symmetric(mut self, symmetric: bool) -> DistCsr {
        self.symmetric = symmetric;
        self
    }

    pub fn is_symmetric(&self) -> bool {
        self.symmetric
    }

    /// Distribution of the rows (range of the operator).
    pub fn row_map(&self) -> &RowMap {
        &self.row_map
    }

    /// Distribution of the vectors the matrix multiplies (domain of the operator).
    pub fn col_map(&self) -> &RowMap {
        &self.col_map
    }

    /// Global number of rows.
    pub fn nrows(&self) -> usize {
        self.row_map.n()
    }

    /// Global number of columns.
    pub fn ncols(&self) -> usize {
        self.col_map.n()
    }

    /// Number of rows this rank owns.
    pub fn local_nrows(&self) -> usize {
        self.indptr.len() - 1
    }

    /// Stored entries on this rank.
    pub fn local_nnz(&self) -> usize {
        self.vals.len()
    }

    /// Stored entries on all ranks (collective).
    pub fn global_nnz(&self, comm: &Comm) -> u64 {
        comm.allreduce(self.local_nnz() as u64, ReduceOp::Sum)
    }

    /// Global indices of the ghost columns, ascending.
    pub fn ghosts(&self) -> &[usize] {
        &self.ghosts
    }

    /// The import plan of the domain vector.
    pub fn import_plan(&self) -> &ImportPlan {
        &self.plan
    }

    /// Row pointers of the local rows.
    pub fn indptr(&self) -> &[usize] {
        &self.indptr
    }

    /// Local column indices (see the module docs).
    pub fn local_cols(&self) -> &[u32] {
        &self.cols
    }

    /// Stored values, in storage order.
    pub fn values(&self) -> &[f64] {
        &self.vals
    }

    /// Mutable stored values (the pattern stays fixed).
    pub fn values_mut(&mut self) -> &mut [f64] {
        &mut self.vals
    }

    /// Number of owned columns: local column indices below it are owned, the rest ghosts.
    pub fn n_owned_cols(&self) -> usize {
        self.col_map.local_len(self.rank)
    }

    /// Global column index of a local column index.
    #[inline]
    pub fn global_col(&self, l: u32) -> usize {
        let n_own = self.col_map.local_len(self.rank);
        let l = l as usize;
        if l < n_own {
            self.col_map.start(self.rank) + l
        } else {
            self.ghosts[l - n_own]
        }
    }

    /// Storage ranges of local row `i`'s entries on and right of the diagonal (global
    /// column ≥ global row): its owned columns from the diagonal on, then its ghost columns
    /// beyond the row. Both parts are contiguous because a row stores its owned columns
    /// ascending and then its ghosts in ascending global order; found by bisection, not by
    /// a global index per entry.
    pub fn upper_ranges(&self, i: usize) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let row = self.row_map.start(self.rank) + i;
        let col_start = self.col_map.start(self.rank);
        let n_own = self.n_owned_cols();
        let (a, g, b) = (self.indptr[i], self.ghost_start[i], self.indptr[i + 1]);
        let own = a + self.cols[a..g].partition_point(|&l| col_start + (l as usize) < row);
        let ghost = g + self.cols[g..b].partition_point(|&l| self.ghosts[l as usize - n_own] < row);
        (own..g, ghost..b)
    }

    /// Entries of local row `i` as (global column, value), owned columns first.
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        (self.indptr[i]..self.indptr[i + 1]).map(move |k| (self.global_col(self.cols[k]), self.vals[k]))
    }

    pub(super) fn check_vec(&self, x: &DistMultiVec, y: &DistMultiVec) -> Result<(), DistError> {
        if x.map() != &self.col_map {
            return Err(DistError::MapMismatch { what: "x is not distributed like the matrix columns".into() });
        }
        if y.map() != &self.row_map {
            return Err(DistError::MapMismatch { what: "y is not distributed like the matrix rows".into() });
        }
        if x.ncols() != y.ncols() {
            return Err(DistError::DimMismatch { what: format!("x has {} columns, y has {}", x.ncols(), y.ncols()) });
        }
        Ok(())
    }
}

fn check_triplets(row_map: &RowMap, col_map: &RowMap, rows: &[usize], cols: &[usize], vals: &[f64]) -> Result<(), DistError> {
    if rows.len() != cols.len() || rows.len() != vals.len() {
        return Err(DistError::DimMismatch {
            what: format!("{} rows, {} columns, {} values", rows.len(), cols.len(), vals.len()),
        });
    }
    for ((&r, &c), &v) in rows.iter().zip(cols).zip(vals) {
        if r >= row_map.n() {
            return Err(DistError::RowOutOfRange { row: r, nrows: row_map.n() });
        }
        if c >= col_map.n() {
            return Err(DistError::ColOutOfRange { col: c, ncols: col_map.n() });
        }
        if !v.is_finite() {
            return Err(DistError::NotFinite { row: r, col: c, value: v });
        }
    }
    Ok(())
}
