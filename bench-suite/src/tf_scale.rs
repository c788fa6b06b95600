//! Suite `reduce`, large part: `femor tfc` as a user runs it on the generated ≥ 400 k-DOF
//! crankshaft with many inputs and outputs: p = q = 156 and p = q = 24 point forces and
//! sensors at 50 frequencies (the p columns solved as one block per factorization), and
//! the damped transfer function against the undamped one at a few points. Each run in its
//! own process: wall time, time per point and peak RSS.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use femor_distmat::Comm;
use serde_json::{json, Value};

use super::femor_command;
use crate::eigen_large::{model_file, DOFS, LAYOUT};

/// Input and output counts compared.
const SIZES: [usize; 2] = [24, 156];
/// Points of the undamped runs, and of the damped comparison.
const POINTS: usize = 50;
const DAMPED_POINTS: usize = 4;

/// `count` (node, direction) pairs spread over the model's translational DOF, starting at
/// offset `phase` of the stride (inputs and outputs get different DOF).
fn spread(model: &femor_io::FeModel, count: usize, phase: usize) -> Vec<(u64, u8)> {
    let stride = (model.n() / count).max(1);
    (0..count)
        .map(|k| (k * stride + phase * stride / 2).min(model.n() - 1))
        .map(|g| (model.dofs.node[g], model.dofs.dir[g]))
        .collect()
}

/// A force pattern or sensor table: one unit entry per column.
fn write_pattern(path: &Path, entries: &[(u64, u8)]) -> Result<()> {
    let mut s = String::from("node,direction,value,column\n");
    for (c, (node, dir)) in entries.iter().enumerate() {
        writeln!(s, "{node},{dir},1.0,{}", c + 1)?;
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// The model with inputs B24, B156 and outputs C24, C156 (generated once).
fn model_with_loads(dir: &Path) -> Result<PathBuf> {
    let path = std::env::temp_dir().join(format!("femor-bench-crankshaft-{DOFS}-loads.h5"));
    if path.is_file() {
        return Ok(path);
    }
    let base = model_file()?;
    let model = femor_io::h5store::read_model(&Comm::single(), &base)?;
    let mut args: Vec<String> = vec!["generate".into(), "--shape".into(), "crankshaft".into(), "--dofs".into(), DOFS.to_string()];
    for &p in &SIZES {
        let (b, c) = (dir.join(format!("b{p}.csv")), dir.join(format!("c{p}.csv")));
        write_pattern(&b, &spread(&model, p, 0))?;
        write_pattern(&c, &spread(&model, p, 1))?;
        args.extend(["--input".into(), format!("B{p}={}", b.display()), "--output".into(), format!("C{p}={}", c.display())]);
    }
    drop(model);
    let part = std::env::temp_dir().join(format!("femor-bench-crankshaft-{DOFS}-loads.part.h5"));
    let st = femor_command(LAYOUT)?.args(&args).arg("-o").arg(&part).status().context("starting femor generate")?;
    anyhow::ensure!(st.success(), "femor generate failed: {st}");
    std::fs::rename(&part, &path)?;
    Ok(path)
}

/// One femor process with `--json`; its JSON with the wall time added.
fn femor_json(args: &[String]) -> Result<Value> {
    let t = Instant::now();
    let out = femor_command(LAYOUT)?.args(args).arg("--json").output().context("starting femor")?;
    let wall = t.elapsed().as_secs_f64();
    anyhow::ensure!(out.status.success(), "femor {} failed: {}\n{}", args[0], out.status, String::from_utf8_lossy(&out.stderr));
    let mut v: Value = serde_json::from_slice(&out.stdout).context("parsing femor's JSON")?;
    v["wall_s"] = json!(wall);
    Ok(v)
}

fn peak_gib(v: &Value) -> f64 {
    v["peak_rss_bytes"].as_array().and_then(|p| p.iter().filter_map(Value::as_f64).reduce(f64::max)).unwrap_or(f64::NAN)
        / (1u64 << 30) as f64
}

/// The runs, their JSON and a markdown table.
pub fn drive() -> Result<(Value, String)> {
    let dir = std::env::temp_dir().join(format!("femor-bench-tf-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let model = model_with_loads(&dir)?;
    let m = model.display().to_string();
    let mut runs = Vec::new();
    for &p in &SIZES {
        // a small reduced model for these inputs and outputs (one moment at one point)
        let cfg = dir.join(format!("r{p}.toml"));
        let res = dir.join(format!("r{p}.h5"));
        std::fs::write(
            &cfg,
            format!("model = \"{m}\"\n[[methods]]\nkind = \"moment-matching\"\ninputs = \"B24\"\nfrequencies_hz = [500.0]\nmoments = [1]\n[tfc]\nenabled = false\nreference_modes = 0\ninputs = \"B{p}\"\noutputs = \"C{p}\"\n[output]\nfile = \"{}\"\n", res.display()),
        )?;
        femor_json(&["reduce".into(), cfg.display().to_string()])?;
        let tf = |extra: &[&str]| -> Result<Value> {
            let mut a: Vec<String> = ["tfc", &m, &res.display().to_string(), "--f-min", "10", "--f-max", "2000"]
                .iter()
                .map(|s| s.to_string())
                .collect();
            a.extend(extra.iter().map(|s| s.to_string()));
            femor_json(&a)
        };
        let mut v = tf(&["--points", &POINTS.to_string()])?;
        v["p"] = json!(p);
        v["damped"] = json!(false);
        runs.push(v);
        if p == SIZES[0] {
            for rayleigh in [None, Some("5.0,2e-6")] {
                let mut extra = vec!["--points".to_string(), DAMPED_POINTS.to_string()];
                if let Some(r) = rayleigh {
                    extra.extend(["--rayleigh".into(), r.into()]);
                }
                let mut v = tf(&extra.iter().map(|s| s.as_str()).collect::<Vec<_>>())?;
                v["p"] = json!(p);
                v["damped"] = json!(rayleigh.is_some());
                runs.push(v);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let mut md = format!(
        "\n**`femor tfc` with many inputs and outputs** on the generated crankshaft ({DOFS} DOF target, {}; each run its own process; band 10–2000 Hz; B: p unit point forces, C: q unit point sensors at other DOF; the p columns are solved as one block per factorization):\n\n| p = q | damped | points | full TF (s) | per point (s) | factorizations | wall (s) | peak RSS |\n|---:|---|---:|---:|---:|---:|---:|---:|\n",
        LAYOUT.label()
    );
    for r in &runs {
        let t = |k: &str| r["times_s"][k].as_f64().unwrap_or(f64::NAN);
        writeln!(
            md,
            "| {} | {} | {} | {:.1} | {:.2} | {} | {:.1} | {:.2} GiB |",
            r["p"],
            if r["damped"].as_bool() == Some(true) { "Rayleigh α = 5, β = 2e-6" } else { "no" },
            r["points"],
            t("full"),
            t("per_point"),
            r["factorizations"],
            r["wall_s"].as_f64().unwrap_or(f64::NAN),
            peak_gib(r)
        )?;
    }
    let per = |p: usize, damped: bool, pts: usize| {
        runs.iter()
            .find(|r| r["p"] == json!(p) && r["damped"] == json!(damped) && r["points"] == json!(pts))
            .and_then(|r| r["times_s"]["per_point"].as_f64())
            .unwrap_or(f64::NAN)
    };
    let growth = per(156, false, POINTS) / per(24, false, POINTS);
    let damped_cost = per(24, true, DAMPED_POINTS) / per(24, false, DAMPED_POINTS);
    writeln!(md, "\nTime per point, p = q = 156 against 24: {growth:.2}×. Damped against undamped (p = 24, {DAMPED_POINTS} points each): {damped_cost:.2}× per point.")?;
    Ok((json!({"runs": runs, "per_point_156_over_24": growth, "damped_over_undamped": damped_cost}), md))
}
