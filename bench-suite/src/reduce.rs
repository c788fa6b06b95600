//! Suite `reduce`: run time against error for every reduction method (the core table):
//! each method in a fresh session (its time includes the analysis, factorizations and
//! eigensolves it needs), the full transfer function once, and a Pareto chart.

use std::time::Instant;

use anyhow::Result;
use femor_cli::plot::{Chart, Series};
use femor_distmat::Comm;
use femor_io::config::RunConfig;
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_mor::reduced::hz;
use femor_mor::session::Session;
use femor_mor::tfc::{error_curve, frequency_grid, full_transfer, reduced_transfer_function, RanksPerPoint};
use femor_mor::Problem;
use serde_json::{json, Value};

use crate::util;

fn model(comm: &Comm, quick: bool) -> Result<(String, femor_io::FeModel)> {
    if let Some(spec) = super::shared_model_spec(true).filter(|_| !quick) {
        return Ok((
            "crankshaft-s (shared, 32 817 DOF, 24 interface DOF)".into(),
            femor_io::import::import_mtx(comm, &spec, &Default::default())?.0,
        ));
    }
    let g = generate(comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1500))?;
    Ok((format!("generated hex20 bar ({} DOF)", g.n()), g))
}

pub fn drive(quick: bool, _reps: usize) -> Result<(Value, String)> {
    let comm = Comm::single();
    let (name, model) = model(&comm, quick)?;
    let mut methods: Vec<(String, String)> = Vec::new();
    let modal_n: &[usize] = if quick { &[10, 20] } else { &[10, 20, 40, 80, 160] };
    for &n in modal_n {
        methods.push(("modal".into(), format!("kind = \"modal\"\nn = {n}\n")));
    }
    for &n in if quick { &[10usize][..] } else { &[10, 20, 40][..] } {
        methods.push(("modal + static".into(), format!("kind = \"modal\"\nn = {n}\nstatic_correction = true\n")));
    }
    for &n in if quick { &[0usize, 10][..] } else { &[0, 10, 20, 40, 80][..] } {
        methods.push(("Craig–Bampton".into(), format!("kind = \"craig-bampton\"\ninterface = \"interface\"\nn = {n}\n")));
    }
    let pts: &[&[f64]] = if quick { &[&[500.0]] } else { &[&[2000.0], &[1000.0, 5000.0], &[500.0, 2500.0, 5000.0, 7500.0]] };
    for p in pts {
        for &q in if quick { &[1usize][..] } else { &[1, 2, 4][..] } {
            let f: Vec<String> = p.iter().map(|x| format!("{x:.1}")).collect();
            methods.push((
                "moment matching".into(),
                format!(
                    "kind = \"moment-matching\"\ninterface = \"interface\"\nfrequencies_hz = [{}]\nmoments = [{q}]\n",
                    f.join(", ")
                ),
            ));
        }
    }
    // the full model: reference eigenfrequencies and the transfer function, once
    let problem = Problem::new(&comm, &model, None)?;
    let mut session = Session::new(&comm, &problem);
    let n_ref = if quick { 20 } else { 40 };
    let reference: Vec<f64> = session.lowest_modes(n_ref)?.solution.eigenvalues.iter().map(|&l| hz(l)).collect();
    let f_max = 1.2 * reference[(if quick { 15 } else { 39 }).min(reference.len() - 1)];
    let points = if quick { 40 } else { 200 };
    let rows = problem.rows_of(&model.sets["interface"], "interface")?;
    let b = problem.unit_loads(&comm, &rows);
    let t = Instant::now();
    let full = full_transfer(&mut session, &b, None, &frequency_grid(f_max, points), RanksPerPoint::Auto)?;
    let t_full = util::secs(t);
    let mut out = Vec::new();
    for (family, body) in &methods {
        let cfg = RunConfig::from_toml_str(
            &format!("model = \"m.h5\"\n[[methods]]\n{body}[tfc]\nenabled = false\nreference_modes = 0\n"),
            "bench",
        )?;
        let t = Instant::now();
        let r = femor_mor::pipeline::run(&comm, &model, &cfg, |_| {})?;
        let total = util::secs(t);
        let m = &r.methods[0];
        let red = reduced_transfer_function(&m.reduced.kr, &m.reduced.mr, &m.reduced.br, &m.reduced.cr, &full.frequencies_hz);
        let c = error_curve(&full, &red, &reference);
        let fe: Vec<f64> = reference.iter().zip(&m.frequencies_hz).skip(6).take(20).map(|(&f, &g)| (g - f).abs() / f).collect();
        out.push(json!({"family": family, "label": m.label, "n": m.reduced.kr.nrows(), "time_s": total,
            "basis_s": m.time_basis_s, "projection_s": m.time_project_s, "factorizations": r.timings.factorizations,
            "analysis_s": r.timings.analysis_s, "factor_s": r.timings.factor_s, "eigen_s": r.timings.eigen_s,
            "tf_median": c.median, "tf_max_off_resonance": c.max_off_resonance, "near_resonance_points": c.near_resonance_points,
            "freq_err_max_20": fe.iter().cloned().fold(0.0, f64::max), "freq_errors_20": fe}));
    }
    // Pareto chart: time against median TF error, one series per family
    let families = ["modal", "modal + static", "Craig–Bampton", "moment matching"];
    let series = families
        .iter()
        .map(|fam| Series {
            name: fam.to_string(),
            points: out
                .iter()
                .filter(|r| r["family"] == *fam)
                .map(|r| (r["time_s"].as_f64().unwrap(), r["tf_median"].as_f64().unwrap().max(1e-16)))
                .collect(),
            markers: true,
        })
        .collect();
    let chart = Chart {
        title: format!("run time against transfer-function error — {name}"),
        x_label: "reduction time [s]".into(),
        y_label: "median relative TF error".into(),
        log_x: true,
        log_y: true,
        series,
    };
    let svg = chart.to_svg();
    let v = json!({"model": name, "n": model.n(), "band_hz": f_max, "points": points, "full_tf_s": t_full,
        "reference_hz": reference, "methods": out, "pareto_svg": svg, "peak_rss_bytes": util::peak_rss_bytes()});
    let mut md = format!(
        "Each method on {name} in a fresh session (its time includes the analysis, factorizations and eigensolves it needs, 1 rank × {} threads), against the full model's transfer function G(f) = Bᵀ(K − (2πf)²M)⁻¹B at the 24 interface DOF over 0 < f ≤ {f_max:.0} Hz (1.2 × f_{}), {points} points (full model: {t_full:.1} s). Median and maximum of ‖G − G̃‖_F/‖G‖_F, the maximum over the points farther than 0.5 % from every full-model eigenfrequency; eigenfrequency errors over the first 20 elastic modes. Pareto chart: `bench/reduce-pareto.svg` (and `.png`).\n\n",
        rayon::current_num_threads(),
        if quick { 16 } else { 40 }
    );
    md.push_str("Phases: *analysis*, *factorizations* (their number) and *eigen* are the session's totals, every factorization and eigensolve of the run; *basis* is the method's own step after the shared modes (Craig–Bampton: the factorization of K_ii, the fixed-interface modes and the constraint modes, which the totals count too; modal + static: the static correction; moment matching: the moment vectors); *projection* is VᵀKV, VᵀMV, VᵀB; *time* is the whole run. *Near resonance*: the grid points within 0.5 % of a full-model eigenfrequency, left out of the maximum (the median counts them).\n\n");
    md.push_str("| method | n | time (s) | analysis | factorizations (count) | eigen | basis | projection | median TF error | max TF error (off resonance) | near resonance | max eigenfrequency error (elastic modes 7–26 the reduced model has) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in v["methods"].as_array().unwrap() {
        let t = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        md.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {:.2} ({}) | {:.2} | {:.3} | {:.3} | {:.2e} | {:.2e} | {} | {:.2e} |\n",
            r["label"].as_str().unwrap(),
            r["n"],
            t("time_s"),
            t("analysis_s"),
            t("factor_s"),
            r["factorizations"],
            t("eigen_s"),
            t("basis_s"),
            t("projection_s"),
            t("tf_median"),
            t("tf_max_off_resonance"),
            r["near_resonance_points"],
            t("freq_err_max_20")
        ));
    }
    if !quick {
        let (tv, tmd) = crate::tf_scale::drive()?;
        md.push_str(&tmd);
        let mut v = v;
        v["transfer_function_scale"] = tv;
        return Ok((v, md));
    }
    Ok((v, md))
}
