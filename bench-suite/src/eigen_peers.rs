//! Suite `eigen`, the peers beside `femor eigen` on one model file: SLEPc Krylov–Schur
//! (shift-invert, Cholesky by CHOLMOD or MUMPS, tol 1e-10) and SciPy `eigsh` (ARPACK) with
//! CHOLMOD, each in its own process after femor's, on the model's own K and M (written once
//! in the peers' lower-CSC format). The reference for the peers' frequencies is femor's own
//! run; femor's against a converged reference is the shared model's CalculiX table.
//!
//! Peers need Debian's `python3-slepc4py` (SLEPc and PETSc 3.18) under `/usr/bin/python3`, and
//! for `eigsh` a Python with SciPy and scikit-sparse (`FEMOR_PEER_PYTHON`, default `python3`);
//! see `../shared/peers/README.md`. A peer that cannot run is reported with its reason.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use femor_distmat::Comm;
use serde_json::{json, Value};

use crate::util;

/// SLEPc's target for the lowest pairs: −(2π·1 Hz)², as its users pass it.
pub fn slepc_shift() -> f64 {
    -(2.0 * std::f64::consts::PI).powi(2)
}

/// The peers' inputs for `model` (K.csc, M.csc, sigma.json under `DIR/bench`), written once
/// per model file; returns DIR.
fn inputs(model: &Path) -> Result<PathBuf> {
    let stem = model.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    let dir = std::env::temp_dir().join(format!("femor-bench-peers-{stem}"));
    let b = dir.join("bench");
    if !b.join("M.csc").is_file() {
        std::fs::create_dir_all(&b).with_context(|| format!("creating {}", b.display()))?;
        let m = femor_io::h5store::read_model(&Comm::single(), model)?;
        crate::factor::peers::write_lcsc(&b.join("K.csc"), &m.k)?;
        crate::factor::peers::write_lcsc(&b.join("M.csc"), &m.m)?;
        let info = json!({"n": m.n(), "sigma_pd": slepc_shift(), "sigma_ind": 0.0, "written_by": "femor bench eigen"});
        util::write_atomic(&b.join("sigma.json"), info.to_string().as_bytes())?;
    }
    Ok(dir)
}

/// femor's frequencies as the reference of the peers' (one per line, and in the CalculiX
/// table layout that `py_peers.py eigsh` reads); returns the one-per-line file.
fn reference(dir: &Path, tag: &str, freqs: &[f64]) -> Result<PathBuf> {
    let plain = dir.join(format!("femor_hz_{tag}.txt"));
    let lines: String = freqs.iter().map(|f| format!("{f:.17e}\n")).collect();
    util::write_atomic(&plain, lines.as_bytes())?;
    if tag == "40" {
        let mut t = String::from("# femor eigen (the reference of the peers' frequencies)\n# mode eigenvalue freq_Hz\n");
        for (j, f) in freqs.iter().enumerate() {
            t.push_str(&format!("{} {:.17e} {f:.17e}\n", j + 1, (2.0 * std::f64::consts::PI * f).powi(2)));
        }
        util::write_atomic(&dir.join("reference_freqs_free.txt"), t.as_bytes())?;
    }
    Ok(plain)
}

/// One SLEPc run of `bench-suite/scripts/slepc_nev.py` (its line is logged as it comes: a
/// later failure of the suite keeps it).
fn slepc(dir: &Path, solver: &str, nev: usize, reference: &Path) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slepc_nev.py");
    let b = dir.join("bench").display().to_string();
    let v = crate::eigen::peer(
        "/usr/bin/python3",
        &[
            &script.display().to_string(),
            &b,
            solver,
            &nev.to_string(),
            &slepc_shift().to_string(),
            "1e-10",
            &reference.display().to_string(),
        ],
    );
    eprintln!("femor bench eigen: peer SLEPc/{solver}, {nev} pairs: {v}");
    v
}

fn freqs(run: &Value) -> Result<Vec<f64>> {
    run["frequencies_hz"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .context("a femor eigen run without frequencies")
}

fn femor_peak_gib(r: &Value) -> Option<f64> {
    r["peak_rss_bytes"].as_array()?.iter().filter_map(Value::as_f64).reduce(f64::max).map(|b| b / (1u64 << 30) as f64)
}

/// The peers beside femor's default-shift runs of 40 pairs (`runs`, the first `reps` of
/// them), then femor and SLEPc + CHOLMOD for 200 pairs: the JSON and a markdown section.
pub fn side_by_side(model: &Path, runs: &[Value], reps: usize) -> Result<(Value, String)> {
    let reps = reps.max(1);
    let dir = match inputs(model) {
        Ok(d) => d,
        Err(e) => return Ok((json!({"error": format!("{e:#}")}), format!("\nPeers not run: {e:#}.\n"))),
    };
    let ref40 = reference(&dir, "40", &freqs(&runs[0])?)?;
    let mut p = json!({});
    p["slepc_cholmod"] = Value::Array((0..reps).map(|_| slepc(&dir, "cholmod", 40, &ref40)).collect());
    p["slepc_mumps"] = json!([slepc(&dir, "mumps", 40, &ref40)]);
    let python = std::env::var("FEMOR_PEER_PYTHON").unwrap_or_else(|_| "python3".into());
    let d = dir.display().to_string();
    p["eigsh_cholmod"] = json!([crate::eigen::peer(&python, &["../shared/peers/py_peers.py", "eigsh", &d, "cholmod"])]);
    eprintln!("femor bench eigen: peer eigsh/CHOLMOD: {}", p["eigsh_cholmod"][0]);
    // 200 pairs: femor's windows against SLEPc with nev = 200
    // (a failed femor run is a result of the table, not the end of the suite)
    let f200 = crate::eigen_large::run(model, 200, None).unwrap_or_else(|e| json!({"error": format!("{e:#}")}));
    let ref200 = match freqs(&f200) {
        Ok(f) => reference(&dir, "200", &f)?,
        Err(_) => PathBuf::new(),
    };
    p["slepc_cholmod_200"] = json!([slepc(&dir, "cholmod", 200, &ref200)]);

    // the table: femor's median of the default runs against each peer's median
    let totals: Vec<f64> = runs[..reps.min(runs.len())].iter().filter_map(|r| r["times_s"]["total"].as_f64()).collect();
    let reads: Vec<f64> = runs[..reps.min(runs.len())].iter().filter_map(|r| r["times_s"]["read"].as_f64()).collect();
    let (fmed, _, _) = util::median_spread(&totals);
    let (rmed, _, _) = if reads.is_empty() { (0.0, 0.0, 0.0) } else { util::median_spread(&reads) };
    let fpeak = runs.iter().take(reps).filter_map(femor_peak_gib).fold(0.0, f64::max);
    let peer_time = |r: &Value| r["eig_s"].as_f64().or_else(|| r["eig40_s"].as_f64());
    let mut md = format!(
        "\n**Side by side on the same model** (each in its own process, one after the other, 2 threads, OpenBLAS unpinned; peers tol 1e-10 at σ = −(2π·1 Hz)²; femor τ = 1e-8 on the true residual with the inertia proof and the mass check, its time without reading the file: median {:.2} s of {reps}, peak {fpeak:.2} GiB):\n\n| solver | pairs | runs | time (s) | femor / peer | peak RSS | femor / peer | accuracy |\n|---|---:|---:|---:|---:|---:|---:|---|\n",
        fmed - rmed
    );
    let f200t = f200["times_s"]["total"].as_f64().unwrap_or(f64::NAN) - f200["times_s"]["read"].as_f64().unwrap_or(0.0);
    if let Some(e) = f200["error"].as_str() {
        md.push_str(&format!("| femor eigen | 200 | 1 | – | – | – | – | failed: {} |\n", e.lines().last().unwrap_or(e)));
    } else {
        md.push_str(&format!(
            "| femor eigen (complete: {}) | 200 | 1 | {f200t:.2} | – | {:.2} GiB | – | worst true residual {:.1e}, n_sol {} |\n",
            f200["complete"],
            femor_peak_gib(&f200).unwrap_or(f64::NAN),
            f200["max_residual"].as_f64().unwrap_or(f64::NAN),
            f200["n_solves"]
        ));
    }
    for (key, pairs) in [("slepc_cholmod", 40), ("slepc_mumps", 40), ("eigsh_cholmod", 40), ("slepc_cholmod_200", 200)] {
        let rs: Vec<&Value> = p[key].as_array().map(|a| a.iter().collect()).unwrap_or_default();
        let ts: Vec<f64> = rs.iter().filter_map(|r| peer_time(r)).collect();
        if ts.is_empty() {
            let why = rs.first().and_then(|r| r["error"].as_str()).unwrap_or("no result");
            md.push_str(&format!("| {key} | {pairs} | {} | – | – | – | – | not run: {why} |\n", rs.len()));
            continue;
        }
        let (t, _, _) = util::median_spread(&ts);
        let peak = rs.iter().filter_map(|r| r["rss_peak_GiB"].as_f64()).fold(0.0, f64::max);
        let (ft, fp) = if pairs == 200 { (f200t, femor_peak_gib(&f200).unwrap_or(f64::NAN)) } else { (fmed - rmed, fpeak) };
        let acc = rs[0]["max_rel_freq_err_vs_femor_elastic"]
            .as_f64()
            .or_else(|| rs[0]["max_rel_freq_err_vs_ccx_elastic_7_40"].as_f64())
            .map_or("–".into(), |e| format!("elastic frequencies within {e:.1e} of femor's"));
        md.push_str(&format!(
            "| {} | {pairs} | {} | {t:.2} | {:.2} | {peak:.2} GiB | {:.2} | {acc} |\n",
            rs[0]["peer"].as_str().unwrap_or(key),
            ts.len(),
            ft / t,
            fp / peak
        ));
    }
    p["femor_200"] = f200;
    p["femor_median_s_without_read"] = json!(fmed - rmed);
    p["femor_peak_gib"] = json!(fpeak);
    Ok((p, md))
}

/// `femor eigen --nev 40` on the shared model as a user runs it (imported once to a model
/// file, so that M's facts come from the file), `reps` times, with the peers beside it.
pub fn shared(reps: usize) -> Result<(Value, String)> {
    let d = Path::new(crate::SHARED_MODEL);
    let h5 = std::env::temp_dir().join("femor-bench-crankshaft-s.h5");
    if !h5.is_file() {
        let part = std::env::temp_dir().join("femor-bench-crankshaft-s.part.h5");
        let st = crate::femor_command(crate::eigen_large::LAYOUT)?
            .arg("import")
            .arg("--k")
            .arg(d.join("K.mtx.gz"))
            .arg("--m")
            .arg(d.join("M.mtx.gz"))
            .arg("-o")
            .arg(&part)
            .status()
            .context("starting femor import")?;
        anyhow::ensure!(st.success(), "femor import of the shared model failed: {st}");
        std::fs::rename(&part, &h5).with_context(|| format!("renaming {}", part.display()))?;
    }
    let runs = (0..reps.max(1)).map(|_| crate::eigen_large::run(&h5, 40, None)).collect::<Result<Vec<_>>>()?;
    let (mut v, md) = side_by_side(&h5, &runs, reps)?;
    v["femor_runs"] = json!(runs);
    Ok((v, format!("\n**`femor eigen --nev 40` on the shared model**, its own process:\n{md}")))
}
