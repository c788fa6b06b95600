//! The generated elements against beam theory: the first free-free bending frequencies of
//! a slender bar (L/b = 30, 20-node bricks) within 1 % of Euler–Bernoulli, computed with
//! femor's own factorization by shift-invert subspace iteration.

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions};

/// The `p` lowest eigenvalues of K φ = λ M φ by subspace iteration with A = K − σM.
fn lowest_eigenvalues(comm: &Comm, k: &DistCsr, m: &DistCsr, sigma: f64, p: usize, iters: usize) -> Vec<f64> {
    let (a, _) = DistCsr::linear_combination(comm, 1.0, k, -sigma, m).unwrap();
    let an = Analysis::new(comm, &a, &AnalysisOptions::default()).unwrap();
    let f = Factor::new(comm, &an, &a, &FactorOptions::default()).unwrap();
    let mut x =
        DistMultiVec::from_fn(comm, k.row_map().clone(), p, |i, c| (((i * 7919 + c * 104729) % 1009) as f64) / 1009.0 - 0.5);
    let mut lam = vec![0.0; p];
    for _ in 0..iters {
        let mut mx = DistMultiVec::zeros(comm, k.row_map().clone(), p);
        m.spmm(comm, &x, &mut mx).unwrap();
        let y = f.solve(comm, &mx).unwrap();
        // Rayleigh–Ritz: M-orthonormalize Y, then the eigenvectors of YᵀKY
        let my = DistMultiVec::gram_a(comm, &y, m, &y).unwrap();
        let l = my.llt(faer::Side::Lower).expect("Y has full rank in the M inner product");
        let mut linv = Mat::<f64>::identity(p, p);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.L(), linv.as_mut(), faer::Par::Seq);
        let ky = DistMultiVec::gram_a(comm, &y, k, &y).unwrap();
        let linv_l = linv.as_ref();
        let c = linv_l * &ky * linv_l.transpose();
        let c = Mat::from_fn(p, p, |i, j| 0.5 * (c[(i, j)] + c[(j, i)]));
        let e = c.self_adjoint_eigen(faer::Side::Lower).unwrap();
        for i in 0..p {
            lam[i] = e.S()[i];
        }
        let q = linv_l.transpose() * e.U();
        x = y.mul_small(q.as_ref()).unwrap();
    }
    lam
}

#[test]
fn slender_bar_bending_matches_euler_bernoulli() {
    let comm = Comm::single();
    let mut spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 6000);
    spec.aspect = 30.0;
    let model = generate(&comm, &spec).unwrap();
    let (b, l) = (0.1f64, 3.0f64);
    let (e, rho) = (spec.material.e, spec.material.rho);
    let ei = e * b.powi(4) / 12.0;
    let ra = rho * b * b;
    let beta = 4.730_040_745;
    let omega = beta * beta * (ei / (ra * l.powi(4))).sqrt();
    let lam = lowest_eigenvalues(&comm, &model.k, &model.m, -(2.0 * std::f64::consts::PI).powi(2) * 100.0, 12, 30);
    // six rigid-body modes, then the two first bending modes (square section: a pair)
    let scale = lam[11].abs();
    assert!(lam[..6].iter().all(|v| v.abs() < 1e-6 * scale), "rigid-body eigenvalues {:?}", &lam[..6]);
    for &l2 in &lam[6..8] {
        let rel = (l2.sqrt() - omega) / omega;
        assert!(rel.abs() < 0.01, "first bending ω = {} vs Euler–Bernoulli {omega} (relative {rel:.4})", l2.sqrt());
    }
    eprintln!(
        "bending: {:.3} Hz, {:.3} Hz; Euler–Bernoulli {:.3} Hz",
        lam[6].sqrt() / (2.0 * std::f64::consts::PI),
        lam[7].sqrt() / (2.0 * std::f64::consts::PI),
        omega / (2.0 * std::f64::consts::PI)
    );
}
