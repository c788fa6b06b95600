//! The adaptive reduction against the full model: the promise (true error ≤ ε over a fine
//! grid, resonances apart), the static response matched exactly on a clamped body, the
//! certificate, the size cap's honest end, and bad input refused before any work.

use faer::linalg::solvers::Solve;
use faer::Mat;
use femor_distmat::{Comm, DistCsr};
use femor_io::config::RunConfig;
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_io::model::FeModel;
use femor_mor::adaptive::{adaptive_basis, AdaptiveOptions};
use femor_mor::session::Session;
use femor_mor::Problem;

fn bar(comm: &Comm) -> FeModel {
    generate(comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1500)).unwrap()
}

fn config(body: &str) -> RunConfig {
    RunConfig::from_toml_str(&format!("model = \"bar.h5\"\n{body}"), "run.toml").unwrap()
}

fn dense(a: &DistCsr) -> Mat<f64> {
    let mut d = Mat::zeros(a.nrows(), a.ncols());
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            d[(i, j)] += v;
        }
    }
    d
}

#[test]
fn the_true_error_over_the_band_stays_below_every_target() {
    let comm = Comm::single();
    let model = bar(&comm);
    for eps in [1e-3, 1e-6] {
        let c = config(&format!(
            "[[methods]]\nkind = \"adaptive\"\ntarget_error = {eps:e}\nband_hz = [0.0, 3000.0]\n[tfc]\npoints = 300\nf_max_hz = 3000.0\nreference_modes = 40\n"
        ));
        let report = femor_mor::pipeline::run(&comm, &model, &c, |_| {}).unwrap();
        let m = &report.methods[0];
        let cert = m.certificate.as_ref().unwrap();
        assert!(cert.certified(), "{eps:e}: {}", cert.message);
        assert!(report.reference_hz.last().unwrap() > &3000.0, "the reference modes cover the band");
        let curve = m.curve.as_ref().unwrap();
        assert!(curve.max_off_resonance <= eps, "{eps:e}: true error {:e} over 300 points", curve.max_off_resonance);
        // the certificate: every check point listed with its true error, the estimate on
        // every candidate, the expansion points, and the figures in the parameters
        assert_eq!(cert.check_hz.len(), cert.check_error.len());
        assert!(cert.check_hz.len() >= 6 && cert.estimate.len() == cert.candidate_hz.len());
        assert!(cert.check_error.iter().zip(&cert.check_near_resonance).all(|(&e, &near)| near || e <= eps));
        assert_eq!(cert.expansion_hz.len(), cert.moments.len());
        assert_eq!(cert.columns.iter().sum::<u64>() as usize, m.reduced.kr.nrows());
        assert!(cert.basis_parts.contains("rigid-body modes"), "a free bar: {}", cert.basis_parts);
        assert!(m.parameters["factorizations"].as_u64().unwrap() >= 6);
    }
}

#[test]
fn a_clamped_body_matches_the_static_response_exactly() {
    let comm = Comm::single();
    let model = bar(&comm);
    let problem = Problem::new(&comm, &model, Some("clamped")).unwrap();
    // loads on the last nodes (the far end from the clamp)
    let rows: Vec<usize> = (problem.n() - 12..problem.n()).collect();
    let b = problem.unit_loads(&comm, &rows);
    let mut session = Session::new(&comm, &problem);
    let o = AdaptiveOptions { target_error: 1e-5, band_hz: [0.0, 2000.0], max_size: 300, check_points: 6, candidates: 200 };
    let ab = adaptive_basis(&mut session, Some(&model), &b, None, &o).unwrap();
    assert!(ab.certificate.certified(), "{}", ab.certificate.message);
    assert!(ab.certificate.basis_parts.contains("0 Hz"), "{}", ab.certificate.basis_parts);
    assert_eq!(ab.certificate.expansion_hz[0], 0.0);
    // G(0) = BᵀK⁻¹B against the dense solve
    let p = femor_mor::project::project(&comm, &problem.k, &problem.m, &b, None, &ab.v).unwrap();
    let g_red = femor_mor::reduced::reduced_transfer(p.kr.as_ref(), p.mr.as_ref(), p.br.as_ref(), p.cr.as_ref(), 0.0);
    let (k, bd) = (dense(&problem.k), b.gather(&comm, 0).unwrap());
    let g = bd.transpose() * k.partial_piv_lu().solve(&bd);
    let e = (&g - &g_red).norm_l2() / g.norm_l2();
    assert!(e < 1e-11, "static response: {e:e}");
}

#[test]
fn a_size_cap_too_small_ends_with_the_best_model_and_says_so() {
    let comm = Comm::single();
    let model = bar(&comm);
    let problem = Problem::new(&comm, &model, None).unwrap();
    let rows = problem.rows_of(&model.sets["interface"], "interface").unwrap();
    let b = problem.unit_loads(&comm, &rows);
    let mut session = Session::new(&comm, &problem);
    let cap = b.ncols() + 10;
    let o = AdaptiveOptions { target_error: 1e-9, band_hz: [0.0, 3000.0], max_size: cap, check_points: 4, candidates: 100 };
    let ab = adaptive_basis(&mut session, Some(&model), &b, None, &o).unwrap();
    let c = &ab.certificate;
    assert_eq!(c.status, "size-cap");
    assert!(c.message.contains("NOT met") && c.message.contains(&cap.to_string()), "{}", c.message);
    assert!(ab.v.ncols() <= cap);
}

#[test]
fn bad_requests_are_refused_before_any_work() {
    let comm = Comm::single();
    let model = bar(&comm);
    let m = "[[methods]]\nkind = \"adaptive\"\n";
    for (body, what) in [
        ("target_error = 0.0\nband_hz = [0.0, 10.0]\n", "must lie in (0, 1)"),
        ("target_error = 1.0\nband_hz = [0.0, 10.0]\n", "must lie in (0, 1)"),
        ("target_error = 1e-3\nband_hz = [10.0, 10.0]\n", "0 ≤ f1 < f2"),
        ("target_error = 1e-3\nband_hz = [10.0]\n", "band_hz must be [f1, f2]"),
        ("band_hz = [0.0, 10.0]\n", "needs `target_error`"),
        ("target_error = 1e-3\nband_hz = [0.0, 10.0]\nmoments = [2]\n", "do not apply"),
    ] {
        let e = RunConfig::from_toml_str(&format!("model = \"m\"\n{m}{body}"), "a.toml").unwrap_err().to_string();
        assert!(e.contains("a.toml") && e.contains("methods[0]") && e.contains(what), "{body}: {e}");
    }
    let e = RunConfig::from_toml_str("model = \"m\"\n[[methods]]\nkind = \"modal\"\nn = 4\ntarget_error = 1e-3\n", "b.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("apply only to kind = \"adaptive\""), "{e}");
    let mut empty = bar(&comm);
    empty.sets.insert("nothing".into(), vec![]);
    for (model, body, what) in [
        (&model, "target_error = 1e-3\nband_hz = [0.0, 1e9]\n", "above the highest frequency the mesh carries"),
        (&model, "target_error = 1e-3\nband_hz = [0.0, 100.0]\nmax_size = 5\n", "max_size = 5 is below the 24 inputs"),
        (&empty, "target_error = 1e-3\nband_hz = [0.0, 100.0]\ninterface = \"nothing\"\n", "empty"),
    ] {
        let c = config(&format!("{m}{body}"));
        let e = femor_mor::pipeline::run(&comm, model, &c, |_| panic!("no work may start")).err().unwrap().to_string();
        assert!(e.contains(what), "{body}: {e}");
    }
}
