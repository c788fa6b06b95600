//! Suite `eigen`: the published Krylov–Schur experiments on the largest shared model
//! (block-size table, basis-size sweep), and 40 lowest eigenpairs against SciPy `eigsh`
//! (ARPACK) and SLEPc Krylov–Schur timed by the peer scripts in the same run; in the full
//! run also `femor eigen` on the generated 420 k-DOF crankshaft ([`crate::eigen_large`]).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use femor_distmat::Comm;
use femor_eigen::{krylov_schur, nearest_eigenpairs, DriverOptions, KrylovSchurOptions, ShiftInvert, ShiftedMatrix};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};
use serde_json::{json, Value};

use crate::util;

fn shared_model(comm: &Comm) -> Result<Option<femor_io::FeModel>> {
    let Some(spec) = super::shared_model_spec(false) else {
        return Ok(None);
    };
    Ok(Some(femor_io::import::import_mtx(comm, &spec, &Default::default())?.0))
}

/// One Krylov–Schur run at the base shift: n_sol, n_r, seconds, worst true residual.
fn ks_run(
    comm: &Comm,
    m: &femor_io::FeModel,
    f: &femor_multifrontal::Factor,
    sigma: f64,
    o: &KrylovSchurOptions,
) -> Result<Value> {
    let mut op = ShiftInvert::new(&m.m, f, sigma);
    let t = Instant::now();
    let r = krylov_schur(comm, &mut op, &m.k, &m.m, o, None);
    let dt = util::secs(t);
    Ok(match r {
        Ok(s) => json!({"ok": true, "n_solves": s.stats.n_solves, "n_restarts": s.stats.n_restarts, "time_s": dt,
            "found": s.eigenvalues.len(), "unconverged": s.unconverged.len(),
            "max_residual": s.residuals.iter().cloned().fold(0.0, f64::max),
            "time_solve_s": s.stats.time_solve_s, "time_orthogonalization_s": s.stats.time_orthogonalization_s}),
        Err(e) => json!({"ok": false, "error": e.to_string(), "time_s": dt}),
    })
}

/// Runs a peer script, returns its JSON line (or why not).
pub(crate) fn peer(cmd: &str, args: &[&str]) -> Value {
    let out = Command::new(cmd)
        .args(args)
        .env("OMP_NUM_THREADS", "2")
        .env("OPENBLAS_NUM_THREADS", "2")
        .env("MKL_NUM_THREADS", "2")
        .env("PETSC_DIR", "/usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real")
        .env("SLEPC_DIR", "/usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real")
        // the Haswell pin some machines set costs the peers' OpenBLAS ≈ 15 % on AVX-512
        .env_remove("OPENBLAS_CORETYPE")
        .env_remove("OPENBLAS_L2_SIZE")
        .output();
    match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout)
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<Value>(l).ok())
            .unwrap_or_else(|| json!({"error": "no JSON output"})),
        Ok(o) => {
            json!({"error": format!("exit {}: {}", o.status, String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or(""))})
        }
        Err(e) => json!({"error": e.to_string()}),
    }
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    let comm = Comm::single();
    let (name, model, shared) = match (quick, shared_model(&comm)?) {
        (false, Some(m)) => ("crankshaft-s (shared, 32 817 DOF)".to_string(), m, true),
        _ => {
            let g = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 3000))?;
            (format!("generated hex20 bar ({} DOF)", g.n()), g, false)
        }
    };
    let sigma = femor_eigen::default_shift(&comm, &model.k, &model.m);
    let t = Instant::now();
    let a = ShiftedMatrix::new(&comm, &model.k, &model.m, sigma)?;
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default())?;
    let t_an = util::secs(t);
    let t = Instant::now();
    let f = a.factor(&comm, &analysis, &FactorOptions::default())?;
    let t_fac = util::secs(t);
    // block-size table: n_EV = 40, n_K = 80
    let blocks: &[usize] = if quick { &[1, 4] } else { &[1, 2, 4, 5, 8, 10, 16] };
    let mut bs = Vec::new();
    for &b in blocks {
        let o = KrylovSchurOptions { nev: 40, block_size: b, basis_size: Some(80 / b * b), ..Default::default() };
        let mut r = ks_run(&comm, &model, &f, sigma, &o)?;
        r["block_size"] = json!(b);
        r["num_blocks"] = json!(80 / b);
        bs.push(r);
    }
    // basis-size sweep: n_sol against n_K for n_EV ∈ {10, 20, 30, 40}
    let nevs: &[usize] = if quick { &[10] } else { &[10, 20, 30, 40] };
    let mut sweep = Vec::new();
    for &nev in nevs {
        let mut runs = Vec::new();
        for nk in [nev + 5, nev * 3 / 2, 2 * nev, 3 * nev] {
            let o = KrylovSchurOptions { nev, basis_size: Some(nk), ..Default::default() };
            let mut r = ks_run(&comm, &model, &f, sigma, &o)?;
            r["basis_size"] = json!(nk);
            runs.push(r);
        }
        sweep.push(json!({"nev": nev, "runs": runs}));
    }
    // run time against the number of eigenpairs, split by phase (the driver as a user runs
    // it: inertia-proven, planned windows beyond 48 pairs); the base factorization is shared
    let counts: &[usize] = if quick { &[10, 20] } else { &[10, 20, 40, 80, 160] };
    let mut by_nev = Vec::new();
    for &nev in counts {
        let mut a3 = ShiftedMatrix::new(&comm, &model.k, &model.m, sigma)?;
        let o = DriverOptions { ks: KrylovSchurOptions { nev, ..Default::default() }, ..Default::default() };
        let t = Instant::now();
        let r = nearest_eigenpairs(&comm, &model.k, &model.m, &analysis, &mut a3, &f, sigma, None, &o)?;
        let st = &r.solution.stats;
        by_nev.push(json!({"nev": nev, "time_s": util::secs(t), "n_solves": st.n_solves, "time_solve_s": st.time_solve_s,
            "time_orthogonalization_s": st.time_orthogonalization_s, "time_dense_s": st.time_dense_s,
            "time_residual_s": st.time_residual_s, "time_factor_and_check_s": r.time_check_s,
            "factorizations": a3.factorizations.get(), "windows": r.slices, "complete": r.completeness.map(|c| c.complete)}));
    }
    // 40 lowest modes, everything included (analysis, factor, Krylov–Schur, inertia check),
    // with the default block size and with n_BS = 4 (the fastest of the table above)
    // the same accuracy figure as the peers print: max relative error of modes 7–40
    // against CalculiX's own frequencies (it prints 8 significant digits)
    let ccx: Option<Vec<f64>> = std::fs::read_to_string(Path::new(super::SHARED_MODEL).join("reference_freqs_free.txt"))
        .ok()
        .filter(|_| shared)
        .map(|t| t.lines().filter(|l| !l.starts_with('#')).filter_map(|l| l.split_whitespace().nth(2)?.parse().ok()).collect());
    let freq_err = |lam: &[f64]| -> Option<f64> {
        let r = ccx.as_ref()?;
        (6..40.min(r.len()).min(lam.len()))
            .map(|j| (femor_mor::reduced::hz(lam[j]) - r[j]).abs() / r[j])
            .fold(None, |a: Option<f64>, e| Some(a.map_or(e, |a| a.max(e))))
    };
    // (time, time with the check, complete, n_sol, frequency error vs CalculiX) per repetition
    type Run = (f64, f64, bool, usize, Option<f64>);
    let lowest40 = |block_size: usize| -> Result<Vec<Run>> {
        let mut totals = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let mut a2 = ShiftedMatrix::new(&comm, &model.k, &model.m, sigma)?;
            let an2 = Analysis::new(&comm, &a2.a, &AnalysisOptions::default())?;
            let f2 = a2.factor(&comm, &an2, &FactorOptions::default())?;
            let ks = KrylovSchurOptions { nev: 40, block_size, ..Default::default() };
            let o = DriverOptions { ks, check: false, ..Default::default() };
            let r = nearest_eigenpairs(&comm, &model.k, &model.m, &an2, &mut a2, &f2, sigma, None, &o)?;
            let without_check = util::secs(t);
            let t2 = Instant::now();
            let hi = 0.5 * (r.solution.eigenvalues[39] + r.solution.next_estimate.unwrap_or(r.solution.eigenvalues[39] * 1.01));
            let c = femor_eigen::check_completeness(
                &comm,
                &mut a2,
                &model.k,
                &model.m,
                &an2,
                &FactorOptions::default(),
                &r.solution.eigenvalues,
                sigma,
                Some(f2.inertia().negative),
                hi,
            )?;
            totals.push((
                without_check,
                without_check + util::secs(t2),
                c.complete,
                r.solution.stats.n_solves,
                freq_err(&r.solution.eigenvalues),
            ));
        }
        Ok(totals)
    };
    let totals = lowest40(1)?;
    let (med, lo, hi) = util::median_spread(&totals.iter().map(|t| t.0).collect::<Vec<_>>());
    let (medc, _, _) = util::median_spread(&totals.iter().map(|t| t.1).collect::<Vec<_>>());
    let totals4 = lowest40(4)?;
    let (med4, lo4, hi4) = util::median_spread(&totals4.iter().map(|t| t.0).collect::<Vec<_>>());
    let (medc4, _, _) = util::median_spread(&totals4.iter().map(|t| t.1).collect::<Vec<_>>());
    // the peers, same machine, same run
    let mut peers = json!({});
    if shared && !quick {
        let dir = std::env::temp_dir().join("femor-bench-crankshaft-s");
        if !dir.join("bench/K.csc").is_file() {
            std::fs::create_dir_all(&dir)?;
            for f in ["K.mtx.gz", "M.mtx.gz", "reference_freqs_free.txt"] {
                std::fs::copy(Path::new(super::SHARED_MODEL).join(f), dir.join(f)).with_context(|| format!("copying {f}"))?;
            }
            // the peers' inputs: without them (no SciPy here) the peers are reported as not run
            let out = Command::new("python3").arg("../shared/peers/prep.py").arg(&dir).output();
            if let Some(why) = match &out {
                Ok(o) if o.status.success() => None,
                Ok(o) => Some(format!("prep.py: {}", String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("failed"))),
                Err(e) => Some(format!("prep.py: {e}")),
            } {
                for k in ["scipy_eigsh_superlu", "scipy_eigsh_cholmod", "slepc_mumps", "slepc_cholmod"] {
                    peers[k] = json!({ "error": why });
                }
            }
        }
        if peers.as_object().is_some_and(|o| o.is_empty()) {
            let d = dir.display().to_string();
            peers["scipy_eigsh_superlu"] = peer("python3", &["../shared/peers/py_peers.py", "eigsh", &d, "splu"]);
            peers["scipy_eigsh_cholmod"] = peer("python3", &["../shared/peers/py_peers.py", "eigsh", &d, "cholmod"]);
            peers["slepc_mumps"] = peer("/usr/bin/python3", &["../shared/peers/slepc_eig.py", &d, "mumps"]);
            peers["slepc_cholmod"] = peer("/usr/bin/python3", &["../shared/peers/slepc_eig.py", &d, "cholmod"]);
        }
    }
    let mut v = json!({"model": name, "n": model.n(), "shift": sigma, "threads": rayon::current_num_threads(),
        "analysis_s": t_an, "factor_s": t_fac, "block_sizes": bs, "basis_sweep": sweep, "by_nev": by_nev,
        "lowest40": {"median_s": med, "spread": [lo, hi], "with_check_median_s": medc, "complete": totals.iter().all(|t| t.2),
                     "n_solves": totals[0].3, "max_rel_freq_err_vs_ccx_elastic_7_40": totals[0].4},
        "lowest40_block4": {"median_s": med4, "spread": [lo4, hi4], "with_check_median_s": medc4, "complete": totals4.iter().all(|t| t.2),
                     "n_solves": totals4[0].3, "max_rel_freq_err_vs_ccx_elastic_7_40": totals4[0].4},
        "peers": peers, "peak_rss_bytes": util::peak_rss_bytes()});
    // report
    let mut md = format!(
        "Block Krylov–Schur on {name}, shift-invert at σ = {sigma:.3e} (the default, −1e-6·‖K‖₁/‖M‖₁), τ = 1e-8 on the true residual ‖Kφ − λMφ‖/(|λ|‖Mφ‖ + ‖Kφ‖), 1 rank × {} threads; analysis {t_an:.3} s, factorization {t_fac:.3} s (not in the times below). Convergence is tested after every block, so a run stops as soon as n_EV pairs pass (n_sol can be below n_K).\n\n",
        rayon::current_num_threads()
    );
    md.push_str("**Block size** (n_EV = 40, n_K = 80):\n\n| n_BS | n_B | n_r | n_sol | time (s) | solves (s) | orthogonalization (s) | worst residual |\n|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in &bs {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {} |\n",
            r["block_size"],
            r["num_blocks"],
            r["n_restarts"],
            r["n_solves"],
            r["time_s"].as_f64().unwrap_or(0.0),
            r["time_solve_s"].as_f64().unwrap_or(0.0),
            r["time_orthogonalization_s"].as_f64().unwrap_or(0.0),
            r["max_residual"].as_f64().map(|x| format!("{x:.1e}")).unwrap_or_else(|| r["error"].to_string())
        ));
    }
    md.push_str("\n**Basis size** (n_BS = 1): n_sol and restarts n_r for n_K = n_EV + 5, 1.5·n_EV, 2·n_EV, 3·n_EV (published optimum: n_K = 25, 42, 64, 73 for n_EV = 10, 20, 30, 40):\n\n| n_EV | n_K → n_sol / n_r / time (s) |\n|---:|---|\n");
    for s in &sweep {
        let cells: Vec<String> = s["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                if r["ok"].as_bool() == Some(true) {
                    format!(
                        "{} → {} / {} / {:.2}",
                        r["basis_size"],
                        r["n_solves"],
                        r["n_restarts"],
                        r["time_s"].as_f64().unwrap_or(0.0)
                    )
                } else {
                    format!("{} → failed", r["basis_size"])
                }
            })
            .collect();
        md.push_str(&format!("| {} | {} |\n", s["nev"], cells.join("; ")));
    }
    md.push_str("\n**Run time against n_EV** (n_BS = 1, n_K = 3·n_EV, the driver with its inertia proof; more than 48 pairs come from planned windows; the base factorization is shared and not counted; factorizations = the driver's own: inertia counts and one per window):\n\n| n_EV | time (s) | solves (s) | orthogonalization (s) | dense (s) | residuals (s) | inertia counts (s) | factorizations | windows | n_sol | complete |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n");
    for r in &by_nev {
        let g = |k: &str| r[k].as_f64().unwrap_or(0.0);
        md.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} | {:.2} | {} | {} | {} | {} |\n",
            r["nev"],
            g("time_s"),
            g("time_solve_s"),
            g("time_orthogonalization_s"),
            g("time_dense_s"),
            g("time_residual_s"),
            g("time_factor_and_check_s"),
            r["factorizations"],
            r["windows"],
            r["n_solves"],
            r["complete"]
        ));
    }
    md.push_str(&format!(
        "\n**40 lowest eigenpairs, everything included** (analysis, factorization, Krylov–Schur n_BS = 1, n_K = 120): median {med:.2} s ({lo:.2}–{hi:.2}) over {reps}, n_sol = {}; with the inertia completeness check (one more factorization) {medc:.2} s, complete: {}.\n",
        totals[0].3,
        totals.iter().all(|t| t.2)
    ));
    md.push_str(&format!(
        "With n_BS = 4 (n_K = 120): median {med4:.2} s ({lo4:.2}–{hi4:.2}), n_sol = {}; with the check {medc4:.2} s, complete: {}.\n",
        totals4[0].3,
        totals4.iter().all(|t| t.2)
    ));
    if let (Some(e1), Some(e4)) = (totals[0].4, totals4[0].4) {
        md.push_str(&format!(
            "femor's accuracy figure (as the peers'): max relative frequency error of modes 7–40 vs CalculiX {e1:.1e} (n_BS = 1), {e4:.1e} (n_BS = 4).\n"
        ));
    }
    if let Some(obj) = peers.as_object().filter(|o| !o.is_empty()) {
        md.push_str("\n| peer (same run, 2 threads) | 40 modes (s) | femor / peer (n_BS = 1, no check) | with check | n_BS = 4, no check | with check | peer's own accuracy figure | note |\n|---|---:|---:|---:|---:|---:|---|---|\n");
        for (k, p) in obj {
            match p["eig40_s"].as_f64() {
                Some(t) => md.push_str(&format!(
                    "| {k} | {t:.2} | {:.2} | {:.2} | {:.2} | {:.2} | max freq. error vs CalculiX (7–40) {:.1e} | tol {} |\n",
                    med / t,
                    medc / t,
                    med4 / t,
                    medc4 / t,
                    p["max_rel_freq_err_vs_ccx_elastic_7_40"].as_f64().unwrap_or(f64::NAN),
                    p["tol"]
                )),
                None => {
                    md.push_str(&format!("| {k} | – | – | – | – | – | – | not run: {} |\n", p["error"].as_str().unwrap_or("?")))
                }
            }
        }
        md.push_str("\n(The peers do the same work as femor without the check: analysis, factorization, Krylov–Schur; they do not prove completeness. Peers run after femor in the same process tree.)\n");
    }
    // `femor eigen` in its own process beside the peers, then the large model (not in the
    // quick run: minutes)
    if shared && !quick {
        let (sv, smd) = crate::eigen_peers::shared(reps)?;
        v["shared_side_by_side"] = sv;
        md.push_str(&smd);
    }
    if !quick {
        let (lv, lmd) = crate::eigen_large::drive(reps)?;
        v["large"] = lv;
        md.push_str(&lmd);
    }
    Ok((v, md))
}
