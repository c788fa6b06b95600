//! Suite `eigen`, large part: `femor eigen` as a user runs it (its own process, M's facts
//! from the model file, the automatic block size, the inertia proof) on the generated
//! ≥ 400 k-DOF crankshaft, at the default shift and at the user shifts of issue 38:
//! −(2π·1 Hz)² (the shift SLEPc and ARPACK users pass), 0 and −10⁻³·λ₇: phase table,
//! factor shift, solves and peak RSS per run. Then the peers on the same matrices, each in its
//! own process after femor's ([`crate::eigen_peers`]): SLEPc Krylov–Schur with CHOLMOD and
//! with MUMPS and SciPy `eigsh` with CHOLMOD for the 40 lowest pairs, and femor and SLEPc +
//! CHOLMOD for the 200 lowest.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::{json, Value};

use super::{femor_command, Layout};

/// DOF of the generated model.
pub const DOFS: usize = 420_000;

pub const LAYOUT: Layout = Layout { ranks: 1, threads: 2 };

/// The model file, generated once into the temporary directory (with M's facts).
pub fn model_file() -> Result<PathBuf> {
    let path = std::env::temp_dir().join(format!("femor-bench-crankshaft-{DOFS}.h5"));
    if !path.is_file() {
        let part = std::env::temp_dir().join(format!("femor-bench-crankshaft-{DOFS}.part.h5"));
        let st = femor_command(LAYOUT)?
            .args(["generate", "--shape", "crankshaft", "--dofs", &DOFS.to_string(), "-o"])
            .arg(&part)
            .status()
            .context("starting femor generate")?;
        anyhow::ensure!(st.success(), "femor generate failed: {st}");
        std::fs::rename(&part, &path).with_context(|| format!("renaming {}", part.display()))?;
    }
    Ok(path)
}

/// One `femor eigen --nev NEV` process; its JSON with the wall time added.
pub(crate) fn run(path: &std::path::Path, nev: usize, shift: Option<f64>) -> Result<Value> {
    let mut c = femor_command(LAYOUT)?;
    c.arg("eigen").arg(path).args(["--nev", &nev.to_string(), "--json"]);
    if let Some(s) = shift {
        c.arg(format!("--shift={s}"));
    }
    let t = Instant::now();
    let out = c.output().context("starting femor eigen")?;
    let wall = t.elapsed().as_secs_f64();
    anyhow::ensure!(out.status.success(), "femor eigen failed: {}\n{}", out.status, String::from_utf8_lossy(&out.stderr));
    let mut v: Value = serde_json::from_slice(&out.stdout).context("parsing the output of femor eigen")?;
    v["wall_s"] = json!(wall);
    v["shift_given"] = json!(shift);
    // the vectors' figures are long; the table needs the worst
    let worst = v["residuals"].as_array().map(|r| r.iter().filter_map(Value::as_f64).fold(0.0, f64::max));
    v["max_residual"] = json!(worst);
    if let Some(o) = v.as_object_mut() {
        o.remove("residuals");
        o.remove("eigenvalues");
        o.remove("completeness");
    }
    Ok(v)
}

/// `reps` runs at the default shift, then one each at −(2π·1 Hz)², 0 and −10⁻³·λ₇ (λ₇
/// from the first run): the JSON and a markdown table.
pub fn drive(reps: usize) -> Result<(Value, String)> {
    let path = model_file()?;
    let mut runs = Vec::new();
    for _ in 0..reps.max(1) {
        runs.push(run(&path, 40, None)?);
    }
    let f7 = runs[0]["frequencies_hz"][6].as_f64().context("the default run returned no 7th frequency")?;
    let lambda7 = (2.0 * std::f64::consts::PI * f7).powi(2);
    for user in [-(2.0 * std::f64::consts::PI).powi(2), 0.0, -1e-3 * lambda7] {
        runs.push(run(&path, 40, Some(user))?);
    }
    let mut md = format!(
        "\n**`femor eigen --nev 40` on the generated crankshaft** ({} DOF, {}; its own process each, one after the other, M's facts from the model file, automatic block size, inertia proof included):\n\n| shift | factor shift | wall (s) | total | analysis | factor | check | solves | orthogonalization | residuals | n_BS | n_sol | complete | worst residual | peak RSS |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|\n",
        runs[0]["n"],
        LAYOUT.label()
    );
    for r in &runs {
        let t = |k: &str| r["times_s"][k].as_f64().map_or("–".to_string(), |x| format!("{x:.1}"));
        let peak = r["peak_rss_bytes"].as_array().and_then(|p| p.iter().filter_map(Value::as_f64).reduce(f64::max));
        md.push_str(&format!(
            "| {} | {:.4e} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1e} | {} |\n",
            r["shift_given"].as_f64().map_or("default".to_string(), |s| format!("{s:.3}")),
            r["factor_shift"].as_f64().unwrap_or(f64::NAN),
            r["wall_s"].as_f64().unwrap_or(f64::NAN),
            t("total"),
            t("analysis"),
            t("factor"),
            t("check"),
            t("solve"),
            t("orthogonalization"),
            t("residuals"),
            r["block_size"],
            r["n_solves"],
            r["complete"],
            r["max_residual"].as_f64().unwrap_or(f64::NAN),
            peak.map_or("–".to_string(), |b| format!("{:.2} GiB", b / (1u64 << 30) as f64)),
        ));
    }
    let (peers, pmd) = crate::eigen_peers::side_by_side(&path, &runs, reps)?;
    md.push_str(&pmd);
    Ok((json!({"dofs_target": DOFS, "runs": runs, "peers": peers}), md))
}
