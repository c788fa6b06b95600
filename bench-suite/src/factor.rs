//! Suite `factor`: femor's multifrontal LDLᵀ against faer's sparse LLᵀ (SPD shift) and
//! faer's sparse LBLᵀ (indefinite shift) in the same process, with the same ordering
//! (femor's METIS permutation handed to faer), and against faer's dense GEMM rate.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, SymmetricOrdering};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Mat, Par, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_eigen::{nearest_eigenpairs, DriverOptions, KrylovSchurOptions, ShiftedMatrix};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::symbolic::Amalgamation;
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, RefineOptions, RefinementReport};
use serde_json::{json, Value};

use super::{run_worker, Layout};
use crate::util::median_spread;

/// faer's dense GEMM rate (GFLOP/s) for n × n matrices with the current thread count.
pub fn gemm_rate(n: usize, reps: usize) -> f64 {
    let a = Mat::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 13) as f64);
    let b = Mat::<f64>::from_fn(n, n, |i, j| ((i + 2 * j) % 11) as f64);
    let mut c = Mat::<f64>::zeros(n, n);
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(2) {
        let t = Instant::now();
        faer::linalg::matmul::matmul(c.as_mut(), faer::Accum::Replace, a.as_ref(), b.as_ref(), 1.0, Par::rayon(0));
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&c);
    2.0 * (n as f64).powi(3) / best / 1e9
}

/// Bucket of a front dimension: exact to 16, then 8 buckets per octave (≤ 12.5 % wide).
fn shape_bucket(x: usize) -> usize {
    if x <= 16 {
        return x;
    }
    let shift = x.ilog2() - 3;
    x >> shift << shift
}

/// Best seconds of `f` over at least 5 ms in all and at least two calls, or one call of over
/// 20 ms (at most 200 calls): the 421 k-DOF model's large fronts timed twice took a minute.
fn best_seconds(mut f: impl FnMut()) -> f64 {
    let (mut best, mut total, mut calls) = (f64::INFINITY, 0.0, 0);
    while (calls < 2 && total < 20e-3) || (total < 5e-3 && calls < 200) {
        let t = Instant::now();
        f();
        let s = t.elapsed().as_secs_f64();
        best = best.min(s);
        total += s;
        calls += 1;
    }
    best
}

/// faer's best GEMM rate (GFLOP/s) on all threads for C (m × m) += A (m × k) B (k × m): one
/// GEMM on every thread, or one sequential GEMM per thread side by side, whichever is faster.
fn shape_gemm_rate(m: usize, k: usize) -> f64 {
    let threads = rayon::current_num_threads().max(1);
    let a = Mat::<f64>::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 13) as f64 * 0.1);
    let b = Mat::<f64>::from_fn(k, m, |i, j| ((i + 2 * j) % 11) as f64 * 0.1);
    let mut cs: Vec<Mat<f64>> = (0..threads).map(|_| Mat::zeros(m, m)).collect();
    let flops = 2.0 * (m * m * k) as f64;
    let one = best_seconds(|| {
        faer::linalg::matmul::matmul(cs[0].as_mut(), faer::Accum::Add, a.as_ref(), b.as_ref(), 1.0, Par::rayon(0))
    });
    let side_by_side = best_seconds(|| {
        use rayon::prelude::*;
        cs.par_iter_mut()
            .for_each(|c| faer::linalg::matmul::matmul(c.as_mut(), faer::Accum::Add, a.as_ref(), b.as_ref(), 1.0, Par::Seq))
    });
    std::hint::black_box(&cs);
    (flops / one).max(threads as f64 * flops / side_by_side) / 1e9
}

/// An upper bound on the numeric phase's rate for this assembly tree on this machine: every
/// front's flops at faer's best GEMM rate for its bounding shape (m rows, k fully summed
/// columns: an m × k by k × m product, shapes bucketed 8 per octave and timed at the
/// bucket's largest m and k), on every thread at once, with assembly, pivoting and copies
/// free. GFLOP/s, the seconds it implies, and the share of the flops in fronts of ≤ 1000 rows.
pub fn shape_bound(sym: &femor_multifrontal::Symbolic) -> Value {
    use std::collections::BTreeMap;
    // bucket → (largest m, largest k, flops)
    let mut buckets: BTreeMap<(usize, usize), (usize, usize, f64)> = BTreeMap::new();
    let (mut total, mut small) = (0.0, 0.0);
    for f in &sym.fronts {
        let (m, k) = (f.ncols() + f.nrows_below(), f.ncols());
        if k == 0 {
            continue;
        }
        let fl = femor_multifrontal::symbolic::front_flops(m, k);
        let e = buckets.entry((shape_bucket(m), shape_bucket(k))).or_insert((0, 0, 0.0));
        (e.0, e.1, e.2) = (e.0.max(m), e.1.max(k), e.2 + fl);
        total += fl;
        if m <= 1000 {
            small += fl;
        }
    }
    let t = Instant::now();
    let seconds: f64 = buckets.values().map(|&(m, k, fl)| fl / (shape_gemm_rate(m, k) * 1e9)).sum();
    json!({"gflops": total / seconds / 1e9, "seconds": seconds, "flops": total, "buckets": buckets.len(),
        "flop_share_fronts_le_1000_rows": small / total, "measured_in_s": t.elapsed().as_secs_f64()})
}

/// The lower triangle of A by columns in the original numbering.
fn lower_csc(a: &DistCsr) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let n = a.nrows();
    let mut colptr = vec![0usize];
    let mut rows = Vec::new();
    let mut vals = Vec::new();
    for j in 0..n {
        let mut col: Vec<(usize, f64)> = a.row(j).filter(|&(i, _)| i >= j).collect();
        col.sort_unstable_by_key(|e| e.0);
        for (i, v) in col {
            rows.push(i);
            vals.push(v);
        }
        colptr.push(rows.len());
    }
    (colptr, rows, vals)
}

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

/// The peers' input format (`../shared/peers/prep.py`): magic, n, nnz, colptr (i64),
/// row indices (i32), values (f64) of the lower triangle by columns, little endian.
fn write_lcsc(path: &Path, a: &DistCsr) -> Result<()> {
    let (colptr, rows, vals) = lower_csc(a);
    let mut buf: Vec<u8> = Vec::with_capacity(24 + 8 * colptr.len() + 12 * rows.len());
    buf.extend_from_slice(b"LCSC0001");
    buf.extend_from_slice(&(a.nrows() as i64).to_le_bytes());
    buf.extend_from_slice(&(rows.len() as i64).to_le_bytes());
    colptr.iter().for_each(|&p| buf.extend_from_slice(&(p as i64).to_le_bytes()));
    rows.iter().for_each(|&r| buf.extend_from_slice(&(r as i32).to_le_bytes()));
    vals.iter().for_each(|&v| buf.extend_from_slice(&v.to_le_bytes()));
    crate::util::write_atomic(path, &buf).with_context(|| format!("writing {}", path.display()))
}

/// The benchmarks' 24 right-hand sides (the ones [`time_solve24`] solves), entry (i, c).
fn rhs24(i: usize, c: usize) -> f64 {
    (((i * 31 + c * 17) % 97) as f64) / 97.0 - 0.5
}

/// A_pd, A_ind, the right-hand sides (n × 24 column-major) and the shifts in `dir/bench/`,
/// as the peer scripts read them.
fn write_peer_inputs(dir: &Path, apd: &DistCsr, aind: &DistCsr, sigma_pd: f64, sigma_ind: f64) -> Result<()> {
    let b = dir.join("bench");
    std::fs::create_dir_all(&b).with_context(|| format!("creating {}", b.display()))?;
    write_lcsc(&b.join("A_pd.csc"), apd)?;
    write_lcsc(&b.join("A_ind.csc"), aind)?;
    let n = apd.nrows();
    let mut rhs = Vec::with_capacity(8 * 24 * n);
    for c in 0..24 {
        (0..n).for_each(|i| rhs.extend_from_slice(&rhs24(i, c).to_le_bytes()));
    }
    crate::util::write_atomic(&b.join("rhs24.bin"), &rhs)?;
    let info = json!({"n": n, "sigma_pd": sigma_pd, "sigma_ind": sigma_ind, "written_by": "femor bench factor"});
    crate::util::write_atomic(&b.join("sigma.json"), info.to_string().as_bytes())?;
    Ok(())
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
    let f: Vec<f64> = r.solution.eigenvalues.iter().map(|&l| femor_mor::dense::hz(l)).collect();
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

/// Builds the MUMPS driver of `../shared/peers/` (sequential Debian MUMPS 5.5.1, METIS)
/// once into `dir`.
fn mumps_driver(dir: &Path) -> Result<PathBuf> {
    let exe = dir.join("mumps_bench");
    if exe.is_file() {
        return Ok(exe);
    }
    std::fs::create_dir_all(dir)?;
    let src = Path::new("../shared/peers/mumps/mumps_bench.c");
    anyhow::ensure!(src.is_file(), "{} is missing", src.display());
    let out = Command::new("gcc")
        .args(["-O2", "-I/usr/include/mumps_seq", "-o"])
        .arg(&exe)
        .arg(src)
        .args(["-ldmumps_seq", "-lmumps_common_seq", "-lmpiseq_seq", "-lpord_seq", "-lmetis", "-lm"])
        .output()
        .context("running gcc")?;
    anyhow::ensure!(
        out.status.success(),
        "building mumps_bench: {}",
        String::from_utf8_lossy(&out.stderr).lines().next().unwrap_or("")
    );
    Ok(exe)
}

/// Each peer `reps` times on one model's inputs: MUMPS LDLᵀ of A_ind (SYM = 2) and of A_pd
/// (SYM = 1), CHOLMOD's supernodal LLᵀ of A_pd, MKL PARDISO's LDLᵀ of A_ind (Bunch–Kaufman,
/// pypardiso), all with METIS, 2 threads.
fn run_peers(dir: &Path, reps: usize) -> Value {
    let b = dir.join("bench");
    let (ind, pd, rhs) = (b.join("A_ind.csc"), b.join("A_pd.csc"), b.join("rhs24.bin"));
    let s = |p: &Path| p.display().to_string();
    let mumps = mumps_driver(&std::env::temp_dir().join("femor-peers"));
    let runs = |cmd: &str, args: &[String]| -> Value {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        Value::Array((0..reps).map(|_| super::eigen::peer(cmd, &a)).collect())
    };
    let mut v = json!({});
    match &mumps {
        Ok(exe) => {
            let exe = s(exe);
            v["mumps_indefinite"] = runs(&exe, &[s(&ind), s(&rhs), "metisu".into(), "2".into()]);
            v["mumps_spd"] = runs(&exe, &[s(&pd), s(&rhs), "metisu".into(), "1".into()]);
        }
        Err(e) => v["mumps_error"] = json!(e.to_string()),
    }
    v["cholmod_spd"] = runs("python3", &["../shared/peers/py_peers.py".into(), "cholmod".into(), s(dir), "metis".into()]);
    v["pardiso_indefinite"] = runs("python3", &["../shared/peers/py_peers.py".into(), "pardiso".into(), s(dir)]);
    v
}

/// `femor factor` in its own process on the model of `dir` at shift λ, like a peer: read,
/// analyse, factor, solve the 24 right-hand sides and refine; its JSON (peak RSS and the
/// times of every phase), or the error.
fn femor_alone(dir: &Path, lambda: f64) -> Value {
    let run = || -> Result<Value> {
        let mut cmd = super::femor_command(Layout { ranks: 1, threads: 2 })?;
        cmd.arg("factor").arg(dir.join("model.h5")).arg(format!("--shift={lambda:e}")).args(["--nrhs", "24", "--json"]);
        let out = cmd.output().context("starting femor factor")?;
        anyhow::ensure!(out.status.success(), "femor factor failed: {}", String::from_utf8_lossy(&out.stderr));
        Ok(serde_json::from_slice(&out.stdout)?)
    };
    run().unwrap_or_else(|e| json!({"error": format!("{e:#}")}))
}

/// Median of a peer's runs of `key` (None when every run failed).
fn peer_median(runs: &Value, key: &str) -> Option<(f64, f64, f64)> {
    let x: Vec<f64> = runs.as_array()?.iter().filter_map(|r| r[key].as_f64()).collect();
    (!x.is_empty()).then(|| median_spread(&x))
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

/// "median % (min–max)" of the repetitions' rates over the GEMM timed right before each, or
/// "—" in results written before it was measured.
fn paired_cell(r: &Value) -> String {
    match (r["of_gemm_paired"].as_f64(), r["of_gemm_paired_spread"][0].as_f64(), r["of_gemm_paired_spread"][1].as_f64()) {
        (Some(m), Some(lo), Some(hi)) => format!("{:.0} % ({:.0}–{:.0})", 100.0 * m, 100.0 * lo, 100.0 * hi),
        _ => "—".into(),
    }
}

/// Each model's [`shape_bound`] beside the GEMM rate and femor's rate.
fn shape_bound_table(v: &Value, gemm: f64, md: &mut String) {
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

/// Each model's [`amalgamation_sweep`], against the default setting and MUMPS's entries.
fn amalgamation_table(v: &Value, gemm: f64, md: &mut String) {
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
fn peers_table(v: &Value, md: &mut String) {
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
