//! Suite `ooc`: the out-of-core factor store against the in-core one on the generated 3D
//! elasticity model, each in its own worker process (so that the peak RSS of each is its
//! own): factorization and 24-right-hand-side solve times, peak RSS, and the resident
//! memory before the factorization (the model, A and the analysis), which both share.

use std::time::Instant;

use anyhow::{Context, Result};
use femor_distmat::{Comm, DistCsr};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, OocOptions};
use serde_json::{json, Value};

use super::{run_worker, Layout};
use crate::util::{fmt_bytes, median_spread};

/// One layout: in core (`on_disk` false) or every panel on disk (budget 0).
pub fn worker(comm: &Comm, dofs: usize, reps: usize, on_disk: bool) -> Result<Value> {
    let g = generate(comm, &GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, dofs))?;
    let spd_shift = -(2.0 * std::f64::consts::PI).powi(2);
    let (a, _) = DistCsr::linear_combination(comm, 1.0, &g.k, -spd_shift, &g.m)?;
    let a = a.with_symmetric(true);
    drop(g);
    crate::util::release_free_memory();
    let analysis = Analysis::new(comm, &a, &AnalysisOptions::default())?;
    crate::util::release_free_memory();
    let rss_before = crate::util::rss_bytes();
    // restart the peak (VmHWM) here, so that the generator's peak does not hide the
    // factorization's (Linux ≥ 4.0: writing 5 to clear_refs resets it)
    let phase_peak_reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let dir = std::env::temp_dir();
    let opts = FactorOptions { ooc: on_disk.then(|| OocOptions { dir: dir.clone(), budget_bytes: 0 }), ..Default::default() };
    let mut times = Vec::new();
    let mut factor = None;
    for _ in 0..reps {
        drop(factor.take());
        let t = Instant::now();
        factor = Some(Factor::new(comm, &analysis, &a, &opts)?);
        times.push(t.elapsed().as_secs_f64());
    }
    let f = factor.context("at least one repetition")?;
    let (st, rep) = super::factor::time_solve24(comm, &f, &a, reps)?;
    let (fm, flo, fhi) = median_spread(&times);
    let (sm, slo, shi) = median_spread(&st);
    let s = f.stats();
    Ok(json!({"ranks": comm.size(), "threads": rayon::current_num_threads(), "n": a.nrows(), "on_disk": on_disk,
        "ooc_dir": on_disk.then(|| dir.display().to_string()),
        "factor_s": fm, "factor_spread": [flo, fhi], "solve24_s": sm, "solve24_spread": [slo, shi],
        "factor_bytes_in_core": s.factor_bytes, "factor_bytes_on_disk": s.factor_bytes_on_disk,
        "backward_error": rep.backward_error.iter().copied().fold(0.0, f64::max),
        "rss_before_factor_bytes": rss_before, "peak_rss_bytes": crate::util::peak_rss_per_rank(comm),
        "peak_is_of_factor_and_solve": phase_peak_reset}))
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    let dofs = if quick { 20_000 } else { 400_000 };
    let extra = vec!["--dofs".to_string(), dofs.to_string(), "--reps".into(), reps.to_string()];
    let layout = Layout { ranks: 1, threads: 2 };
    let incore = run_worker(layout, "ooc-incore", &extra)?;
    let disk = run_worker(layout, "ooc-disk", &extra)?;
    let peak = |v: &Value| v["peak_rss_bytes"][0].as_u64().unwrap_or(0);
    let total = |v: &Value| v["factor_s"].as_f64().unwrap_or(0.0) + v["solve24_s"].as_f64().unwrap_or(0.0);
    let mut md = format!(
        "The in-core and the out-of-core factor store (every panel on disk: budget 0, `ooc_dir` = the system temporary directory) on a generated tet10 crankshaft, n = {}, A = K + (2π·1 Hz)²M, 1 rank × 2 threads, each in its own process; {reps} repetitions. Peak RSS is that of the factorization and the solves (the process peak is reset after the analysis{}); it includes what both share before the factorization (the model's A and the analysis, the 'before' column). The panels are read back through the page cache here: the file is small next to this machine's memory, so the solve times measure the streaming, not a cold disk.\n\n",
        incore["n"],
        if incore["peak_is_of_factor_and_solve"].as_bool() == Some(true) { "" } else { " — not possible here: the process peak, generation included" }
    );
    md.push_str("| store | factor (s) | 24-RHS solve (s) | factor + solve vs in core | RSS before factor | peak RSS | peak vs in core | panels in core | on disk | backward error |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for (name, v) in [("in core", &incore), ("out of core", &disk)] {
        md.push_str(&format!(
            "| {name} | {:.3} ({:.3}–{:.3}) | {:.3} | {:.2} | {} | {} | {:.2} | {} | {} | {:.1e} |\n",
            v["factor_s"].as_f64().unwrap_or(0.0),
            v["factor_spread"][0].as_f64().unwrap_or(0.0),
            v["factor_spread"][1].as_f64().unwrap_or(0.0),
            v["solve24_s"].as_f64().unwrap_or(0.0),
            total(v) / total(&incore),
            fmt_bytes(v["rss_before_factor_bytes"].as_u64().unwrap_or(0)),
            fmt_bytes(peak(v)),
            peak(v) as f64 / peak(&incore).max(1) as f64,
            fmt_bytes(v["factor_bytes_in_core"].as_u64().unwrap_or(0)),
            fmt_bytes(v["factor_bytes_on_disk"].as_u64().unwrap_or(0)),
            v["backward_error"].as_f64().unwrap_or(0.0)
        ));
    }
    Ok((json!({"in_core": incore, "out_of_core": disk}), md))
}
