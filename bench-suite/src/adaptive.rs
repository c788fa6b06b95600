//! Suites `adaptive` and `adaptive-large`: the adaptive reduction for ε = 1e-2 … 1e-8 over
//! [0, 5 kHz] against the fixed-size methods, on the shared model (`adaptive`) and on the
//! generated ≥ 400 k-DOF crankshaft (`adaptive-large`), each model in its own process.
//! Per ε: the size, the time, the certificate, the true maximum error over 500 points
//! (resonances ±0.5 % counted apart), the modal + static correction and Craig–Bampton
//! sizes that reach the same error, and one fixed-size moment-matching run of the same
//! size for the time ratio.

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

const EPSILONS: [f64; 4] = [1e-2, 1e-4, 1e-6, 1e-8];

/// The model of a worker: 0 = the shared model, 1 = the quick bar, else the generated
/// crankshaft of the large suites.
fn model(comm: &Comm, which: usize) -> Result<(String, femor_io::FeModel)> {
    match which {
        0 => {
            let spec = super::shared_model_spec(true).ok_or_else(|| anyhow::anyhow!("the shared model is missing"))?;
            Ok(("crankshaft-s (shared, 32 817 DOF)".into(), femor_io::import::import_mtx(comm, &spec, &Default::default())?.0))
        }
        1 => {
            let g = generate(comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1500))?;
            Ok((format!("generated hex20 bar ({} DOF)", g.n()), g))
        }
        _ => {
            let m = femor_io::h5store::read_model(comm, &crate::eigen_large::model_file()?)?;
            Ok((format!("generated tet10 crankshaft ({} DOF)", m.n()), m))
        }
    }
}

/// One method through the pipeline in a fresh session: (n, seconds, report).
fn run_method(comm: &Comm, model: &femor_io::FeModel, body: &str) -> Result<(usize, f64, femor_mor::pipeline::RunReport)> {
    let cfg =
        RunConfig::from_toml_str(&format!("model = \"m.h5\"\n{body}[tfc]\nenabled = false\nreference_modes = 0\n"), "bench")?;
    let t = Instant::now();
    let r = femor_mor::pipeline::run(comm, model, &cfg, |_| {})?;
    Ok((r.methods[0].reduced.kr.nrows(), util::secs(t), r))
}

/// The worker: every figure of one model.
pub fn worker(comm: &Comm, which: usize) -> Result<Value> {
    let quick = which == 1;
    let (name, model) = model(comm, which)?;
    let f2 = if quick { 3000.0 } else { 5000.0 };
    let points = if quick { 100 } else { 500 };
    let eps: &[f64] = if quick { &EPSILONS[..2] } else { &EPSILONS };
    // the full model: its eigenfrequencies through the band and G on 500 points
    let problem = Problem::new(comm, &model, None)?;
    let mut session = Session::new(comm, &problem);
    let t = Instant::now();
    let in_band = session.count_below((2.0 * std::f64::consts::PI * f2 * 1.01).powi(2))?;
    let reference: Vec<f64> = session.lowest_modes(in_band + 1)?.solution.eigenvalues.iter().map(|&l| hz(l)).collect();
    let t_modes = util::secs(t);
    let rows = problem.rows_of(&model.sets["interface"], "interface")?;
    let b = problem.unit_loads(comm, &rows);
    let t = Instant::now();
    let full = full_transfer(&mut session, &b, None, &frequency_grid(f2, points), RanksPerPoint::Auto)?;
    let t_full = util::secs(t);
    drop(session);
    let truth = |r: &femor_mor::pipeline::RunReport| {
        let m = &r.methods[0].reduced;
        error_curve(&full, &reduced_transfer_function(&m.kr, &m.mr, &m.br, &m.cr, &full.frequencies_hz), &reference)
    };
    let p = b.ncols();
    let mut adaptive = Vec::new();
    for &e in eps {
        let body =
            format!("[[methods]]\nkind = \"adaptive\"\ntarget_error = {e:e}\nband_hz = [0.0, {f2:.1}]\nallow_partial = true\n");
        let (n, secs, r) = run_method(comm, &model, &body)?;
        let c = truth(&r);
        let cert = r.methods[0].certificate.clone().unwrap();
        // one fixed-size moment-matching run of the same size: ⌈n/p⌉ points, one moment each
        let k = n.div_ceil(p).max(1);
        let f: Vec<String> = (0..k).map(|j| format!("{:.3}", f2 * (j as f64 + 0.5) / k as f64)).collect();
        let mm = format!(
            "[[methods]]\nkind = \"moment-matching\"\ninterface = \"interface\"\nfrequencies_hz = [{}]\nmoments = [1]\n",
            f.join(", ")
        );
        let (mm_n, mm_secs, mm_r) = run_method(comm, &model, &mm)?;
        let mm_c = truth(&mm_r);
        adaptive.push(json!({"target_error": e, "n": n, "time_s": secs, "status": cert.status, "message": cert.message,
            "factorizations": cert.factorizations, "expansion_hz": cert.expansion_hz, "moments": cert.moments,
            "check_max": cert.check_error.iter().zip(&cert.check_near_resonance).filter(|(_, &near)| !near).map(|(&x, _)| x).fold(0.0, f64::max),
            "true_max_off_resonance": c.max_off_resonance, "true_max": c.max, "near_resonance_points": c.near_resonance_points,
            "mm": {"n": mm_n, "time_s": mm_secs, "points": k, "true_max_off_resonance": mm_c.max_off_resonance}}));
    }
    // the fixed-size families: the size each needs for an error
    let modal_n: &[usize] = if quick { &[10, 20, 40] } else { &[10, 20, 30, 40, 60, 80, 120, 160, 240] };
    let mut modal = Vec::new();
    for &n in modal_n.iter().filter(|&&n| n < in_band + 400) {
        let (size, secs, r) =
            run_method(comm, &model, &format!("[[methods]]\nkind = \"modal\"\nn = {n}\nstatic_correction = true\n"))?;
        modal.push(json!({"n_modes": n, "n": size, "time_s": secs, "true_max_off_resonance": truth(&r).max_off_resonance}));
    }
    let cb_n: &[usize] = if quick { &[0, 10, 20] } else { &[0, 10, 20, 40, 80, 160] };
    let mut cb = Vec::new();
    for &n in cb_n {
        let (size, secs, r) =
            run_method(comm, &model, &format!("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"interface\"\nn = {n}\n"))?;
        cb.push(json!({"n_modes": n, "n": size, "time_s": secs, "true_max_off_resonance": truth(&r).max_off_resonance}));
    }
    Ok(json!({"model": name, "n_full": model.n(), "ranks": comm.size(), "band_hz": [0.0, f2], "points": points, "inputs": p,
        "modes_in_band": in_band, "reference_modes_s": t_modes, "full_tf_s": t_full,
        "adaptive": adaptive, "modal_static": modal, "craig_bampton": cb, "peak_rss_bytes": util::peak_rss_bytes()}))
}

/// The smallest size of a family whose error is ≤ ε ("> largest" when none is).
fn needed(family: &[Value], e: f64) -> String {
    let best = family
        .iter()
        .filter(|r| r["true_max_off_resonance"].as_f64().unwrap_or(f64::INFINITY) <= e)
        .map(|r| r["n"].as_u64().unwrap())
        .min();
    match best {
        Some(n) => n.to_string(),
        None => format!("> {}", family.iter().filter_map(|r| r["n"].as_u64()).max().unwrap_or(0)),
    }
}

/// The markdown table and the chart of one model's figures.
pub fn report(v: &Value) -> (String, String) {
    let mut md = format!(
        "{} ({} DOF), 1 rank × {} threads, {} unit inputs at the interface, band [0, {:.0}] Hz: the full model's G at {} points (0 < f ≤ f₂, {:.1} s) and its {} eigenfrequencies in the band ({:.1} s) are the truth. *true max*: the largest ‖G − G̃‖_F/‖G‖_F over the points farther than 0.5 % from every full-model eigenfrequency (the points within are counted in *near res.* and in *max incl. res.*). *modal+static* and *Craig–Bampton*: the smallest size of those tried (modal + static correction with n = 10 … 240 modes, Craig–Bampton with 0 … 160 fixed-interface modes) whose true max is ≤ ε. *MM same size*: moment matching at ⌈n/p⌉ points (centres of equal sub-bands, one block moment each) in a fresh session; *time ratio* = adaptive time / its time. Peak RSS of the process: {}.\n\n",
        v["model"].as_str().unwrap_or(""),
        v["n_full"],
        rayon::current_num_threads(),
        v["inputs"],
        v["band_hz"][1].as_f64().unwrap_or(0.0),
        v["points"],
        v["full_tf_s"].as_f64().unwrap_or(0.0),
        v["modes_in_band"],
        v["reference_modes_s"].as_f64().unwrap_or(0.0),
        util::fmt_bytes(v["peak_rss_bytes"].as_u64().unwrap_or(0)),
    );
    md.push_str("| ε | status | n | time (s) | factorizations | true max | near res. | max incl. res. | check points max | modal+static size | Craig–Bampton size | MM same size: n, time (s), true max | time ratio |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|\n");
    let (modal, cb) =
        (v["modal_static"].as_array().cloned().unwrap_or_default(), v["craig_bampton"].as_array().cloned().unwrap_or_default());
    for a in v["adaptive"].as_array().cloned().unwrap_or_default() {
        let f = |k: &str| a[k].as_f64().unwrap_or(f64::NAN);
        let e = f("target_error");
        md.push_str(&format!(
            "| {e:.0e} | {} | {} | {:.2} | {} | {:.2e} | {} | {:.2e} | {:.2e} | {} | {} | {}, {:.2}, {:.2e} | {:.2} |\n",
            a["status"].as_str().unwrap_or(""),
            a["n"],
            f("time_s"),
            a["factorizations"],
            f("true_max_off_resonance"),
            a["near_resonance_points"],
            f("true_max"),
            f("check_max"),
            needed(&modal, e),
            needed(&cb, e),
            a["mm"]["n"],
            a["mm"]["time_s"].as_f64().unwrap_or(f64::NAN),
            a["mm"]["true_max_off_resonance"].as_f64().unwrap_or(f64::NAN),
            f("time_s") / a["mm"]["time_s"].as_f64().unwrap_or(f64::NAN),
        ));
    }
    let pts = |rows: &[Value]| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r["n"].as_f64().unwrap(), r["true_max_off_resonance"].as_f64().unwrap().max(1e-16))).collect()
    };
    let adaptive = v["adaptive"].as_array().cloned().unwrap_or_default();
    let targets: Vec<(f64, f64)> =
        adaptive.iter().map(|a| (a["n"].as_f64().unwrap(), a["target_error"].as_f64().unwrap())).collect();
    let chart = Chart {
        title: format!("size against true TF error — {}", v["model"].as_str().unwrap_or("")),
        x_label: "reduced size n".into(),
        y_label: "max relative TF error off resonance".into(),
        log_x: true,
        log_y: true,
        series: vec![
            Series { name: "adaptive".into(), points: pts(&adaptive), markers: true },
            Series { name: "its target ε".into(), points: targets, markers: true },
            Series { name: "modal + static".into(), points: pts(&modal), markers: true },
            Series { name: "Craig–Bampton".into(), points: pts(&cb), markers: true },
        ],
    };
    (md, chart.to_svg())
}

/// Suite `adaptive` (the shared model; quick: a small bar) or `adaptive-large`.
pub fn drive(quick: bool, large: bool) -> Result<(Value, String)> {
    let which = if quick || (!large && super::shared_model_spec(true).is_none()) {
        1
    } else if large {
        2
    } else {
        0
    };
    let v = super::run_worker(crate::eigen_large::LAYOUT, "adaptive", &["--dofs".into(), which.to_string()])?;
    let (md, svg) = report(&v);
    let mut v = v;
    v[if large { "adaptive_large_svg" } else { "adaptive_svg" }] = json!(svg);
    Ok((v, md))
}
