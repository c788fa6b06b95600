//! Suite `scaling`: the distributed multifrontal solver on 1, 2 and 4 ranks, in core and
//! out of core, against `femor plan`'s prediction; eigen and a whole reduction on 1, 2 and
//! 4 ranks.
//!
//! Every run is its own `femor factor` (`femor eigen`, `femor reduce`) process under `mpiexec`, so that
//! each peak RSS is its own; the factorization runs with `--rss-trace`, whose samples give
//! the memory-over-time plot. This machine has 2 cores: 4 ranks are oversubscribed (two
//! ranks per core), which the tables say.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use femor_cli::plot::{Chart, Series};
use serde_json::{json, Value};

use super::Layout;
use crate::util::{fmt_bytes, median_spread};

/// Runs `femor args…` in `layout` and parses the JSON object it prints.
fn run_femor(layout: Layout, args: &[String]) -> Result<Value> {
    let out = super::femor_command(layout)?.args(args).output().with_context(|| format!("starting femor {}", args.join(" ")))?;
    if !out.status.success() {
        bail!("femor {} ({}) failed: {}\n{}", args.join(" "), layout.label(), out.status, String::from_utf8_lossy(&out.stderr));
    }
    let s = String::from_utf8_lossy(&out.stdout);
    let start = s.find('{').with_context(|| format!("no JSON from femor {}: {s}", args.join(" ")))?;
    serde_json::from_str(s[start..].trim()).with_context(|| format!("parsing the output of femor {}", args.join(" ")))
}

/// The generated model of `dofs` DOF (and the shared model when present) as HDF5 files in
/// the temporary directory.
fn models(quick: bool) -> Result<Vec<(String, PathBuf)>> {
    let dir = std::env::temp_dir().join("femor-bench-scaling");
    std::fs::create_dir_all(&dir)?;
    let dofs = if quick { 20_000 } else { 400_000 };
    let gen = dir.join(format!("tet10-{dofs}.h5"));
    let one = Layout { ranks: 1, threads: 2 };
    run_femor(
        one,
        &["generate".into(), "--dofs".into(), dofs.to_string(), "-o".into(), gen.display().to_string(), "--json".into()],
    )?;
    let mut out = vec![(format!("generated tet10 crankshaft ({dofs} DOF wanted)"), gen)];
    if let Some(spec) = super::shared_model_spec(false) {
        let h5 = dir.join("crankshaft-s.h5");
        run_femor(
            one,
            &[
                "import".into(),
                "--k".into(),
                spec.k.display().to_string(),
                "--m".into(),
                spec.m.display().to_string(),
                "-o".into(),
                h5.display().to_string(),
                "--json".into(),
            ],
        )?;
        out.push(("shared crankshaft-s (CalculiX)".into(), h5));
    }
    Ok(out)
}

/// One factor layout: the median times of `reps` runs, the last run's figures and trace.
fn factor_runs(model: &Path, layout: Layout, ooc: bool, reps: usize, trace: &Path) -> Result<Value> {
    let mut args: Vec<String> = ["factor", &model.display().to_string(), "--shift", "-4e4", "--nrhs", "24", "--json"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend(["--threads".into(), layout.threads.to_string(), "--rss-trace".into(), trace.display().to_string()]);
    if ooc {
        args.extend(["--ooc".into(), std::env::temp_dir().display().to_string(), "--ooc-budget".into(), "0".into()]);
    }
    let mut runs = Vec::new();
    for _ in 0..reps {
        runs.push(run_femor(layout, &args)?);
    }
    let t = |k: &str| -> Vec<f64> { runs.iter().map(|r| r["times_s"][k].as_f64().unwrap_or(0.0)).collect() };
    let (an, _, _) = median_spread(&t("analysis"));
    let (fa, flo, fhi) = median_spread(&t("factor"));
    let (so, slo, shi) = median_spread(&t("solve"));
    let last = runs.pop().context("at least one run")?;
    let trace: Value = serde_json::from_str(&std::fs::read_to_string(trace)?)?;
    Ok(json!({"ranks": layout.ranks, "threads": layout.threads, "ooc": ooc, "analysis_s": an, "factor_s": fa,
        "factor_spread": [flo, fhi], "solve24_s": so, "solve24_spread": [slo, shi],
        "peak_rss_bytes": last["peak_rss_bytes"], "per_rank": last["per_rank"], "factor_bytes": last["factor_bytes"],
        "backward_error": last["backward_error"], "inertia": last["inertia"], "n": last["n"], "trace": trace["traces"]}))
}

/// The layout cell of a run's row, "ranks × threads", marked where this 2-core machine is
/// oversubscribed (more than two ranks).
fn layout_cell(run: &Value) -> String {
    let ranks = run["ranks"].as_u64().unwrap_or(0);
    format!("{ranks} × {}{}", run["threads"], if ranks > 2 { " (oversubscribed)" } else { "" })
}

fn max_u64(v: &Value) -> u64 {
    v.as_array().map(|a| a.iter().filter_map(|x| x.as_u64()).max().unwrap_or(0)).unwrap_or(0)
}

/// The memory-over-time chart: RSS of every rank against the run's normalized time.
fn memory_chart(title: &str, runs: &[&Value]) -> Chart {
    let mut series = Vec::new();
    for r in runs {
        let label = format!(
            "{} rank{}{}",
            r["ranks"],
            if r["ranks"].as_u64() == Some(1) { "" } else { "s" },
            if r["ooc"].as_bool() == Some(true) { ", out of core" } else { ", in core" }
        );
        for (q, t) in r["trace"].as_array().cloned().unwrap_or_default().iter().enumerate() {
            let s = t["samples"].as_array().cloned().unwrap_or_default();
            let end = s.last().and_then(|p| p[0].as_f64()).unwrap_or(1.0).max(1e-9);
            let points = s
                .iter()
                .map(|p| (p[0].as_f64().unwrap_or(0.0) / end, p[1].as_f64().unwrap_or(0.0) / (1u64 << 30) as f64))
                .collect();
            series.push(Series { name: format!("{label}, rank {q}"), points, markers: false });
        }
    }
    Chart {
        title: title.into(),
        x_label: "normalized time".into(),
        y_label: "RSS per rank (GiB)".into(),
        log_x: false,
        log_y: false,
        series,
    }
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    let layouts = [
        Layout { ranks: 1, threads: 2 },
        Layout { ranks: 1, threads: 1 },
        Layout { ranks: 2, threads: 1 },
        Layout { ranks: 4, threads: 1 },
    ];
    let tdir = std::env::temp_dir().join("femor-bench-scaling");
    let mut figures = Vec::new();
    let mut md = String::from(
        "The distributed multifrontal solver (`femor factor`, A = K + 4·10⁴ M, SPD, 24 right-hand sides, refined) on 1, 2 and 4 ranks, in core and out of core (every panel on disk, budget 0), each run its own process; 4 ranks on this 2-core machine are **oversubscribed** (two ranks per core). Times are medians of the repetitions (spread in parentheses); peak RSS is the largest rank's. *Predicted* is `femor plan`'s peak for the largest rank, from the analysis alone; *error* is the largest |measured/predicted − 1| over the ranks.\n",
    );
    let models_done = models(quick)?;
    for (name, model) in models_done.clone() {
        let mut runs = Vec::new();
        for (i, &l) in layouts.iter().enumerate() {
            for ooc in [false, true] {
                let trace = tdir.join(format!("trace-{i}-{ooc}.json"));
                eprintln!("femor bench scaling: {name}: {}{}", l.label(), if ooc { ", out of core" } else { "" });
                runs.push(factor_runs(&model, l, ooc, reps, &trace)?);
            }
        }
        let plan = run_femor(
            Layout { ranks: 1, threads: 2 },
            &[
                "plan".into(),
                model.display().to_string(),
                "--ranks".into(),
                "1,2,4,8,16,32,64,128,192".into(),
                "--ooc".into(),
                "--json".into(),
            ],
        )?;
        let predicted = |ranks: u64, ooc: bool| -> Option<&Value> {
            plan["prediction"].as_array()?.iter().find(|r| r["ranks"].as_u64() == Some(ranks) && r["ooc"].as_bool() == Some(ooc))
        };
        let base = runs[0].clone();
        let base_peak = max_u64(&base["peak_rss_bytes"]) as f64;
        let base_time = base["factor_s"].as_f64().unwrap_or(0.0) + base["solve24_s"].as_f64().unwrap_or(0.0);
        md.push_str(&format!("\n### {name}, n = {}\n\n", base["n"]));
        md.push_str("| layout | store | analysis (s) | factor (s) | 24-RHS solve (s) | factor + solve vs 1 × 2 in core | peak RSS (largest rank) | vs 1 × 2 in core | predicted | error | backward error |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        for r in &runs {
            let ranks = r["ranks"].as_u64().unwrap_or(1);
            let ooc = r["ooc"].as_bool().unwrap_or(false);
            let peak = max_u64(&r["peak_rss_bytes"]);
            let pred = predicted(ranks, ooc);
            let pred_peak = pred.and_then(|p| p["max_peak_rss_bytes"].as_u64()).unwrap_or(0);
            let err = pred
                .and_then(|p| p["per_rank"].as_array())
                .map(|pr| {
                    pr.iter()
                        .zip(r["peak_rss_bytes"].as_array().cloned().unwrap_or_default())
                        .map(|(p, m)| (m.as_f64().unwrap_or(0.0) / p["peak_bytes"].as_f64().unwrap_or(1.0) - 1.0).abs())
                        .fold(0.0, f64::max)
                })
                .unwrap_or(f64::NAN);
            let total = r["factor_s"].as_f64().unwrap_or(0.0) + r["solve24_s"].as_f64().unwrap_or(0.0);
            md.push_str(&format!(
                "| {} | {} | {:.2} | {:.2} ({:.2}–{:.2}) | {:.2} | {:.2} | {} | {:.2} | {} | {:.0} % | {:.1e} |\n",
                layout_cell(r),
                if ooc { "out of core" } else { "in core" },
                r["analysis_s"].as_f64().unwrap_or(0.0),
                r["factor_s"].as_f64().unwrap_or(0.0),
                r["factor_spread"][0].as_f64().unwrap_or(0.0),
                r["factor_spread"][1].as_f64().unwrap_or(0.0),
                r["solve24_s"].as_f64().unwrap_or(0.0),
                total / base_time.max(1e-9),
                fmt_bytes(peak),
                peak as f64 / base_peak.max(1.0),
                fmt_bytes(pred_peak),
                100.0 * err,
                r["backward_error"].as_f64().unwrap_or(0.0),
            ));
        }
        md.push_str("\nPredicted by `femor plan` (a **prediction** from the analysis and the mapping, no delayed pivots; not measured):\n\n| ranks | store | factor (total) | factor per rank (largest) | peak RSS per rank (largest) | flop balance (mean/max) |\n|---:|---|---:|---:|---:|---:|\n");
        for p in plan["prediction"].as_array().cloned().unwrap_or_default() {
            let per = p["per_rank"].as_array().cloned().unwrap_or_default();
            let fmax = per.iter().filter_map(|m| m["factor_bytes_in_core"].as_u64()).max().unwrap_or(0);
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.2} |\n",
                p["ranks"],
                if p["ooc"].as_bool() == Some(true) { "out of core" } else { "in core" },
                fmt_bytes(p["factor_bytes"].as_u64().unwrap_or(0)),
                fmt_bytes(fmax),
                fmt_bytes(p["max_peak_rss_bytes"].as_u64().unwrap_or(0)),
                p["flop_balance"].as_f64().unwrap_or(1.0)
            ));
        }
        let mut plan_small = plan.clone();
        if let Some(o) = plan_small.as_object_mut() {
            o.remove("model");
        }
        let runs_small: Vec<Value> = runs
            .iter()
            .map(|r| {
                let mut r = r.clone();
                r.as_object_mut().map(|o| o.remove("trace"));
                r
            })
            .collect();
        figures.push(json!({"model": name, "runs": runs_small, "plan": plan_small}));
        if figures.len() == 1 {
            let chart = memory_chart(
                &format!("femor factor, n = {}: RSS per rank over time", base["n"]),
                &[&runs[0], &runs[1], &runs[4], &runs[5]],
            );
            let mut strong = Vec::new();
            for (phase, key) in [("factor", "factor_s"), ("24-RHS solve", "solve24_s"), ("analysis", "analysis_s")] {
                let points = runs
                    .iter()
                    .filter(|r| r["ooc"].as_bool() == Some(false) && r["threads"].as_u64() == Some(1))
                    .map(|r| (r["ranks"].as_f64().unwrap_or(1.0), r[key].as_f64().unwrap_or(0.0)))
                    .collect();
                strong.push(Series { name: format!("{phase} (in core)"), points, markers: true });
            }
            let strong = Chart {
                title: format!("n = {}: 1 thread per rank (4 ranks on 2 cores)", base["n"]),
                x_label: "ranks".into(),
                y_label: "time (s)".into(),
                log_x: true,
                log_y: true,
                series: strong,
            };
            figures.push(json!({"memory_svg": chart.to_svg(), "strong_svg": strong.to_svg()}));
        }
    }
    // eigen on 1, 2 and 4 ranks (one run each: a minute apiece on the large model)
    let (name, model) = models_done.first().cloned().context("a model")?;
    let nev = if quick { 10 } else { 20 };
    md.push_str(&format!("\n### `femor eigen --nev {nev}` on {name} (one run per layout)\n\n| layout | total (s) | analysis | factor | solves | orthogonalization | completeness check | peak RSS (largest rank) | vs 1 × 2 |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"));
    let mut eig = Vec::new();
    for l in [layouts[0], layouts[2], layouts[3]] {
        eprintln!("femor bench scaling: eigen, {}", l.label());
        let v = run_femor(l, &["eigen".into(), model.display().to_string(), "--nev".into(), nev.to_string(), "--json".into()])?;
        eig.push(json!({"ranks": l.ranks, "threads": l.threads, "times_s": v["times_s"], "peak_rss_bytes": v["peak_rss_bytes"], "n_solves": v["n_solves"], "frequencies_hz": v["frequencies_hz"]}));
    }
    let p0 = max_u64(&eig[0]["peak_rss_bytes"]) as f64;
    for e in &eig {
        let t = |k: &str| e["times_s"][k].as_f64().unwrap_or(0.0);
        md.push_str(&format!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {:.2} |\n",
            layout_cell(e),
            t("total"),
            t("analysis"),
            t("factor"),
            t("solve"),
            t("orthogonalization"),
            t("check"),
            fmt_bytes(max_u64(&e["peak_rss_bytes"])),
            max_u64(&e["peak_rss_bytes"]) as f64 / p0.max(1.0)
        ));
    }
    figures.push(json!({"eigen": eig}));
    // the whole reduction (Craig–Bampton with its reference eigenfrequencies, the reduced
    // model written; no transfer function, whose full-model solves would dwarf the rest)
    let red = whole_reduction(&model, &name, [layouts[0], layouts[2], layouts[3]], quick, &mut md)?;
    figures.push(json!({"reduce": red}));
    md.push_str("\nMemory over time (first model): [SVG](scaling-memory.svg), strong scaling: [SVG](scaling-strong.svg).\n");
    let svgs = figures.iter().find(|f| f.get("memory_svg").is_some()).cloned().unwrap_or(Value::Null);
    let figures: Vec<Value> = figures.into_iter().filter(|f| f.get("memory_svg").is_none()).collect();
    Ok((json!({"models": figures, "memory_svg": svgs["memory_svg"], "strong_svg": svgs["strong_svg"]}), md))
}

/// `femor reduce` of a Craig–Bampton model (the model's "interface" set, n_i fixed-interface
/// modes) in each layout, one run each: its phases and peak RSS as a table in `md`.
fn whole_reduction(model: &Path, name: &str, layouts: [Layout; 3], quick: bool, md: &mut String) -> Result<Vec<Value>> {
    let n_i = if quick { 10 } else { 20 };
    let dir = std::env::temp_dir().join("femor-bench-scaling");
    let config = dir.join("reduce.toml");
    let out = dir.join("reduced.h5");
    let toml = format!(
        "model = {:?}\n[[methods]]\n  kind = \"craig-bampton\"\n  interface = \"interface\"\n  n = {n_i}\n[tfc]\n  enabled = false\n[output]\n  file = {:?}\n",
        model.display().to_string(),
        out.display().to_string()
    );
    std::fs::write(&config, toml).with_context(|| format!("writing {}", config.display()))?;
    md.push_str(&format!("\n### `femor reduce`: Craig–Bampton, 24 interface DOF, n_i = {n_i}, on {name} (one run per layout)\n\nThe whole job: read, analysis, every factorization, the fixed-interface and the reference eigenpairs, constraint modes, projection and the written model (no transfer function).\n\n| layout | total (s) | analysis | factorizations (count) | eigen | peak RSS (largest rank) | vs 1 × 2 | time vs 1 × 2 | max eigenfrequency error |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"));
    let mut runs = Vec::new();
    for l in layouts {
        eprintln!("femor bench scaling: reduce, {}", l.label());
        let v = run_femor(l, &["reduce".into(), config.display().to_string(), "--json".into()])?;
        let err = v["methods"][0]["max_frequency_error"].clone();
        runs.push(json!({"ranks": l.ranks, "threads": l.threads, "times_s": v["times_s"], "factorizations": v["factorizations"],
            "peak_rss_bytes": v["peak_rss_bytes"], "n": v["methods"][0]["n"], "max_frequency_error": err}));
    }
    let _ = std::fs::remove_file(&out);
    let p0 = max_u64(&runs[0]["peak_rss_bytes"]) as f64;
    let t0 = runs[0]["times_s"]["total"].as_f64().unwrap_or(0.0);
    for r in &runs {
        let t = |k: &str| r["times_s"][k].as_f64().unwrap_or(0.0);
        md.push_str(&format!(
            "| {} | {:.1} | {:.1} | {:.1} ({}) | {:.1} | {} | {:.2} | {:.2} | {:.1e} |\n",
            layout_cell(r),
            t("total"),
            t("analysis"),
            t("factorizations"),
            r["factorizations"],
            t("eigen"),
            fmt_bytes(max_u64(&r["peak_rss_bytes"])),
            max_u64(&r["peak_rss_bytes"]) as f64 / p0.max(1.0),
            t("total") / t0.max(1e-12),
            r["max_frequency_error"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    Ok(runs)
}
