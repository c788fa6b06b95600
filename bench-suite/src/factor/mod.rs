//! Suite `factor`: femor's multifrontal LDLᵀ against faer's sparse LLᵀ (SPD shift) and
//! faer's sparse LBLᵀ (indefinite shift) in the same process, with the same ordering
//! (femor's METIS permutation handed to faer), and against faer's dense GEMM rate.

mod bound;
pub(crate) mod peers;
mod tables;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, SymmetricOrdering};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Par, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_eigen::{nearest_eigenpairs, DriverOptions, KrylovSchurOptions, ShiftedMatrix};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::symbolic::Amalgamation;
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, RefineOptions, RefinementReport};
use serde_json::{json, Value};

use crate::util::median_spread;
use crate::{run_worker, Layout};

pub use bound::*;
use peers::*;
use tables::*;

/// faer's sparse factorization of `a` with femor's permutation, symbolic phase done: each
/// call of the returned closure times one numeric factorization (LBLᵀ or LLᵀ) from fresh
/// buffers, dropped before it returns.
fn faer_factorizer(a: &DistCsr, perm: &[usize], lblt: bool) -> Result<impl FnMut() -> Result<f64>> {
    let n = a.nrows();
    let (colptr, rows, vals) = lower_csc(a);
    let mut inv = vec![0usize; n];
    for (k, &p) in perm.iter().enumerate() {
        inv[p] = k;
    }
    let symbolic = {
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &colptr, None, &rows);
        let ordering = SymmetricOrdering::Custom(PermRef::new_checked(perm, &inv, n));
        factorize_symbolic_cholesky(sym, Side::Lower, ordering, CholeskySymbolicParams::default())
            .map_err(|e| anyhow::anyhow!("faer symbolic: {e:?}"))?
    };
    let par = Par::rayon(0);
    Ok(move || -> Result<f64> {
        let mat = SparseColMatRef::new(SymbolicSparseColMatRef::new_checked(n, n, &colptr, None, &rows), &vals);
        let mut l = vec![0.0f64; symbolic.len_val()];
        let t = Instant::now();
        if lblt {
            let mut sub = vec![0.0f64; n];
            let (mut pf, mut pi) = (vec![0usize; n], vec![0usize; n]);
            let mut mem = MemBuffer::new(symbolic.factorize_numeric_intranode_lblt_scratch::<f64>(par, Default::default()));
            symbolic.factorize_numeric_intranode_lblt(
                &mut l,
                &mut sub,
                &mut pf,
                &mut pi,
                mat,
                Side::Lower,
                par,
                MemStack::new(&mut mem),
                Default::default(),
            );
        } else {
            let mut mem = MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
            symbolic
                .factorize_numeric_llt(
                    &mut l,
                    mat,
                    Side::Lower,
                    Default::default(),
                    par,
                    MemStack::new(&mut mem),
                    Default::default(),
                )
                .map_err(|_| anyhow::anyhow!("faer LLᵀ: not positive definite"))?;
        }
        Ok(t.elapsed().as_secs_f64())
    })
}

/// Seconds of `reps` solves with the benchmarks' 24 right-hand sides, and the refined
/// solve's report.
pub fn time_solve24(comm: &Comm, f: &Factor, a: &DistCsr, reps: usize) -> Result<(Vec<f64>, RefinementReport)> {
    let b = DistMultiVec::from_fn(comm, a.row_map().clone(), 24, rhs24);
    let mut st = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        let _ = f.solve(comm, &b)?;
        st.push(t.elapsed().as_secs_f64());
    }
    let (_, rep) = f.solve_refined(comm, a, &b, &RefineOptions::default())?;
    Ok((st, rep))
}

/// One measurement: femor (analysis once, numeric reps) vs faer on one matrix, and with
/// `bound` the analysis' [`shape_bound`] after them.
fn measure(comm: &Comm, a: &DistCsr, lblt: bool, reps: usize, bound: bool) -> Result<(Value, Value)> {
    let t = Instant::now();
    let analysis = Analysis::new(comm, a, &AnalysisOptions::default())?;
    let t_an = t.elapsed().as_secs_f64();
    let perm = analysis.symbolic().context("rank 0 holds the analysis")?.perm.clone();
    let mut faer = faer_factorizer(a, &perm, lblt)?;
    // femor's and faer's repetitions alternate, each from nothing (the previous factor
    // dropped first), which of the two goes first alternating too: a drift of the
    // machine's load then falls on both alike
    let (mut times, mut ft, mut gemm) = (Vec::new(), Vec::new(), Vec::new());
    let mut factor = None;
    for r in 0..reps {
        if r % 2 == 1 {
            ft.push(faer()?);
        }
        drop(factor.take());
        // faer's GEMM right before each repetition, each repetition's rate over it: the
        // machine's speed drifts within a run by more than the target's margin (the run's
        // one GEMM figure, timed at its end, came out 76–90 GFLOP/s in runs of the same
        // code), and a reference timed seconds or minutes away from the factorization it
        // is compared with carries that drift into the ratio
        gemm.push(gemm_rate(2000, 2));
        let t = Instant::now();
        let f = Factor::new(comm, &analysis, a, &FactorOptions::default())?;
        times.push(t.elapsed().as_secs_f64());
        factor = Some(f);
        if r % 2 == 0 {
            ft.push(faer()?);
        }
    }
    drop(faer);
    let f = factor.context("at least one repetition")?;
    let (st, rep) = time_solve24(comm, &f, a, reps)?;
    let (fm, flo, fhi) = median_spread(&times);
    let (gm, glo, ghi) = median_spread(&ft);
    let (sm, _, _) = median_spread(&st);
    let s = f.stats();
    let of_gemm: Vec<f64> = times.iter().zip(&gemm).map(|(t, g)| s.flops / t / 1e9 / g).collect();
    let (pm, plo, phi) = median_spread(&of_gemm);
    let shape = match (bound, analysis.symbolic()) {
        (true, Some(sym)) => shape_bound(sym),
        _ => Value::Null,
    };
    let v = json!({
        "n": a.nrows(), "nnz": a.global_nnz(comm), "analysis_s": t_an,
        "femor_factor_s": fm, "femor_factor_spread": [flo, fhi], "faer_factor_s": gm, "faer_factor_spread": [glo, ghi],
        "ratio_femor_over_faer": fm / gm, "femor_solve24_s": sm, "gflops": s.flops / fm / 1e9, "flops": s.flops,
        "factor_entries": s.factor_entries, "predicted_factor_entries": analysis.prediction().factor_entries,
        "delayed_pivots": s.delayed_pivots, "two_by_two_pivots": s.two_by_two_pivots,
        "inertia": s.inertia, "backward_error": rep.backward_error.iter().copied().fold(0.0, f64::max),
        "peak_active_bytes": s.peak_active_bytes, "predicted_peak_active_bytes": analysis.prediction().peak_active_bytes,
        "gemm_paired_gflops": gemm, "of_gemm_paired": pm, "of_gemm_paired_spread": [plo, phi],
        "thread_seconds": {"assembly": s.time_assembly_s, "dense": s.time_dense_s, "copy": s.time_copy_s},
    });
    Ok((v, shape))
}

/// The settings of the relaxed-amalgamation sweep, tightest first, the default among them:
/// a child merges into its parent when the merged front has at most `always` columns, or
/// at most `ncols[q]` columns with at most a fraction `zeros[q]` of explicit zeros.
pub fn amalgamation_settings() -> Vec<(&'static str, Amalgamation)> {
    vec![
        ("none", Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] }),
        ("tighter", Amalgamation { always: 8, ncols: [16, 32, 64], zeros: [0.3, 0.1, 0.03] }),
        ("default", Amalgamation::default()),
        ("looser", Amalgamation { always: 32, ncols: [64, 128, 256], zeros: [0.6, 0.25, 0.1] }),
        ("loosest", Amalgamation { always: 64, ncols: [128, 256, 512], zeros: [0.7, 0.35, 0.15] }),
    ]
}

/// The relaxed-amalgamation sweep on `a`: each setting's own analysis, and `reps` numeric
/// factorizations of each, the settings interleaved in every round (so that a drift of the
/// machine falls on all alike), each factorization from nothing; per setting the fronts,
/// factor entries, flops and predicted active memory it gives and the median time.
pub fn amalgamation_sweep(comm: &Comm, a: &DistCsr, reps: usize) -> Result<Value> {
    let settings = amalgamation_settings();
    let mut analyses = Vec::new();
    for (_, rule) in &settings {
        let t = Instant::now();
        let an = Analysis::new(comm, a, &AnalysisOptions { amalgamation: rule.clone(), ..Default::default() })?;
        analyses.push((an, t.elapsed().as_secs_f64()));
    }
    let mut times = vec![Vec::new(); settings.len()];
    let mut stats = vec![None; settings.len()];
    for _ in 0..reps.max(1) {
        for (q, (an, _)) in analyses.iter().enumerate() {
            let t = Instant::now();
            let f = Factor::new(comm, an, a, &FactorOptions::default())?;
            times[q].push(t.elapsed().as_secs_f64());
            stats[q] = Some(f.stats().clone());
        }
    }
    let rows = settings
        .iter()
        .zip(&analyses)
        .zip(times.iter().zip(&stats))
        .map(|(((name, rule), (an, t_an)), (t, st))| {
            let st = st.as_ref().expect("at least one round");
            let (fm, lo, hi) = median_spread(t);
            let p = an.prediction();
            json!({"setting": name, "always": rule.always, "ncols": rule.ncols, "zeros": rule.zeros,
                "fronts": p.n_fronts, "factor_entries": st.factor_entries, "flops": st.flops,
                "predicted_peak_active_bytes": p.peak_active_bytes, "analysis_s": t_an,
                "factor_s": fm, "factor_spread": [lo, hi], "gflops": st.flops / fm / 1e9})
        })
        .collect();
    Ok(Value::Array(rows))
}

/// Halfway between the 10th and 11th elastic eigenfrequencies (modes 16 and 17 of the free
/// body, six rigid-body modes first) by femor's shift-invert Krylov–Schur: the generated
/// model has no reference frequencies, and the indefinite case's inertia (16 negative)
/// then confirms where σ lies.
fn tenth_eleventh_hz(comm: &Comm, model: &femor_io::FeModel) -> Result<f64> {
    let (k, m) = (&model.k, &model.m);
    let sigma = femor_eigen::default_shift(comm, k, m);
    let mut shifted = ShiftedMatrix::new(comm, k, m, sigma)?;
    let analysis = Analysis::new(comm, &shifted.a, &AnalysisOptions::default())?;
    let fopts = FactorOptions::default();
    let factor = shifted.factor(comm, &analysis, &fopts)?;
    let ks = KrylovSchurOptions { nev: 17, ..Default::default() };
    // with the inertia proof: without it a Krylov–Schur run that misses a close pair puts
    // σ above the 11th elastic mode (18 eigenvalues below it instead of 16)
    let dopts = DriverOptions { ks, check: true, factor: fopts, ..Default::default() };
    let r = nearest_eigenpairs(comm, k, m, &analysis, &mut shifted, &factor, sigma, None, &dopts)?;
    anyhow::ensure!(r.completeness.as_ref().is_some_and(|c| c.complete), "the 17 lowest modes are not proved complete");
    let f: Vec<f64> = r.solution.eigenvalues.iter().map(|&l| femor_mor::reduced::hz(l)).collect();
    anyhow::ensure!(f.len() >= 17, "the eigensolver found {} of the 17 lowest modes", f.len());
    Ok(0.5 * (f[15] + f[16]))
}

pub fn worker(comm: &Comm, dofs: usize, reps: usize, peer_inputs: Option<&Path>) -> Result<Value> {
    // the largest shared model when present, plus a generated 3D elasticity model
    let mut models: Vec<(String, femor_io::FeModel, f64)> = Vec::new();
    if let Some(spec) = super::shared_model_spec(false) {
        let shared = std::path::Path::new(super::SHARED_MODEL);
        let (m, _) = femor_io::import::import_mtx(comm, &spec, &Default::default())?;
        // halfway between the 10th and 11th elastic frequencies of CalculiX (modes 16, 17)
        let text = std::fs::read_to_string(shared.join("reference_freqs_free.txt"))?;
        let f: Vec<f64> =
            text.lines().filter(|l| !l.starts_with('#')).filter_map(|l| l.split_whitespace().nth(2)?.parse().ok()).collect();
        let hz = 0.5 * (f[15] + f[16]);
        models.push(("crankshaft-s (shared, CalculiX)".into(), m, hz));
    }
    let g = generate(comm, &GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, dofs))?;
    let hz = tenth_eleventh_hz(comm, &g)?;
    models.push((format!("generated tet10 crankshaft {}", g.n()), g, hz));
    let mut out = Vec::new();
    for (q, (name, m, hz)) in models.iter().enumerate() {
        let sigma = (2.0 * std::f64::consts::PI * hz).powi(2);
        let spd_shift = -(2.0 * std::f64::consts::PI).powi(2);
        let (apd, _) = DistCsr::linear_combination(comm, 1.0, &m.k, -spd_shift, &m.m)?;
        let (aind, _) = DistCsr::linear_combination(comm, 1.0, &m.k, -sigma, &m.m)?;
        let dir = peer_inputs.map(|d| d.join(format!("model-{q}")));
        if let Some(d) = &dir {
            write_peer_inputs(d, &apd, &aind, spd_shift, sigma)?;
            // the model itself, for `femor factor` in its own process beside the peers
            femor_io::h5store::write_model(comm, m, &d.join("model.h5"))?;
        }
        // one pattern, one analysis: the shape bound once, after the SPD case
        let (spd, bound) = measure(comm, &apd, false, reps, true)?;
        let (ind, _) = measure(comm, &aind, true, reps, false)?;
        let amalgamation = amalgamation_sweep(comm, &aind, reps)?;
        out.push(json!({"model": name, "shift_hz": hz, "spd_shift": spd_shift, "sigma": sigma, "spd": spd, "indefinite": ind,
            "shape_bound": bound, "amalgamation": amalgamation,
            "peer_inputs": dir.map(|d| d.display().to_string())}));
    }
    Ok(json!({"ranks": comm.size(), "threads": rayon::current_num_threads(), "gemm_gflops": gemm_rate(2000, 3), "models": out,
        "peak_rss_bytes": crate::util::peak_rss_per_rank(comm)}))
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    // 420 000 requested: the generator's nearest mesh has 421 425 DOF (the issue asks ≥ 400 k)
    let dofs = if quick { 20_000 } else { 420_000 };
    let mut extra = vec!["--dofs".to_string(), dofs.to_string(), "--reps".into(), reps.to_string()];
    let peer_dir = std::env::temp_dir().join("femor-bench-factor-peers");
    let with_peers = !quick && Path::new("../shared/peers/py_peers.py").is_file();
    if with_peers {
        extra.extend(["--peer-inputs".to_string(), peer_dir.display().to_string()]);
    }
    let mut v = run_worker(Layout { ranks: 1, threads: 2 }, "factor", &extra)?;
    // the peers after the worker, each in its own process, on the same matrices
    if with_peers {
        for m in v["models"].as_array_mut().context("models")? {
            if let Some(d) = m["peer_inputs"].as_str().map(PathBuf::from) {
                eprintln!("femor bench factor: peers on {}", m["model"].as_str().unwrap_or(""));
                m["peers"] = run_peers(&d, reps);
                m["femor_alone"] = json!({
                    "spd": femor_alone(&d, m["spd_shift"].as_f64().context("spd_shift")?),
                    "indefinite": femor_alone(&d, m["sigma"].as_f64().context("sigma")?),
                });
                let _ = std::fs::remove_dir_all(&d);
            }
        }
    }
    let gemm = v["gemm_gflops"].as_f64().unwrap_or(0.0);
    let mut md = format!(
        "Numeric factorization of A = K + (2π·1 Hz)²M (SPD) and A = K − σM (indefinite; σ halfway between the 10th and 11th elastic eigenfrequency: CalculiX's for the shared model, femor's Krylov–Schur's for the generated one), 1 rank × 2 threads. faer runs in the same process with femor's METIS permutation: sparse LLᵀ for the SPD case, sparse intranode LBLᵀ for the indefinite one. faer's dense GEMM (n = 2000) reaches {gemm:.1} GFLOP/s in the same run (best of three at its end: *% of GEMM*); *% of GEMM, paired* is the median (min–max) over the repetitions of each one's rate over faer's GEMM timed right before it (best of two).\n\n"
    );
    md.push_str("| model | case | n | femor factor (s) | faer factor (s) | femor / faer | femor GFLOP/s | % of GEMM | % of GEMM, paired | 24-RHS solve (s) | factor entries (pred.) | delayed | 2×2 | inertia −/+ | backward error |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|\n");
    for m in v["models"].as_array().unwrap() {
        for (case, key) in [("SPD", "spd"), ("indefinite", "indefinite")] {
            let r = &m[key];
            md.push_str(&format!(
                "| {} | {case} | {} | {:.3} ({:.3}–{:.3}) | {:.3} | {:.2} | {:.1} | {:.0} % | {} | {:.3} | {} ({}) | {} | {} | {}/{} | {:.1e} |\n",
                m["model"].as_str().unwrap(),
                r["n"],
                r["femor_factor_s"].as_f64().unwrap(),
                r["femor_factor_spread"][0].as_f64().unwrap(),
                r["femor_factor_spread"][1].as_f64().unwrap(),
                r["faer_factor_s"].as_f64().unwrap(),
                r["ratio_femor_over_faer"].as_f64().unwrap(),
                r["gflops"].as_f64().unwrap(),
                100.0 * r["gflops"].as_f64().unwrap() / gemm,
                paired_cell(r),
                r["femor_solve24_s"].as_f64().unwrap(),
                r["factor_entries"],
                r["predicted_factor_entries"],
                r["delayed_pivots"],
                r["two_by_two_pivots"],
                r["inertia"]["negative"],
                r["inertia"]["positive"],
                r["backward_error"].as_f64().unwrap()
            ));
        }
    }
    shape_bound_table(&v, gemm, &mut md);
    amalgamation_table(&v, gemm, &mut md);
    md.push_str(&format!(
        "\nPeak RSS of the worker (both models, femor and faer): {}.\n",
        crate::util::fmt_bytes(v["peak_rss_bytes"][0].as_u64().unwrap_or(0))
    ));
    peers_table(&v, &mut md);
    Ok((v, md))
}

#[cfg(test)]
mod tests {
    use super::*;
    use femor_multifrontal::symbolic::{analyze_pattern, LowerPattern};

    #[test]
    fn the_amalgamation_sweep_applies_each_setting_and_renders_against_the_default() {
        // 2D Laplacian plus a diagonal shift on a 30 × 30 grid (SPD: no delayed pivots, so
        // every setting's factor has exactly its predicted entries)
        let k = 30;
        let (mut r, mut c, mut x) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..k * k {
            let mut push = |j: usize, v: f64| {
                r.push(i);
                c.push(j);
                x.push(v);
            };
            push(i, 4.5);
            for j in [i.wrapping_sub(1), i + 1, i.wrapping_sub(k), i + k] {
                let neighbour = j < k * k && (j / k == i / k || j % k == i % k);
                if neighbour && j != i {
                    push(j, -1.0);
                }
            }
        }
        let comm = Comm::single();
        let map = femor_distmat::RowMap::uniform(k * k, 1);
        let a = DistCsr::from_triplets(&comm, map.clone(), map, &r, &c, &x).unwrap();
        let rows = amalgamation_sweep(&comm, &a, 2).unwrap();
        let rows = rows.as_array().unwrap();
        let names: Vec<&str> = rows.iter().map(|r| r["setting"].as_str().unwrap()).collect();
        assert_eq!(names, ["none", "tighter", "default", "looser", "loosest"]);
        let def = Analysis::new(&comm, &a, &AnalysisOptions::default()).unwrap();
        assert_eq!(rows[2]["factor_entries"].as_u64(), Some(def.prediction().factor_entries));
        for row in rows {
            let rule = amalgamation_settings().into_iter().find(|s| s.0 == row["setting"]).unwrap().1;
            let an = Analysis::new(&comm, &a, &AnalysisOptions { amalgamation: rule, ..Default::default() }).unwrap();
            assert_eq!(row["factor_entries"].as_u64(), Some(an.prediction().factor_entries));
            assert_eq!(row["fronts"].as_u64(), Some(an.prediction().n_fronts as u64));
            assert!(row["factor_s"].as_f64().unwrap() > 0.0);
        }
        let fronts = |q: usize| rows[q]["fronts"].as_u64().unwrap();
        assert!(fronts(0) > fronts(2) && fronts(2) > fronts(4), "looser settings merge more fronts");
        let v = json!({"models": [{"model": "grid", "amalgamation": rows}]});
        let mut md = String::new();
        amalgamation_table(&v, 100.0, &mut md);
        let default_row = md.lines().find(|l| l.starts_with("| grid | default |")).unwrap();
        assert!(default_row.contains("| 1.00 | — | 1.00 |"), "{default_row}");
        assert_eq!(md.lines().filter(|l| l.starts_with("| grid |")).count(), 5);
    }

    #[test]
    fn shape_buckets_are_exact_to_16_then_eight_per_octave() {
        assert!((0..=16).all(|x| shape_bucket(x) == x));
        let mut last = 0;
        for x in 17..5000 {
            let b = shape_bucket(x);
            assert!(b <= x && (x - b) * 8 < b, "{x} → {b}");
            assert!(b >= last);
            last = b;
        }
        let in_octave: std::collections::BTreeSet<usize> = (1024..2048).map(shape_bucket).collect();
        assert_eq!(in_octave.len(), 8);
    }

    #[test]
    fn shape_bound_counts_every_fronts_flops_once() {
        // 5-point Laplacian of a 24 × 24 grid: fronts of many shapes
        let k = 24;
        let (mut colptr, mut rowidx) = (vec![0], Vec::new());
        for j in 0..k * k {
            rowidx.push(j);
            if j % k + 1 < k {
                rowidx.push(j + 1);
            }
            if j + k < k * k {
                rowidx.push(j + k);
            }
            colptr.push(rowidx.len());
        }
        let sym = analyze_pattern(&LowerPattern { n: k * k, colptr, rowidx }, &Default::default()).unwrap();
        let b = shape_bound(&sym);
        let flops = b["flops"].as_f64().unwrap();
        assert!((flops - sym.prediction.flops).abs() <= 1e-9 * flops, "{flops} against {}", sym.prediction.flops);
        let (g, s) = (b["gflops"].as_f64().unwrap(), b["seconds"].as_f64().unwrap());
        assert!(g > 0.0 && g.is_finite() && (g * s * 1e9 - flops).abs() <= 1e-6 * flops);
        assert_eq!(b["flop_share_fronts_le_1000_rows"].as_f64(), Some(1.0));
        let shapes: std::collections::BTreeSet<(usize, usize)> = sym
            .fronts
            .iter()
            .filter(|f| f.ncols() > 0)
            .map(|f| (shape_bucket(f.ncols() + f.nrows_below()), shape_bucket(f.ncols())))
            .collect();
        assert_eq!(b["buckets"].as_u64(), Some(shapes.len() as u64));
    }
}
