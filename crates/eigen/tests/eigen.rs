//! Block Krylov–Schur and block Arnoldi against dense generalized eigendecompositions.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec, IndexSet, RowMap};
use femor_eigen::{
    block_arnoldi, check_completeness, krylov_schur, mass_check, nearest_eigenpairs, rigid::rigid_body_modes, DriverOptions,
    ExpansionPoint, InnerProduct, KrylovSchurOptions, ShiftInvert, ShiftedMatrix,
};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};

fn dense(a: &DistCsr) -> Mat<f64> {
    let n = a.nrows();
    let mut d = Mat::zeros(n, n);
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            d[(i, j)] += v;
        }
    }
    d
}

/// Eigenvalues of (K, M) for SPD M, ascending.
fn dense_gen_eigs(k: &Mat<f64>, m: &Mat<f64>) -> Vec<f64> {
    let l = m.llt(Side::Lower).unwrap();
    let lf = l.L();
    let n = k.nrows();
    // C = L⁻¹ K L⁻ᵀ
    let mut x = k.clone();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, x.as_mut(), faer::Par::Seq);
    let mut xt = x.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, xt.as_mut(), faer::Par::Seq);
    let c = Mat::from_fn(n, n, |i, j| 0.5 * (xt[(i, j)] + xt[(j, i)]));
    c.self_adjoint_eigenvalues(Side::Lower).unwrap()
}

struct Problem {
    k: DistCsr,
    m: DistCsr,
}

fn bar(target: usize, aspect: f64) -> (femor_io::model::FeModel, Problem) {
    let comm = Comm::single();
    let mut spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, target);
    spec.aspect = aspect;
    let model = generate(&comm, &spec).unwrap();
    let p = Problem { k: model.k.clone(), m: model.m.clone() };
    (model, p)
}

fn solve(p: &Problem, sigma: f64, opts: &KrylovSchurOptions) -> (femor_eigen::EigenSolution, usize) {
    let comm = Comm::single();
    let a = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let f = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let below = f.inertia().negative;
    let mut op = ShiftInvert::new(&p.m, &f, sigma);
    (krylov_schur(&comm, &mut op, &p.k, &p.m, opts, None).unwrap(), below)
}

#[test]
fn free_bar_matches_dense_for_every_block_size() {
    let (_, p) = bar(900, 10.0);
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let scale = reference[6];
    let sigma = femor_eigen::default_shift(&Comm::single(), &p.k, &p.m);
    for b in [1, 2, 4, 8] {
        let opts = KrylovSchurOptions { nev: 16, block_size: b, tol: 1e-10, ..Default::default() };
        let (sol, _) = solve(&p, sigma, &opts);
        assert_eq!(sol.eigenvalues.len(), 16);
        for (j, (&l, &r)) in sol.eigenvalues.iter().zip(&reference).enumerate() {
            let tol = if j < 6 { 1e-8 * scale } else { 1e-8 * r };
            assert!((l - r).abs() <= tol, "block size {b}: λ_{j} = {l:e}, dense {r:e}");
        }
        assert!(sol.residuals.iter().all(|&r| r <= 1e-10), "b = {b}: residuals {:?}", sol.residuals);
        // M-orthonormal
        let comm = Comm::single();
        let g = DistMultiVec::gram_a(&comm, &sol.vectors, &p.m, &sol.vectors).unwrap();
        for i in 0..16 {
            for j in 0..16 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((g[(i, j)] - e).abs() < 1e-8, "b = {b}: (VᵀMV)[{i},{j}] = {}", g[(i, j)]);
            }
        }
    }
}

#[test]
fn restarts_and_locking_reach_the_same_values() {
    let (_, p) = bar(900, 10.0);
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let sigma = femor_eigen::default_shift(&Comm::single(), &p.k, &p.m);
    // a basis barely larger than n_EV forces many restarts
    let opts = KrylovSchurOptions { nev: 12, block_size: 2, basis_size: Some(18), tol: 1e-9, ..Default::default() };
    let (sol, _) = solve(&p, sigma, &opts);
    assert!(sol.stats.n_restarts > 0);
    for j in 6..12 {
        assert!((sol.eigenvalues[j] - reference[j]).abs() <= 1e-8 * reference[j]);
    }
}

/// A target at or below 0 (−(2π·1 Hz)² and far below) is factored at the default shift
/// and still gets the pairs nearest it, proven; an indefinite K (no shift at or below 0
/// is below its spectrum) is factored at the target itself.
#[test]
fn a_target_at_or_below_zero_is_factored_at_the_default_shift() {
    let (_, p) = bar(900, 10.0);
    let comm = Comm::single();
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let default = femor_eigen::default_shift(&comm, &p.k, &p.m);
    let fopts = FactorOptions::default();
    for target in [-(2.0 * std::f64::consts::PI).powi(2), 0.0, -1e3 * reference[40]] {
        let mut shifted = ShiftedMatrix::new(&comm, &p.k, &p.m, target).unwrap();
        let analysis = Analysis::new(&comm, &shifted.a, &AnalysisOptions::default()).unwrap();
        let (f, sigma) = shifted.factor_for_target(&comm, &p.k, &p.m, &analysis, &fopts, target).unwrap();
        assert_eq!(sigma, default, "target {target:e}");
        let dopts = DriverOptions {
            ks: KrylovSchurOptions { nev: 16, block_size: 4, ..Default::default() },
            target: Some(target),
            ..Default::default()
        };
        let r = nearest_eigenpairs(&comm, &p.k, &p.m, &analysis, &mut shifted, &f, sigma, None, &dopts).unwrap();
        let c = r.completeness.unwrap();
        assert!(c.complete && c.lo < target && c.hi > reference[15], "target {target:e}: {}", c.message);
        let found = r.solution.eigenvalues.len();
        assert!((16..=18).contains(&found), "target {target:e}: {found} pairs (n_EV 16, a cut cluster whole)");
        for j in 6..found {
            assert!((r.solution.eigenvalues[j] - reference[j]).abs() <= 1e-8 * reference[j], "target {target:e}, λ_{j}");
        }
    }
    // K − 2λ₇M: its lowest eigenvalues lie at −2λ₇ … −λ₇, the default shift inside the spectrum
    let lift = 2.0 * reference[6];
    let k2 = ShiftedMatrix::new(&comm, &p.k, &p.m, lift).unwrap().a;
    let mut shifted = ShiftedMatrix::new(&comm, &k2, &p.m, 0.0).unwrap();
    let analysis = Analysis::new(&comm, &shifted.a, &AnalysisOptions::default()).unwrap();
    let (f, sigma) = shifted.factor_for_target(&comm, &k2, &p.m, &analysis, &fopts, 0.0).unwrap();
    assert_eq!(sigma, 0.0);
    assert_eq!(f.inertia().negative, reference.iter().filter(|&&l| l < lift).count());
}

/// Factored just below the rigid-body modes the far pairs stall (their estimates can be
/// copies of found pairs); what comes back is never called complete with fewer than n_EV,
/// and what is called complete is right.
#[test]
fn a_factor_at_the_rigid_body_modes_is_never_complete_and_short() {
    let (_, p) = bar(900, 10.0);
    let comm = Comm::single();
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let sigma = -1e-8 * reference[6];
    let mut shifted = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma).unwrap();
    let analysis = Analysis::new(&comm, &shifted.a, &AnalysisOptions::default()).unwrap();
    let (f, sigma) = shifted.factor_near(&comm, &p.k, &p.m, &analysis, &FactorOptions::default(), sigma).unwrap();
    let dopts = DriverOptions {
        ks: KrylovSchurOptions { nev: 16, block_size: 4, tol: 1e-9, ..Default::default() },
        ..Default::default()
    };
    let r = nearest_eigenpairs(&comm, &p.k, &p.m, &analysis, &mut shifted, &f, sigma, None, &dopts).unwrap();
    let c = r.completeness.unwrap();
    let found = r.solution.eigenvalues.len();
    if c.complete {
        assert!(found >= 16, "complete with {found} pairs: {}", c.message);
        for j in 6..found {
            assert!((r.solution.eigenvalues[j] - reference[j]).abs() <= 1e-8 * reference[j], "λ_{j}");
        }
    } else {
        assert!(found < 16 || c.expected != c.found, "{}", c.message);
    }
}

#[test]
fn clamped_bar_and_completeness_check() {
    let (model, p) = bar(900, 10.0);
    let comm = Comm::single();
    let fixed = IndexSet::from_global_list(&comm, p.k.row_map().clone(), &model.sets["clamped"]).unwrap();
    let free = fixed.complement(&comm);
    let k = p.k.extract(&comm, &free, &free, None).unwrap();
    let m = p.m.extract(&comm, &free, &free, None).unwrap();
    let reference = dense_gen_eigs(&dense(&k), &dense(&m));
    // σ = 0 is fine for a clamped body
    let a = ShiftedMatrix::new(&comm, &k, &m, 0.0).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let f = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let mut op = ShiftInvert::new(&m, &f, 0.0);
    let opts = KrylovSchurOptions { nev: 9, block_size: 3, ..Default::default() };
    let sol = krylov_schur(&comm, &mut op, &k, &m, &opts, None).unwrap();
    for j in 0..9 {
        assert!((sol.eigenvalues[j] - reference[j]).abs() <= 1e-7 * reference[j]);
    }
    let lmax = sol.eigenvalues[8];
    let hi = 0.5 * (lmax + sol.next_estimate.unwrap());
    let mut shifted = a;
    let c =
        check_completeness(&comm, &mut shifted, &k, &m, &analysis, &FactorOptions::default(), &sol.eigenvalues, 0.0, Some(0), hi)
            .unwrap();
    assert!(c.complete, "{}", c.message);
    assert_eq!(c.expected, 9);
    // a window that holds an eigenvalue we do not report is caught
    let c = check_completeness(
        &comm,
        &mut shifted,
        &k,
        &m,
        &analysis,
        &FactorOptions::default(),
        &sol.eigenvalues[..8],
        0.0,
        Some(0),
        hi,
    )
    .unwrap();
    assert!(!c.complete && c.expected == 9 && c.found == 8, "{}", c.message);
    // n_EV = 10 cuts the double pair λ₁₀ = λ₁₁: the driver returns the pair whole
    let dopts = DriverOptions { ks: KrylovSchurOptions { nev: 10, ..Default::default() }, ..Default::default() };
    let r = nearest_eigenpairs(&comm, &k, &m, &analysis, &mut shifted, &f, 0.0, None, &dopts).unwrap();
    let c = r.completeness.unwrap();
    assert!(c.complete, "{}", c.message);
    assert_eq!(r.solution.eigenvalues.len(), 11);
    for j in 0..11 {
        assert!((r.solution.eigenvalues[j] - reference[j]).abs() <= 1e-7 * reference[j]);
    }
}

#[test]
fn cube_multiplicities_are_found_in_full() {
    let (_, p) = bar(1500, 1.0);
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let sigma = femor_eigen::default_shift(&Comm::single(), &p.k, &p.m);
    // flexible part of the lowest 20 of a cube: multiple eigenvalues by symmetry
    let flex = &reference[6..20];
    let multiple = flex.windows(2).filter(|w| (w[1] - w[0]).abs() < 1e-9 * w[1]).count();
    assert!(multiple >= 3, "the cube should have repeated eigenvalues: {flex:?}");
    let comm = Comm::single();
    let mut a = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let f = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    // n_EV = 20 is followed by a triple eigenvalue: 21 is the safe count here
    for b in [4, 1] {
        let ks = KrylovSchurOptions { nev: 20, block_size: b, tol: 1e-10, ..Default::default() };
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
        assert!(c.complete, "b = {b}: {}", c.message);
        // a block as large as the multiplicity needs no second round
        if b == 4 {
            assert_eq!(r.rounds, 1);
        }
        let sol = r.solution;
        for j in 6..20 {
            assert!(
                (sol.eigenvalues[j] - reference[j]).abs() <= 1e-8 * reference[j],
                "b = {b}: λ_{j} = {:e}, dense {:e}",
                sol.eigenvalues[j],
                reference[j]
            );
        }
    }
}

#[test]
fn exact_rigid_body_modes_deflate() {
    let (model, p) = bar(900, 10.0);
    let comm = Comm::single();
    let nodes = model.nodes.as_ref().unwrap();
    let coords: Vec<[f64; 3]> = model.dofs.node.iter().map(|&id| nodes.coord(id).unwrap()).collect();
    let dirs: Vec<u8> = model.dofs.dir.iter().map(|&d| d - 1).collect();
    let rb = rigid_body_modes(&comm, p.k.row_map(), &coords, &dirs, [0.5, 0.0, 0.0], &p.m).unwrap();
    assert_eq!(rb.ncols(), 6);
    let kr = DistMultiVec::gram_a(&comm, &rb, &p.k, &rb).unwrap();
    let knorm = p.k.norm_one(&comm);
    for i in 0..6 {
        assert!(kr[(i, i)].abs() < 1e-9 * knorm, "rigid mode {i} strains: {}", kr[(i, i)]);
    }
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let sigma = femor_eigen::default_shift(&comm, &p.k, &p.m);
    let a = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let f = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let mut op = ShiftInvert::new(&p.m, &f, sigma);
    let opts = KrylovSchurOptions { nev: 12, ..Default::default() };
    let sol = krylov_schur(&comm, &mut op, &p.k, &p.m, &opts, Some((&rb, &[0.0; 6]))).unwrap();
    for j in 6..12 {
        assert!((sol.eigenvalues[j] - reference[j]).abs() <= 1e-8 * reference[j]);
    }
}

#[test]
fn singular_mass_is_reported_and_does_not_pollute() {
    // K = tridiag(−1, 2, −1) + 0.1 I, M = diag with every fourth entry zero (massless DOF)
    let comm = Comm::single();
    let n = 60;
    let map = RowMap::uniform(n, 1);
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for i in 0..n {
        r.push(i);
        c.push(i);
        v.push(2.1);
        if i > 0 {
            r.extend([i, i - 1]);
            c.extend([i - 1, i]);
            v.extend([-1.0, -1.0]);
        }
    }
    let k = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &r, &c, &v).unwrap();
    let ids: Vec<usize> = (0..n).collect();
    let md: Vec<f64> = (0..n).map(|i| if i % 4 == 3 { 0.0 } else { 1.0 + 0.01 * i as f64 }).collect();
    let m = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &ids, &ids, &md).unwrap();
    // reference: finite eigenvalues from the Schur complement onto the massive DOF
    let kd = dense(&k);
    let mass: Vec<usize> = (0..n).filter(|i| i % 4 != 3).collect();
    let zero: Vec<usize> = (0..n).filter(|i| i % 4 == 3).collect();
    let kmm = Mat::from_fn(mass.len(), mass.len(), |i, j| kd[(mass[i], mass[j])]);
    let kmz = Mat::from_fn(mass.len(), zero.len(), |i, j| kd[(mass[i], zero[j])]);
    let kzz = Mat::from_fn(zero.len(), zero.len(), |i, j| kd[(zero[i], zero[j])]);
    let x = kzz.partial_piv_lu().solve(kmz.transpose());
    let schur = &kmm - &kmz * &x;
    let mm = Mat::from_fn(mass.len(), mass.len(), |i, j| if i == j { md[mass[i]] } else { 0.0 });
    let reference = dense_gen_eigs(&schur, &mm);

    let mut a = ShiftedMatrix::new(&comm, &k, &m, -0.01).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let mc = mass_check(&comm, &mut a, &k, &m, &analysis, &FactorOptions::default()).unwrap();
    assert_eq!(mc.null_dimension, zero.len());
    // static pivoting would replace the null pivots that count the null space: not used
    let stat = FactorOptions { static_pivoting: true, ..Default::default() };
    assert_eq!(mass_check(&comm, &mut a, &k, &m, &analysis, &stat).unwrap().null_dimension, zero.len());
    let f = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let mut op = ShiftInvert::new(&m, &f, -0.01);
    let opts = KrylovSchurOptions { nev: 8, block_size: 2, tol: 1e-10, ..Default::default() };
    let sol = krylov_schur(&comm, &mut op, &k, &m, &opts, None).unwrap();
    for j in 0..8 {
        assert!(
            (sol.eigenvalues[j] - reference[j]).abs() < 1e-9 * reference[j],
            "{j}: {} vs {}",
            sol.eigenvalues[j],
            reference[j]
        );
    }
    assert!(sol.residuals.iter().all(|&r| r < 1e-10), "{:?}", sol.residuals);
    // the returned basis is M-orthonormal (final Rayleigh–Ritz step) although M is singular
    let g = DistMultiVec::gram_a(&comm, &sol.vectors, &m, &sol.vectors).unwrap();
    for i in 0..g.nrows() {
        for j in 0..g.ncols() {
            let id = if i == j { 1.0 } else { 0.0 };
            assert!((g[(i, j)] - id).abs() < 1e-13, "ΦᵀMΦ[{i},{j}] = {}", g[(i, j)]);
        }
    }
}

#[test]
fn block_arnoldi_spans_the_moments() {
    let (model, p) = bar(600, 10.0);
    let comm = Comm::single();
    let iface = &model.sets["interface"];
    let nb = iface.len();
    let bmat = DistMultiVec::from_fn(&comm, p.k.row_map().clone(), nb, |i, c| if iface[c] == i { 1.0 } else { 0.0 });
    let sigmas = [1e5, 4e6];
    let a0 = ShiftedMatrix::new(&comm, &p.k, &p.m, sigmas[0]).unwrap();
    let analysis = Analysis::new(&comm, &a0.a, &AnalysisOptions::default()).unwrap();
    let f0 = a0.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let a1 = ShiftedMatrix::new(&comm, &p.k, &p.m, sigmas[1]).unwrap();
    let f1 = a1.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let mut op0 = ShiftInvert::new(&p.m, &f0, sigmas[0]);
    let mut op1 = ShiftInvert::new(&p.m, &f1, sigmas[1]);
    let (basis, stats) = {
        let mut points = [ExpansionPoint { op: &mut op0, moments: 2 }, ExpansionPoint { op: &mut op1, moments: 1 }];
        block_arnoldi(&comm, &mut points, &bmat, InnerProduct::Matrix(&p.m)).unwrap()
    };
    assert_eq!(basis.ncols(), 3 * nb - stats.deflated.iter().sum::<usize>());
    let g = DistMultiVec::gram_a(&comm, &basis, &p.m, &basis).unwrap();
    for i in 0..basis.ncols() {
        for j in 0..basis.ncols() {
            assert!((g[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-10);
        }
    }
    // A₁⁻¹B lies in the span: its M-projection onto the basis reproduces it
    let x = f1.solve(&comm, &bmat).unwrap();
    let c = DistMultiVec::gram_a(&comm, &basis, &p.m, &x).unwrap();
    let mut r = x.clone();
    r.add_mul_small(-1.0, &basis, c.as_ref()).unwrap();
    let rel: Vec<f64> = r.column_norms(&comm).iter().zip(x.column_norms(&comm)).map(|(a, b)| a / b).collect();
    assert!(rel.iter().all(|&e| e < 1e-9), "{rel:?}");
}

#[test]
fn a_window_inside_the_spectrum_is_found_whole() {
    let (_, p) = bar(1500, 1.0);
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let comm = Comm::single();
    let sigma0 = femor_eigen::default_shift(&comm, &p.k, &p.m);
    let mut a = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma0).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    // bounds halfway between distinct eigenvalues around modes 9..=22 of the cube
    let mid = |i: usize| 0.5 * (reference[i] + reference[i + 1]);
    let (mut i0, mut i1) = (8, 22);
    while (reference[i0 + 1] - reference[i0]).abs() < 1e-6 * reference[i0] {
        i0 += 1;
    }
    while (reference[i1 + 1] - reference[i1]).abs() < 1e-6 * reference[i1] {
        i1 += 1;
    }
    let (lo, hi) = (mid(i0), mid(i1));
    let inside: Vec<f64> = reference.iter().copied().filter(|&l| l > lo && l < hi).collect();
    assert!(inside.windows(2).any(|w| (w[1] - w[0]).abs() < 1e-9 * w[1]), "the window should hold a multiple eigenvalue");
    for b in [1, 4] {
        let ks = KrylovSchurOptions { block_size: b, tol: 1e-10, ..Default::default() };
        let opts = DriverOptions { ks, ..Default::default() };
        let r = femor_eigen::eigenpairs_in_window(&comm, &p.k, &p.m, &analysis, &mut a, lo, hi, &opts).unwrap();
        let c = r.completeness.as_ref().unwrap();
        assert!(c.complete && c.expected == inside.len(), "b = {b}: {}", c.message);
        assert_eq!(r.solution.eigenvalues.len(), inside.len(), "b = {b}");
        for (l, d) in r.solution.eigenvalues.iter().zip(&inside) {
            assert!((l - d).abs() <= 1e-8 * d, "b = {b}: λ = {l:e}, dense {d:e}");
        }
    }
    // a window between two neighbours holds nothing, and says so
    let (lo, hi) =
        (reference[i1] + 0.1 * (reference[i1 + 1] - reference[i1]), reference[i1] + 0.9 * (reference[i1 + 1] - reference[i1]));
    let r = femor_eigen::eigenpairs_in_window(&comm, &p.k, &p.m, &analysis, &mut a, lo, hi, &DriverOptions::default()).unwrap();
    assert!(r.solution.eigenvalues.is_empty() && r.completeness.unwrap().complete);
}

#[test]
fn many_pairs_come_from_planned_windows() {
    let (_, p) = bar(1500, 1.0);
    let reference = dense_gen_eigs(&dense(&p.k), &dense(&p.m));
    let comm = Comm::single();
    let sigma = femor_eigen::default_shift(&comm, &p.k, &p.m);
    let mut a = ShiftedMatrix::new(&comm, &p.k, &p.m, sigma).unwrap();
    let analysis = Analysis::new(&comm, &a.a, &AnalysisOptions::default()).unwrap();
    let f = a.factor(&comm, &analysis, &FactorOptions::default()).unwrap();
    let nev = 110;
    assert!(nev > femor_eigen::windows::PLAN_SLICES_ABOVE);
    let ks = KrylovSchurOptions { nev, tol: 1e-10, ..Default::default() };
    let r =
        nearest_eigenpairs(&comm, &p.k, &p.m, &analysis, &mut a, &f, sigma, None, &DriverOptions { ks, ..Default::default() })
            .unwrap();
    let c = r.completeness.as_ref().unwrap();
    assert!(c.complete, "{}", c.message);
    assert!(r.slices >= 2, "{} windows after the first batch", r.slices);
    let sol = &r.solution;
    assert!(sol.eigenvalues.len() >= nev);
    let scale = reference[6];
    for (j, (&l, &d)) in sol.eigenvalues.iter().zip(&reference).enumerate() {
        let tol = if j < 6 { 1e-8 * scale } else { 1e-8 * d };
        assert!((l - d).abs() <= tol, "λ_{j} = {l:e}, dense {d:e}");
    }
    assert!(sol.residuals.iter().all(|&x| x <= 1e-10));
    // M-orthonormal across windows
    let g = DistMultiVec::gram_a(&comm, &sol.vectors, &p.m, &sol.vectors).unwrap();
    for i in 0..g.nrows() {
        for j in 0..g.ncols() {
            let e = if i == j { 1.0 } else { 0.0 };
            assert!((g[(i, j)] - e).abs() < 1e-7, "(VᵀMV)[{i},{j}] = {:e}", g[(i, j)]);
        }
    }
}

#[test]
fn the_automatic_block_size_blocks_only_large_factors_and_never_exceeds_nev() {
    use femor_eigen::krylov_schur::{AUTO_BLOCK_SIZE, BLOCKED_SOLVES_FROM_BYTES};
    assert_eq!(femor_eigen::auto_block_size(BLOCKED_SOLVES_FROM_BYTES - 1, 40), 1);
    assert_eq!(femor_eigen::auto_block_size(BLOCKED_SOLVES_FROM_BYTES, 40), AUTO_BLOCK_SIZE);
    assert_eq!(femor_eigen::auto_block_size(u64::MAX, 3), 3);
    let o = KrylovSchurOptions { nev: 3, block_size: femor_eigen::auto_block_size(u64::MAX, 3), ..Default::default() };
    o.validate_request(1000).unwrap();
}
