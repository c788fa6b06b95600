//! User inputs B and outputs C ≠ Bᵀ through a whole run, against a dense reference: the
//! full transfer function, the reduced one at a moment-matching expansion point, Craig–
//! Bampton's projected Cr = CV, the band grids, and the damped transfer function.

use faer::linalg::solvers::Solve;
use faer::Mat;
use femor_distmat::{Comm, DistCsr, RowMap};
use femor_io::config::{RunConfig, Spacing};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_io::model::FeModel;
use femor_mor::damped::{damped_full_transfer, damped_reduced_transfer, Rayleigh};
use femor_mor::session::Session;
use femor_mor::tfc::band_points;
use femor_mor::Problem;

fn dense(a: &DistCsr) -> Mat<f64> {
    let mut d = Mat::zeros(a.nrows(), a.ncols());
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            d[(i, j)] += v;
        }
    }
    d
}

/// A small deterministic generator (xorshift), values in [−1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// `cols` columns of `per` random entries at random DOF of an n-row matrix.
fn random_pattern(comm: &Comm, n: usize, cols: usize, per: usize, seed: u64) -> DistCsr {
    let mut rng = Rng(seed);
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for col in 0..cols {
        for _ in 0..per {
            r.push((rng.next() % n as u64) as usize);
            c.push(col);
            v.push(rng.unit());
        }
    }
    DistCsr::from_triplets(comm, RowMap::uniform(n, 1), RowMap::uniform(cols, 1), &r, &c, &v).unwrap()
}

/// A hex20 bar with a 30-column random force pattern and 7 random sensors.
fn model_with_loads(comm: &Comm) -> FeModel {
    let mut model = generate(comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1500)).unwrap();
    let n = model.n();
    model.loads.inputs.insert("forces".into(), random_pattern(comm, n, 30, 3, 0x9E37_79B9));
    model.loads.outputs.insert("sensors".into(), random_pattern(comm, n, 7, 5, 0x2545_F491));
    model
}

/// G = C (K − ω²M)⁻¹ B, dense.
fn dense_g(model: &FeModel, f: f64) -> Mat<f64> {
    let (k, m) = (dense(&model.k), dense(&model.m));
    let b = dense(&model.loads.inputs["forces"]);
    let ct = dense(&model.loads.outputs["sensors"]);
    let s = (2.0 * std::f64::consts::PI * f).powi(2);
    let a = &k - s * &m;
    ct.transpose() * a.partial_piv_lu().solve(&b)
}

fn rel(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (a - b).norm_l2() / a.norm_l2()
}

#[test]
fn moment_matching_with_user_b_and_c_matches_the_dense_full_tf_at_its_point() {
    let comm = Comm::single();
    let model = model_with_loads(&comm);
    let f0 = 137.0;
    let config = RunConfig::from_toml_str(
        &format!(
            r#"
model = "bar.h5"
[[methods]]
kind = "moment-matching"
frequencies_hz = [{f0}]
moments = [2]
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 6
[tfc]
inputs = "forces"
outputs = "sensors"
frequencies_hz = [{f0}, 411.0]
reference_modes = 0
[output]
write_v = true
"#
        ),
        "run.toml",
    )
    .unwrap();
    let report = femor_mor::pipeline::run(&comm, &model, &config, |_| {}).unwrap();
    assert_eq!((report.inputs.as_str(), report.outputs.as_str()), ("input:forces", "output:sensors"));
    let full = report.full_tf.as_ref().unwrap();
    assert_eq!(full.frequencies_hz, vec![f0, 411.0]);
    for (i, &f) in full.frequencies_hz.iter().enumerate() {
        let g = dense_g(&model, f);
        assert_eq!((g.nrows(), g.ncols()), (7, 30));
        let e = rel(&g, &full.g[i]);
        assert!(e < 1e-10, "full G at {f} Hz: {e:e} from the dense reference");
    }
    let mm = &report.methods[0];
    let red = mm.reduced_tf.as_ref().unwrap();
    let e = rel(&dense_g(&model, f0), &red.g[0]);
    assert!(e < 1e-10, "moment matching at its expansion point: {e:e}");
    assert!(mm.curve.as_ref().unwrap().relative_error[1] > 1e-8, "away from the point the reduced TF differs");
    // Craig–Bampton keeps its interface and projects B and C: Br = VᵀB, Cr = CV
    let cb = &report.methods[1];
    let v = cb.v.as_ref().unwrap().gather(&comm, 0).unwrap();
    let cr = dense(&model.loads.outputs["sensors"]).transpose() * &v;
    let br = v.transpose() * dense(&model.loads.inputs["forces"]);
    assert!(rel(&cr, &cb.reduced.cr) < 1e-12 && rel(&br, &cb.reduced.br) < 1e-12);
    assert_eq!((cb.reduced.cr.nrows(), cb.reduced.br.ncols()), (7, 30));
}

#[test]
fn unknown_input_names_are_refused_before_any_work_listing_the_names() {
    let comm = Comm::single();
    let model = model_with_loads(&comm);
    let config = RunConfig::from_toml_str(
        "model = \"m\"\n[[methods]]\nkind = \"moment-matching\"\ninputs = \"force\"\nfrequencies_hz = [10.0]\nmoments = [1]\n",
        "c.toml",
    )
    .unwrap();
    let e = femor_mor::pipeline::run(&comm, &model, &config, |_| panic!("no work may start")).err().unwrap().to_string();
    assert!(e.contains("methods[0]") && e.contains("\"force\"") && e.contains("forces"), "{e}");
    let config =
        RunConfig::from_toml_str("model = \"m\"\n[[methods]]\nkind = \"modal\"\nn = 8\n[tfc]\noutputs = \"x\"\n", "c.toml")
            .unwrap();
    let e = femor_mor::pipeline::run(&comm, &model, &config, |_| panic!("no work may start")).err().unwrap().to_string();
    assert!(e.contains("\"x\"") && e.contains("sensors"), "{e}");
}

#[test]
fn band_grids_linear_log_and_lists() {
    let lin = band_points(Some(55.0), 65.0, 11, Spacing::Linear, &[]).unwrap();
    assert_eq!(lin.len(), 11);
    assert!((lin[1] - 56.0).abs() < 1e-12 && lin[0] == 55.0 && lin[10] == 65.0);
    let log = band_points(Some(1.0), 1000.0, 4, Spacing::Log, &[]).unwrap();
    for (a, b) in log.iter().zip([1.0, 10.0, 100.0, 1000.0]) {
        assert!((a - b).abs() < 1e-9 * b, "{log:?}");
    }
    assert_eq!(band_points(None, 10.0, 2, Spacing::Linear, &[]).unwrap(), vec![5.0, 10.0]);
    assert_eq!(band_points(None, 0.0, 2, Spacing::Linear, &[61.0]).unwrap(), vec![61.0]);
    for (fmin, fmax, sp, list, want) in [
        (Some(65.0), 55.0, Spacing::Linear, vec![], "below"),
        (Some(0.0), 55.0, Spacing::Log, vec![], "log"),
        (None, 55.0, Spacing::Log, vec![], "log"),
        (None, 55.0, Spacing::Linear, vec![10.0, -1.0], "-1"),
        (None, 55.0, Spacing::Linear, vec![10.0, 20.0, 10.0], "twice"),
    ] {
        let e = band_points(fmin, fmax, 5, sp, &list).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn damped_full_tf_by_the_real_equivalent_equals_the_dense_complex_solve() {
    let comm = Comm::single();
    let model = model_with_loads(&comm);
    let problem = Problem::new(&comm, &model, None).unwrap();
    let b = problem.load_vectors(&comm, &model.loads.inputs["forces"]).unwrap();
    let ct = problem.load_vectors(&comm, &model.loads.outputs["sensors"]).unwrap();
    let d = Rayleigh::new(3.0, 2e-5).unwrap();
    // well above 0 Hz: there the free body's rigid-body modes meet only −ω² + iωα, and the
    // operator's condition (≈ ‖K‖/ω² there) limits any two solvers' agreement
    let freqs = [90.0, 300.0, 700.0];
    let mut session = Session::new(&comm, &problem);
    let full = damped_full_transfer(&mut session, &b, Some(&ct), &freqs, &d).unwrap();
    // the dense real form of the same operator, independently
    let (k, m) = (dense(&model.k), dense(&model.m));
    let (bd, cd) = (b.gather(&comm, 0).unwrap(), ct.gather(&comm, 0).unwrap().transpose().to_owned());
    let dense_tf = damped_reduced_transfer(&k, &m, &bd, &cd, &freqs, &d);
    for i in 0..freqs.len() {
        let scale = full.g[i].norm_l2().hypot(full.g_im[i].norm_l2());
        let e = (&full.g[i] - &dense_tf.g[i]).norm_l2().hypot((&full.g_im[i] - &dense_tf.g_im[i]).norm_l2()) / scale;
        assert!(e < 1e-10, "damped G at {} Hz: {e:e}", freqs[i]);
    }
    assert!(full.g_im[0].norm_l2() > 1e-6 * full.g[0].norm_l2(), "damping makes G complex");
}
