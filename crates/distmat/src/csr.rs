//! Row-distributed sparse matrices in CSR form.
//!
//! ```
//! use femor_distmat::{Comm, RowMap, DistCsr, DistMultiVec};
//! let comm = Comm::single();
//! let map = RowMap::uniform(3, 1);
//! // the 1D Laplacian [2 -1 0; -1 2 -1; 0 -1 2] from triplets
//! let (r, c, v) = (vec![0, 0, 1, 1, 1, 2, 2], vec![0, 1, 0, 1, 2, 1, 2],
//!                  vec![2.0, -1.0, -1.0, 2.0, -1.0, -1.0, 2.0]);
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &r, &c, &v).unwrap();
//! let x = DistMultiVec::from_local(&comm, map.clone(), 1, vec![1.0, 1.0, 1.0]).unwrap();
//! let mut y = DistMultiVec::zeros(&comm, map, 1);
//! a.spmm(&comm, &x, &mut y).unwrap();
//! assert_eq!(y.col(0), &[1.0, 0.0, 1.0]);
//! ```
//!
//! Storage. Each rank keeps its rows of the matrix; within a row the entries are stored
//! with *local* column indices (`u32`): indices below the number of owned columns refer to
//! the rank's own block of the domain vector (global column = block start + index), the
//! others to the rank's ghost columns, whose global indices (`usize`) are kept once in
//! [`DistCsr::ghosts`]. Owned columns come first in every row, so that a product can work
//! on them while the ghost values are still in flight. Symmetric matrices are stored with
//! both triangles (SpMM needs no transposed contributions); [`DistCsr::is_symmetric`]
//! records the claim.

use rayon::prelude::*;

use crate::comm::{Comm, ReduceOp};
use crate::error::DistError;
use crate::halo::ImportPlan;
use crate::kernels::SharedRows;
use crate::multivec::DistMultiVec;
use crate::rowmap::RowMap;

/// A sparse matrix distributed by rows.
#[derive(Clone, Debug)]
pub struct DistCsr {
    row_map: RowMap,
    col_map: RowMap,
    rank: usize,
    indptr: Vec<usize>,
    /// per local row: index of its first ghost entry (`indptr[i] ≤ ghost_start[i] ≤ indptr[i+1]`)
    ghost_start: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
    ghosts: Vec<usize>,
    plan: ImportPlan,
    symmetric: bool,
}

/// One triplet as it travels between ranks during assembly.
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct Triplet {
    row: u64,
    col: u64,
    val: f64,
}

/// Scratch space for repeated products with one matrix (ghost values and message buffers).
#[derive(Default, Debug)]
pub struct SpmmWorkspace {
    ghost: Vec<f64>,
    send: Vec<f64>,
    recv: Vec<f64>,
}

/// Rows per rayon task in the product kernels.
const ROW_CHUNK: usize = 512;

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

    fn check_vec(&self, x: &DistMultiVec, y: &DistMultiVec) -> Result<(), DistError> {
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

    /// y = A x for a block of vectors (SpMM); the halo exchange overlaps the owned part.
    pub fn spmm(&self, comm: &Comm, x: &DistMultiVec, y: &mut DistMultiVec) -> Result<(), DistError> {
        let mut ws = SpmmWorkspace::default();
        self.spmm_with(comm, x, y, &mut ws)
    }

    /// y = A x reusing `ws` between calls (no allocation after the first).
    pub fn spmm_with(
        &self,
        comm: &Comm,
        x: &DistMultiVec,
        y: &mut DistMultiVec,
        ws: &mut SpmmWorkspace,
    ) -> Result<(), DistError> {
        self.check_vec(x, y)?;
        self.spmm_columns(comm, x, 0..x.ncols(), y, ws)
    }

    /// y = A x[:, c0..c1], the product with a range of x's columns without copying them
    /// (y has c1 − c0 columns).
    pub fn spmm_columns(
        &self,
        comm: &Comm,
        x: &DistMultiVec,
        cols: std::ops::Range<usize>,
        y: &mut DistMultiVec,
        ws: &mut SpmmWorkspace,
    ) -> Result<(), DistError> {
        if x.map() != &self.col_map || y.map() != &self.row_map {
            return Err(DistError::MapMismatch { what: "x or y is not distributed like the matrix".into() });
        }
        if cols.start > cols.end || cols.end > x.ncols() || y.ncols() != cols.len() {
            return Err(DistError::DimMismatch {
                what: format!("columns {cols:?} of {} into a block of {}", x.ncols(), y.ncols()),
            });
        }
        let k = cols.len();
        let ng = self.ghosts.len();
        ws.ghost.resize(ng * k, 0.0);
        let ldx = x.local_len();
        let xl = &x.local_data()[cols.start * ldx..cols.end * ldx];
        let ldy = y.local_len();
        let yptr = SharedRows(y.local_data_mut().as_mut_ptr());
        let SpmmWorkspace { ghost, send, recv } = ws;
        self.plan.import_cols(comm, xl, ldx, k, ghost, send, recv, || {
            self.kernel(xl, ldx, k, yptr, ldy, false, xl, 0);
        });
        if ng > 0 {
            self.kernel(xl, ldx, k, yptr, ldy, true, ghost, ng);
        }
        Ok(())
    }

    /// y = A x for row-major local blocks (`x`: owned rows × k, `y`: local rows × k); the
    /// ghost rows travel while the owned part is computed. `ghost` and `send` are scratch
    /// space kept between calls.
    pub fn spmm_rows(
        &self,
        comm: &Comm,
        x: &[f64],
        k: usize,
        y: &mut [f64],
        ghost: &mut Vec<f64>,
        send: &mut Vec<f64>,
    ) -> Result<(), DistError> {
        let n_own = self.col_map.local_len(self.rank);
        if x.len() != n_own * k || y.len() != self.local_nrows() * k {
            return Err(DistError::DimMismatch {
                what: format!(
                    "row-major product: x has {} values for {n_own} rows × {k}, y {} for {} rows",
                    x.len(),
                    y.len(),
                    self.local_nrows()
                ),
            });
        }
        let ng = self.ghosts.len();
        ghost.resize(ng * k, 0.0);
        let yp = SharedRows(y.as_mut_ptr());
        self.plan.import_rows(comm, x, k, ghost, send, || self.rows_kernel(x, k, yp, false, &[]));
        if ng > 0 {
            self.rows_kernel(x, k, yp, true, ghost);
        }
        Ok(())
    }

    /// y = Aᵀ x for row-major local blocks (`x`: local rows × k, `y`: owned columns × k)
    /// without forming Aᵀ: each row scatters into the columns it holds, per-thread
    /// accumulators are summed, and the ghost columns' sums travel to their owners.
    /// Collective.
    pub fn spmm_transpose_rows(&self, comm: &Comm, x: &[f64], k: usize, y: &mut [f64]) -> Result<(), DistError> {
        let n_own = self.col_map.local_len(self.rank);
        let nloc = self.local_nrows();
        if x.len() != nloc * k || y.len() != n_own * k {
            return Err(DistError::DimMismatch {
                what: format!("row-major Aᵀx: x has {} values for {nloc} rows × {k}, y {} for {n_own} columns", x.len(), y.len()),
            });
        }
        let m = (n_own + self.ghosts.len()) * k;
        let chunks = nloc.div_ceil(ROW_CHUNK);
        let threads = rayon::current_num_threads().max(1);
        let acc = (0..chunks)
            .into_par_iter()
            .with_min_len(chunks.div_ceil(threads).max(1))
            .fold(
                || vec![0.0f64; m],
                |mut acc, chunk| {
                    let r0 = chunk * ROW_CHUNK;
                    let r1 = (r0 + ROW_CHUNK).min(nloc);
                    for i in r0..r1 {
                        let xi = &x[i * k..(i + 1) * k];
                        for e in self.indptr[i]..self.indptr[i + 1] {
                            let v = self.vals[e];
                            let dst = &mut acc[self.cols[e] as usize * k..(self.cols[e] as usize + 1) * k];
                            for (d, s) in dst.iter_mut().zip(xi) {
                                *d += v * s;
                            }
                        }
                    }
                    acc
                },
            )
            .reduce(
                || vec![0.0f64; m],
                |mut a, b| {
                    for (p, q) in a.iter_mut().zip(&b) {
                        *p += q;
                    }
                    a
                },
            );
        y.copy_from_slice(&acc[..n_own * k]);
        self.plan.export_rows_add(comm, &acc[n_own * k..], k, y);
        Ok(())
    }

    /// Row-major product kernel: owned part (y = A_own x) or ghost part (y += A_ghost g).
    fn rows_kernel(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64]) {
        let nloc = self.local_nrows();
        let level = crate::kernels::simd_level();
        (0..nloc.div_ceil(ROW_CHUNK)).into_par_iter().for_each(|chunk| {
            let r0 = chunk * ROW_CHUNK;
            let r1 = (r0 + ROW_CHUNK).min(nloc);
            // SAFETY: the instruction set was detected; rows r0..r1 belong to this task
            unsafe {
                match level {
                    #[cfg(target_arch = "x86_64")]
                    crate::kernels::SimdLevel::Avx512 => self.rows_avx512(x, k, y, ghost_pass, g, r0, r1),
                    #[cfg(target_arch = "x86_64")]
                    crate::kernels::SimdLevel::Avx2 => self.rows_avx2(x, k, y, ghost_pass, g, r0, r1),
                    _ => self.rows_body(x, k, y, ghost_pass, g, r0, r1),
                }
            }
        });
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn rows_avx512(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64], r0: usize, r1: usize) {
        self.rows_body(x, k, y, ghost_pass, g, r0, r1)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn rows_avx2(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64], r0: usize, r1: usize) {
        self.rows_body(x, k, y, ghost_pass, g, r0, r1)
    }

    /// Rows r0..r1 of the row-major product, 16, 8, 4 or 1 columns at a time.
    #[inline(always)]
    fn rows_body(&self, x: &[f64], k: usize, y: SharedRows, ghost_pass: bool, g: &[f64], r0: usize, r1: usize) {
        use crate::kernels::accumulate_rows;
        let n_own = self.col_map.local_len(self.rank);
        let (src, shift) = if ghost_pass { (g, n_own) } else { (x, 0) };
        for i in r0..r1 {
            // SAFETY: row i belongs to the calling task only; y has nloc·k entries.
            let yi = unsafe { std::slice::from_raw_parts_mut(y.get().add(i * k), k) };
            let (a, b) =
                if ghost_pass { (self.ghost_start[i], self.indptr[i + 1]) } else { (self.indptr[i], self.ghost_start[i]) };
            if ghost_pass && a == b {
                continue;
            }
            let (cols, vals) = (&self.cols[a..b], &self.vals[a..b]);
            let mut c0 = 0;
            while c0 < k {
                let w = crate::kernels::block_width(k - c0);
                let dst = &mut yi[c0..c0 + w];
                macro_rules! put {
                    ($w:literal) => {{
                        let acc = accumulate_rows::<$w>(cols, vals, src, k, c0, shift);
                        for (d, s) in dst.iter_mut().zip(&acc) {
                            if ghost_pass {
                                *d += s;
                            } else {
                                *d = *s;
                            }
                        }
                    }};
                }
                match w {
                    16 => put!(16),
                    8 => put!(8),
                    4 => put!(4),
                    _ => put!(1),
                }
                c0 += w;
            }
        }
    }

    /// The product kernel over row chunks. `ghost_pass == false`: y = (owned part) x;
    /// `true`: y += (ghost part) g, with g column-major of leading dimension `ldg`.
    #[allow(clippy::too_many_arguments)]
    fn kernel(&self, x: &[f64], ldx: usize, k: usize, y: SharedRows, ldy: usize, ghost_pass: bool, g: &[f64], ldg: usize) {
        let nloc = self.local_nrows();
        let n_own = self.col_map.local_len(self.rank) as u32;
        (0..nloc.div_ceil(ROW_CHUNK)).into_par_iter().for_each(|chunk| {
            let r0 = chunk * ROW_CHUNK;
            let r1 = (r0 + ROW_CHUNK).min(nloc);
            let mut c0 = 0;
            while c0 < k {
                let w = if k - c0 >= 8 {
                    8
                } else if k - c0 >= 4 {
                    4
                } else {
                    1
                };
                for i in r0..r1 {
                    let (a, b, src, ld, shift) = if ghost_pass {
                        (self.ghost_start[i], self.indptr[i + 1], g, ldg, n_own)
                    } else {
                        (self.indptr[i], self.ghost_start[i], x, ldx, 0)
                    };
                    if ghost_pass && a == b {
                        continue;
                    }
                    let cols = &self.cols[a..b];
                    let vals = &self.vals[a..b];
                    // SAFETY: row i belongs to this task only; y has ldy·k entries.
                    unsafe {
                        match w {
                            8 => row_dot::<8>(cols, vals, src, ld, c0, shift, y.get(), ldy, i, ghost_pass),
                            4 => row_dot::<4>(cols, vals, src, ld, c0, shift, y.get(), ldy, i, ghost_pass),
                            _ => row_dot::<1>(cols, vals, src, ld, c0, shift, y.get(), ldy, i, ghost_pass),
                        }
                    }
                }
                c0 += w;
            }
        });
    }

    /// For each stored entry of this matrix, the index of the same entry in `b` (or `NONE`);
    /// `None` when `b` has an entry outside this matrix's pattern. Local (no messages).
    fn places_of(&self, b: &DistCsr) -> Option<Vec<usize>> {
        let mut pos = vec![NONE; self.local_nnz()];
        let mut row: Vec<(usize, usize)> = Vec::new();
        for i in 0..self.local_nrows() {
            row.clear();
            row.extend((self.indptr[i]..self.indptr[i + 1]).map(|k| (self.global_col(self.cols[k]), k)));
            row.sort_unstable();
            for kb in b.indptr[i]..b.indptr[i + 1] {
                let g = b.global_col(b.cols[kb]);
                let t = row.binary_search_by_key(&g, |e| e.0).ok()?;
                pos[row[t].1] = kb;
            }
        }
        Some(pos)
    }

    /// αA + βB over the union of the patterns, and the plan that refills it for new α, β
    /// (how A = K − σM is formed once and updated for every shift). Collective.
    pub fn linear_combination(
        comm: &Comm,
        alpha: f64,
        a: &DistCsr,
        beta: f64,
        b: &DistCsr,
    ) -> Result<(DistCsr, CombinationPlan), DistError> {
        if a.row_map != b.row_map || a.col_map != b.col_map {
            return Err(DistError::MapMismatch { what: "αA + βB needs A and B distributed alike".into() });
        }
        // K and M of one mesh share their pattern, or M's lies inside K's: then C keeps A's
        // pattern, and a map of places (one index per entry of C, more than C's own column
        // index) is needed for B's entries at most
        let b_in_a =
            if a.indptr == b.indptr && a.cols == b.cols && a.ghosts == b.ghosts { Some(None) } else { a.places_of(b).map(Some) };
        if comm.all_ok(b_in_a.is_some()) {
            let b_pos = b_in_a.unwrap_or_default();
            let plan = CombinationPlan { a_nnz: a.local_nnz(), b_nnz: b.local_nnz(), a_pos: None, b_pos };
            let mut c = a.clone().with_symmetric(a.symmetric && b.symmetric);
            plan.refill(alpha, a, beta, b, &mut c)?;
            return Ok((c, plan));
        }
        let nloc = a.local_nrows();
        let mut indptr = vec![0usize; nloc + 1];
        let mut gcols = Vec::with_capacity(a.local_nnz().max(b.local_nnz()));
        let mut ra: Vec<(usize, usize)> = Vec::new();
        let mut rb: Vec<(usize, usize)> = Vec::new();
        for i in 0..nloc {
            ra.clear();
            rb.clear();
            ra.extend((a.indptr[i]..a.indptr[i + 1]).map(|k| (a.global_col(a.cols[k]), k)));
            rb.extend((b.indptr[i]..b.indptr[i + 1]).map(|k| (b.global_col(b.cols[k]), k)));
            ra.sort_unstable();
            rb.sort_unstable();
            let (mut p, mut q) = (0, 0);
            while p < ra.len() || q < rb.len() {
                let ca = ra.get(p).map(|e| e.0).unwrap_or(usize::MAX);
                let cb = rb.get(q).map(|e| e.0).unwrap_or(usize::MAX);
                let c = ca.min(cb);
                gcols.push(c);
                if ca == c {
                    p += 1;
                }
                if cb == c {
                    q += 1;
                }
            }
            indptr[i + 1] = gcols.len();
        }
        let nnz = gcols.len();
        let c = DistCsr::from_local_rows(comm, a.row_map.clone(), a.col_map.clone(), indptr, gcols, vec![0.0; nnz])?;
        // where each stored entry of C comes from in A and B
        let mut a_pos = vec![NONE; nnz];
        let mut b_pos = vec![NONE; nnz];
        for i in 0..nloc {
            ra.clear();
            rb.clear();
            ra.extend((a.indptr[i]..a.indptr[i + 1]).map(|k| (a.global_col(a.cols[k]), k)));
            rb.extend((b.indptr[i]..b.indptr[i + 1]).map(|k| (b.global_col(b.cols[k]), k)));
            ra.sort_unstable();
            rb.sort_unstable();
            for k in c.indptr[i]..c.indptr[i + 1] {
                let g = c.global_col(c.cols[k]);
                if let Ok(t) = ra.binary_search_by_key(&g, |e| e.0) {
                    a_pos[k] = ra[t].1;
                }
                if let Ok(t) = rb.binary_search_by_key(&g, |e| e.0) {
                    b_pos[k] = rb[t].1;
                }
            }
        }
        let plan = CombinationPlan { a_nnz: a.local_nnz(), b_nnz: b.local_nnz(), a_pos: Some(a_pos), b_pos: Some(b_pos) };
        let mut c = c.with_symmetric(a.symmetric && b.symmetric);
        plan.refill(alpha, a, beta, b, &mut c)?;
        Ok((c, plan))
    }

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

const NONE: usize = usize::MAX;

/// # Safety
/// `y` must point to a column-major array of leading dimension `ldy` with at least
/// `c0 + W` columns, row `i` written by this caller only.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn row_dot<const W: usize>(
    cols: &[u32],
    vals: &[f64],
    x: &[f64],
    ldx: usize,
    c0: usize,
    shift: u32,
    y: *mut f64,
    ldy: usize,
    i: usize,
    add: bool,
) {
    if W == 1 {
        // one column: four independent partial sums, so the loop is bound by memory
        // traffic rather than by the latency of one chain of dependent additions
        let xc = &x[c0 * ldx..];
        let mut s = [0.0f64; 4];
        let n4 = cols.len() / 4 * 4;
        let mut p = 0;
        while p < n4 {
            for q in 0..4 {
                s[q] += *vals.get_unchecked(p + q) * *xc.get_unchecked((*cols.get_unchecked(p + q) - shift) as usize);
            }
            p += 4;
        }
        for p in n4..cols.len() {
            s[0] += *vals.get_unchecked(p) * *xc.get_unchecked((*cols.get_unchecked(p) - shift) as usize);
        }
        let sum = (s[0] + s[1]) + (s[2] + s[3]);
        let dst = y.add(i + c0 * ldy);
        if add {
            *dst += sum;
        } else {
            *dst = sum;
        }
        return;
    }
    let mut acc = [0.0f64; W];
    for (&j, &a) in cols.iter().zip(vals) {
        let j = (j - shift) as usize;
        for (q, s) in acc.iter_mut().enumerate() {
            *s += a * *x.get_unchecked(j + (c0 + q) * ldx);
        }
    }
    for (q, s) in acc.iter().enumerate() {
        let p = y.add(i + (c0 + q) * ldy);
        if add {
            *p += *s;
        } else {
            *p = *s;
        }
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

/// Positions that refill αA + βB into the union pattern without searching.
#[derive(Clone, Debug)]
pub struct CombinationPlan {
    a_nnz: usize,
    b_nnz: usize,
    /// where each entry of C comes from in A and in B (`NONE`: not there); `None` where C
    /// has that matrix's pattern (entry k of C is its entry k)
    a_pos: Option<Vec<usize>>,
    b_pos: Option<Vec<usize>>,
}

impl CombinationPlan {
    /// c ← αA + βB in place (A, B must be the matrices the plan was made from).
    pub fn refill(&self, alpha: f64, a: &DistCsr, beta: f64, b: &DistCsr, c: &mut DistCsr) -> Result<(), DistError> {
        let c_nnz = self.a_pos.as_ref().map_or(self.a_nnz, Vec::len);
        if a.local_nnz() != self.a_nnz || b.local_nnz() != self.b_nnz || c.local_nnz() != c_nnz {
            return Err(DistError::DimMismatch {
                what: "matrices differ from the ones the combination plan was built for".into(),
            });
        }
        let term = |pos: &Option<Vec<usize>>, m: &DistCsr, k: usize| match pos {
            None => m.vals[k],
            Some(p) if p[k] == NONE => 0.0,
            Some(p) => m.vals[p[k]],
        };
        c.vals.par_iter_mut().enumerate().with_min_len(4096).for_each(|(k, v)| {
            *v = alpha * term(&self.a_pos, a, k) + beta * term(&self.b_pos, b, k);
        });
        Ok(())
    }
}

/// A distributed, sorted set of global indices: each rank holds the members it owns in
/// the parent map. Position in the set gives the new numbering of extracted submatrices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IndexSet {
    parent: RowMap,
    local: Vec<usize>,
    offset: usize,
    len: usize,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn lap(n: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        for i in 0..n {
            r.push(i);
            c.push(i);
            v.push(2.0);
            if i > 0 {
                r.push(i);
                c.push(i - 1);
                v.push(-1.0);
                r.push(i - 1);
                c.push(i);
                v.push(-1.0);
            }
        }
        (r, c, v)
    }

    #[test]
    fn duplicates_are_summed_and_errors_typed() {
        let comm = Comm::single();
        let m = RowMap::uniform(2, 1);
        let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0, 0, 1], &[1, 1, 0], &[1.0, 2.0, 4.0]).unwrap();
        assert_eq!(a.row(0).collect::<Vec<_>>(), vec![(1, 3.0)]);
        let e = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[2], &[0], &[1.0]).unwrap_err();
        assert_eq!(e, DistError::RowOutOfRange { row: 2, nrows: 2 });
        let e = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0], &[5], &[1.0]).unwrap_err();
        assert_eq!(e, DistError::ColOutOfRange { col: 5, ncols: 2 });
        let e = DistCsr::from_triplets(&comm, m.clone(), m, &[0], &[0], &[f64::NAN]).unwrap_err();
        assert!(matches!(e, DistError::NotFinite { .. }));
    }

    #[test]
    fn product_with_a_column_range_equals_the_copied_columns() {
        let comm = Comm::single();
        let m = RowMap::uniform(7, 1);
        let (r, c, v) = lap(7);
        let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
        let x = DistMultiVec::from_fn(&comm, m.clone(), 5, |i, c| (i * 3 + c * 11) as f64 % 7.0 - 3.0);
        let mut ws = SpmmWorkspace::default();
        let mut y = DistMultiVec::zeros(&comm, m.clone(), 3);
        a.spmm_columns(&comm, &x, 1..4, &mut y, &mut ws).unwrap();
        let mut want = DistMultiVec::zeros(&comm, m.clone(), 3);
        a.spmm(&comm, &x.columns(1, 4), &mut want).unwrap();
        assert_eq!(y.local_data(), want.local_data());
        assert!(a.spmm_columns(&comm, &x, 3..6, &mut y, &mut ws).is_err());
    }

    #[test]
    fn upper_ranges_hold_the_entries_on_and_right_of_the_diagonal() {
        let comm = Comm::single();
        let m = RowMap::uniform(6, 1);
        // rows given out of order, one row without a diagonal, one empty
        let (r, c) = (vec![0, 0, 1, 1, 1, 3, 3, 4, 4, 2], vec![5, 0, 4, 0, 2, 1, 3, 4, 0, 1]);
        let v: Vec<f64> = (0..r.len()).map(|k| k as f64 + 1.0).collect();
        let a = DistCsr::from_triplets(&comm, m.clone(), m, &r, &c, &v).unwrap();
        for i in 0..6 {
            let (own, ghost) = a.upper_ranges(i);
            assert!(ghost.is_empty());
            let got: Vec<usize> = own.map(|k| a.global_col(a.local_cols()[k])).collect();
            let want: Vec<usize> = {
                let mut w: Vec<usize> = a.row(i).map(|e| e.0).filter(|&j| j >= i).collect();
                w.sort_unstable();
                w
            };
            assert_eq!(got, want, "row {i}");
        }
    }

    #[test]
    fn from_lower_rows_mirrors() {
        let comm = Comm::single();
        let m = RowMap::uniform(3, 1);
        // lower triangle of [[2, -1, 0], [-1, 2, -1], [0, -1, 2]]
        let a =
            DistCsr::from_lower_rows(&comm, m.clone(), &[0, 1, 3, 5], &[0, 0, 1, 1, 2], &[2.0, -1.0, 2.0, -1.0, 2.0]).unwrap();
        let (r, c, v) = lap(3);
        let b = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
        for i in 0..3 {
            let mut x: Vec<_> = a.row(i).collect();
            let mut y: Vec<_> = b.row(i).collect();
            x.sort_by_key(|e| e.0);
            y.sort_by_key(|e| e.0);
            assert_eq!(x, y);
        }
        assert!(DistCsr::from_lower_rows(&comm, m, &[0, 1, 1, 1], &[2], &[1.0]).is_err());
    }

    #[test]
    fn norms_symmetry_diagonal() {
        let comm = Comm::single();
        let (r, c, v) = lap(5);
        let m = RowMap::uniform(5, 1);
        let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
        assert_eq!(a.norm_inf(&comm), 4.0);
        assert_eq!(a.norm_one(&comm), 4.0);
        assert!((a.norm_fro(&comm) - (5.0 * 4.0 + 8.0f64).sqrt()).abs() < 1e-14);
        assert_eq!(a.symmetry_error(&comm).unwrap(), 0.0);
        assert_eq!(a.diagonal(), vec![2.0; 5]);
        let b = DistCsr::from_triplets(&comm, m.clone(), m, &[0, 1], &[1, 0], &[1.0, 0.5]).unwrap();
        assert!((b.symmetry_error(&comm).unwrap() - 0.5).abs() < 1e-15);
    }

    #[test]
    fn combination_refills_for_new_shift() {
        let comm = Comm::single();
        let (r, c, v) = lap(4);
        let m = RowMap::uniform(4, 1);
        let k = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
        let mm = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0, 1, 2, 3], &[0, 1, 2, 3], &[1.0; 4]).unwrap();
        let (mut a, plan) = DistCsr::linear_combination(&comm, 1.0, &k, -0.5, &mm).unwrap();
        assert_eq!(a.diagonal(), vec![1.5; 4]);
        plan.refill(1.0, &k, -2.0, &mm, &mut a).unwrap();
        assert_eq!(a.diagonal(), vec![0.0; 4]);
        assert_eq!(a.row(1).filter(|e| e.0 != 1).map(|e| e.1).collect::<Vec<_>>(), vec![-1.0, -1.0]);
    }

    #[test]
    fn combination_of_one_pattern_keeps_it_and_refills() {
        // K and M of one mesh: C takes their pattern, without position maps
        let comm = Comm::single();
        let (r, c, v) = lap(6);
        let m = RowMap::uniform(6, 1);
        let k = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
        let w: Vec<f64> = (0..v.len()).map(|i| 0.25 + i as f64).collect();
        let mm = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &w).unwrap();
        let dense = |x: &DistCsr| -> Vec<f64> {
            let mut d = vec![0.0; 36];
            for i in 0..6 {
                for (j, y) in x.row(i) {
                    d[i * 6 + j] += y;
                }
            }
            d
        };
        let want = |beta: f64| -> Vec<f64> { dense(&k).iter().zip(dense(&mm)).map(|(x, y)| 2.0 * x + beta * y).collect() };
        let (mut a, plan) = DistCsr::linear_combination(&comm, 2.0, &k, -0.5, &mm).unwrap();
        assert!(plan.a_pos.is_none() && plan.b_pos.is_none());
        assert_eq!(a.local_nnz(), k.local_nnz());
        assert_eq!(dense(&a), want(-0.5));
        plan.refill(2.0, &k, 3.0, &mm, &mut a).unwrap();
        assert_eq!(dense(&a), want(3.0));
        // M's pattern inside K's (a lumped mass): K's pattern, a map of M's places alone
        let d = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0, 1, 2, 3, 4, 5], &[0, 1, 2, 3, 4, 5], &[1.5; 6]).unwrap();
        let (mut g, plan) = DistCsr::linear_combination(&comm, 1.0, &k, -1.0, &d).unwrap();
        assert!(plan.a_pos.is_none() && plan.b_pos.as_ref().is_some_and(|p| p.len() == k.local_nnz()));
        assert_eq!(g.local_nnz(), k.local_nnz());
        assert_eq!(g.diagonal(), vec![0.5; 6]);
        plan.refill(2.0, &k, 1.0, &d, &mut g).unwrap();
        assert_eq!(g.diagonal(), vec![5.5; 6]);
        assert!(plan.refill(1.0, &k, 1.0, &mm, &mut a).is_err());
        // K's pattern inside M's: the union, both maps
        let (u, plan) = DistCsr::linear_combination(&comm, 1.0, &d, 1.0, &k).unwrap();
        assert!(plan.a_pos.is_some() && plan.b_pos.is_some());
        assert_eq!(u.local_nnz(), k.local_nnz());
        assert_eq!(u.diagonal(), vec![3.5; 6]);
    }

    #[test]
    fn extraction_and_index_sets() {
        let comm = Comm::single();
        let (r, c, v) = lap(5);
        let m = RowMap::uniform(5, 1);
        let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
        let b = IndexSet::from_global_list(&comm, m.clone(), &[4, 0]).unwrap();
        let i = b.complement(&comm);
        assert_eq!(i.local(), &[1, 2, 3]);
        let kii = a.extract(&comm, &i, &i, None).unwrap();
        assert_eq!(kii.nrows(), 3);
        assert_eq!(kii.diagonal(), vec![2.0; 3]);
        let kib = a.extract(&comm, &i, &b, None).unwrap();
        assert_eq!((kib.nrows(), kib.ncols()), (3, 2));
        assert_eq!(kib.row(0).collect::<Vec<_>>(), vec![(0, -1.0)]);
        assert_eq!(kib.row(2).collect::<Vec<_>>(), vec![(1, -1.0)]);
        assert!(matches!(IndexSet::from_global_list(&comm, m.clone(), &[1, 1]), Err(DistError::DuplicateIndex { index: 1 })));
        assert!(matches!(IndexSet::from_global_list(&comm, m, &[9]), Err(DistError::RowOutOfRange { .. })));
    }
}
