//! femor's multifrontal LDLᵀ for symmetric (indefinite) sparse matrices.
//!
//! ```
//! use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
//! use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions};
//! let comm = Comm::single();
//! let map = RowMap::uniform(3, 1);
//! // [[2, -1, 0], [-1, 2, -1], [0, -1, 2]]
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(),
//!     &[0, 0, 1, 1, 1, 2, 2], &[0, 1, 0, 1, 2, 1, 2], &[2., -1., -1., 2., -1., -1., 2.]).unwrap();
//! let analysis = Analysis::new(&comm, &a, &AnalysisOptions::default()).unwrap();
//! let factor = Factor::new(&comm, &analysis, &a, &FactorOptions::default()).unwrap();
//! let b = DistMultiVec::from_fn(&comm, map, 1, |i, _| [1.0, 0.0, 1.0][i]);
//! let x = factor.solve(&comm, &b).unwrap();
//! assert!((x.col(0)[1] - 1.0).abs() < 1e-14);
//! assert_eq!(factor.stats().inertia.positive, 3);
//! ```
//!
//! Phases are separate types: [`Analysis`] (ordering, assembly tree, index maps and the
//! predicted factor size, flops and memory — once per sparsity pattern) and [`Factor`]
//! (the numeric factorization for one set of values, e.g. one shift σ of K − σM, with
//! solves, iterative refinement and the inertia). The API is distributed: it takes a
//! [`DistCsr`] and a [`Comm`] and solves for [`DistMultiVec`]s in their row distribution.
//! On more than one rank the analysis (ordering, tree) runs on rank 0 on the gathered
//! pattern, and the factorization and solves are distributed over the ranks by
//! [`dist`]: subtrees on single ranks, the fronts above them shared, A's values and the
//! right-hand sides moved straight from their row distribution to the ranks that need
//! them. faer provides dense kernels only.

pub mod dense;
pub mod dist;
pub mod error;
pub mod isa;
pub mod numeric;
pub mod ordering;
pub mod pages;
pub mod panel;
pub mod scaling;
pub mod solve;
pub mod stats;
pub mod store;
pub mod symbolic;
pub mod update_kernel;

use std::sync::Arc;
use std::time::Instant;

use femor_distmat::{Comm, DistCsr, DistMultiVec, ReduceOp};
use rayon::prelude::*;

pub use error::FactorError;
pub use numeric::{FactorOptions, NumericFactor};
pub use ordering::Ordering;
pub use stats::{FactorStats, Inertia, RankStats};
pub use store::OocOptions;
pub use symbolic::{AnalysisOptions, Prediction, Symbolic};

/// This rank's part of the lower triangle's pattern by columns: for each local row i, the
/// number of entries (i, j) with j ≥ i and their j in storage order (column i of the lower
/// triangle by symmetry).
fn local_lower_pattern(a: &DistCsr) -> (Vec<u64>, Vec<u64>) {
    let cols = a.local_cols();
    let mut counts = Vec::with_capacity(a.local_nrows());
    let mut rows = Vec::new();
    for i in 0..a.local_nrows() {
        let (own, ghost) = a.upper_ranges(i);
        counts.push((own.len() + ghost.len()) as u64);
        rows.extend(own.chain(ghost).map(|k| a.global_col(cols[k]) as u64));
    }
    (counts, rows)
}

/// A fingerprint of this rank's CSR structure (the row distribution, row pointers, column
/// indices and the ghost columns' global indices: everything that places an entry, and so
/// everything the analysed lower pattern depends on): the factorization reads values by
/// their position in the analysed layout, so a matrix with another layout must be
/// refused, not silently misread.
fn layout_fingerprint(a: &DistCsr) -> u64 {
    // FNV-1a, enough to tell layouts apart (not a cryptographic check), over the hashes of
    // fixed-size runs of words: the runs are hashed in parallel, and the fingerprint does
    // not depend on the number of threads
    const RUN: usize = 1 << 16;
    let pointers: Vec<u64> = a.indptr().par_chunks(RUN).map(|c| fnv_lanes(c, |&p| p as u64)).collect();
    let columns: Vec<u64> = a.local_cols().par_chunks(RUN).map(|c| fnv_lanes(c, |&l| l as u64)).collect();
    let head = [a.nrows() as u64, fnv_lanes(a.row_map().offsets(), |&o| o as u64), fnv_lanes(a.ghosts(), |&g| g as u64)];
    fnv(FNV_BASIS, head.into_iter().chain(pointers).chain(columns))
}

const FNV_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0100_0000_01b3;

fn fnv(h: u64, words: impl Iterator<Item = u64>) -> u64 {
    words.fold(h, |h, w| (h ^ w).wrapping_mul(FNV_PRIME))
}

/// FNV-1a of `x` in 8 interleaved lanes (word k in lane k mod 8), folded into one hash
/// with the tail and the length: in one lane it is one chain of multiplies, 1.5–3 ms over
/// the 33 k model's 2.3 M words, a twentieth of its factorization.
fn fnv_lanes<T>(x: &[T], word: impl Fn(&T) -> u64) -> u64 {
    let mut lanes = [FNV_BASIS; 8];
    let mut chunks = x.chunks_exact(8);
    for c in &mut chunks {
        for (h, v) in lanes.iter_mut().zip(c) {
            *h = (*h ^ word(v)).wrapping_mul(FNV_PRIME);
        }
    }
    let tail = fnv(FNV_BASIS, chunks.remainder().iter().map(&word));
    fnv(FNV_BASIS, lanes.into_iter().chain([tail, x.len() as u64]))
}

/// Every rank's `local` concatenated on rank 0 (None elsewhere); one process keeps its
/// vector without a copy, since A's lower triangle is the largest thing the analysis and
/// the one-rank factorization hold.
fn gather_concat<T: bytemuck::Pod>(comm: &Comm, local: Vec<T>) -> Option<Vec<T>> {
    if comm.size() == 1 {
        return Some(local);
    }
    let parts = comm.gatherv(&local, 0);
    drop(local);
    parts.map(|p| {
        let mut all = Vec::with_capacity(p.iter().map(Vec::len).sum());
        for part in p {
            all.extend_from_slice(&part);
        }
        all
    })
}

fn check_square(a: &DistCsr) -> Result<(), FactorError> {
    if a.nrows() != a.ncols() || a.row_map() != a.col_map() {
        return Err(FactorError::NotSquare { nrows: a.nrows(), ncols: a.ncols() });
    }
    // the factor keeps its rows' positions as u32
    if a.nrows() > u32::MAX as usize {
        return Err(FactorError::DimMismatch(format!("{} rows: at most 2^32 − 1 are supported", a.nrows())));
    }
    Ok(())
}

/// What rank 0's analysis hands on: the whole tree (one rank) or every rank's plan.
enum RootWork {
    Whole(Symbolic),
    Plans(Prediction, dist::EncodedPlans),
}

/// The symbolic analysis, held on rank 0 (one rank) or as each rank's [`dist::DistPlan`];
/// the prediction is known on every rank.
pub struct Analysis {
    sym: Option<Arc<Symbolic>>,
    /// more than one rank: this rank's part of the tree and the placement of every front
    dist: Option<Arc<dist::DistPlan>>,
    /// this rank's CSR layout the analysis was made for (see [`layout_fingerprint`])
    layout: u64,
    prediction: Prediction,
    n: usize,
    time_s: f64,
}

impl Analysis {
    /// Analyses the pattern of the symmetric matrix `a` (both triangles stored). Collective.
    pub fn new(comm: &Comm, a: &DistCsr, opts: &AnalysisOptions) -> Result<Analysis, FactorError> {
        check_square(a)?;
        let t = Instant::now();
        let (counts, rows) = local_lower_pattern(a);
        let local_nnz = rows.len();
        if comm.size() > 1 && comm.is_root() {
            tracing::info!("multifrontal: gathering the pattern to rank 0 for the ordering and the assembly tree");
        }
        // the entries each rank holds (rank 0), for the routing plans of several ranks
        let lower_counts: Vec<u64> = comm.gatherv(&[local_nnz as u64], 0).unwrap_or_default().concat();
        let all_counts = gather_concat(comm, counts);
        let all_rows = gather_concat(comm, rows);
        let nranks = comm.size();
        let mut result: Result<Option<RootWork>, FactorError> = Ok(None);
        if let (Some(c), Some(r)) = (all_counts, all_rows) {
            let n = a.nrows();
            let mut colptr = Vec::with_capacity(n + 1);
            colptr.push(0usize);
            for x in c {
                colptr.push(colptr.last().unwrap() + x as usize);
            }
            // usize and u64 have the same layout on the 64-bit targets femor builds for
            let rowidx: Vec<usize> = bytemuck::allocation::cast_vec(r);
            let p = symbolic::LowerPattern { n, colptr, rowidx };
            result = if nranks == 1 {
                // one rank reads A's rows in place and needs no map of A's entries
                symbolic::analyze_pattern_with(&p, opts, false).map(|s| Some(RootWork::Whole(s)))
            } else {
                // several ranks route the values to the fronts by those maps. The analysis
                // runs on a thread of its own: its many small pieces live in that thread's
                // malloc arena, so the heap of the main thread (where the factorization's
                // small allocations go) is not left full of holes the factorization would
                // scatter over (on 4 ranks that cost rank 0 some 6 bytes per entry of A)
                let counts = &lower_counts;
                let work = move || -> Result<Option<RootWork>, FactorError> {
                    let sym = symbolic::analyze_pattern_with(&p, opts, true)?;
                    drop(p);
                    let prediction = sym.prediction.clone();
                    let plans = dist::EncodedPlans::new(sym, counts, nranks, opts.min_shared_flops, opts.split_cols);
                    Ok(Some(RootWork::Plans(prediction, plans)))
                };
                std::thread::scope(|sc| {
                    match std::thread::Builder::new().name("analysis".into()).stack_size(64 << 20).spawn_scoped(sc, work) {
                        Ok(h) => h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
                        Err(e) => Err(FactorError::Store(format!("cannot start the analysis thread: {e}"))),
                    }
                })
            };
        }
        // agree on the outcome and share the prediction
        let ok = comm.all_ok(result.is_ok());
        let work = result?;
        if !ok {
            return Err(FactorError::DimMismatch("the analysis failed on rank 0".into()));
        }
        let mut bytes = match &work {
            Some(RootWork::Whole(s)) => serde_json::to_vec(&s.prediction).expect("serializable"),
            Some(RootWork::Plans(p, _)) => serde_json::to_vec(p).expect("serializable"),
            None => Vec::new(),
        };
        comm.broadcast_vec(&mut bytes, 0);
        let prediction: Prediction = serde_json::from_slice(&bytes).map_err(|e| FactorError::Store(e.to_string()))?;
        let (sym, plans) = match work {
            Some(RootWork::Whole(s)) => (Some(s), None),
            Some(RootWork::Plans(_, e)) => (None, Some(e)),
            None => (None, None),
        };
        if nranks > 1 {
            // every rank keeps its part of the tree; rank 0 lets go of the plans
            let plan = dist::DistPlan::scatter(comm, plans, prediction.clone());
            // the gathered pattern and the whole tree are gone: give their pages back, so
            // that rank 0's peak is its share of the factorization, not the analysis plus it
            // SAFETY: malloc_trim only releases free heap pages to the system
            unsafe {
                libc::malloc_trim(0);
            }
            return Ok(Analysis {
                sym: None,
                dist: Some(Arc::new(plan)),
                layout: layout_fingerprint(a),
                prediction,
                n: a.nrows(),
                time_s: t.elapsed().as_secs_f64(),
            });
        }
        Ok(Analysis {
            sym: sym.map(Arc::new),
            dist: None,
            layout: layout_fingerprint(a),
            prediction,
            n: a.nrows(),
            time_s: t.elapsed().as_secs_f64(),
        })
    }

    /// What the numeric phase will cost (without delayed pivots).
    pub fn prediction(&self) -> &Prediction {
        &self.prediction
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The symbolic structure: the whole tree on one rank; on several ranks this rank's
    /// part (every front's columns and parent, the structure of the fronts it works on,
    /// and the whole permutation).
    pub fn symbolic(&self) -> Option<&Symbolic> {
        self.sym.as_deref().or(self.dist.as_deref().map(|d| &d.sym))
    }

    /// Where each front is factored (several ranks only).
    pub fn placement(&self) -> Option<&[dist::Placement]> {
        self.dist.as_deref().map(|d| &d.place[..])
    }
}

/// The numeric factorization of one matrix with the pattern of an [`Analysis`].
pub struct Factor {
    sym: Option<Arc<Symbolic>>,
    num: Option<NumericFactor>,
    /// several ranks: this rank's part of the factor
    dist: Option<dist::DistFactor>,
    /// symmetric scaling S (rank 0; empty: none): the factor is of S A S
    scale: Vec<f64>,
    stats: FactorStats,
    n: usize,
}

/// Per-column outcome of [`Factor::solve_refined`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RefinementReport {
    /// normwise backward error ‖b − Ax‖∞ / (‖A‖∞‖x‖∞ + ‖b‖∞) before refinement, per column
    pub initial_backward_error: Vec<f64>,
    /// after refinement, per column
    pub backward_error: Vec<f64>,
    /// refinement steps taken, per column
    pub steps: Vec<usize>,
}

/// Options of iterative refinement.
#[derive(Clone, Debug, PartialEq)]
pub struct RefineOptions {
    pub tol: f64,
    pub max_steps: usize,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions { tol: 1e-15, max_steps: 10 }
    }
}

impl Factor {
    /// Factors `a` (same pattern as analysed). Collective; a singular matrix is an error
    /// on every rank (unless `opts.allow_singular`).
    pub fn new(comm: &Comm, analysis: &Analysis, a: &DistCsr, opts: &FactorOptions) -> Result<Factor, FactorError> {
        check_square(a)?;
        let same = layout_fingerprint(a) == analysis.layout;
        if a.nrows() != analysis.n || !comm.all_ok(same) {
            return Err(FactorError::PatternMismatch("the matrix does not have the analysed pattern".into()));
        }
        if let Some(plan) = &analysis.dist {
            let store: Result<Box<dyn store::FactorStore>, FactorError> = match &opts.ooc {
                None => Ok(Box::new(store::InCoreStore::new(plan.sym.fronts.len()))),
                Some(o) => numeric::check_disk_space(o, plan.sym.prediction.factor_bytes / comm.size() as u64)
                    .and_then(|_| store::OutOfCoreStore::create(o, plan.sym.fronts.len()))
                    .map(|s| Box::new(s) as Box<dyn store::FactorStore>),
            };
            // every rank stops when one cannot open its store
            let ok = comm.all_ok(store.is_ok());
            let store = match (store, ok) {
                (Ok(s), true) => s,
                (Err(e), _) => return Err(e),
                (Ok(_), false) => return Err(FactorError::Store("another rank cannot open its out-of-core store".into())),
            };
            let (df, stats) = dist::factor(comm, Arc::clone(plan), a, opts, store)?;
            return Ok(Factor { sym: None, num: None, dist: Some(df), scale: Vec::new(), stats, n: a.nrows() });
        }
        // one rank: the values are read from A's rows where they are, scaled on the way in
        let mut outcome: Result<Option<NumericFactor>, FactorError> = Ok(None);
        let mut scale = Vec::new();
        if let Some(sym) = analysis.sym.as_ref() {
            // the equilibration's last pass finds the largest scaled magnitude on the way
            let mut amax = None;
            if opts.scaling {
                let e = scaling::distributed_equilibration(comm, a, opts.parallel);
                (scale, amax) = (e.scale, Some(e.local_max));
            }
            outcome = numeric::factor_rows(sym, a, &scale, amax, opts).map(Some);
        }
        // share the outcome: 0 ok, 1 singular, 2 other error (message on rank 0)
        let (code, msg, stats) = match &outcome {
            Ok(Some(f)) => (0u8, String::new(), Some(f.stats.clone())),
            Ok(None) => (0u8, String::new(), None),
            Err(FactorError::Singular { count, dofs, tiny, positive, negative }) => {
                let s = FactorStats {
                    null_pivots: *count,
                    null_pivot_dofs: dofs.clone(),
                    tiny_pivots: *tiny,
                    inertia: Inertia { positive: *positive, negative: *negative, zero: *count },
                    ..Default::default()
                };
                (1u8, String::new(), Some(s))
            }
            Err(e) => (2u8, e.to_string(), None),
        };
        let mut code = [code];
        comm.broadcast(&mut code, 0);
        let mut payload = if comm.is_root() {
            if code[0] == 2 {
                msg.into_bytes()
            } else {
                serde_json::to_vec(&stats).unwrap()
            }
        } else {
            Vec::new()
        };
        comm.broadcast_vec(&mut payload, 0);
        match code[0] {
            0 => {
                let stats: Option<FactorStats> =
                    serde_json::from_slice(&payload).map_err(|e| FactorError::Store(e.to_string()))?;
                let stats = stats.unwrap_or_default();
                Ok(Factor { sym: analysis.sym.clone(), num: outcome?, dist: None, scale, stats, n: a.nrows() })
            }
            1 => {
                let s: Option<FactorStats> = serde_json::from_slice(&payload).map_err(|e| FactorError::Store(e.to_string()))?;
                let s = s.unwrap_or_default();
                Err(FactorError::Singular {
                    count: s.null_pivots,
                    dofs: s.null_pivot_dofs,
                    tiny: s.tiny_pivots,
                    positive: s.inertia.positive,
                    negative: s.inertia.negative,
                })
            }
            _ => match outcome {
                Err(e) => Err(e),
                _ => Err(FactorError::Store(String::from_utf8_lossy(&payload).into_owned())),
            },
        }
    }

    /// Figures of the factorization (on every rank).
    pub fn stats(&self) -> &FactorStats {
        &self.stats
    }

    pub fn inertia(&self) -> Inertia {
        self.stats.inertia
    }

    /// X = A⁻¹ B for a block of right-hand sides in their row distribution. Collective.
    pub fn solve(&self, comm: &Comm, b: &DistMultiVec) -> Result<DistMultiVec, FactorError> {
        let mut x = b.clone();
        self.solve_into(comm, &mut x)?;
        Ok(x)
    }

    /// Overwrites the block of right-hand sides `x` with A⁻¹ x, in its row distribution.
    /// One rank solves in x's own storage (each column permuted in place, through one
    /// column of scratch): a block of right-hand sides is as large as a tenth of some
    /// factors.
    /// Collective.
    pub fn solve_into(&self, comm: &Comm, x: &mut DistMultiVec) -> Result<(), FactorError> {
        if x.nrows() != self.n {
            return Err(FactorError::DimMismatch(format!("right-hand side has {} rows, the matrix {}", x.nrows(), self.n)));
        }
        if let Some(d) = &self.dist {
            *x = d.solve(comm, x)?;
            return Ok(());
        }
        let k = x.ncols();
        let mut result = Ok(());
        if let (Some(num), Some(sym)) = (self.num.as_ref(), self.sym.as_ref()) {
            // one rank holds every row, column by column
            let data = x.local_data_mut();
            // A⁻¹ = S (S A S)⁻¹ S
            let scale = |x: &mut [f64]| {
                if !self.scale.is_empty() {
                    for col in x.chunks_mut(self.n) {
                        for (xi, si) in col.iter_mut().zip(&self.scale) {
                            *xi *= si;
                        }
                    }
                }
            };
            scale(data);
            result = num.solve_in_place(sym, data, k);
            scale(data);
        }
        if !comm.all_ok(result.is_ok()) {
            result?;
            return Err(FactorError::Store("the solve failed on rank 0".into()));
        }
        Ok(())
    }

    /// Solves with iterative refinement on the distributed residual until the normwise
    /// backward error reaches `opts.tol` or stops improving. Collective.
    pub fn solve_refined(
        &self,
        comm: &Comm,
        a: &DistCsr,
        b: &DistMultiVec,
        opts: &RefineOptions,
    ) -> Result<(DistMultiVec, RefinementReport), FactorError> {
        let k = b.ncols();
        let anorm = a.norm_inf(comm);
        let mut x = self.solve(comm, b)?;
        let mut ws = femor_distmat::SpmmWorkspace::default();
        let bnorm = col_inf_norms(comm, b);
        let all: Vec<usize> = (0..k).collect();
        let mut report = RefinementReport { steps: vec![0; k], ..Default::default() };
        let mut err = Vec::new();
        for step in 0..=opts.max_steps {
            // the residuals' norms a few columns at a time: no n × k residual block unless
            // some column needs a correction
            let mut rn = vec![0.0; k];
            residual_columns(comm, a, &x, b, &all, &mut ws, |j, r| {
                rn[j] = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            })?;
            comm.allreduce_slice(&mut rn, ReduceOp::Max);
            let xn = col_inf_norms(comm, &x);
            let new_err: Vec<f64> = (0..k)
                .map(|c| {
                    let den = anorm * xn[c] + bnorm[c];
                    if den == 0.0 {
                        0.0
                    } else {
                        rn[c] / den
                    }
                })
                .collect();
            if step == 0 {
                report.initial_backward_error = new_err.clone();
            }
            // stop when every column is converged or none improved by half
            let improved = step == 0 || (0..k).any(|c| new_err[c] < 0.5 * err[c] && err[c] > opts.tol);
            if !improved {
                break;
            }
            err = new_err;
            if err.iter().all(|&e| e <= opts.tol) || step == opts.max_steps {
                break;
            }
            // columns already converged keep their solution; the others' residuals are
            // formed again (one more product with A for those columns, instead of keeping
            // all of them from the norms above: a block of n × k) and solved in place into
            // their corrections
            let open: Vec<usize> = (0..k).filter(|&c| err[c] > opts.tol).collect();
            let mut r = DistMultiVec::zeros(comm, b.map().clone(), open.len());
            residual_columns(comm, a, &x, b, &open, &mut ws, |j, res| r.col_mut(j).copy_from_slice(res))?;
            self.solve_into(comm, &mut r)?;
            for (j, &c) in open.iter().enumerate() {
                for (xv, dv) in x.col_mut(c).iter_mut().zip(r.col(j)) {
                    *xv += dv;
                }
                report.steps[c] += 1;
            }
        }
        report.backward_error = err;
        Ok((x, report))
    }
}

/// Columns of the residual at a time in [`residual_columns`].
const RESIDUAL_CHUNK: usize = 4;

/// Calls `f(j, r)` with this rank's rows of the residual r = b_c − A x_c of every column
/// c = `cols[j]`, computed [`RESIDUAL_CHUNK`] columns at a time. Collective.
fn residual_columns(
    comm: &Comm,
    a: &DistCsr,
    x: &DistMultiVec,
    b: &DistMultiVec,
    cols: &[usize],
    ws: &mut femor_distmat::SpmmWorkspace,
    mut f: impl FnMut(usize, &[f64]),
) -> Result<(), FactorError> {
    let mut y = DistMultiVec::zeros(comm, b.map().clone(), 0);
    for (ci, chunk) in cols.chunks(RESIDUAL_CHUNK).enumerate() {
        if y.ncols() != chunk.len() {
            y = DistMultiVec::zeros(comm, b.map().clone(), chunk.len());
        }
        if chunk.windows(2).all(|w| w[1] == w[0] + 1) {
            a.spmm_columns(comm, x, chunk[0]..chunk[0] + chunk.len(), &mut y, ws)?;
        } else {
            a.spmm_with(comm, &x.select_columns(chunk), &mut y, ws)?;
        }
        for (t, &c) in chunk.iter().enumerate() {
            let yc = y.col_mut(t);
            for (yi, bi) in yc.iter_mut().zip(b.col(c)) {
                *yi = bi - *yi;
            }
            f(ci * RESIDUAL_CHUNK + t, yc);
        }
    }
    Ok(())
}

fn col_inf_norms(comm: &Comm, x: &DistMultiVec) -> Vec<f64> {
    let mut v: Vec<f64> = (0..x.ncols()).map(|c| x.col(c).iter().fold(0.0f64, |m, a| m.max(a.abs()))).collect();
    comm.allreduce_slice(&mut v, ReduceOp::Max);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every word counts, in whichever lane or in the tail it falls, and so does the length.
    #[test]
    fn the_fingerprint_lanes_see_every_word() {
        let x: Vec<u64> = (0..21).map(|k| k * 7 + 3).collect();
        let h = fnv_lanes(&x, |&w| w);
        assert_eq!(h, fnv_lanes(&x.clone(), |&w| w));
        for k in 0..x.len() {
            let mut y = x.clone();
            y[k] ^= 1 << (k % 13);
            assert_ne!(fnv_lanes(&y, |&w| w), h, "word {k}");
        }
        assert_ne!(fnv_lanes(&x[..20], |&w| w), h);
        let mut z = x.clone();
        z.push(0);
        assert_ne!(fnv_lanes(&z, |&w| w), h);
    }
}
