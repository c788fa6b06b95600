//! `femor factor`: factor A = K − λM of a model, solve random right-hand sides, refine,
//! and report the solver's figures (the command solver researchers use directly).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, Ordering, RefineOptions};
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  femor factor crank.h5 --shift-hz 2000 --nrhs 24 --json\n  femor factor crank.h5 --shift-hz 2000 --ooc /scratch --ooc-budget 512M"
)]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Shift λ in rad²/s² (A = K − λM)
    #[arg(long, allow_hyphen_values = true, conflicts_with = "shift_hz")]
    shift: Option<f64>,
    /// Shift as a frequency f in Hz (λ = (2πf)²)
    #[arg(long)]
    shift_hz: Option<f64>,
    /// Number of random right-hand sides
    #[arg(long, default_value_t = 1)]
    nrhs: usize,
    /// metis, amd or natural
    #[arg(long, default_value = "metis")]
    ordering: Ordering,
    /// Threads (default: all cores)
    #[arg(long)]
    threads: Option<usize>,
    /// Pivot threshold u
    #[arg(long, default_value_t = 0.01)]
    threshold: f64,
    /// Static pivoting instead of delayed pivots
    #[arg(long)]
    static_pivoting: bool,
    /// Null-pivot tolerance relative to max |aᵢⱼ|
    #[arg(long, default_value_t = FactorOptions::default().null_pivot_tol)]
    null_tol: f64,
    /// Maximum refinement steps
    #[arg(long, default_value_t = 10)]
    refine: usize,
    /// Out-of-core: write the factor's panels beyond the budget to a file in this directory
    /// (unlinked at once, so nothing is left behind)
    #[arg(long)]
    ooc: Option<PathBuf>,
    /// Panel bytes kept in memory with --ooc (suffixes K, M, G: powers of 1024)
    #[arg(long, default_value = "0", value_parser = parse_bytes, requires = "ooc")]
    ooc_budget: u64,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
    /// Write every rank's resident memory over time (20 ms samples, phase marks) as JSON
    #[arg(long, value_name = "FILE")]
    rss_trace: Option<PathBuf>,
}

/// "512M", "2G", "1000": bytes.
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (num, mult) = match t.chars().last() {
        Some('K' | 'k') => (&t[..t.len() - 1], 1u64 << 10),
        Some('M' | 'm') => (&t[..t.len() - 1], 1 << 20),
        Some('G' | 'g') => (&t[..t.len() - 1], 1 << 30),
        _ => (t, 1),
    };
    num.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| *v >= 0.0)
        .map(|v| (v * mult as f64) as u64)
        .ok_or_else(|| format!("{s:?} is not a byte count (e.g. 512M)"))
}

/// A = K − λM with the combination plan (pattern shared for every shift).
pub fn shifted(comm: &Comm, k: &DistCsr, m: &DistCsr, lambda: f64) -> Result<DistCsr> {
    let (a, _) = DistCsr::linear_combination(comm, 1.0, k, -lambda, m)?;
    Ok(a.with_symmetric(true))
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    util::set_threads(a.threads)?;
    if let Some(p) = &a.rss_trace {
        femor_io::paths::Inputs::new([a.model.as_path()]).check_output_all(comm, p)?;
    }
    let lambda = match (a.shift, a.shift_hz) {
        (Some(l), None) => l,
        (None, Some(f)) => (2.0 * std::f64::consts::PI * f).powi(2),
        (None, None) => 0.0,
        _ => unreachable!(),
    };
    let mut trace = util::RssTrace::start();
    trace.mark("read");
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let mat = shifted(comm, &model.k, &model.m, lambda)?;
    // from here on only A is needed: K and M would stay beside the factor for nothing
    drop(model);
    util::release_free_memory();
    let pb = util::spinner(comm, "analysis");
    trace.mark("analysis");
    let t = Instant::now();
    let analysis = Analysis::new(comm, &mat, &AnalysisOptions { ordering: a.ordering.clone(), ..Default::default() })?;
    let t_an = util::secs(t);
    util::release_free_memory();
    // the factor (in core) and the right-hand sides, solutions and the solve's block, by
    // the analysis' prediction, before any of it is allocated
    let n = mat.nrows() as u128;
    let in_core = if a.ooc.is_some() { 0 } else { analysis.prediction().factor_bytes as u128 };
    util::check_fits(
        &format!("the factor and --nrhs {} right-hand sides of {n} DOF", a.nrhs),
        in_core + 3 * 8 * n * a.nrhs as u128,
    )?;
    pb.set_message("numeric factorization");
    trace.mark("factor");
    let fopts = FactorOptions {
        threshold: a.threshold,
        static_pivoting: a.static_pivoting,
        null_pivot_tol: a.null_tol,
        ooc: a.ooc.clone().map(|dir| femor_multifrontal::OocOptions { dir, budget_bytes: a.ooc_budget }),
        ..Default::default()
    };
    let t = Instant::now();
    let factor =
        Factor::new(comm, &analysis, &mat, &fopts).map_err(|e| anyhow::anyhow!("factorization of K − {lambda:.6e}·M: {e}"))?;
    let t_fac = util::secs(t);
    // the fronts' and contribution blocks' buffers are free now: the solve need not sit on them
    util::release_free_memory();
    pb.set_message("solve");
    trace.mark("solve");
    let b = DistMultiVec::from_fn(comm, mat.row_map().clone(), a.nrhs, |i, c| {
        // deterministic pseudo-random right-hand sides
        let x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (c as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    });
    let t = Instant::now();
    drop(factor.solve(comm, &b)?);
    let t_solve = util::secs(t);
    let t = Instant::now();
    let (_, rep) = factor.solve_refined(comm, &mat, &b, &RefineOptions { max_steps: a.refine, ..Default::default() })?;
    let t_refined = util::secs(t);
    pb.finish_and_clear();
    trace.mark("end");
    let traces = util::gather_traces(comm, trace.finish());
    if let (Some(path), Some(t)) = (&a.rss_trace, traces) {
        let v = json!({"ranks": comm.size(), "threads": rayon::current_num_threads(), "ooc": a.ooc.is_some(), "traces": t});
        util::write_atomic(path, serde_json::to_string(&v)?.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    let s = factor.stats();
    let p = analysis.prediction();
    let worst = rep.backward_error.iter().copied().fold(0.0, f64::max);
    // collective: every rank, whichever output follows
    let nnz = mat.global_nnz(comm);
    let v = json!({
        "n": mat.nrows(), "nnz": nnz, "shift": lambda, "ordering": format!("{:?}", a.ordering).to_lowercase(),
        "ranks": comm.size(), "mpi": comm.is_mpi(), "threads": rayon::current_num_threads(),
        "factor_entries": s.factor_entries, "predicted_factor_entries": p.factor_entries, "factor_bytes": s.factor_bytes + s.factor_bytes_on_disk,
        "factor_bytes_in_core": s.factor_bytes, "factor_bytes_on_disk": s.factor_bytes_on_disk,
        "ooc": a.ooc.as_ref().map(|d| json!({"dir": d.display().to_string(), "budget_bytes": a.ooc_budget})),
        "flops": s.flops, "predicted_flops": p.flops, "delayed_pivots": s.delayed_pivots, "two_by_two_pivots": s.two_by_two_pivots,
        "static_pivots": s.static_pivots, "static_null_pivots": s.static_null_pivots, "null_pivots": s.null_pivots,
        "warnings": s.warnings(),
        "inertia": {"positive": s.inertia.positive, "negative": s.inertia.negative, "zero": s.inertia.zero},
        "backward_error": worst, "backward_error_initial": rep.initial_backward_error.iter().copied().fold(0.0, f64::max),
        "refinement_steps": rep.steps.iter().copied().max().unwrap_or(0),
        "times_s": {"analysis": t_an, "factor": t_fac, "solve": t_solve, "solve_refined": t_refined},
        "factor_thread_seconds": {"assembly": s.time_assembly_s, "dense": s.time_dense_s, "copy": s.time_copy_s},
        "gflops_factor": s.flops / t_fac / 1e9, "max_front": s.max_front, "n_fronts": p.n_fronts,
        "peak_active_bytes": s.peak_active_bytes, "predicted_peak_active_bytes": p.peak_active_bytes,
        "peak_rss_bytes": util::peak_rss_per_rank(comm),
        "per_rank": s.per_rank,
    });
    if comm.is_root() {
        for w in s.warnings() {
            eprintln!("warning: {w}");
        }
    }
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        println!("A = K − {lambda:.6e}·M: n = {}, {nnz} nonzeros", mat.nrows());
        println!(
            "analysis   {t_an:.3} s  ({} fronts, largest {}, predicted {} entries, {:.3e} flops)",
            p.n_fronts, p.max_front, p.factor_entries, p.flops
        );
        println!(
            "factor     {t_fac:.3} s  ({:.2} GFLOP/s, {} entries, {} delayed, {} 2×2, {} null pivots)",
            s.flops / t_fac / 1e9,
            s.factor_entries,
            s.delayed_pivots,
            s.two_by_two_pivots,
            s.null_pivots
        );
        println!("inertia    +{} −{} 0:{}", s.inertia.positive, s.inertia.negative, s.inertia.zero);
        println!(
            "solve      {t_solve:.3} s for {} right-hand sides; refined: worst backward error {worst:.2e} in ≤ {} steps",
            a.nrhs,
            rep.steps.iter().max().unwrap_or(&0)
        );
    }
    Ok(())
}
