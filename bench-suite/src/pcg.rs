//! Suite `pcg`: Craig–Bampton constraint modes K_ii Ψ = −K_ib (24 right-hand sides) by
//! block PCG with smoothed-aggregation multigrid against the multifrontal solver, each in
//! its own worker process, on the shared model and on a generated ≥ 1 M-DOF crankshaft.
//! Per solver: time (analysis + factorization + solve, or multigrid set-up + CG), peak RSS
//! of that phase (the process peak is reset once only K_ii and the right-hand sides are
//! left), CG iterations per column; then the Craig–Bampton model built with that solver and
//! its eigenfrequencies (the direct and the iterative model must agree to the tolerance).

use std::time::Instant;

use anyhow::{bail, Context, Result};
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_io::model::FeModel;
use femor_iterative::{block_pcg, AmgOptions, PcgOptions, RowBlock};
use femor_mor::cms::{constraint_system, craig_bampton_basis, ConstraintSolver, CraigBamptonOptions, InnerNodes, PcgAmgOptions};
use femor_mor::project::project;
use femor_mor::reduced::{hz, reduced_eigenvalues};
use femor_mor::session::Session;
use femor_mor::Problem;
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions};
use serde_json::{json, Value};

use super::{run_worker, Layout};
use crate::util::{self, fmt_bytes, median_spread};

/// CG tolerance of the benchmark (the published reference's).
const TOL: f64 = 1e-8;

fn load(comm: &Comm, dofs: usize) -> Result<(String, FeModel)> {
    if dofs == 0 {
        let spec = super::shared_model_spec(true).context("the shared model is not there")?;
        let (m, _) = femor_io::import::import_mtx(comm, &spec, &Default::default())?;
        return Ok(("crankshaft-s (shared, CalculiX)".into(), m));
    }
    let g = generate(comm, &GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, dofs))?;
    Ok((format!("generated tet10 crankshaft {}", g.n()), g))
}

/// K_ii, the right-hand sides K_ib (one column per interface DOF) and the inner rows'
/// node data, without the model.
struct ConstraintProblem {
    kii: DistCsr,
    rhs: DistMultiVec,
    nodes: InnerNodes,
}

fn constraint_problem(comm: &Comm, model: &FeModel) -> Result<ConstraintProblem> {
    let p = Problem::new(comm, model, None)?;
    let iface = model.sets.get("interface").context("the model has no interface set")?;
    let cs = constraint_system(comm, &p, iface)?;
    let nodes = InnerNodes::new(comm, &p, &cs.iset)?;
    Ok(ConstraintProblem { kii: cs.kii, rhs: cs.kib_cols, nodes })
}

/// The SpMM rate (GFLOP/s) of K_ii times 24 columns in femor's two layouts.
fn spmm_rates(comm: &Comm, a: &DistCsr, x: &DistMultiVec) -> Result<(f64, f64)> {
    let flops = 2.0 * a.global_nnz(comm) as f64 * x.ncols() as f64;
    let mut y = DistMultiVec::zeros(comm, a.row_map().clone(), x.ncols());
    let reps = 5;
    let t = Instant::now();
    for _ in 0..reps {
        a.spmm(comm, x, &mut y)?;
    }
    let col = flops * reps as f64 / util::secs(t) / 1e9;
    let xr = RowBlock::from_multivec(x);
    let mut yr = RowBlock::zeros(comm, a.row_map().clone(), x.ncols());
    let mut ws = Default::default();
    let t = Instant::now();
    for _ in 0..reps {
        femor_iterative::block::spmm(comm, a, &xr, &mut yr, &mut ws)?;
    }
    let row = flops * reps as f64 / util::secs(t) / 1e9;
    Ok((col, row))
}

/// One solver on one model: the timed constraint-mode solve, then the Craig–Bampton model.
pub fn worker(comm: &Comm, dofs: usize, reps: usize, iterative: bool) -> Result<Value> {
    let (name, model) = load(comm, dofs)?;
    let n_modes = if dofs == 0 { 20 } else { 0 };
    let cp = constraint_problem(comm, &model)?;
    drop(model);
    let (rate_col, rate_row) = spmm_rates(comm, &cp.kii, &cp.rhs)?;
    let nnz_kii = cp.kii.global_nnz(comm);
    // give what the model and the import freed back to the system, so that 'before' is
    // what the solve really starts from (K_ii and the right-hand sides)
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases free heap pages
    unsafe {
        libc::malloc_trim(0);
    }
    let rss_before = util::rss_bytes();
    let phase_peak_reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let mut setup = Vec::new();
    let mut solve = Vec::new();
    let mut extra = json!({});
    for _ in 0..reps.max(1) {
        if iterative {
            let t = Instant::now();
            let mut amg = cp.nodes.multigrid(comm, &cp.kii, &AmgOptions::default())?;
            setup.push(util::secs(t));
            let t = Instant::now();
            let r = block_pcg(comm, &cp.kii, &cp.rhs, &mut amg, &PcgOptions { tol: TOL, max_iterations: 2000 })?;
            solve.push(util::secs(t));
            if !r.all_converged() {
                bail!("block PCG did not converge: true residuals {:?}", r.true_residual);
            }
            let st = amg.stats();
            extra = json!({"iterations": r.iterations, "block_iterations": r.block_iterations, "true_residual_max": r.true_residual.iter().copied().fold(0.0, f64::max),
                "dropped_directions": r.dropped_directions, "levels": st.levels, "operator_complexity": st.operator_complexity,
                "hierarchy_bytes": amg.max_bytes(comm), "coarse_factor_s": st.coarse_factor_s,
                "precond_s": r.time_precond_s, "matvec_s": r.time_matvec_s, "history_col0": r.history[0]});
        } else {
            let t = Instant::now();
            let analysis = Analysis::new(comm, &cp.kii, &AnalysisOptions::default())?;
            let f = Factor::new(comm, &analysis, &cp.kii, &FactorOptions::default())?;
            setup.push(util::secs(t));
            let t = Instant::now();
            let x = f.solve(comm, &cp.rhs)?;
            solve.push(util::secs(t));
            let mut ax = DistMultiVec::zeros(comm, cp.kii.row_map().clone(), x.ncols());
            cp.kii.spmm(comm, &x, &mut ax)?;
            ax.axpy(-1.0, &cp.rhs)?;
            let (rn, bn) = (ax.column_norms(comm), cp.rhs.column_norms(comm));
            let worst = rn.iter().zip(&bn).map(|(r, b)| r / b).fold(0.0, f64::max);
            extra = json!({"factor_entries": f.stats().factor_entries, "factor_bytes": f.stats().factor_bytes, "true_residual_max": worst});
        }
    }
    let peak = util::peak_rss_per_rank(comm);
    drop(cp);
    // the Craig–Bampton model with this solver (fixed-interface modes too on the shared model)
    let (_, model) = load(comm, dofs)?;
    let problem = Problem::new(comm, &model, None)?;
    let mut session = Session::new(comm, &problem);
    let rows = problem.rows_of(&model.sets["interface"], "interface")?;
    let solver = if iterative {
        ConstraintSolver::PcgAmg(PcgAmgOptions { pcg: PcgOptions { tol: TOL, max_iterations: 2000 }, ..Default::default() })
    } else {
        ConstraintSolver::Direct
    };
    let o = CraigBamptonOptions { interface: "interface".into(), n_modes, orthonormalize: false, constraint_solver: solver };
    let t = Instant::now();
    let cb = craig_bampton_basis(&mut session, &rows, &o)?;
    let cb_s = util::secs(t);
    let b = problem.unit_loads(comm, &rows);
    let red = project(comm, &problem.k, &problem.m, &b, None, &cb.v)?;
    let freqs: Vec<f64> = reduced_eigenvalues(red.kr.as_ref(), red.mr.as_ref())?.into_iter().map(hz).collect();
    // the full model's eigenfrequencies for the errors (direct worker, shared model only)
    let reference: Vec<f64> = if !iterative && dofs == 0 {
        session.lowest_modes(freqs.len())?.solution.eigenvalues.iter().map(|&l| hz(l)).collect()
    } else {
        vec![]
    };
    let (sm, slo, shi) = median_spread(&setup);
    let (vm, vlo, vhi) = median_spread(&solve);
    Ok(json!({"ranks": comm.size(), "threads": rayon::current_num_threads(), "model": name, "n_inner": problem.n() - rows.len(),
        "nnz_kii": nnz_kii, "rhs": rows.len(), "iterative": iterative,
        "setup_s": sm, "setup_spread": [slo, shi], "solve_s": vm, "solve_spread": [vlo, vhi],
        "rss_before_bytes": rss_before, "peak_rss_bytes": peak, "peak_is_of_solve": phase_peak_reset,
        "spmm24_gflops_column_major": rate_col, "spmm24_gflops_row_major": rate_row,
        "details": extra, "cb_n_modes": n_modes, "cb_s": cb_s, "cb_eigen_s": cb.time_eigen_s,
        "cb_eigen_solve_columns": cb.iterative.as_ref().map(|r| r.eigen_solve_columns),
        "cb_frequencies_hz": freqs, "reference_hz": reference}))
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    let layout = Layout { ranks: 1, threads: 2 };
    let mut models: Vec<(usize, usize)> = Vec::new();
    if quick {
        models.push((12_000, 1));
    } else {
        if super::shared_model_spec(true).is_some() {
            models.push((0, reps));
        }
        models.push((1_050_000, 1));
    }
    let mut md = format!(
        "Craig–Bampton constraint modes K_ii Ψ = −K_ib for the 24 interface DOF, tolerance {TOL:e} on ‖b_j − K_ii ψ_j‖/‖b_j‖ (the direct solver's residual is reported alike), {}; each solver in its own process. **direct**: femor's multifrontal LDLᵀ (analysis + factorization, then the 24-column solve). **pcg-amg**: smoothed-aggregation multigrid (rigid-body near-null space, Chebyshev degree 2, coarsest level ≤ 3000 rows factored) set-up, then block PCG. Peak RSS is that of this phase: the process peak is reset when only K_ii and the right-hand sides are left (the 'before' column, shared by both). Then each solver builds the Craig–Bampton model (n_i fixed-interface modes; with pcg-amg the shift-invert solves run through CG at 1e-10) and its eigenfrequencies are compared.\n\n\
| model | n (inner) | solver | set-up (s) | solve (s) | total (s) | total vs direct | RSS before | peak RSS | peak vs direct | above 'before' vs direct | CG iterations per column (min–max) | levels (rows) | worst true residual |\n|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|\n",
        layout.label()
    );
    let mut figures = serde_json::Map::new();
    let mut agree = String::new();
    for (dofs, r) in models {
        let extra = vec!["--dofs".to_string(), dofs.to_string(), "--reps".into(), r.to_string()];
        let d = run_worker(layout, "pcg-direct", &extra)?;
        let it = run_worker(layout, "pcg-amg", &extra)?;
        let total = |v: &Value| v["setup_s"].as_f64().unwrap_or(0.0) + v["solve_s"].as_f64().unwrap_or(0.0);
        let peak = |v: &Value| v["peak_rss_bytes"][0].as_u64().unwrap_or(0);
        let before = |v: &Value| v["rss_before_bytes"].as_u64().unwrap_or(0);
        for (label, v) in [("direct", &d), ("pcg-amg", &it)] {
            let iters: Vec<u64> =
                v["details"]["iterations"].as_array().map(|a| a.iter().filter_map(|x| x.as_u64()).collect()).unwrap_or_default();
            let levels: Vec<String> =
                v["details"]["levels"].as_array().map(|a| a.iter().map(|l| l["rows"].to_string()).collect()).unwrap_or_default();
            md.push_str(&format!(
                "| {} | {} | {label} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {:.2} | {:.2} | {} | {} | {:.1e} |\n",
                v["model"].as_str().unwrap_or(""),
                v["n_inner"],
                v["setup_s"].as_f64().unwrap_or(0.0),
                v["solve_s"].as_f64().unwrap_or(0.0),
                total(v),
                total(v) / total(&d),
                fmt_bytes(before(v)),
                fmt_bytes(peak(v)),
                peak(v) as f64 / peak(&d).max(1) as f64,
                peak(v).saturating_sub(before(v)) as f64 / peak(&d).saturating_sub(before(&d)).max(1) as f64,
                if iters.is_empty() {
                    "—".to_string()
                } else {
                    format!("{}–{}", iters.iter().min().unwrap(), iters.iter().max().unwrap())
                },
                if levels.is_empty() { "—".to_string() } else { levels.join(" → ") },
                v["details"]["true_residual_max"].as_f64().unwrap_or(0.0)
            ));
        }
        // the two Craig–Bampton models
        let fd: Vec<f64> =
            d["cb_frequencies_hz"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
        let fi: Vec<f64> =
            it["cb_frequencies_hz"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
        let fref: Vec<f64> =
            d["reference_hz"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
        let elastic = |f: &[f64]| f.iter().skip(6).copied().collect::<Vec<_>>();
        let (ed, ei) = (elastic(&fd), elastic(&fi));
        let diff = ed.iter().zip(&ei).map(|(a, b)| (a - b).abs() / a).fold(0.0, f64::max);
        let err = |e: &[f64]| {
            let r = elastic(&fref);
            if r.is_empty() {
                "—".to_string()
            } else {
                format!("{:.2e}", e.iter().zip(&r).take(20).map(|(a, b)| (a - b).abs() / b).fold(0.0, f64::max))
            }
        };
        agree.push_str(&format!(
            "| {} | {} | {} | {:.2e} | {} | {} | {:.2} | {:.2} |\n",
            d["model"].as_str().unwrap_or(""),
            d["cb_n_modes"],
            ed.len(),
            diff,
            err(&ed),
            err(&ei),
            d["cb_s"].as_f64().unwrap_or(0.0),
            it["cb_s"].as_f64().unwrap_or(0.0)
        ));
        md.push_str(&format!(
            "| ↳ SpMM with 24 columns, {} | | | | | | | | | | | column-major {:.1} GFLOP/s, row-major {:.1} GFLOP/s | | |\n",
            d["model"].as_str().unwrap_or(""),
            it["spmm24_gflops_column_major"].as_f64().unwrap_or(0.0),
            it["spmm24_gflops_row_major"].as_f64().unwrap_or(0.0)
        ));
        figures.insert(format!("direct-{dofs}"), d);
        figures.insert(format!("pcg-amg-{dofs}"), it);
    }
    md.push_str("\nThe Craig–Bampton models built with each solver (n_i fixed-interface modes; their elastic eigenfrequencies, the first six being rigid-body modes; errors of the first 20 elastic ones against the full model's eigenfrequencies where the direct worker computed them):\n\n| model | n_i | elastic frequencies | max relative difference pcg-amg vs direct | max error vs full, modes 7–26 (direct) | same (pcg-amg) | CB time direct (s) | CB time pcg-amg (s) |\n|---|---:|---:|---:|---:|---:|---:|---:|\n");
    md.push_str(&agree);
    Ok((Value::Object(figures), md))
}
