//! `femor demo`: the main job on a built-in model, no input needed.
//!
//! Generates a crankshaft-like model, stores it in HDF5, reads it back in parallel, runs
//! the solver stages (an indefinite factorization with its inertia, refined solves) and
//! then the real job: modal (with static correction), Craig–Bampton and moment-matching
//! reductions with the transfer-function error of each, a summary table, result files and
//! plots in `--out` (default `femor-demo/`).

use std::time::Instant;

use anyhow::{Context, Result};
use femor_distmat::{Comm, DistMultiVec, Runtime};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, RefineOptions};

use crate::util;

#[derive(clap::Args)]
pub struct Args {
    /// Size of the built-in model in DOF
    #[arg(long, default_value_t = 20_000)]
    dofs: usize,
    /// Directory for the reduced models, tables and plots
    #[arg(long, default_value = "femor-demo")]
    out: std::path::PathBuf,
    /// Frequency points of the transfer-function error
    #[arg(long, default_value_t = 150)]
    points: usize,
}

pub fn run(comm: &Comm, rt: &Runtime, a: Args) -> Result<()> {
    let root = comm.is_root();
    if root {
        println!(
            "femor {} demo — {} rank(s) × {} thread(s), MPI: {}",
            env!("CARGO_PKG_VERSION"),
            comm.size(),
            rayon::current_num_threads(),
            rt.library_version().lines().next().unwrap_or("")
        );
    }
    let mut rows: Vec<(String, f64, String)> = Vec::new();
    let t = Instant::now();
    let model = generate(comm, &GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, a.dofs))?;
    rows.push((
        "generate crankshaft (tet10)".into(),
        util::secs(t),
        format!("{} DOF, {} nonzeros in K", model.n(), model.k.global_nnz(comm)),
    ));
    let mut pid = [std::process::id()];
    comm.broadcast(&mut pid, 0);
    let dir = std::env::temp_dir().join(format!("femor-demo-{}", pid[0]));
    if root {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    comm.barrier();
    let path = dir.join("crankshaft.h5");
    let t = Instant::now();
    femor_io::h5store::write_model(comm, &model, &path)?;
    rows.push(("write HDF5 model".into(), util::secs(t), format!("{}", path.display())));
    let t = Instant::now();
    let back = femor_io::h5store::read_model(comm, &path)?;
    rows.push(("read HDF5 model (row blocks)".into(), util::secs(t), format!("{} DOF", back.n())));
    let t = Instant::now();
    let sym = back.k.symmetry_error(comm)?;
    let mass = back.total_mass(comm)?;
    rows.push(("check symmetry, mass".into(), util::secs(t), format!("‖K−Kᵀ‖/‖K‖ = {sym:.1e}, mass {mass:.4} kg")));
    let x = DistMultiVec::from_fn(comm, back.k.row_map().clone(), 8, |i, c| ((i * 13 + c) % 17) as f64);
    let mut y = DistMultiVec::zeros(comm, back.k.row_map().clone(), 8);
    let mut ws = femor_distmat::SpmmWorkspace::default();
    let t = Instant::now();
    for _ in 0..10 {
        back.k.spmm_with(comm, &x, &mut y, &mut ws)?;
    }
    let dt = util::secs(t) / 10.0;
    rows.push((
        "SpMM K·X, 8 columns".into(),
        dt,
        format!("{:.2} GFLOP/s", 2.0 * back.k.global_nnz(comm) as f64 * 8.0 / dt / 1e9),
    ));
    // the sparse direct solver on A = K − σM, σ = (2π·2 kHz)²: indefinite
    let sigma = (2.0 * std::f64::consts::PI * 2000.0f64).powi(2);
    let (a_mat, _) = femor_distmat::DistCsr::linear_combination(comm, 1.0, &back.k, -sigma, &back.m)?;
    let t = Instant::now();
    let analysis = Analysis::new(comm, &a_mat, &AnalysisOptions::default())?;
    let p = analysis.prediction().clone();
    rows.push((
        "analysis (METIS, assembly tree)".into(),
        util::secs(t),
        format!("{} fronts, predicted {} factor entries, {:.2e} flops", p.n_fronts, p.factor_entries, p.flops),
    ));
    let t = Instant::now();
    let factor = Factor::new(comm, &analysis, &a_mat, &FactorOptions::default())?;
    let dt = util::secs(t);
    let st = factor.stats().clone();
    rows.push((
        "factor K − (2π·2 kHz)²M".into(),
        dt,
        format!(
            "{:.1} GFLOP/s, inertia +{}/−{} (−: modes below 2 kHz, rigid ones included), {} 2×2 pivots",
            st.flops / dt / 1e9,
            st.inertia.positive,
            st.inertia.negative,
            st.two_by_two_pivots
        ),
    ));
    let b = DistMultiVec::from_fn(comm, a_mat.row_map().clone(), 8, |i, c| (((i * 17 + c * 29) % 101) as f64) / 101.0 - 0.5);
    let t = Instant::now();
    let (_, rep) = factor.solve_refined(comm, &a_mat, &b, &RefineOptions::default())?;
    rows.push((
        "solve 8 RHS + refinement".into(),
        util::secs(t),
        format!("backward error {:.1e}", rep.backward_error.iter().copied().fold(0.0, f64::max)),
    ));
    // the real job: three reductions and their transfer-function errors
    let config = femor_io::config::RunConfig::from_toml_str(
        &format!(
            r#"
model = "crankshaft.h5"
[[methods]]
kind = "modal"
n = 20
static_correction = true
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 20
[[methods]]
kind = "moment-matching"
interface = "interface"
frequencies_hz = [500.0, 4000.0]
moments = [2]
[tfc]
points = {}
reference_modes = 20
[output]
write_v = true
"#,
            a.points
        ),
        "demo configuration",
    )?;
    let t = Instant::now();
    let pb = util::spinner(comm, "reduce");
    let report = femor_mor::pipeline::run(comm, &back, &config, |s| pb.set_message(s.to_string()))?;
    pb.finish_and_clear();
    rows.push((
        "reduce: modal+static, Craig–Bampton, moment matching; TF error".into(),
        util::secs(t),
        format!("{} factorizations with one analysis, {} TF points", report.timings.factorizations, a.points),
    ));
    if root {
        std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    }
    comm.barrier();
    let written = crate::reduce_out::write_outputs(
        comm,
        &report,
        &path.display().to_string(),
        &back,
        &a.out.join("crankshaft-reduced.h5"),
        Some(&a.out),
        &femor_io::paths::Inputs::new([path.as_path()]),
    )?;
    // the Craig–Bampton body for a multibody code: SID with mass invariants at the interface nodes
    let t = Instant::now();
    let cb = &report.methods[1];
    let red = femor_io::result::ReducedModel {
        method: "craig-bampton".into(),
        mr: cb.reduced.mr.clone(),
        kr: cb.reduced.kr.clone(),
        n_full: back.n() as u64,
        ..Default::default()
    };
    let ids = back.nodes_of_set(comm, "interface").context("the demo model's interface set")?;
    let opts = femor_mor::export::ExportOptions { damping_ratio: 0.02, ..Default::default() };
    let body =
        femor_mor::export::prepare_body(comm, &back, &red, cb.v.as_ref().context("V of the Craig–Bampton basis")?, &ids, &opts)?;
    let sid_path = a.out.join("crankshaft-cb.SID_FEM");
    if root {
        femor_io::sid::write_sid(&body.to_sid("femor demo: Craig-Bampton crankshaft"), &sid_path, Default::default())?;
    }
    comm.barrier();
    rows.push((
        "export Craig–Bampton body to SID (mass invariants)".into(),
        util::secs(t),
        format!(
            "{} elastic coordinates, {} interface nodes, m = {:.4} kg, second-order invariants {:?}: {}",
            body.nq(),
            ids.len(),
            body.invariants.mass,
            body.invariants.second_order,
            sid_path.display()
        ),
    ));
    let t = Instant::now();
    let modes_png = mode_shapes(comm, &back, &path, &red, cb.v.as_ref().context("V of the Craig–Bampton basis")?, &a.out)?;
    rows.push(("draw the first elastic mode shapes on the surface".into(), util::secs(t), modes_png.display().to_string()));
    if root {
        println!("\n| step | time (s) | result |\n|---|---:|---|");
        for (s, t, r) in &rows {
            println!("| {s} | {t:.3} | {r} |");
        }
        crate::reduce_out::print_table(&report);
        println!(
            "\nwrote {} files to {} (tf.svg/.png, tf-error.svg/.png, tf.csv, frequencies.csv, one result file per method; crankshaft-cb.SID_FEM for a multibody code; modes.svg/.png)",
            written.len(),
            a.out.display()
        );
        println!(
            "\npeak RSS per rank: {}",
            util::peak_rss_per_rank(comm).iter().map(|&b| util::fmt_bytes(b)).collect::<Vec<_>>().join(", ")
        );
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        util::peak_rss_per_rank(comm);
    }
    Ok(())
}

/// The first four elastic mode shapes of the reduced body drawn on the model's outer
/// surface, written as `modes.svg` and `modes.png` in `out`; returns the PNG's path. Collective.
fn mode_shapes(
    comm: &Comm,
    model: &femor_io::FeModel,
    path: &std::path::Path,
    red: &femor_io::result::ReducedModel,
    v: &DistMultiVec,
    out: &std::path::Path,
) -> Result<std::path::PathBuf> {
    let cells = femor_io::mesh::read_h5(path)?.context("the demo model has no mesh")?;
    let xyz = model.all_node_coords(comm);
    let tris = cells.outer_surface(|id| xyz.get(&id).copied()).map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
    let mut ids: Vec<u64> = tris.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let body = femor_mor::export::prepare_body(comm, model, red, v, &ids, &Default::default())?;
    let index = |id: u64| ids.binary_search(&id).expect("a surface node");
    let modes = (0..body.nq().min(4))
        .map(|q| {
            let label = format!("elastic mode {}: {:.1} Hz", q + 1, body.frequencies_hz[q]);
            (label, body.nodes.iter().map(|n| [n.phi[(0, q)], n.phi[(1, q)], n.phi[(2, q)]]).collect())
        })
        .collect();
    let view = femor_cli::mode_plot::ModeView {
        title: format!("Craig–Bampton body: the first elastic modes ({} surface triangles)", tris.len()),
        positions: body.nodes.iter().map(|n| n.position).collect(),
        triangles: tris.iter().map(|t| t.map(index)).collect(),
        modes,
    };
    let png = out.join("modes.png");
    if comm.is_root() {
        let svg = view.to_svg();
        util::write_atomic(&out.join("modes.svg"), svg.as_bytes())?;
        util::write_atomic(&png, &femor_cli::plot::svg_to_png(&svg, 1.5)?)?;
    }
    comm.barrier();
    Ok(png)
}
