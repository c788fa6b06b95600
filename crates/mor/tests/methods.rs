//! The reduction methods on generated models: modal, Craig–Bampton convergence, moment
//! matching of the transfer function and its derivatives, and bad input.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_io::config::RunConfig;
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_io::model::FeModel;
use femor_mor::cms::{craig_bampton_basis, CraigBamptonOptions};
use femor_mor::krylov::{moment_matching_basis, MomentMatchingOptions};
use femor_mor::modal::{modal_basis, ModalOptions};
use femor_mor::project::project;
use femor_mor::reduced::reduced_eigenvalues;
use femor_mor::session::Session;
use femor_mor::{MorError, Problem};

fn bar(target: usize) -> FeModel {
    generate(&Comm::single(), &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, target)).unwrap()
}

fn iface(model: &FeModel) -> Vec<usize> {
    model.sets["interface"].clone()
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

/// √trace(YᵀMY)
fn m_norm(m: &Mat<f64>, y: &Mat<f64>) -> f64 {
    let g = y.transpose() * (m * y);
    (0..g.nrows()).map(|i| g[(i, i)]).sum::<f64>().sqrt()
}

#[test]
fn static_correction_is_the_residual_flexibility_of_the_free_body() {
    let comm = Comm::single();
    let model = bar(900);
    let p = Problem::new(&comm, &model, None).unwrap();
    let mut s = Session::new(&comm, &p);
    let b = p.unit_loads(&comm, &p.rows_of(&iface(&model), "interface").unwrap());
    let o = ModalOptions { n: Some(12), n_elastic: None, f_max_hz: None, static_correction: true };
    let mb = modal_basis(&mut s, Some(&model), &o, Some(&b)).unwrap();
    assert!(mb.exact_rigid && mb.rigid == 6 && mb.static_columns > 0 && mb.static_steps >= 1);
    // dense reference: inertia relief B_e = (I − MΦΦᵀ)B, then K x = B_e with x M-orthogonal
    // to Φ, from the regular (K + αMΦΦᵀM) y = B_e (its solution is that x)
    let (k, m) = (dense(&p.k), dense(&p.m));
    let phi = p.rigid_body_modes(&comm, &model).unwrap().gather(&comm, 0).unwrap();
    let bd = b.gather(&comm, 0).unwrap();
    let mphi = &m * &phi;
    let be = &bd - &mphi * (phi.transpose() * &bd);
    // scaled like K so that the rigid directions are as well conditioned as the elastic ones
    let alpha = k.norm_l2() / (mphi.norm_l2() * mphi.norm_l2());
    let a = &k + faer::Scale(alpha) * (&mphi * mphi.transpose());
    let x = a.llt(Side::Lower).unwrap().solve(&be);
    let rigid_part = (phi.transpose() * (&m * &x)).norm_l2() / m_norm(&m, &x);
    let null = (&k * &phi).norm_l2() / (k.norm_l2() * phi.norm_l2());
    assert!(rigid_part < 1e-8, "dense reference: rigid part {rigid_part:e} (‖KΦ‖ relative {null:e})");
    // x lies in span(V) (V is M-orthonormal): what V misses of it is round-off
    let v = mb.v.gather(&comm, 0).unwrap();
    let r = &x - &v * (v.transpose() * (&m * &x));
    let rel = m_norm(&m, &r) / m_norm(&m, &x);
    assert!(rel < 1e-9, "K⁺B_e is not in the modal + static basis: relative miss {rel:e} after {} steps", mb.static_steps);
}

#[test]
fn craig_bampton_converges_from_above() {
    let comm = Comm::single();
    let model = bar(1500);
    let p = Problem::new(&comm, &model, None).unwrap();
    let mut s = Session::new(&comm, &p);
    let full: Vec<f64> = s.lowest_modes(16).unwrap().solution.eigenvalues.clone();
    let rows = iface(&model);
    let b = p.unit_loads(&comm, &rows);
    let mut prev: Option<Vec<f64>> = None;
    for ni in [0, 5, 10, 20, 40] {
        let o = CraigBamptonOptions {
            interface: "interface".into(),
            n_modes: ni,
            orthonormalize: false,
            constraint_solver: Default::default(),
        };
        let cb = craig_bampton_basis(&mut s, &rows, &o).unwrap();
        let red = project(&comm, &p.k, &p.m, &b, None, &cb.v).unwrap();
        let lr = reduced_eigenvalues(red.kr.as_ref(), red.mr.as_ref()).unwrap();
        // flexible modes 7..12: above the full ones (Rayleigh–Ritz) and decreasing in n_i
        for j in 6..12 {
            assert!(lr[j] >= full[j] * (1.0 - 1e-9), "n_i = {ni}: mode {j} {} below full {}", lr[j], full[j]);
            if let Some(pv) = &prev {
                assert!(lr[j] <= pv[j] * (1.0 + 1e-9), "n_i = {ni}: mode {j} rose from {} to {}", pv[j], lr[j]);
            }
        }
        if ni == 40 {
            for j in 6..12 {
                assert!((lr[j] - full[j]) / full[j] < 1e-3, "mode {j}: {} vs {}", lr[j], full[j]);
            }
        }
        prev = Some(lr);
    }
    // orthonormalized: same span, so the same eigenvalues, and VᵀMV = I
    let o = CraigBamptonOptions {
        interface: "interface".into(),
        n_modes: 10,
        orthonormalize: true,
        constraint_solver: Default::default(),
    };
    let cbo = craig_bampton_basis(&mut s, &rows, &o).unwrap();
    let red = project(&comm, &p.k, &p.m, &b, None, &cbo.v).unwrap();
    for i in 0..red.mr.nrows() {
        assert!((red.mr[(i, i)] - 1.0).abs() < 1e-10);
    }
    let o2 = CraigBamptonOptions { orthonormalize: false, ..o };
    let cb = craig_bampton_basis(&mut s, &rows, &o2).unwrap();
    let red2 = project(&comm, &p.k, &p.m, &b, None, &cb.v).unwrap();
    let (l1, l2) = (
        reduced_eigenvalues(red.kr.as_ref(), red.mr.as_ref()).unwrap(),
        reduced_eigenvalues(red2.kr.as_ref(), red2.mr.as_ref()).unwrap(),
    );
    for j in 6..20 {
        assert!((l1[j] - l2[j]).abs() < 1e-8 * l2[j]);
    }
}

/// Moments m_k = Bᵀ(A⁻¹M)ᵏA⁻¹B of the full model at σ (k = 0..count).
fn full_moments(s: &mut Session<'_>, b: &DistMultiVec, sigma: f64, count: usize) -> Vec<Mat<f64>> {
    let comm = s.comm;
    let p = s.problem;
    let f = s.factor_at(sigma).unwrap();
    let mut x = f.solve(comm, b).unwrap();
    let mut out = vec![DistMultiVec::gram(comm, b, &x).unwrap()];
    for _ in 1..count {
        let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        p.m.spmm(comm, &x, &mut mx).unwrap();
        x = f.solve(comm, &mx).unwrap();
        out.push(DistMultiVec::gram(comm, b, &x).unwrap());
    }
    out
}

fn reduced_moments(kr: &Mat<f64>, mr: &Mat<f64>, br: &Mat<f64>, sigma: f64, count: usize) -> Vec<Mat<f64>> {
    let n = kr.nrows();
    let a = Mat::from_fn(n, n, |i, j| kr[(i, j)] - sigma * mr[(i, j)]);
    let lu = a.partial_piv_lu();
    let mut x = lu.solve(br);
    let mut out = vec![br.transpose() * &x];
    for _ in 1..count {
        x = lu.solve(mr * &x);
        out.push(br.transpose() * &x);
    }
    out
}

#[test]
fn moment_matching_matches_the_transfer_function_and_its_derivatives() {
    let comm = Comm::single();
    let model = bar(1500);
    let p = Problem::new(&comm, &model, None).unwrap();
    let mut s = Session::new(&comm, &p);
    let rows = iface(&model);
    let b = p.unit_loads(&comm, &rows);
    let freqs = vec![50.0, 900.0];
    let q = vec![2, 1];
    let kb =
        moment_matching_basis(&mut s, &b, &MomentMatchingOptions { frequencies_hz: freqs.clone(), moments: q.clone() }).unwrap();
    assert_eq!(kb.v.ncols(), 3 * rows.len() - kb.stats.deflated.iter().sum::<usize>());
    let red = project(&comm, &p.k, &p.m, &b, None, &kb.v).unwrap();
    for (&f, &qj) in freqs.iter().zip(&q) {
        let sigma = (2.0 * std::f64::consts::PI * f).powi(2);
        // one-sided projection of a symmetric system matches 2q moments
        let fm = full_moments(&mut s, &b, sigma, 2 * qj);
        let rm = reduced_moments(&red.kr, &red.mr, &red.br, sigma, 2 * qj);
        for k in 0..2 * qj {
            let e = femor_mor::reduced::relative_error(fm[k].as_ref(), rm[k].as_ref());
            assert!(e < 1e-8, "f = {f} Hz, derivative {k}: relative error {e:e}");
        }
    }
    // one point, one block moment: m₀ and m₁ match, m₂ does not (the check can fail)
    let kb = moment_matching_basis(&mut s, &b, &MomentMatchingOptions { frequencies_hz: vec![300.0], moments: vec![1] }).unwrap();
    let red = project(&comm, &p.k, &p.m, &b, None, &kb.v).unwrap();
    let sigma = (2.0 * std::f64::consts::PI * 300.0f64).powi(2);
    let fm = full_moments(&mut s, &b, sigma, 3);
    let rm = reduced_moments(&red.kr, &red.mr, &red.br, sigma, 3);
    let e: Vec<f64> = (0..3).map(|k| femor_mor::reduced::relative_error(fm[k].as_ref(), rm[k].as_ref())).collect();
    assert!(e[0] < 1e-8 && e[1] < 1e-8 && e[2] > 1e-6, "{e:?}");
}

#[test]
fn pipeline_runs_every_method_and_reports_errors() {
    let comm = Comm::single();
    let model = bar(900);
    let cfg = RunConfig::from_toml_str(
        r#"
model = "bar.h5"
[[methods]]
kind = "modal"
n = 16
static_correction = true
interface = "interface"
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 10
[[methods]]
kind = "moment-matching"
interface = "interface"
frequencies_hz = [100.0, 1500.0]
moments = [2]
[tfc]
points = 60
reference_modes = 16
"#,
        "run.toml",
    )
    .unwrap();
    let r = femor_mor::pipeline::run(&comm, &model, &cfg, |_| {}).unwrap();
    assert_eq!(r.methods.len(), 3);
    assert_eq!(r.reference_complete, Some(true));
    let full = r.full_tf.as_ref().unwrap();
    assert_eq!(full.frequencies_hz.len(), 60);
    for m in &r.methods {
        let c = m.curve.as_ref().unwrap();
        // every method is exact in the quasi-static limit (static modes / rigid modes / expansion at 100 Hz)
        assert!(c.relative_error[0] < 1e-3, "{}: TF error {} at the lowest frequency", m.label, c.relative_error[0]);
        assert!(m.reduced.asymmetry_k < 1e-8 && m.reduced.asymmetry_m < 1e-8);
        assert!(m.frequency_errors.iter().all(|&e| e >= 0.0));
    }
    // modal: the first 10 flexible frequencies are the full ones; the band error is small
    let modal = &r.methods[0];
    assert!(modal.curve.as_ref().unwrap().median < 0.01);
    for (j, &e) in modal.frequency_errors.iter().take(10).enumerate() {
        assert!(e < 1e-7, "modal frequency {j}: error {e:e}");
    }
    // Craig–Bampton: from above, and the grid point that fell on the double eigenvalue
    // λ₁₆ (1.2·f₁₆·50/60 = f₁₆) was moved off it
    let cb = &r.methods[1];
    assert!(cb.frequency_errors.iter().take(6).all(|&e| (0.0..0.05).contains(&e)), "{:?}", cb.frequency_errors);
    assert!(full.frequencies_hz.iter().all(|&f| f > 0.0));
}

#[test]
fn bad_input_is_named() {
    let comm = Comm::single();
    let mut model = bar(600);
    let mk = |body: &str| RunConfig::from_toml_str(&format!("model = \"bar.h5\"\n{body}"), "run.toml").unwrap();
    // unknown set
    let e = femor_mor::pipeline::run(
        &comm,
        &model,
        &mk("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"nope\"\nn = 2\n"),
        |_| {},
    )
    .err()
    .unwrap();
    assert!(matches!(&e, MorError::UnknownSet { name, known } if name == "nope" && known.contains("interface")), "{e}");
    // empty set and a set that covers everything
    model.sets.insert("empty".into(), vec![]);
    model.sets.insert("all".into(), (0..model.n()).collect());
    let e = femor_mor::pipeline::run(
        &comm,
        &model,
        &mk("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"empty\"\nn = 2\n"),
        |_| {},
    )
    .err()
    .unwrap();
    assert!(matches!(e, MorError::EmptySet { .. }), "{e}");
    let e = femor_mor::pipeline::run(
        &comm,
        &model,
        &mk("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"all\"\nn = 2\n"),
        |_| {},
    )
    .err()
    .unwrap();
    assert!(matches!(e, MorError::SetCoversAll { .. }), "{e}");
    // n larger than possible
    let e = femor_mor::pipeline::run(&comm, &model, &mk(&format!("[[methods]]\nkind = \"modal\"\nn = {}\n", model.n())), |_| {})
        .err()
        .unwrap();
    assert!(e.to_string().contains("not smaller than the number of DOF"), "{e}");
    let e = femor_mor::pipeline::run(
        &comm,
        &model,
        &mk(&format!("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"interface\"\nn = {}\n[tfc]\nenabled = false\nreference_modes = 0\n", model.n())),
        |_| {},
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("inner part has"), "{e}");
    // expansion at an eigenfrequency: 0 Hz on a free body
    let e = femor_mor::pipeline::run(
        &comm,
        &model,
        &mk("[[methods]]\nkind = \"moment-matching\"\ninterface = \"interface\"\nfrequencies_hz = [0.0]\nmoments = [1]\n[tfc]\nenabled = false\nreference_modes = 0\n"),
        |_| {},
    )
    .err()
    .unwrap();
    assert!(matches!(e, MorError::AtEigenfrequency { .. }) && e.to_string().contains("small positive frequency"), "{e}");
    // a floating inner part: an interface of one node cannot hold the body
    let one_node: Vec<usize> = model.sets["interface"][..3].to_vec();
    model.sets.insert("one".into(), one_node);
    let e = femor_mor::pipeline::run(
        &comm,
        &model,
        &mk("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"one\"\nn = 2\n[tfc]\nenabled = false\nreference_modes = 0\n"),
        |_| {},
    )
    .err()
    .unwrap();
    assert!(matches!(e, MorError::FloatingInner { .. }), "{e}");
}

/// Craig–Bampton with the iterative constraint solver (block PCG + smoothed-aggregation
/// multigrid, several levels) gives the direct solver's basis to the CG tolerance: the same
/// constraint modes, fixed-interface frequencies and reduced frequencies.
#[test]
fn craig_bampton_with_pcg_amg_equals_the_direct_one() {
    use femor_iterative::{AmgOptions, PcgOptions, SmootherKind};
    use femor_mor::cms::{ConstraintSolver, PcgAmgOptions};
    let comm = Comm::single();
    let model = bar(6000);
    let p = Problem::new(&comm, &model, None).unwrap();
    let mut s = Session::new(&comm, &p);
    let rows = iface(&model);
    let b = p.unit_loads(&comm, &rows);
    let direct = CraigBamptonOptions {
        interface: "interface".into(),
        n_modes: 8,
        orthonormalize: false,
        constraint_solver: Default::default(),
    };
    let cbd = craig_bampton_basis(&mut s, &rows, &direct).unwrap();
    let red_d = project(&comm, &p.k, &p.m, &b, None, &cbd.v).unwrap();
    let ld = reduced_eigenvalues(red_d.kr.as_ref(), red_d.mr.as_ref()).unwrap();
    for smoother in
        [SmootherKind::Chebyshev { degree: 2, ratio: 20.0 }, SmootherKind::SymmetricGaussSeidel { sweeps: 1, damping: 1.0 }]
    {
        let it = PcgAmgOptions {
            pcg: PcgOptions { tol: 1e-10, max_iterations: 500 },
            amg: AmgOptions { smoother, max_coarse: 300, ..Default::default() },
            eigen_solve_tol: 1e-10,
        };
        let o = CraigBamptonOptions { constraint_solver: ConstraintSolver::PcgAmg(it), ..direct.clone() };
        let cbi = craig_bampton_basis(&mut s, &rows, &o).unwrap();
        let rep = cbi.iterative.as_ref().unwrap();
        eprintln!("{smoother:?}: levels {:?}, complexity {:.2}, iterations {:?}, eigen solves {} in {} block iterations, setup {:.3} s, solve {:.3} s, eigen {:.3} s (direct: factor {:.3} s, Ψ {:.3} s, Φ {:.3} s)", rep.amg.levels.iter().map(|l| l.rows).collect::<Vec<_>>(), rep.amg.operator_complexity, rep.iterations, rep.eigen_solve_columns, rep.eigen_block_iterations, rep.time_setup_s, rep.time_solve_s, cbi.time_eigen_s, cbd.time_factor_s, cbd.time_constraint_modes_s, cbd.time_eigen_s);
        assert!(rep.amg.levels.len() >= 3, "{smoother:?}: levels {:?}", rep.amg.levels);
        assert!(rep.true_residual.iter().all(|&r| r <= 1e-10), "{smoother:?}: {:?}", rep.true_residual);
        // multigrid: iterations far below unpreconditioned CG's (hundreds here)
        assert!(rep.iterations.iter().all(|&i| i <= 60), "{smoother:?}: iterations {:?}", rep.iterations);
        assert_eq!(rep.history.len(), rows.len());
        // constraint modes: same columns to about the tolerance
        let (vd, vi) = (cbd.v.gather(&comm, 0).unwrap(), cbi.v.gather(&comm, 0).unwrap());
        let nb = rows.len();
        let diff = (vd.subcols(0, nb) - vi.subcols(0, nb)).norm_l2() / vd.subcols(0, nb).norm_l2();
        assert!(diff < 1e-7, "{smoother:?}: constraint modes differ by {diff:e}");
        for (a, d) in cbi.fixed_interface_eigenvalues.iter().zip(&cbd.fixed_interface_eigenvalues) {
            assert!((a - d).abs() < 1e-8 * d, "{smoother:?}: fixed-interface eigenvalue {a} vs {d}");
        }
        let red_i = project(&comm, &p.k, &p.m, &b, None, &cbi.v).unwrap();
        let li = reduced_eigenvalues(red_i.kr.as_ref(), red_i.mr.as_ref()).unwrap();
        for j in 6..li.len() {
            assert!((li[j] - ld[j]).abs() < 1e-8 * ld[j], "{smoother:?}: reduced eigenvalue {j}: {} vs {}", li[j], ld[j]);
        }
    }
}

/// The iterative constraint solver needs node coordinates (its rigid-body modes): a model
/// without them gets an error that says so, not a weaker preconditioner.
#[test]
fn pcg_amg_without_coordinates_is_a_clear_error() {
    use femor_mor::cms::{ConstraintSolver, PcgAmgOptions};
    let comm = Comm::single();
    let mut model = bar(900);
    model.nodes = None;
    let p = Problem::new(&comm, &model, None).unwrap();
    let mut s = Session::new(&comm, &p);
    let rows = iface(&model);
    let o = CraigBamptonOptions {
        interface: "interface".into(),
        n_modes: 2,
        orthonormalize: false,
        constraint_solver: ConstraintSolver::PcgAmg(PcgAmgOptions::default()),
    };
    let e = craig_bampton_basis(&mut s, &rows, &o).err().expect("no coordinates").to_string();
    assert!(e.contains("coordinates"), "{e}");
}

/// `Problem::take_from` gives the problem `Problem::new` gives, free and clamped, and
/// leaves the model its tables without the matrices.
#[test]
fn take_from_moves_the_matrices_and_builds_the_same_problem() {
    let comm = Comm::single();
    for fix in [None, Some("interface")] {
        let mut model = bar(900);
        let want = Problem::new(&comm, &model, fix).unwrap();
        let got = Problem::take_from(&comm, &mut model, fix).unwrap();
        assert_eq!(got.n(), want.n());
        assert_eq!(got.model_dofs, want.model_dofs);
        assert_eq!((&got.node, &got.dir), (&want.node, &want.dir));
        let x = DistMultiVec::from_fn(&comm, want.k.row_map().clone(), 2, |i, c| (i * (c + 3) % 7) as f64);
        for (a, b) in [(&got.k, &want.k), (&got.m, &want.m)] {
            let mut ya = DistMultiVec::zeros(&comm, a.row_map().clone(), 2);
            let mut yb = DistMultiVec::zeros(&comm, b.row_map().clone(), 2);
            a.spmm(&comm, &x, &mut ya).unwrap();
            b.spmm(&comm, &x, &mut yb).unwrap();
            assert_eq!(ya.local_data(), yb.local_data(), "fix {fix:?}");
        }
        assert_eq!((model.k.nrows(), model.m.nrows()), (0, 0), "fix {fix:?}: the model keeps no matrix");
        assert!(!model.dofs.node.is_empty() && model.sets.contains_key("interface"));
    }
}

#[test]
fn n_elastic_counts_elastic_modes_on_free_and_clamped_bodies() {
    let comm = Comm::single();
    let model = bar(900);
    let o = ModalOptions { n: None, n_elastic: Some(5), f_max_hz: None, static_correction: false };
    let p = Problem::new(&comm, &model, None).unwrap();
    let mut s = Session::new(&comm, &p);
    let free = modal_basis(&mut s, Some(&model), &o, None).unwrap();
    // the square bar's bending pairs may widen the count by one to keep a pair whole
    assert_eq!(free.rigid, 6);
    assert!((5..=6).contains(&(free.eigenvalues.len() - 6)), "{} modes", free.eigenvalues.len());
    let clamped = Problem::new(&comm, &model, Some("clamped")).unwrap();
    let mut s = Session::new(&comm, &clamped);
    let c = modal_basis(&mut s, Some(&model), &o, None).unwrap();
    assert_eq!(c.rigid, 0);
    assert!((5..=6).contains(&c.eigenvalues.len()), "{} modes", c.eigenvalues.len());
}
