//! `femor plan`: from the analysis alone, the factor size, flops and peak memory per rank
//! of `femor factor` for a list of rank counts, in core and out of core — "does this model
//! fit on four 32 GB machines?" answered before any numeric work.
//!
//! The peak resident memory of a rank is the largest of its phases (see [`predict_rank`]):
//! reading the model and forming A, the analysis (rank 0 holds the gathered pattern and
//! the whole tree), the factorization (A, the panels it keeps, its fronts and the
//! contribution blocks waiting to be received; on several ranks the larger of two steps,
//! the subtrees beside all of A's routed values and the shared fronts beside their own;
//! `femor factor` lets K and M go once A is formed) and the solve (right-hand sides,
//! solution, refinement vectors, and on several ranks the rows its fronts touch). The
//! per-rank factor bytes and fronts come from the same mapping the factorization uses;
//! the constants per entry were measured on this code (`femor bench scaling` compares
//! every prediction with the measured peaks).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_multifrontal::dist::{predict_ranks, RankPrediction};
use femor_multifrontal::{Analysis, AnalysisOptions, Ordering};
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  femor plan crank.h5 --ranks 1,2,4,8\n  femor plan crank.h5 --ranks 4 --ooc --ooc-budget 1G --json"
)]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Rank counts to predict, comma separated
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32,64,128,192")]
    ranks: Vec<usize>,
    /// Also predict out-of-core runs
    #[arg(long)]
    ooc: bool,
    /// Panel bytes an out-of-core store keeps in memory per rank (K, M, G suffixes)
    #[arg(long, default_value = "0", value_parser = crate::cmd_factor::parse_bytes)]
    ooc_budget: u64,
    /// Right-hand sides of the solve
    #[arg(long, default_value_t = 24)]
    nrhs: usize,
    /// metis, amd or natural
    #[arg(long, default_value = "metis")]
    ordering: Ordering,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
}

/// Sizes of the model that the memory of a rank depends on.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct ModelSize {
    pub n: u64,
    pub nnz_k: u64,
    pub nnz_m: u64,
    pub nnz_a: u64,
}

/// Process baseline: code, MPI and HDF5 buffers, thread stacks (≈ 28-32 MB when `femor
/// factor` starts reading; fitted with [`HEAP_LEFT`] on the shared 33 k-DOF model on 1, 2
/// and 4 ranks, where the two dominate).
const BASE: f64 = 30e6;
/// Of [`BASE`], MPICH's initialization: one rank started without a launcher runs on the
/// one-process communicator and does not pay it (33 k model: 130 MB against 140 MB).
const MPI_INIT: f64 = 10e6;
/// Free heap that reading, the analysis and the factorization hold in their allocators'
/// lists until `femor factor` hands it back after the factorization: counted in every
/// phase but the solve.
const HEAP_LEFT: f64 = 15e6;
/// Peak while reading and forming A = K − σM, per byte of the rank's K and M (lower
/// triangles expanded to both, then A beside them), A itself counted apart.
const READ_PEAK: f64 = 1.65;
/// Rank 0's extra memory during the analysis, bytes per stored lower entry of A: the
/// gathered pattern, the graph, METIS, the tree with its index maps; on several ranks
/// also the plans it scatters.
const ANALYSIS_PEAK_ONE: f64 = 32.0;
const ANALYSIS_PEAK_MANY: f64 = 47.0;
/// The other ranks during the analysis, bytes per local lower entry: their pattern on its
/// way to rank 0, then their part of the tree and its maps as they arrive.
const ANALYSIS_PEAK_SHARE: f64 = 40.0;
/// Rank 0 on several ranks after the analysis, bytes per lower entry: what the gathered
/// pattern and the whole tree leave behind (the analysis thread's arena, pieces of the
/// heap the factorization touches again). Fitted before the analysis moved to its own
/// thread; still within 3 % of rank 0's peak on 2 and 4 ranks of the 383 k and 1.56 M
/// models after it (it may now count a little too much).
const ANALYSIS_HEAP_LEFT: f64 = 6.0;
/// What one rank keeps of the analysis, bytes per lower entry: the tree and its row lists
/// on one rank (which reads A's rows in place and keeps no map of A's entries), its share
/// of the index maps of A's entries on several.
const ANALYSIS_KEEP_ONE: f64 = 3.0;
const ANALYSIS_KEEP_SHARE: f64 = 16.0;
/// A's values on their way into the fronts, bytes per (local) lower entry, on several
/// ranks: routed from the row distribution (one rank reads A's rows in place).
const VALUES_SHARE: f64 = 16.0;
/// One rank factors independent subtrees on several threads at once: more fronts and
/// contribution blocks are alive than in the sequential traversal the analysis counts
/// (2 threads: 1.56 × on the 33 k-DOF shared model, 1.71 × on the 421 k-DOF generated one).
const THREADED_ACTIVE: f64 = 1.75;
/// Several ranks: what a rank's solves hold beyond their blocks of rows — the outbox of
/// posted messages, the stash of early ones, the buffers of the exchanges (measured on
/// the 33 k-DOF shared model on 2 and 4 ranks, where it is most of the solve's growth).
const SOLVE_MESSAGES: f64 = 12e6;
/// Out of core: panels on their way to the file and heap left by them, as a fraction of
/// the rank's factor.
const OOC_TRANSIT: f64 = 0.1;

/// Predicted peak resident bytes of one rank and its phases.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RankMemory {
    pub rank: usize,
    pub factor_bytes: u64,
    pub factor_bytes_in_core: u64,
    pub active_bytes: u64,
    pub flops: f64,
    pub read_bytes: u64,
    pub analysis_bytes: u64,
    pub factor_phase_bytes: u64,
    pub solve_bytes: u64,
    pub peak_bytes: u64,
}

/// The phases of rank `q` of `p` (see the module docs).
pub fn predict_rank(
    size: &ModelSize,
    q: usize,
    p: usize,
    r: &RankPrediction,
    ooc_budget: Option<u64>,
    nrhs: usize,
) -> RankMemory {
    let share = 1.0 / p as f64;
    let n = size.n as f64;
    let lower = (size.nnz_a as f64 + n) / 2.0;
    let model = 12.0 * (size.nnz_k + size.nnz_m) as f64 * share + 16.0 * n * share;
    let a = 12.0 * size.nnz_a as f64 * share + 8.0 * n * share;
    // from the analysis on, `femor factor` holds A alone (K and M are dropped)
    let resident = if p == 1 { BASE - MPI_INIT } else { BASE } + a;
    // every phase before the solve also carries the free heap (handed back after the factor)
    let before_solve = resident + HEAP_LEFT;
    let read = before_solve + READ_PEAK * model;
    let keep = if p == 1 { ANALYSIS_KEEP_ONE * lower } else { ANALYSIS_KEEP_SHARE * lower * share };
    let analysis = before_solve
        + match (q, p) {
            (0, 1) => ANALYSIS_PEAK_ONE * lower,
            (0, _) => ANALYSIS_PEAK_MANY * lower,
            _ => ANALYSIS_PEAK_SHARE * lower * share,
        };
    let heap_left = if q == 0 && p > 1 { ANALYSIS_HEAP_LEFT * lower } else { 0.0 };
    let in_core = match ooc_budget {
        None => r.factor_bytes,
        Some(b) => r.factor_bytes.min(b),
    };
    let transit = if ooc_budget.is_some() { OOC_TRANSIT * r.factor_bytes as f64 } else { 0.0 };
    let work = if p == 1 {
        in_core as f64 + THREADED_ACTIVE * r.active_bytes as f64
    } else {
        // several ranks: first the subtrees, beside all of A's values routed to this rank;
        // then the shared fronts, beside their own values only
        let sub_in_core = ooc_budget.map_or(r.subtree_factor_bytes, |b| r.subtree_factor_bytes.min(b));
        let subtrees = sub_in_core as f64 + r.subtree_active_bytes as f64 + VALUES_SHARE * lower * share;
        let shared_values = VALUES_SHARE * lower * r.shared_cols as f64 / n.max(1.0);
        let shared = in_core as f64 + r.shared_active_bytes as f64 + shared_values;
        subtrees.max(shared)
    };
    let factor = before_solve + keep + heap_left + work + transit;
    let k = nrhs as f64;
    // one rank: the right-hand sides, the solution (solved in its own storage), a
    // refinement's correction block (at most one per column) and the residual's 4-column
    // chunk; several ranks: the rows its fronts touch, and its rows of the right-hand
    // sides, solution, residual and their messages
    let rhs =
        if p == 1 { 24.0 * n * k + 32.0 * n } else { SOLVE_MESSAGES + 8.0 * r.touched_rows as f64 * k + 32.0 * n * share * k };
    let solve = resident + keep + heap_left + in_core as f64 + rhs;
    let peak = read.max(analysis).max(factor).max(solve);
    RankMemory {
        rank: q,
        factor_bytes: r.factor_bytes,
        factor_bytes_in_core: in_core,
        active_bytes: r.active_bytes,
        flops: r.flops,
        read_bytes: read as u64,
        analysis_bytes: analysis as u64,
        factor_phase_bytes: factor as u64,
        solve_bytes: solve as u64,
        peak_bytes: peak as u64,
    }
}

/// The prediction for every rank count (and out of core when asked).
pub fn predict(
    analysis: &Analysis,
    size: &ModelSize,
    ranks: &[usize],
    ooc: Option<u64>,
    nrhs: usize,
) -> Result<Vec<serde_json::Value>> {
    let sym = analysis.symbolic().context("the analysis of one rank holds the whole tree")?;
    let opts = AnalysisOptions::default();
    let mut rows = Vec::new();
    for &p in ranks {
        if p == 0 {
            bail!("--ranks: 0 is not a rank count");
        }
        let per = predict_ranks(sym, p, opts.min_shared_flops, opts.split_cols);
        let layouts: Vec<Option<u64>> = if let Some(b) = ooc { vec![None, Some(b)] } else { vec![None] };
        for budget in layouts {
            let mem: Vec<RankMemory> = per.iter().enumerate().map(|(q, r)| predict_rank(size, q, p, r, budget, nrhs)).collect();
            let max_peak = mem.iter().map(|m| m.peak_bytes).max().unwrap_or(0);
            let max_flops = mem.iter().map(|m| m.flops).fold(0.0, f64::max);
            let total_flops: f64 = mem.iter().map(|m| m.flops).sum();
            rows.push(json!({
                "ranks": p,
                "ooc": budget.is_some(),
                "ooc_budget_bytes": budget,
                "factor_bytes": per.iter().map(|r| r.factor_bytes).sum::<u64>(),
                "flops": total_flops,
                "flop_balance": if max_flops > 0.0 { total_flops / p as f64 / max_flops } else { 1.0 },
                "max_peak_rss_bytes": max_peak,
                "per_rank": mem,
            }));
        }
    }
    Ok(rows)
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    if comm.size() > 1 {
        bail!("femor plan predicts runs on any number of ranks from one process: run it without mpiexec");
    }
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let mat = crate::cmd_factor::shifted(comm, &model.k, &model.m, 1.0)?;
    let size = ModelSize {
        n: mat.nrows() as u64,
        nnz_k: model.k.global_nnz(comm),
        nnz_m: model.m.global_nnz(comm),
        nnz_a: mat.global_nnz(comm),
    };
    drop(model);
    let analysis = Analysis::new(comm, &mat, &AnalysisOptions { ordering: a.ordering.clone(), ..Default::default() })?;
    let rows = predict(&analysis, &size, &a.ranks, a.ooc.then_some(a.ooc_budget), a.nrhs)?;
    let p = analysis.prediction();
    if a.json {
        util::print_json(
            comm,
            &json!({
                "model": a.model.display().to_string(), "size": size, "nrhs": a.nrhs,
                "factor_entries": p.factor_entries, "flops": p.flops, "max_front": p.max_front, "n_fronts": p.n_fronts,
                "prediction": rows, "note": "a prediction from the analysis alone (no delayed pivots)",
            }),
        );
        return Ok(());
    }
    println!(
        "{}: n = {}, {} nonzeros; factor {} entries, {:.3e} flops, largest front {}",
        a.model.display(),
        size.n,
        size.nnz_a,
        p.factor_entries,
        p.flops,
        p.max_front
    );
    println!("prediction (from the analysis alone, no delayed pivots):");
    println!(
        "{:>6} {:>5} {:>12} {:>14} {:>14} {:>14} {:>8}",
        "ranks", "ooc", "factor GiB", "factor/rank", "peak RSS/rank", "flops/rank", "balance"
    );
    let gib = |b: f64| b / (1u64 << 30) as f64;
    for r in &rows {
        let per = r["per_rank"].as_array().cloned().unwrap_or_default();
        let max_f = per.iter().map(|m| m["factor_bytes_in_core"].as_u64().unwrap_or(0)).max().unwrap_or(0);
        let max_flops = per.iter().map(|m| m["flops"].as_f64().unwrap_or(0.0)).fold(0.0, f64::max);
        println!(
            "{:>6} {:>5} {:>12.2} {:>10.2} GiB {:>10.2} GiB {:>14.3e} {:>8.2}",
            r["ranks"],
            if r["ooc"].as_bool().unwrap_or(false) { "yes" } else { "no" },
            gib(r["factor_bytes"].as_f64().unwrap_or(0.0)),
            gib(max_f as f64),
            gib(r["max_peak_rss_bytes"].as_f64().unwrap_or(0.0)),
            max_flops,
            r["flop_balance"].as_f64().unwrap_or(1.0),
        );
    }
    Ok(())
}
