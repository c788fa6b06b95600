//! Import of the shared CalculiX model (`../shared/models/crankshaft-s`): the CalculiX
//! matrix storage and the Matrix Market files beside it must give the same K and M (to the 14 digits both files print).

use std::path::PathBuf;

use femor_distmat::Comm;
use femor_io::import::{import_calculix, import_mtx, CalculixImport, ImportOptions, MtxImport};

fn model_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/models/crankshaft-s");
    assert!(d.is_dir(), "shared model directory {} is missing (CI provides ../shared beside the clone)", d.display());
    d
}

fn sorted_rows(a: &femor_distmat::DistCsr) -> Vec<Vec<(usize, f64)>> {
    (0..a.local_nrows())
        .map(|i| {
            let mut r: Vec<_> = a.row(i).collect();
            r.sort_by_key(|e| e.0);
            r
        })
        .collect()
}

/// The same matrix to the precision of the files: both print 14 significant digits and
/// differ in the last ones here and there (the Matrix Market files were made by another
/// program, which also dropped one cancellation-noise entry of 4e-9 next to 1e10), so
/// every entry, a missing one counting as zero, must agree to 1e-13 of its row's largest.
fn assert_same(a: &femor_distmat::DistCsr, b: &femor_distmat::DistCsr, what: &str) {
    let (ra, rb) = (sorted_rows(a), sorted_rows(b));
    assert_eq!(ra.len(), rb.len());
    let mut worst: f64 = 0.0;
    let mut pattern_diffs = 0;
    for (i, (x, y)) in ra.iter().zip(&rb).enumerate() {
        let scale = y.iter().fold(0.0f64, |m, e| m.max(e.1.abs()));
        let mut merged: std::collections::BTreeMap<usize, (f64, f64)> = std::collections::BTreeMap::new();
        for e in x {
            merged.entry(e.0).or_default().0 = e.1;
        }
        for e in y {
            merged.entry(e.0).or_default().1 = e.1;
        }
        pattern_diffs += merged.len() * 2 - x.len() - y.len();
        for (j, (p, q)) in merged {
            let rel = (p - q).abs() / scale;
            assert!(rel <= 1e-13, "{what} ({i}, {j}): {p} vs {q} (relative to the row's largest entry: {rel:.1e})");
            worst = worst.max(rel);
        }
    }
    assert!(pattern_diffs <= 4, "{what}: {pattern_diffs} entries stored in only one of the files");
    eprintln!("{what}: {pattern_diffs} entries in one file only, largest difference {worst:.2e} of the row scale");
}

#[test]
fn calculix_import_reproduces_matrix_market_exactly() {
    let d = model_dir();
    let comm = Comm::single();
    let opts = ImportOptions::default();
    let (ccx, _) = import_calculix(
        &comm,
        &CalculixImport { job: d.join("job_mat"), inp: Some(d.join("job_clamp.inp")), sets: vec![], nsets: vec!["NEND".into()] },
        &opts,
    )
    .unwrap();
    let (mm, _) = import_mtx(
        &comm,
        &MtxImport {
            k: d.join("K.mtx.gz"),
            m: d.join("M.mtx.gz"),
            nodes: Some(d.join("nodes.csv")),
            dofs: Some(d.join("dofs.csv")),
            sets: vec![("clamped".into(), d.join("clamped.txt")), ("interface".into(), d.join("interface.txt"))],
        },
        &opts,
    )
    .unwrap();
    assert_eq!(ccx.n(), 32_817);
    assert_eq!(ccx.n(), mm.n());
    assert_same(&ccx.k, &mm.k, "K");
    assert_same(&ccx.m, &mm.m, "M");
    assert_eq!(ccx.dofs, mm.dofs);
    assert_eq!(ccx.nodes, mm.nodes);
    // the deck's end-face node set is the clamped DOF set of the Matrix Market model
    assert_eq!(ccx.sets["NEND"], mm.sets["clamped"]);
    assert_eq!(mm.sets["interface"].len(), 24);
    // 1 141 829 stored entries of the lower triangle
    assert_eq!((mm.k.global_nnz(&comm) as usize + mm.n()) / 2, 1_141_829);
    let mass = mm.total_mass(&comm).unwrap();
    assert!((mass - 19.43).abs() < 0.01, "mass {mass}");
}

/// The shared model factors at an SPD and an indefinite shift with a backward error of at
/// most 1e-14 after refinement, and the inertia counts the modes below the shift (six
/// rigid-body modes plus the elastic ones CalculiX reports below it).
#[test]
fn shared_model_factors_to_backward_error_1e14() {
    use femor_distmat::{DistCsr, DistMultiVec};
    use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, RefineOptions};
    let d = model_dir();
    let comm = Comm::single();
    let (mm, _) = import_mtx(
        &comm,
        &MtxImport { k: d.join("K.mtx.gz"), m: d.join("M.mtx.gz"), ..Default::default() },
        &ImportOptions::default(),
    )
    .unwrap();
    let text = std::fs::read_to_string(d.join("reference_freqs_free.txt")).unwrap();
    let f: Vec<f64> =
        text.lines().filter(|l| !l.starts_with('#')).filter_map(|l| l.split_whitespace().nth(2)?.parse().ok()).collect();
    let (a0, _) = DistCsr::linear_combination(&comm, 1.0, &mm.k, (2.0 * std::f64::consts::PI).powi(2), &mm.m).unwrap();
    let analysis = Analysis::new(&comm, &a0, &AnalysisOptions::default()).unwrap();
    for (hz, below) in [(-1.0, 0usize), (0.5 * (f[15] + f[16]), 16)] {
        let sigma = (2.0 * std::f64::consts::PI * hz).powi(2) * hz.signum();
        let (a, _) = DistCsr::linear_combination(&comm, 1.0, &mm.k, -sigma, &mm.m).unwrap();
        let factor = Factor::new(&comm, &analysis, &a, &FactorOptions::default()).unwrap();
        assert_eq!(factor.inertia().negative, below, "eigenvalues below {hz} Hz");
        let b = DistMultiVec::from_fn(&comm, a.row_map().clone(), 4, |i, c| (((i * 13 + c * 7) % 31) as f64) - 15.0);
        let (_, rep) = factor.solve_refined(&comm, &a, &b, &RefineOptions::default()).unwrap();
        assert!(rep.backward_error.iter().all(|&e| e <= 1e-14), "backward errors {:?}", rep.backward_error);
    }
}

fn reference(file: &str) -> Vec<f64> {
    std::fs::read_to_string(model_dir().join(file))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split_whitespace().nth(1).unwrap().parse().unwrap())
        .collect()
}

fn shared_model(comm: &Comm) -> femor_io::model::FeModel {
    let d = model_dir();
    import_mtx(
        comm,
        &MtxImport {
            k: d.join("K.mtx.gz"),
            m: d.join("M.mtx.gz"),
            nodes: Some(d.join("nodes.csv")),
            dofs: Some(d.join("dofs.csv")),
            sets: vec![("clamped".into(), d.join("clamped.txt")), ("interface".into(), d.join("interface.txt"))],
        },
        &ImportOptions::default(),
    )
    .unwrap()
    .0
}

/// The first 40 modes, free-free and clamped, within 1e-6 of CalculiX's (which prints 7
/// digits), proven complete by the inertia count, with n_sol ≤ 80 for n_BS = 1 (free); the
/// singular M is reported; every block size gives the same eigenvalues.
#[test]
fn shared_model_eigenfrequencies_match_calculix() {
    use femor_eigen::{mass_check, nearest_eigenpairs, DriverOptions, KrylovSchurOptions, ShiftedMatrix};
    use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};
    let comm = Comm::single();
    let model = shared_model(&comm);
    for (fix, file) in [(None, "reference_freqs_free.txt"), (Some("clamped"), "reference_freqs_clamped.txt")] {
        let refs = reference(file);
        let p = femor_mor::Problem::new(&comm, &model, fix).unwrap();
        let sigma = femor_eigen::default_shift(&comm, &p.k, &p.m);
        let mut a = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma).unwrap();
        let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
        let fo = FactorOptions::default();
        if fix.is_none() {
            let mc = mass_check(&comm, &mut a, &p.k, &p.m, &analysis, &fo).unwrap();
            assert_eq!(mc.null_dimension, 3, "the shared M has a 3-dimensional null space");
        }
        let f = a.factor(&comm, &analysis, &fo).unwrap();
        let blocks: &[usize] = if fix.is_none() { &[1, 2, 4, 8] } else { &[1] };
        let mut first: Option<Vec<f64>> = None;
        for &b in blocks {
            let ks = KrylovSchurOptions { nev: 40, block_size: b, ..Default::default() };
            let r = nearest_eigenpairs(
                &comm,
                &p.k,
                &p.m,
                &analysis,
                &mut a,
                &f,
                sigma,
                None,
                &DriverOptions { ks, ..Default::default() },
            )
            .unwrap();
            let c = r.completeness.as_ref().unwrap();
            assert!(c.complete, "{fix:?}, n_BS = {b}: {}", c.message);
            let ev = &r.solution.eigenvalues;
            assert!(r.solution.residuals.iter().all(|&x| x <= 1e-8), "{fix:?} b = {b}: {:?}", r.solution.residuals);
            let flex0 = if fix.is_none() { 6 } else { 0 };
            for j in 0..flex0 {
                assert!(ev[j].abs() < 1e-9 * refs[6], "rigid-body mode {j}: λ = {}", ev[j]);
            }
            for j in flex0..40 {
                let e = (ev[j] - refs[j]).abs() / refs[j];
                assert!(e < 1e-6, "{fix:?} b = {b}: mode {}: {} vs CalculiX {} ({e:.1e})", j + 1, ev[j], refs[j]);
            }
            if b == 1 && fix.is_none() {
                assert!(r.solution.stats.n_solves <= 80, "n_sol = {}", r.solution.stats.n_solves);
            }
            match &first {
                None => first = Some(ev.clone()),
                Some(f0) => {
                    for j in flex0..40 {
                        assert!((ev[j] - f0[j]).abs() <= 1e-8 * f0[j], "n_BS = {b}: mode {} differs from n_BS = 1", j + 1);
                    }
                }
            }
        }
    }
}

/// 80 fixed-interface modes of the shared model (the Craig–Bampton inner part, σ = 0):
/// from σ = 0 the far end of the range would stall at the residual floor of the solves'
/// accuracy, so they come from planned windows (the lowest 40 from σ, then windows by
/// inertia counts); all 80 pass τ on their true residuals and the inertia counts prove the
/// set complete.
#[test]
fn far_modes_are_finished_by_slicing() {
    use femor_distmat::IndexSet;
    use femor_eigen::{nearest_eigenpairs, DriverOptions, KrylovSchurOptions, ShiftedMatrix};
    use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};
    let comm = Comm::single();
    let model = shared_model(&comm);
    let b = IndexSet::from_global_list(&comm, model.k.row_map().clone(), &model.sets["interface"]).unwrap();
    let i = b.complement(&comm);
    let k = model.k.extract(&comm, &i, &i, None).unwrap();
    let m = model.m.extract(&comm, &i, &i, None).unwrap();
    let mut a = ShiftedMatrix::new(&comm, &k, &m, 0.0).unwrap();
    let an = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let f = a.factor(&comm, &an, &FactorOptions::default()).unwrap();
    let opts = DriverOptions { ks: KrylovSchurOptions { nev: 80, ..Default::default() }, ..Default::default() };
    let r = nearest_eigenpairs(&comm, &k, &m, &an, &mut a, &f, 0.0, None, &opts).unwrap();
    let c = r.completeness.unwrap();
    assert!(c.complete, "{}", c.message);
    assert!(r.solution.eigenvalues.len() >= 80);
    assert!(r.solution.residuals.iter().all(|&x| x <= 1e-8), "{:?}", r.solution.residuals);
    assert!(r.solution.eigenvalues.windows(2).all(|w| w[0] <= w[1]));
    eprintln!("slices {}, rounds {}, n_sol {}", r.slices, r.rounds, r.solution.stats.n_solves);
}

/// The stability suite's case on the shared model: factor, refined solve, inertia against
/// CalculiX's eigenvalue count, 20 modes against CalculiX's frequencies, femor's mass check
/// against an independent null(M) basis, M-orthonormal and purified eigenvectors, and the
/// reductions.
#[test]
fn calculix_singular_mass_case_meets_the_stability_bar() {
    use femor_tests::stability::{calculix_case, run_case, SuiteOptions};
    let comm = Comm::single();
    let case = calculix_case(&comm, &model_dir()).unwrap();
    let r = run_case(&comm, &case, &SuiteOptions::default());
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert!(r.passed(), "{}", r.verdict);
    assert_eq!(r.mass_null_femor, Some(3));
}
