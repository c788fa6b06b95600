//! The null-pivot test against the peers: every stability case that femor's default
//! setting refuses or diagnoses is factored by MUMPS (LDLᵀ, SYM = 2) and MKL PARDISO
//! (Bunch–Kaufman) on the same matrix K − σM with the same right-hand sides, and by femor
//! under a sweep of null-pivot tolerances; each with its backward error and inertia
//! against the dense reference count.

use std::path::Path;

use femor_distmat::{Comm, DistCsr};
use femor_mor::Problem;
use femor_tests::stability::{run_case, CaseResult, HardCase, SuiteOptions};
use serde_json::{json, Value};

/// The null-pivot tolerances (relative to max|aᵢⱼ| of the equilibrated matrix) femor is run with.
pub const SWEEP: [f64; 4] = [1e-11, 1e-12, 1e-13, 1e-14];

/// Whether a default-setting result is worth the comparison: refused or diagnosed.
fn interesting(r: &CaseResult) -> bool {
    !r.ok || !r.diagnostics.is_empty()
}

/// The peers' inputs of a case in `dir/bench/`: A_ind = K − σM at the shift its run used,
/// the right-hand sides, and K and M themselves (K.csc, M.csc) for an independent check.
fn write_inputs(comm: &Comm, case: &HardCase, sigma: f64, dir: &Path) -> Result<(), String> {
    let p = Problem::new(comm, &case.model, case.fixed.as_deref()).map_err(|e| e.to_string())?;
    let (a, _) = DistCsr::linear_combination(comm, 1.0, &p.k, -sigma, &p.m).map_err(|e| e.to_string())?;
    let a = a.with_symmetric(true);
    let e = |e: anyhow::Error| e.to_string();
    crate::factor::peers::write_peer_inputs(dir, &a, &a, sigma, sigma).map_err(e)?;
    crate::factor::peers::write_lcsc(&dir.join("bench/K.csc"), &p.k).map_err(e)?;
    crate::factor::peers::write_lcsc(&dir.join("bench/M.csc"), &p.m).map_err(e)
}

/// One peer's verdict: backward error and negative pivots against the reference count.
fn peer_cell(v: &Value, neg_key: &str, expected: Option<usize>) -> String {
    if let Some(e) = v["error"].as_str() {
        return format!("error: {}", e.chars().take(60).collect::<String>());
    }
    let res = v["residual"].as_f64().unwrap_or(f64::NAN);
    let neg = v[neg_key].as_i64().map(|x| x.to_string()).unwrap_or("?".into());
    let ok = res <= 1e-14 && expected.map(|e| v[neg_key].as_i64() == Some(e as i64)).unwrap_or(false);
    format!("{} be {res:.1e}, ν {neg}", if ok { "meets," } else { "**fails**," })
}

/// LAPACK's counts and how far A is from singular.
fn dense_cell(v: &Value) -> String {
    if let Some(e) = v["error"].as_str() {
        return format!("error: {}", e.chars().take(60).collect::<String>());
    }
    let pencil = v["pencil_below_sigma"].as_i64().map(|x| x.to_string()).unwrap_or("—".into());
    format!("{pencil} / {}, {:.1e}", v["negative"], v["min_abs_eig_relative"].as_f64().unwrap_or(f64::NAN))
}

/// femor's verdict at one tolerance.
fn femor_cell(r: &CaseResult) -> String {
    let what = if r.ok && r.diagnostics.is_empty() {
        "meets".to_string()
    } else if r.ok {
        "diagnosed".to_string()
    } else {
        "**FAIL**".to_string()
    };
    match r.inertia_negative {
        Some(nu) => format!("{what}, be {:.1e}, ν {nu}", r.backward_error_after),
        None => what,
    }
}

/// Runs the comparison for the cases the default setting refused or diagnosed; the JSON and
/// the markdown section. `python` runs `../shared/peers/py_peers.py` (needs pypardiso).
pub fn compare(comm: &Comm, cases: &[HardCase], default: &[CaseResult], python: &str) -> (Value, String) {
    let work = std::env::temp_dir().join(format!("femor-stability-peers-{}", std::process::id()));
    let mumps = crate::factor::peers::mumps_driver(&std::env::temp_dir().join("femor-peers"));
    let mut rows = vec![];
    let mut md = format!(
        "### Null-pivot test against the peers\n\nEvery case the default setting refused or diagnosed, factored at the same σ with the same 24 right-hand sides by MUMPS 5.5.1 (LDLᵀ, SYM = 2, METIS, no null-pivot detection: ICNTL(24) = 0) and MKL PARDISO (pypardiso, Bunch–Kaufman, pivot perturbation 1e-8, no refinement), by LAPACK's dense eigensolvers (scipy: the pencil by Cholesky of M, and A itself; where min|λ(A)|/‖A‖ is below ε, A is singular to working precision and no normwise-stable method can certify its inertia), and by femor (delayed pivots, equilibration, ≤ 3 refinement steps) with its null-pivot tolerance swept over {}. A cell *meets* when the backward error is ≤ 1e-14 and the negative inertia ν equals the dense reference count.\n\n| case | σ | reference ν | LAPACK: eigh(K, M) ν / eigvalsh(A) ν, min\\|λ(A)\\|/‖A‖ | MUMPS | PARDISO | {} |\n|---|---:|---:|---|---|---|{}\n",
        SWEEP.iter().map(|t| format!("{t:.0e}")).collect::<Vec<_>>().join(", "),
        SWEEP.iter().map(|t| format!("femor {t:.0e}")).collect::<Vec<_>>().join(" | "),
        "---|".repeat(SWEEP.len())
    );
    for (case, r) in cases.iter().zip(default).filter(|(_, r)| interesting(r)) {
        let dir = work.join(&case.name);
        let expected = r.inertia_expected;
        let inputs = write_inputs(comm, case, r.sigma, &dir);
        let (mv, pv, dv) = match &inputs {
            Ok(()) => {
                let b = dir.join("bench");
                let s = |p: &Path| p.display().to_string();
                let mv = match &mumps {
                    Ok(exe) => crate::eigen::peer(&s(exe), &[&s(&b.join("A_ind.csc")), &s(&b.join("rhs24.bin")), "metisu", "2"]),
                    Err(e) => json!({"error": e.to_string()}),
                };
                let pv = crate::eigen::peer(python, &["../shared/peers/py_peers.py", "pardiso", &s(&dir)]);
                let dv = crate::eigen::peer(python, &["bench-suite/scripts/dense_inertia.py", &s(&dir)]);
                (mv, pv, dv)
            }
            Err(e) => (json!({"error": e}), json!({"error": e}), json!({"error": e})),
        };
        let sweep: Vec<CaseResult> = SWEEP
            .iter()
            .map(|&t| run_case(comm, case, &SuiteOptions { eigen: false, null_pivot_tol: t, ..Default::default() }))
            .collect();
        md.push_str(&format!(
            "| {} | {:.4e} | {} | {} | {} | {} | {} |\n",
            case.name,
            r.sigma,
            expected.map(|e| e.to_string()).unwrap_or("—".into()),
            dense_cell(&dv),
            peer_cell(&mv, "neg_pivots", expected),
            peer_cell(&pv, "neg_eigs", expected),
            sweep.iter().map(femor_cell).collect::<Vec<_>>().join(" | ")
        ));
        rows.push(json!({
            "case": case.name, "sigma": r.sigma, "reference_negative": expected, "lapack": dv, "mumps": mv, "pardiso": pv,
            "femor": SWEEP.iter().zip(&sweep).map(|(t, s)| json!({"null_pivot_tol": t, "ok": s.ok, "diagnostics": s.diagnostics,
                "verdict": s.verdict, "negative": s.inertia_negative, "backward_error": s.backward_error_after})).collect::<Vec<_>>(),
        }));
    }
    // FEMOR_KEEP_PEER_INPUTS=1 keeps them (to check a reference by other means)
    if std::env::var_os("FEMOR_KEEP_PEER_INPUTS").is_none() {
        let _ = std::fs::remove_dir_all(&work);
    }
    md.push('\n');
    (json!(rows), md)
}
