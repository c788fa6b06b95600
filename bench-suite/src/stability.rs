//! Suite `stability`: every hard case of `femor_tests::stability` under three solver
//! settings — the default (delayed pivots, symmetric equilibration), static pivoting with
//! refinement, and delayed pivots without equilibration — with the verdict, backward
//! errors, inertia and time of each; the eigensolver and the reductions under the first
//! two (the third changes only the pivot tests, which the factor-and-solve rows show).

use anyhow::Result;
use femor_distmat::Comm;
use femor_tests::stability::{calculix_case, hard_cases, run_case, CaseResult, CaseSize, SuiteOptions};
use serde_json::{json, Value};

pub fn drive(quick: bool, _reps: usize) -> Result<(Value, String)> {
    let comm = Comm::single();
    let size = if quick { CaseSize::Small } else { CaseSize::Full };
    let mut cases = hard_cases(&comm, size).map_err(anyhow::Error::msg)?;
    // the case from an independent FE code (its M is singular), when the shared models are here
    let shared = std::path::Path::new(super::SHARED_MODEL);
    let calculix = if shared.is_dir() {
        cases.push(calculix_case(&comm, shared).map_err(anyhow::Error::msg)?);
        "the shared CalculiX crankshaft (32 817 DOF, references: CalculiX's eigenvalues, faer's sparse LU, a null(M) basis by faer's sparse Cholesky)".to_string()
    } else {
        format!("not the shared CalculiX case ({} is missing)", super::SHARED_MODEL)
    };
    let settings = [
        ("delayed pivots + equilibration (default)", SuiteOptions::default()),
        ("static pivoting + refinement", SuiteOptions { static_pivoting: true, ..Default::default() }),
        ("delayed pivots, no equilibration", SuiteOptions { scaling: false, eigen: false, ..Default::default() }),
    ];
    let mut all: Vec<Vec<CaseResult>> = vec![];
    for (name, opts) in &settings {
        eprintln!("femor bench stability: {name}");
        all.push(cases.iter().map(|c| run_case(&comm, c, opts)).collect());
    }
    let mut md = format!(
        "{} hard cases: generated ones ({} DOF bars, hex20; references: dense shift-invert eigenvalues with Rayleigh-quotient refinement of the lowest, a dense LU solve, a dense null(M)) and {calculix}; 1 rank. Acceptance: backward error ≤ 1e-14 after ≤ 3 refinement steps, inertia equal to the reference count, eigen residuals ≤ τ = 1e-8, frequencies within 1e-6 of the reference, returned eigenvectors M-orthonormal to {:.0e} and (singular M) with components along null(M) ≤ τ and femor's null(M) dimension equal to the reference's — or an error naming the cause. Columns per setting: verdict, backward error before → after refinement (steps). A failure is *warned* when femor stopped with an error or printed a warning (static pivoting's replaced pivots, with their DOF), *silent* when it returned its numbers without a word.\n\n",
        cases.len(),
        if quick { "≈ 400–800" } else { "≈ 1 500–3 000" },
        femor_tests::stability::M_ORTHONORMALITY_TOL
    );
    md.push_str("| case | what | default: verdict | be (steps) | fwd error | inertia | eigen: res / freq err / ‖ΦᵀMΦ−I‖ | null(M): femor / ref, component | TF median: modal+static / CB / MM | static pivoting: verdict | be (steps) | no equilibration: verdict | be (steps) |\n|---|---|---|---|---:|---|---|---|---:|---|---|---|---|\n");
    let short = |r: &CaseResult| -> String {
        if r.ok {
            if r.diagnostics.is_empty() {
                "meets".into()
            } else {
                "diagnosed".into()
            }
        } else {
            let how = if r.warned { "FAIL, warned" } else { "FAIL" };
            format!("**{how}** ({})", r.verdict.trim_start_matches("FAIL: ").chars().take(90).collect::<String>())
        }
    };
    let be = |r: &CaseResult| {
        if r.inertia_negative.is_some() {
            format!("{:.1e} → {:.1e} ({})", r.backward_error_before, r.backward_error_after, r.refinement_steps)
        } else {
            "—".into()
        }
    };
    for (i, c) in cases.iter().enumerate() {
        let (d, s, n) = (&all[0][i], &all[1][i], &all[2][i]);
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            c.name,
            c.what,
            short(d),
            be(d),
            if d.inertia_negative.is_some() { format!("{:.1e}", d.forward_error) } else { "—".into() },
            d.inertia_negative.map(|x| format!("{x} / {}", d.inertia_expected.unwrap_or(0))).unwrap_or("—".into()),
            if d.eigen_pairs > 0 {
                format!("{:.1e} / {:.1e} / {:.1e}", d.eigen_max_residual, d.eigen_max_frequency_error, d.m_orthonormality_error)
            } else {
                "—".into()
            },
            match (d.mass_null_femor, d.mass_null_reference) {
                (Some(a), Some(b)) => format!("{a} / {b}, {:.1e}", d.infinite_component.unwrap_or(f64::NAN)),
                _ => "—".into(),
            },
            if d.reductions.is_empty() {
                "—".into()
            } else {
                d.reductions.iter().map(|x| format!("{:.1e}", x.1)).collect::<Vec<_>>().join(" / ")
            },
            short(s),
            be(s),
            short(n),
            be(n)
        ));
    }
    let tally = |rs: &[CaseResult]| {
        (
            rs.iter().filter(|r| r.ok && r.diagnostics.is_empty()).count(),
            rs.iter().filter(|r| r.ok && !r.diagnostics.is_empty()).count(),
            rs.iter().filter(|r| !r.ok && r.warned).count(),
            rs.iter().filter(|r| !r.ok && !r.warned).count(),
        )
    };
    md.push_str("\n| setting | meet the tolerance | stop with a clear diagnostic | fail, warned or stopped | fail, silent | factor + solve time, all cases (s) | max steps |\n|---|---:|---:|---:|---:|---:|---:|\n");
    for ((name, _), rs) in settings.iter().zip(&all) {
        let (m, d, fw, fs) = tally(rs);
        let t: f64 = rs.iter().map(|r| r.factor_solve_s).sum();
        md.push_str(&format!(
            "| {name} | {m} | {d} | {fw} | {fs} | {t:.2} | {} |\n",
            rs.iter().map(|r| r.refinement_steps).max().unwrap_or(0)
        ));
    }
    md.push_str("\nWhat femor said under the default setting (errors that stopped a step, then notes):\n\n");
    for r in &all[0] {
        let said: Vec<String> = r
            .diagnostics
            .iter()
            .map(|d| format!("stopped: {d}"))
            .chain(r.notes.iter().map(|n| format!("note: {n}")))
            .map(|t| if t.chars().count() > 320 { format!("{}…", t.chars().take(320).collect::<String>()) } else { t })
            .collect();
        if !said.is_empty() {
            md.push_str(&format!("- **{}**: {}\n", r.name, said.join(" — ").replace('|', "\\|")));
        }
    }
    md.push('\n');
    // the peers on what the default setting refused or diagnosed (python with pypardiso:
    // FEMOR_PEER_PYTHON, default python3)
    let python = std::env::var("FEMOR_PEER_PYTHON").unwrap_or_else(|_| "python3".into());
    eprintln!("femor bench stability: the peers on the refused and diagnosed cases");
    let (peers, peers_md) = crate::stability_peers::compare(&comm, &cases, &all[0], &python);
    md.push_str(&peers_md);
    let figures = json!({"settings": settings.iter().map(|s| s.0).collect::<Vec<_>>(), "results": all, "peers": peers});
    Ok((figures, md))
}
