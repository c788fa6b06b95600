//! The multifrontal factorization against dense references on small matrices: SPD,
//! indefinite, near-singular, 2×2-pivot (KKT) and singular systems; inertia against a
//! dense eigendecomposition; predictions against what the numeric phase did.

use faer::linalg::solvers::Solve;
use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
use femor_multifrontal::symbolic::Amalgamation;
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorError, FactorOptions, Ordering, RefineOptions};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn to_dist(comm: &Comm, a: &Mat<f64>) -> DistCsr {
    let n = a.nrows();
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for i in 0..n {
        for j in 0..n {
            if a[(i, j)] != 0.0 || i == j {
                r.push(i);
                c.push(j);
                v.push(a[(i, j)]);
            }
        }
    }
    let map = RowMap::uniform(n, comm.size());
    DistCsr::from_triplets(comm, map.clone(), map, &r, &c, &v).unwrap().with_symmetric(true)
}

/// A random sparse symmetric matrix: `shift` on the diagonal plus random couplings.
fn random_sym(n: usize, density: f64, shift: f64, seed: u64) -> Mat<f64> {
    let mut rng = Rng(seed);
    let mut a = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..i {
            if rng.next() < density {
                let v = rng.next() * 2.0 - 1.0;
                a[(i, j)] = v;
                a[(j, i)] = v;
            }
        }
        a[(i, i)] += shift + rng.next();
    }
    a
}

/// The lower triangle of `a` by columns (with every diagonal entry) and its values.
fn lower_by_columns(a: &Mat<f64>) -> (femor_multifrontal::symbolic::LowerPattern, Vec<f64>) {
    let n = a.nrows();
    let (mut colptr, mut rowidx, mut vals) = (vec![0usize], vec![], vec![]);
    for j in 0..n {
        for i in j..n {
            if a[(i, j)] != 0.0 || i == j {
                rowidx.push(i);
                vals.push(a[(i, j)]);
            }
        }
        colptr.push(rowidx.len());
    }
    (femor_multifrontal::symbolic::LowerPattern { n, colptr, rowidx }, vals)
}

fn dense_inertia(a: &Mat<f64>) -> (usize, usize, usize) {
    let ev = a.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    let scale = ev.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = 1e-13 * scale;
    (
        ev.iter().filter(|&&v| v > tol).count(),
        ev.iter().filter(|&&v| v < -tol).count(),
        ev.iter().filter(|&&v| v.abs() <= tol).count(),
    )
}

fn solve_check(a: &Mat<f64>, opts: &AnalysisOptions, fopts: &FactorOptions) -> femor_multifrontal::FactorStats {
    solve_check_tol(a, opts, fopts, 1e-8)
}

/// `ftol`: forward error allowed relative to ‖x‖ (≈ cond(A)·ε).
fn solve_check_tol(a: &Mat<f64>, opts: &AnalysisOptions, fopts: &FactorOptions, ftol: f64) -> femor_multifrontal::FactorStats {
    let comm = Comm::single();
    let n = a.nrows();
    let d = to_dist(&comm, a);
    let an = Analysis::new(&comm, &d, opts).unwrap();
    let f = Factor::new(&comm, &an, &d, fopts).unwrap();
    let b = DistMultiVec::from_fn(&comm, d.row_map().clone(), 3, |i, c| ((i * 7 + c * 3) % 5) as f64 - 2.0);
    let (x, rep) = f.solve_refined(&comm, &d, &b, &RefineOptions::default()).unwrap();
    for c in 0..3 {
        assert!(
            rep.backward_error[c] <= 1e-14,
            "n = {n}: backward error {:?} (initial {:?})",
            rep.backward_error,
            rep.initial_backward_error
        );
    }
    // forward error against a dense solve
    let bd = Mat::from_fn(n, 3, |i, c| ((i * 7 + c * 3) % 5) as f64 - 2.0);
    let xd = a.full_piv_lu().solve(&bd);
    let xnorm = xd.norm_max();
    for c in 0..3 {
        for i in 0..n {
            assert!((x.col(c)[i] - xd[(i, c)]).abs() <= ftol * xnorm.max(1.0), "forward error at ({i},{c})");
        }
    }
    let (p, q, z) = dense_inertia(a);
    let i = f.inertia();
    assert_eq!((i.positive, i.negative, i.zero), (p, q, z), "inertia");
    f.stats().clone()
}

#[test]
fn spd_and_indefinite_with_every_ordering() {
    for (n, dens, shift) in [(1, 0.0, 1.0), (2, 1.0, 3.0), (3, 1.0, -0.2), (30, 0.2, 5.0), (120, 0.05, 0.0), (200, 0.03, -0.5)] {
        let a = random_sym(n, dens, shift, n as u64);
        for ord in [Ordering::Metis, Ordering::Amd, Ordering::Natural] {
            solve_check(&a, &AnalysisOptions { ordering: ord, ..Default::default() }, &FactorOptions::default());
        }
        let user: Vec<usize> = (0..n).rev().collect();
        solve_check(&a, &AnalysisOptions { ordering: Ordering::User(user), ..Default::default() }, &FactorOptions::default());
    }
}

#[test]
fn predictions_match_the_numeric_phase_without_delays() {
    let a = random_sym(300, 0.02, 10.0, 7);
    for amalg in [Amalgamation::default(), Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] }] {
        let comm = Comm::single();
        let d = to_dist(&comm, &a);
        let an =
            Analysis::new(&comm, &d, &AnalysisOptions { ordering: Ordering::Metis, amalgamation: amalg, ..Default::default() })
                .unwrap();
        let p = an.prediction();
        // one thread: the traversal the analysis counts, to the byte
        let f = Factor::new(&comm, &an, &d, &FactorOptions { par: femor_multifrontal::Par::Seq, ..Default::default() }).unwrap();
        let s = f.stats();
        assert_eq!(s.delayed_pivots, 0);
        assert_eq!(p.factor_entries, s.factor_entries);
        assert_eq!(p.factor_bytes, s.factor_bytes);
        assert!((p.flops - s.flops).abs() <= 1e-9 * p.flops);
        assert_eq!(p.max_front, s.max_front);
        assert_eq!(s.peak_active_bytes, p.peak_active_bytes);
    }
}

#[test]
fn zero_diagonal_needs_two_by_two_pivots_and_delays() {
    // [[0, B], [Bᵀ, 0]] blocks and a KKT system [[K, Cᵀ], [C, 0]]
    let n = 40;
    let mut a = Mat::<f64>::zeros(n, n);
    for k in 0..n / 2 {
        a[(2 * k + 1, 2 * k)] = 1.0 + k as f64 * 0.1;
        a[(2 * k, 2 * k + 1)] = 1.0 + k as f64 * 0.1;
    }
    let s = solve_check(&a, &AnalysisOptions::default(), &FactorOptions::default());
    assert!(s.two_by_two_pivots > 0 || s.delayed_pivots > 0);
    let nk = 60;
    let nc = 10;
    let mut kkt = Mat::<f64>::zeros(nk + nc, nk + nc);
    let k = random_sym(nk, 0.1, 4.0, 3);
    let mut rng = Rng(99);
    for i in 0..nk {
        for j in 0..nk {
            kkt[(i, j)] = k[(i, j)];
        }
    }
    for c in 0..nc {
        for t in 0..3 {
            let i = (c * 13 + t * 7) % nk;
            let v = rng.next() + 0.5;
            kkt[(nk + c, i)] = v;
            kkt[(i, nk + c)] = v;
        }
    }
    let s = solve_check(&kkt, &AnalysisOptions::default(), &FactorOptions::default());
    assert_eq!(s.inertia.negative, nc);
}

#[test]
fn near_singular_shift_and_singular_matrices() {
    // K − σM with σ within 1e-10 relative of an eigenvalue of a 1D Laplacian
    let n = 50;
    let lap = Mat::from_fn(n, n, |i, j| {
        if i == j {
            2.0
        } else if i.abs_diff(j) == 1 {
            -1.0
        } else {
            0.0
        }
    });
    let lam3 = 2.0 - 2.0 * (3.0 * std::f64::consts::PI / (n + 1) as f64).cos();
    let shifted = Mat::from_fn(n, n, |i, j| lap[(i, j)] - if i == j { lam3 * (1.0 + 1e-10) } else { 0.0 });
    // cond ≈ 1e10 · ‖A‖: the forward error is ≈ 1e-6, the backward error still ≤ 1e-14
    solve_check_tol(&shifted, &AnalysisOptions::default(), &FactorOptions::default(), 1e-4);
    // singular: a free 1D chain (Neumann Laplacian) has one null pivot
    let free = Mat::from_fn(n, n, |i, j| {
        if i == j {
            if i == 0 || i == n - 1 {
                1.0
            } else {
                2.0
            }
        } else if i.abs_diff(j) == 1 {
            -1.0
        } else {
            0.0
        }
    });
    let comm = Comm::single();
    let d = to_dist(&comm, &free);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    match Factor::new(&comm, &an, &d, &FactorOptions::default()) {
        Err(FactorError::Singular { count, positive, negative, .. }) => {
            assert_eq!((count, positive, negative), (1, n - 1, 0));
        }
        other => panic!("expected a singular error, got {:?}", other.map(|f| f.stats().clone())),
    }
    // an orphan DOF (zero row and column) is reported by its index
    let mut orphan = random_sym(10, 0.3, 5.0, 1);
    for j in 0..10 {
        orphan[(4, j)] = 0.0;
        orphan[(j, 4)] = 0.0;
    }
    let d = to_dist(&comm, &orphan);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    match Factor::new(&comm, &an, &d, &FactorOptions::default()) {
        Err(FactorError::Singular { count: 1, dofs, .. }) => assert_eq!(dofs, vec![4]),
        other => panic!("expected one null pivot at DOF 4, got {:?}", other.map(|f| f.stats().clone())),
    }
    let f = Factor::new(&comm, &an, &d, &FactorOptions { allow_singular: true, ..Default::default() }).unwrap();
    assert_eq!(f.inertia().zero, 1);
}

#[test]
fn static_pivoting_counts_replacements() {
    let n = 30;
    let mut a = Mat::<f64>::zeros(n, n);
    for k in 0..n / 2 {
        a[(2 * k + 1, 2 * k)] = 1.0;
        a[(2 * k, 2 * k + 1)] = 1.0;
    }
    let comm = Comm::single();
    let d = to_dist(&comm, &a);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(&comm, &an, &d, &FactorOptions { static_pivoting: true, ..Default::default() }).unwrap();
    assert!(f.stats().static_pivots > 0);
    assert_eq!(f.stats().delayed_pivots, 0);
    assert_eq!(f.stats().static_pivot_dofs.len(), f.stats().static_pivots);
    // zero diagonals of a nonsingular matrix: replaced, but none was a null pivot
    assert_eq!(f.stats().static_null_pivots, 0);
    let w = f.stats().warnings();
    assert!(w.len() == 1 && w[0].contains("static pivoting replaced") && w[0].contains("inertia"), "{w:?}");
}

/// Refinement corrects only the columns that need it: zero right-hand sides are exact at
/// once, the others converge from a statically pivoted (perturbed) factor.
#[test]
fn refinement_corrects_the_columns_that_need_it() {
    let n = 30;
    let mut a = Mat::<f64>::zeros(n, n);
    for k in 0..n / 2 {
        a[(2 * k + 1, 2 * k)] = 1.0 + 0.1 * k as f64;
        a[(2 * k, 2 * k + 1)] = 1.0 + 0.1 * k as f64;
        a[(2 * k + 1, 2 * k + 1)] = 0.5;
    }
    let comm = Comm::single();
    let d = to_dist(&comm, &a);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(&comm, &an, &d, &FactorOptions { static_pivoting: true, ..Default::default() }).unwrap();
    assert!(f.stats().static_pivots > 0);
    let val = |i: usize, c: usize| if c == 0 || c == 3 { 0.0 } else { ((i * 5 + c * 7) % 9) as f64 - 4.0 };
    let b = DistMultiVec::from_fn(&comm, d.row_map().clone(), 6, val);
    let (x, rep) = f.solve_refined(&comm, &d, &b, &RefineOptions::default()).unwrap();
    assert_eq!((rep.steps[0], rep.steps[3]), (0, 0), "{rep:?}");
    assert!([1, 2, 4, 5].iter().all(|&c| rep.steps[c] >= 1 && rep.initial_backward_error[c] > 1e-15), "{rep:?}");
    assert!(rep.backward_error.iter().all(|&e| e <= 1e-15), "{rep:?}");
    let xd = a.full_piv_lu().solve(Mat::from_fn(n, 6, val));
    for c in 0..6 {
        for i in 0..n {
            assert!((x.col(c)[i] - xd[(i, c)]).abs() <= 1e-13 * xd.norm_max().max(1.0), "({i},{c})");
        }
    }
}

/// Static pivoting on a singular matrix (a zero row and column) factors it, but names the
/// DOF whose null pivot it replaced and says the matrix is singular.
#[test]
fn static_pivoting_warns_on_a_singular_matrix() {
    let n = 20;
    let a = Mat::<f64>::from_fn(n, n, |i, j| {
        if i == 7 || j == 7 {
            0.0
        } else if i == j {
            4.0
        } else if i.abs_diff(j) == 1 {
            -1.0
        } else {
            0.0
        }
    });
    let comm = Comm::single();
    let d = to_dist(&comm, &a);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(&comm, &an, &d, &FactorOptions { static_pivoting: true, ..Default::default() }).unwrap();
    let s = f.stats();
    assert_eq!((s.static_pivots, s.static_null_pivots), (1, 1));
    assert_eq!(s.static_pivot_dofs, vec![7]);
    let w = s.warnings();
    assert!(w[0].contains("[7]") && w[0].contains("singular") && w[0].contains("null pivot"), "{w:?}");
    // the default stops instead, naming the same DOF
    let e = Factor::new(&comm, &an, &d, &FactorOptions::default()).err().expect("singular").to_string();
    assert!(e.contains("singular") && e.contains("7"), "{e}");
}

#[test]
fn empty_matrix() {
    let comm = Comm::single();
    let map = RowMap::uniform(0, 1);
    let d = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &[], &[], &[]).unwrap();
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(&comm, &an, &d, &FactorOptions::default()).unwrap();
    let b = DistMultiVec::zeros(&comm, map, 2);
    assert_eq!(f.solve(&comm, &b).unwrap().nrows(), 0);
}

/// A 2D grid Laplacian (g × g, shifted to be indefinite) with `nc` Lagrange multipliers
/// tying node pairs together: zero diagonal, so 2×2 pivots and delayed pivots occur.
fn grid_kkt(g: usize, nc: usize, shift: f64) -> Mat<f64> {
    let nn = g * g;
    let n = nn + nc;
    let mut a = Mat::<f64>::zeros(n, n);
    for i in 0..g {
        for j in 0..g {
            let p = i * g + j;
            a[(p, p)] = 4.0 - shift;
            for (di, dj) in [(0usize, 1usize), (1, 0)] {
                if i + di < g && j + dj < g {
                    let q = (i + di) * g + j + dj;
                    a[(p, q)] = -1.0;
                    a[(q, p)] = -1.0;
                }
            }
        }
    }
    let mut rng = Rng(7);
    for c in 0..nc {
        let (p, q) = ((rng.next() * nn as f64) as usize, (rng.next() * nn as f64) as usize);
        a[(nn + c, p)] += 1.0;
        a[(p, nn + c)] += 1.0;
        if q != p {
            a[(nn + c, q)] -= 1.0;
            a[(q, nn + c)] -= 1.0;
        }
    }
    a
}

#[test]
fn subtree_parallel_solve_equals_the_sequential_one() {
    let comm = Comm::single();
    let a = grid_kkt(40, 30, 0.37);
    let n = a.nrows();
    let d = to_dist(&comm, &a);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(&comm, &an, &d, &FactorOptions::default()).unwrap();
    assert!(f.stats().two_by_two_pivots + f.stats().delayed_pivots > 0, "the case needs 2×2 or delayed pivots");
    let sym = an.symbolic().unwrap();
    let split = femor_multifrontal::solve::split_tree(sym, 4).expect("a 1 600-node grid splits into subtrees");
    assert!(split.subtrees.len() >= 4 && !split.top.is_empty());
    // each subtree's sums cover the top rows it touches only
    assert!(split.sum_rows() < split.subtrees.len() * split.top_rows.len() / 2, "{} sum rows", split.sum_rows());
    let b = DistMultiVec::from_fn(&comm, d.row_map().clone(), 5, |i, c| ((i * 7 + c * 3) % 11) as f64 - 5.0);
    let pool = |t: usize| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
    let x1 = pool(1).install(|| f.solve(&comm, &b)).unwrap();
    let x4 = pool(4).install(|| f.solve(&comm, &b)).unwrap();
    let bd = Mat::from_fn(n, 5, |i, c| ((i * 7 + c * 3) % 11) as f64 - 5.0);
    let xd = a.full_piv_lu().solve(&bd);
    for c in 0..5 {
        for i in 0..n {
            let scale = xd.norm_max();
            assert!((x1.col(c)[i] - xd[(i, c)]).abs() <= 1e-10 * scale, "sequential solve at ({i},{c})");
            assert!((x4.col(c)[i] - x1.col(c)[i]).abs() <= 1e-12 * scale, "parallel vs sequential at ({i},{c})");
        }
    }
}

#[test]
fn out_of_core_equals_in_core_bit_for_bit_and_leaves_no_file() {
    let comm = Comm::single();
    let a = grid_kkt(40, 30, 0.37);
    let d = to_dist(&comm, &a);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let b = DistMultiVec::from_fn(&comm, d.row_map().clone(), 3, |i, c| ((i * 5 + c) % 7) as f64 - 3.0);
    let fin = Factor::new(&comm, &an, &d, &FactorOptions::default()).unwrap();
    let x_in = fin.solve(&comm, &b).unwrap();
    let dir = std::env::temp_dir().join(format!("femor-ooc-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let total = fin.stats().factor_bytes;
    for budget in [0, total / 3] {
        let opts = FactorOptions {
            ooc: Some(femor_multifrontal::OocOptions { dir: dir.clone(), budget_bytes: budget }),
            ..Default::default()
        };
        let f = Factor::new(&comm, &an, &d, &opts).unwrap();
        let s = f.stats();
        assert!(s.factor_bytes <= budget, "budget {budget}: {} bytes in core", s.factor_bytes);
        assert!(s.factor_bytes_on_disk > 0);
        assert_eq!(s.inertia, fin.stats().inertia);
        // the panel file is unlinked from the start: nothing in the directory
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        let x = f.solve(&comm, &b).unwrap();
        assert_eq!(x.local_data(), x_in.local_data(), "budget {budget}: out-of-core solve differs");
    }
    std::fs::remove_dir_all(&dir).unwrap();
    // an unwritable (here: missing) directory is a clear error naming it
    let missing = std::env::temp_dir().join("femor-no-such-dir/sub");
    let opts = FactorOptions {
        ooc: Some(femor_multifrontal::OocOptions { dir: missing.clone(), budget_bytes: 0 }),
        ..Default::default()
    };
    let e = Factor::new(&comm, &an, &d, &opts).err().expect("a missing directory must fail").to_string();
    assert!(e.contains("femor-no-such-dir"), "{e}");
}

/// One rank reads A's values from its CSR rows in place (no copy, no per-entry maps): the
/// factor and the solution equal those of the analysis's entry maps bit for bit.
#[test]
fn rows_read_in_place_equal_the_entry_maps_bit_for_bit() {
    use femor_multifrontal::numeric::factor_values;
    use femor_multifrontal::symbolic::analyze_pattern;
    let comm = Comm::single();
    let a = grid_kkt(40, 30, 0.37);
    let d = to_dist(&comm, &a);
    let fopts = FactorOptions { scaling: false, ..Default::default() };
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(&comm, &an, &d, &fopts).unwrap();
    assert!(f.stats().two_by_two_pivots + f.stats().delayed_pivots > 0, "the case needs 2×2 or delayed pivots");
    // the same lower triangle by columns, as the analysis of a bare pattern takes it
    let (p, vals) = lower_by_columns(&a);
    let sym = analyze_pattern(&p, &AnalysisOptions::default()).unwrap();
    let g = factor_values(&sym, &vals, &fopts).unwrap();
    assert_eq!(an.symbolic().unwrap().perm, sym.perm);
    assert_eq!(f.stats().factor_entries, g.stats.factor_entries);
    let b = DistMultiVec::from_fn(&comm, d.row_map().clone(), 2, |i, c| ((i * 5 + c) % 7) as f64 - 3.0);
    let x = f.solve(&comm, &b).unwrap();
    let mut y = b.local_data().to_vec();
    g.solve_in_place(&sym, &mut y, 2).unwrap();
    assert!(x.local_data().iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()), "solutions differ");
}

/// The values are read by their position in the analysed layout: a matrix with as many
/// lower entries but another pattern is refused, not silently misread.
#[test]
fn a_matrix_with_another_layout_is_refused() {
    let comm = Comm::single();
    let mut a = random_sym(30, 0.2, 4.0, 11);
    let an = Analysis::new(&comm, &to_dist(&comm, &a), &AnalysisOptions::default()).unwrap();
    // move one coupling: same count of stored entries, another pattern
    let (i, j) = (0..30).flat_map(|i| (0..i).map(move |j| (i, j))).find(|&(i, j)| a[(i, j)] != 0.0).unwrap();
    let (p, q) = (0..30).flat_map(|i| (0..i).map(move |j| (i, j))).find(|&(p, q)| a[(p, q)] == 0.0).unwrap();
    let v = a[(i, j)];
    a[(i, j)] = 0.0;
    a[(j, i)] = 0.0;
    a[(p, q)] = v;
    a[(q, p)] = v;
    match Factor::new(&comm, &an, &to_dist(&comm, &a), &FactorOptions::default()) {
        Err(FactorError::PatternMismatch(_)) => {}
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a matrix of another pattern was factored"),
    }
    // one coupling more
    a[(i, j)] = v;
    a[(j, i)] = v;
    match Factor::new(&comm, &an, &to_dist(&comm, &a), &FactorOptions::default()) {
        Err(FactorError::PatternMismatch(_)) => {}
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a matrix with one more entry was factored"),
    }
}

/// The equilibration on A's rows takes the passes and powers of two of the one on a bare
/// lower pattern, on one thread and on row blocks of several, and finds the largest scaled
/// magnitude on the way.
#[test]
fn equilibration_on_rows_equals_the_one_on_the_lower_pattern() {
    use femor_multifrontal::scaling::distributed_equilibration;
    use femor_multifrontal::scaling::equilibrate;
    let comm = Comm::single();
    let n = 200;
    // badly scaled: row and column i times 10^(i mod 9 − 4)
    let mut a = random_sym(n, 0.05, 3.0, 17);
    let w: Vec<f64> = (0..n).map(|i| 10f64.powi(i as i32 % 9 - 4)).collect();
    for i in 0..n {
        for j in 0..n {
            a[(i, j)] *= w[i] * w[j];
        }
    }
    let d = to_dist(&comm, &a);
    let (p, vals) = lower_by_columns(&a);
    let want = equilibrate(&p, &vals);
    assert!(want.iter().any(|&s| s < 1e-3) && want.iter().any(|&s| s > 1e3), "the case needs a strong scaling");
    let mut amax = 0.0f64;
    for j in 0..n {
        for k in p.colptr[j]..p.colptr[j + 1] {
            amax = amax.max(vals[k].abs() * want[j] * want[p.rowidx[k]]);
        }
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    for par in [femor_multifrontal::Par::Seq, femor_multifrontal::Par::Rayon(0)] {
        let e = pool.install(|| distributed_equilibration(&comm, &d, par));
        assert_eq!(e.scale, want, "{par:?}");
        assert_eq!(e.local_max, amax, "{par:?}");
    }
}

#[test]
fn inertia_only_gives_the_full_factorizations_pivots_and_keeps_no_panel() {
    let comm = Comm::single();
    // SPD, indefinite with 2×2 pivots and delays (KKT), and near an eigenvalue
    for (name, a, threshold) in [
        ("spd", random_sym(120, 0.05, 8.0, 3), 0.01),
        ("kkt", grid_kkt(12, 30, 0.3), 0.5),
        ("shifted", random_sym(150, 0.04, -0.2, 5), 0.1),
    ] {
        let d = to_dist(&comm, &a);
        let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
        let fo = FactorOptions { threshold, ..Default::default() };
        let full = Factor::new(&comm, &an, &d, &fo).unwrap();
        let s = full.stats();
        let io = Factor::inertia_only(&comm, &an, &d, &fo).unwrap();
        assert_eq!(io.inertia, s.inertia, "{name}");
        let (p, q, z) = dense_inertia(&a);
        assert_eq!((io.inertia.positive, io.inertia.negative, io.inertia.zero), (p, q, z), "{name}: dense");
        assert_eq!(
            (io.delayed_pivots, io.two_by_two_pivots, io.factor_entries),
            (s.delayed_pivots, s.two_by_two_pivots, s.factor_entries),
            "{name}"
        );
        assert!(s.factor_bytes > 0 && io.factor_bytes == 0, "{name}: {} bytes kept", io.factor_bytes);
        if name == "kkt" {
            assert!(io.two_by_two_pivots + io.delayed_pivots > 0, "the KKT case tests no 2×2 or delayed pivot");
        }
        // out-of-core options are ignored: nothing to write
        let ooc = FactorOptions {
            ooc: Some(femor_multifrontal::OocOptions { dir: "/nonexistent/femor".into(), budget_bytes: 0 }),
            ..fo.clone()
        };
        assert_eq!(Factor::inertia_only(&comm, &an, &d, &ooc).unwrap().inertia, s.inertia, "{name}: ooc");
    }
    // singular: the same error as the full factorization, and the null pivots when allowed
    let mut orphan = random_sym(10, 0.3, 5.0, 1);
    for j in 0..10 {
        orphan[(4, j)] = 0.0;
        orphan[(j, 4)] = 0.0;
    }
    let d = to_dist(&comm, &orphan);
    let an = Analysis::new(&comm, &d, &AnalysisOptions::default()).unwrap();
    match Factor::inertia_only(&comm, &an, &d, &FactorOptions::default()) {
        Err(FactorError::Singular { count: 1, dofs, .. }) => assert_eq!(dofs, vec![4]),
        other => panic!("expected one null pivot at DOF 4, got {:?}", other.map(|s| s.inertia)),
    }
    let s = Factor::inertia_only(&comm, &an, &d, &FactorOptions { allow_singular: true, ..Default::default() }).unwrap();
    assert_eq!((s.inertia.zero, s.null_pivot_dofs.clone()), (1, vec![4]));
}
