//! The symbolic phase behind [`Analysis`]: the pattern gathered, ordered and analysed,
//! kept whole on one rank or as each rank's part of the tree on several.

use std::sync::Arc;
use std::time::Instant;

use femor_distmat::{Comm, DistCsr};
use rayon::prelude::*;

use crate::dist::{DistPlan, EncodedPlans, Placement};
use crate::error::{agree, FactorError};
use crate::symbolic::{analyze_pattern_with, AnalysisOptions, LowerPattern, Prediction, Symbolic};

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
pub(crate) fn layout_fingerprint(a: &DistCsr) -> u64 {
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
/// with the tail and the length: in one lane it is one chain of multiplies, whose latency
/// over a model's words is a visible part of a small factorization
/// (docs/performance-notes.md).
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

/// Refuses a matrix the factorization cannot take: not square, or too many rows for the
/// 32-bit row positions the factor keeps.
pub(crate) fn check_square(a: &DistCsr) -> Result<(), FactorError> {
    if a.nrows() != a.ncols() || a.row_map() != a.col_map() {
        return Err(FactorError::NotSquare { nrows: a.nrows(), ncols: a.ncols() });
    }
    if a.nrows() > u32::MAX as usize {
        return Err(FactorError::TooManyRows { rows: a.nrows() });
    }
    Ok(())
}

/// Where the analysis lives: the whole tree on one rank, each rank's part of it on several.
pub(crate) enum Tree {
    Local(Arc<Symbolic>),
    Distributed(Arc<DistPlan>),
}

/// The symbolic analysis, held whole (one rank) or as each rank's plan (`dist::DistPlan`); the
/// prediction is known on every rank.
pub struct Analysis {
    pub(crate) tree: Tree,
    /// this rank's CSR layout the analysis was made for (see [`layout_fingerprint`])
    pub(crate) layout: u64,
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
        let tree = if comm.size() == 1 {
            // one rank reads A's rows in place and needs no map of A's entries
            let p = lower_pattern(a.nrows(), counts, rows);
            let sym = analyze_pattern_with(&p, opts, false)?;
            Tree::Local(Arc::new(sym))
        } else {
            Tree::Distributed(Arc::new(analyze_on_root(comm, a.nrows(), counts, rows, local_nnz, opts)?))
        };
        let prediction = match &tree {
            Tree::Local(s) => s.prediction.clone(),
            Tree::Distributed(p) => p.sym.prediction.clone(),
        };
        Ok(Analysis { tree, layout: layout_fingerprint(a), prediction, n: a.nrows(), time_s: t.elapsed().as_secs_f64() })
    }

    /// What the numeric phase will cost (without delayed pivots).
    pub fn prediction(&self) -> &Prediction {
        &self.prediction
    }

    /// The order of the analysed matrix.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Seconds the analysis took on this rank.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The symbolic structure: the whole tree on one rank; on several ranks this rank's
    /// part (every front's columns and parent, the structure of the fronts it works on,
    /// and the whole permutation).
    pub fn symbolic(&self) -> Option<&Symbolic> {
        Some(match &self.tree {
            Tree::Local(s) => s,
            Tree::Distributed(p) => &p.sym,
        })
    }

    /// Where each front is factored (several ranks only).
    pub fn placement(&self) -> Option<&[Placement]> {
        match &self.tree {
            Tree::Local(_) => None,
            Tree::Distributed(p) => Some(&p.place[..]),
        }
    }
}

/// The lower pattern by columns from each column's count and rows.
fn lower_pattern(n: usize, counts: Vec<u64>, rows: Vec<u64>) -> LowerPattern {
    let mut colptr = Vec::with_capacity(n + 1);
    colptr.push(0usize);
    for x in counts {
        colptr.push(colptr.last().unwrap() + x as usize);
    }
    // usize and u64 have the same layout on the 64-bit targets femor builds for
    let rowidx: Vec<usize> = bytemuck::allocation::cast_vec(rows);
    LowerPattern { n, colptr, rowidx }
}

/// Several ranks: the pattern gathered on rank 0, analysed there with the maps that route
/// A's values to the fronts, and each rank's plan scattered to it. Collective; a failure
/// on rank 0 is an error on every rank.
fn analyze_on_root(
    comm: &Comm,
    n: usize,
    counts: Vec<u64>,
    rows: Vec<u64>,
    local_nnz: usize,
    opts: &AnalysisOptions,
) -> Result<DistPlan, FactorError> {
    if comm.is_root() {
        tracing::info!("multifrontal: gathering the pattern to rank 0 for the ordering and the assembly tree");
    }
    // the entries each rank holds (rank 0), for the routing plans
    let lower_counts: Vec<u64> = comm.gatherv(&[local_nnz as u64], 0).unwrap_or_default().concat();
    let all_counts = gather_concat(comm, counts);
    let all_rows = gather_concat(comm, rows);
    let nranks = comm.size();
    let mut result: Result<Option<(Prediction, EncodedPlans)>, FactorError> = Ok(None);
    if let (Some(c), Some(r)) = (all_counts, all_rows) {
        let p = lower_pattern(n, c, r);
        // The analysis runs on a thread of its own: its many small pieces live in that
        // thread's malloc arena, so the heap of the main thread (where the factorization's
        // small allocations go) is not left full of holes the factorization would scatter
        // over (see docs/performance-notes.md). Its recursion needs a deep stack.
        let counts = &lower_counts;
        let work = move || -> Result<Option<(Prediction, EncodedPlans)>, FactorError> {
            let sym = analyze_pattern_with(&p, opts, true)?;
            drop(p);
            let prediction = sym.prediction.clone();
            Ok(Some((prediction, EncodedPlans::new(sym, counts, nranks, opts.min_shared_flops, opts.split_cols))))
        };
        result = std::thread::scope(|sc| {
            match std::thread::Builder::new().name("analysis".into()).stack_size(ANALYSIS_STACK).spawn_scoped(sc, work) {
                Ok(h) => h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
                Err(e) => Err(FactorError::Thread(format!("the analysis thread: {e}"))),
            }
        });
    }
    let work = agree(comm, result)?;
    let mut bytes = match &work {
        Some((p, _)) => serde_json::to_vec(p).expect("a prediction serializes"),
        None => Vec::new(),
    };
    comm.broadcast_vec(&mut bytes, 0);
    let prediction: Prediction =
        serde_json::from_slice(&bytes).map_err(|e| FactorError::Protocol(format!("the prediction from rank 0: {e}")))?;
    // every rank keeps its part of the tree; rank 0 lets go of the plans
    let plan = DistPlan::scatter(comm, work.map(|w| w.1), prediction);
    // the gathered pattern and the whole tree are gone: give their pages back, so that
    // rank 0's peak is its share of the factorization, not the analysis plus it
    // SAFETY: malloc_trim only releases free heap pages to the system
    unsafe {
        libc::malloc_trim(0);
    }
    Ok(plan)
}

/// Stack of the analysis thread: the elimination tree's recursion goes as deep as the
/// tree on some orderings.
const ANALYSIS_STACK: usize = 64 << 20;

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
