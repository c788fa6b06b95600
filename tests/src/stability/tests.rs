//! Tests of the stability suite's own references.

use super::cases::*;
use super::reference::*;
use super::*;

use faer::linalg::solvers::Solve;
use faer::Mat;
use femor_distmat::{Comm, DistMultiVec};
use femor_io::generate::generate;

/// The null(M) measure sees a polluted eigenvector: on the massless-node case, a dense
/// eigenvector of (K, M) has no component along null(M), the same vector plus 1e-3·z has 1e-3.
#[test]
fn null_mass_component_measures_pollution() {
    let comm = Comm::single();
    let base = generate(&comm, &bar_spec(300)).unwrap();
    let model = massless_nodes(&comm, &base).unwrap();
    let (z, res) = mass_null_basis(&comm, &model.m, true).unwrap();
    assert!(z.ncols() > 0 && res < 1e-14, "{} null vectors, residual {res:.1e}", z.ncols());
    // a finite eigenvector: Kφ = λMφ restricted by solving for the massless part
    // (φ_Z = −(ZᵀKZ)⁻¹ ZᵀK φ_rest makes ZᵀKφ = 0)
    let n = model.n();
    let kd = dense(&model.k);
    let zt_k = z.transpose() * &kd;
    let kzz = &zt_k * &z;
    let mut v = Mat::from_fn(n, 1, |i, _| ((i * 7 + 3) % 11) as f64 - 5.0);
    let c = kzz.partial_piv_lu().solve(&(&zt_k * &v));
    v -= &z * &c;
    let phi = DistMultiVec::from_fn(&comm, model.k.row_map().clone(), 2, |i, col| {
        v[(i, 0)] + if col == 1 { 1e-3 * v.norm_l2() * z[(i, 0)] } else { 0.0 }
    });
    let c = null_mass_components(&comm, &model.k, &z, &phi).unwrap();
    assert!(c[0] < 1e-13, "clean vector: {:.1e}", c[0]);
    assert!((c[1] / 1e-3 - 1.0).abs() < 1e-2, "polluted vector: {:.3e}", c[1]);
}

#[test]
fn every_small_case_meets_the_tolerance_or_says_why() {
    let comm = Comm::single();
    let cases = hard_cases(&comm, CaseSize::Small).unwrap();
    let mut failed = vec![];
    let only = std::env::var("CASE").ok();
    for case in &cases {
        if only.as_deref().is_some_and(|o| o != case.name) {
            continue;
        }
        let r = run_case(&comm, case, &SuiteOptions::default());
        eprintln!(
            "{:<22} n={:<5} be {:.1e}→{:.1e} ({} st) fe {:.1e} inertia {:?}/{:?} d{} 2x2 {} | eig {} res {:.1e} ferr {:.1e} | {:?} | {}",
            r.name,
            r.n,
            r.backward_error_before,
            r.backward_error_after,
            r.refinement_steps,
            r.forward_error,
            r.inertia_negative,
            r.inertia_expected,
            r.delayed_pivots,
            r.two_by_two_pivots,
            r.eigen_pairs,
            r.eigen_max_residual,
            r.eigen_max_frequency_error,
            r.reductions.iter().map(|(m, a, b)| format!("{m} {a:.1e}/{b:.1e}")).collect::<Vec<_>>(),
            r.verdict
        );
        for d in &r.diagnostics {
            eprintln!("    said: {d}");
        }
        if !r.passed() {
            failed.push(format!("{}: {}", r.name, r.verdict));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}
