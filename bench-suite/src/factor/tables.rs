//! The markdown tables of the factor suite.

use serde_json::Value;

use super::peers::peer_median;

/// "median % (min–max)" of the repetitions' rates over the GEMM timed right before each, or
/// "—" in results written before it was measured.
pub(super) fn paired_cell(r: &Value) -> String {
    match (r["of_gemm_paired"].as_f64(), r["of_gemm_paired_spread"][0].as_f64(), r["of_gemm_paired_spread"][1].as_f64()) {
        (Some(m), Some(lo), Some(hi)) => format!("{:.0} % ({:.0}–{:.0})", 100.0 * m, 100.0 * lo, 100.0 * hi),
        _ => "—".into(),
    }
}

/// Each model's [`shape_bound`](super::shape_bound) beside the GEMM rate and femor's rate.
pub(super) fn shape_bound_table(v: &Value, gemm: f64, md: &mut String) {
    let models: Vec<&Value> =
        v["models"].as_array().map(|m| m.iter().filter(|m| m["shape_bound"]["gflops"].is_f64()).collect()).unwrap_or_default();
    if models.is_empty() {
        return;
    }
    md.push_str("\nThe rate this assembly tree allows here: every front's flops at faer's best GEMM rate for the front's shape (m rows, k fully summed columns: an m × k by k × m product, timed on both threads as one GEMM and as one sequential GEMM per thread side by side, the faster counted), with assembly, pivoting and copies free and the threads never idle. *femor / bound* is femor's numeric rate above over this one.\n\n| model | bound GFLOP/s | bound / GEMM | flops in fronts ≤ 1000 rows | femor / bound: SPD | indefinite | shape buckets (timed in) |\n|---|---:|---:|---:|---:|---:|---:|\n");
    for m in models {
        let b = &m["shape_bound"];
        let bg = b["gflops"].as_f64().unwrap_or(f64::NAN);
        let pct = |x: f64| format!("{:.0} %", 100.0 * x);
        let of = |key: &str| m[key]["gflops"].as_f64().map(|g| pct(g / bg)).unwrap_or_else(|| "—".into());
        md.push_str(&format!(
            "| {} | {bg:.1} | {} | {} | {} | {} | {} ({:.1} s) |\n",
            m["model"].as_str().unwrap_or(""),
            pct(bg / gemm),
            pct(b["flop_share_fronts_le_1000_rows"].as_f64().unwrap_or(f64::NAN)),
            of("spd"),
            of("indefinite"),
            b["buckets"],
            b["measured_in_s"].as_f64().unwrap_or(f64::NAN)
        ));
    }
}

/// Each model's [`amalgamation_sweep`](super::amalgamation_sweep), against the default setting and MUMPS's entries.
pub(super) fn amalgamation_table(v: &Value, gemm: f64, md: &mut String) {
    let models: Vec<&Value> =
        v["models"].as_array().map(|m| m.iter().filter(|m| m["amalgamation"].is_array()).collect()).unwrap_or_default();
    if models.is_empty() {
        return;
    }
    md.push_str("\nRelaxed amalgamation, the indefinite case: each setting its own analysis (the same METIS ordering), its numeric factorizations interleaved with the other settings' in every round, medians. A child merges into its parent when the merged front has at most *always* columns, or at most *ncols*[q] columns with at most a fraction *zeros*[q] of explicit zeros (or at most a fifth of *zeros*[2] at any size). Flops and rates count the explicit zeros' flops too.\n\n| model | setting | always; ncols; zeros | fronts | factor entries | × default | × MUMPS | flops × default | factor (s) | × default | GFLOP/s | % of GEMM | predicted active memory |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for m in models {
        let rows = m["amalgamation"].as_array().map(Vec::as_slice).unwrap_or_default();
        let Some(def) = rows.iter().find(|r| r["setting"] == "default") else {
            continue;
        };
        let f = |r: &Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        let mumps = m["peers"]["mumps_indefinite"][0]["factor_entries"].as_f64();
        for r in rows {
            let list = |k: &str| {
                r[k].as_array().map(|a| a.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ")).unwrap_or_default()
            };
            md.push_str(&format!(
                "| {} | {} | {}; {}; {} | {} | {} | {:.2} | {} | {:.2} | {:.3} ({:.3}–{:.3}) | {:.2} | {:.1} | {:.0} % | {} |\n",
                m["model"].as_str().unwrap_or(""),
                r["setting"].as_str().unwrap_or(""),
                r["always"],
                list("ncols"),
                list("zeros"),
                r["fronts"],
                r["factor_entries"],
                f(r, "factor_entries") / f(def, "factor_entries"),
                mumps.map(|e| format!("{:.2}", f(r, "factor_entries") / e)).unwrap_or_else(|| "—".into()),
                f(r, "flops") / f(def, "flops"),
                f(r, "factor_s"),
                r["factor_spread"][0].as_f64().unwrap_or(f64::NAN),
                r["factor_spread"][1].as_f64().unwrap_or(f64::NAN),
                f(r, "factor_s") / f(def, "factor_s"),
                f(r, "gflops"),
                100.0 * f(r, "gflops") / gemm,
                crate::util::fmt_bytes(r["predicted_peak_active_bytes"].as_u64().unwrap_or(0)),
            ));
        }
    }
}

/// The peers beside femor on the same matrices and right-hand sides.
pub(super) fn peers_table(v: &Value, md: &mut String) {
    let models: Vec<&Value> =
        v["models"].as_array().map(|m| m.iter().filter(|m| m.get("peers").is_some()).collect()).unwrap_or_default();
    if models.is_empty() {
        return;
    }
    md.push_str("\nPeers on the same matrices and the same 24 right-hand sides (`../shared/peers/`, each its own process after femor's worker, 2 threads, METIS; MUMPS 5.5.1 sequential with METIS_NodeND on the uncompressed graph (its analysis column includes that call), femor METIS on the compressed one; medians of the repetitions). *femor / peer* compares femor's numeric factorization and solve above with the peer's; entries are the factor's stored entries (MUMPS INFOG(29), CHOLMOD nnz(L), PARDISO iparm(18)); the peer's peak RSS includes reading its input, and so does femor's: `femor factor` in its own process on the same model (reading K and M from HDF5, forming A, analysis, factorization, the 24-RHS solve and refinement).\n\n| model | case | peer | analysis (s) | factor (s) | 24-RHS solve (s) | femor / peer: factor | solve | factor entries | femor / peer: entries | peer peak RSS | femor peak RSS | femor / peer: peak | residual |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for m in models {
        for (case, key, peer, label) in [
            ("indefinite", "indefinite", "mumps_indefinite", "MUMPS LDLᵀ (SYM = 2)"),
            ("SPD", "spd", "mumps_spd", "MUMPS (SYM = 1)"),
            ("SPD", "spd", "cholmod_spd", "CHOLMOD LLᵀ"),
            ("indefinite", "indefinite", "pardiso_indefinite", "MKL PARDISO LDLᵀ"),
        ] {
            let runs = &m["peers"][peer];
            let f = &m[key];
            let Some((pf, pflo, pfhi)) = peer_median(runs, "factor_s") else {
                let err = m["peers"]["mumps_error"].as_str().or_else(|| runs[0]["error"].as_str()).unwrap_or("no result");
                md.push_str(&format!(
                    "| {} | {case} | {label} | — | — | — | — | — | — | — | — | — | — | {err} |\n",
                    m["model"].as_str().unwrap_or("")
                ));
                continue;
            };
            let med = |k: &str| peer_median(runs, k).map(|x| x.0).unwrap_or(f64::NAN);
            // MUMPS reports the METIS call apart from its own analysis
            let analysis = med("analysis_s") + peer_median(runs, "metis_s").map(|x| x.0).unwrap_or(0.0);
            let entries = runs[0]["factor_entries"].as_f64().unwrap_or(f64::NAN);
            let fe = f["factor_entries"].as_f64().unwrap_or(f64::NAN);
            let femor_peak = m["femor_alone"][key]["peak_rss_bytes"][0].as_f64().map(|b| b / (1u64 << 30) as f64);
            md.push_str(&format!(
                "| {} | {case} | {label} | {:.3} | {:.3} ({:.3}–{:.3}) | {:.3} | {:.2} | {:.2} | {:.0} | {:.2} | {:.2} GiB | {} | {} | {:.1e} |\n",
                m["model"].as_str().unwrap_or(""),
                analysis,
                pf,
                pflo,
                pfhi,
                med("solve24_s"),
                f["femor_factor_s"].as_f64().unwrap_or(f64::NAN) / pf,
                f["femor_solve24_s"].as_f64().unwrap_or(f64::NAN) / med("solve24_s"),
                entries,
                fe / entries,
                med("rss_peak_GiB"),
                femor_peak.map(|g| format!("{g:.2} GiB")).unwrap_or_else(|| "—".into()),
                femor_peak.map(|g| format!("{:.2}", g / med("rss_peak_GiB"))).unwrap_or_else(|| "—".into()),
                med("residual")
            ));
        }
    }
}
