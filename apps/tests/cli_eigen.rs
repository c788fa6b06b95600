//! `femor eigen --shift σ` returns the eigenvalues nearest σ on both sides with clusters
//! whole and an inertia proof of the window it returned; fewer modes than the rigid-body
//! count are answered (whole cluster) or refused with what to ask for; bad requests stop
//! before any factorization.

use std::path::Path;
use std::process::Command;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// `femor args…` in `dir`: exit status, stdout, stderr.
fn femor(dir: &Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(FEMOR).current_dir(dir).args(args).env("FEMOR_MPI", "never").output().unwrap();
    let s = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.success(), s(&out.stdout), s(&out.stderr))
}

fn eigen_json(dir: &Path, args: &[&str]) -> serde_json::Value {
    let mut a = vec!["eigen", "g.h5", "--json"];
    a.extend_from_slice(args);
    let (ok, out, err) = femor(dir, &a);
    assert!(ok, "{a:?}: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{a:?}: {e}: {out}"))
}

fn floats(v: &serde_json::Value, key: &str) -> Vec<f64> {
    v[key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The returned set is exactly the reference eigenvalues in the proven window, it holds at
/// least `nev`, the window is symmetric about σ and nothing outside is nearer than inside.
fn assert_nearest(v: &serde_json::Value, reference: &[f64], sigma: f64, nev: usize) {
    let lam = floats(v, "eigenvalues");
    let c = &v["completeness"];
    assert_eq!(v["complete"], true, "{v}");
    let (lo, hi) = (c["lo"].as_f64().unwrap(), c["hi"].as_f64().unwrap());
    assert!(((sigma - lo) - (hi - sigma)).abs() <= 1e-9 * (hi - lo), "window ({lo}, {hi}) not about σ = {sigma}");
    assert!(lam.len() >= nev, "{} pairs for n_EV = {nev}", lam.len());
    let near = |l: f64| (l - sigma).abs();
    let inside: Vec<f64> = reference.iter().copied().filter(|&l| l > lo && l < hi).collect();
    assert_eq!(inside.len(), lam.len(), "reference in ({lo:e}, {hi:e}): {inside:?}, returned {lam:?}");
    let far = lam.iter().map(|&l| near(l)).fold(0.0, f64::max);
    let outside_nearest = reference.iter().copied().filter(|&l| !(l > lo && l < hi)).map(near).fold(f64::INFINITY, f64::min);
    assert!(outside_nearest > far, "an eigenvalue outside the window is nearer σ than a returned one");
}

#[test]
fn a_shift_inside_the_spectrum_returns_the_nearest_on_both_sides_with_clusters_whole() {
    let d = std::env::temp_dir().join(format!("femor-eigen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let (ok, _, err) = femor(&d, &["generate", "--dofs", "5000", "-o", "g.h5"]);
    assert!(ok, "{err}");
    // the reference: the 30 lowest (6 rigid-body modes at ≈ 0, then elastic ones)
    let v = eigen_json(&d, &["--nev", "30"]);
    let reference = floats(&v, "eigenvalues");
    let default_shift = v["factor_shift"].as_f64().unwrap();
    // M was factored once, by `generate`: the eigensolve reads what it found from the
    // file, and factors M itself where the file's facts do not cover the problem
    assert_eq!((v["mass_check_source"].as_str(), v["mass_null_dimension"].as_u64()), (Some("model file"), Some(0)), "{v}");
    let (ok, out, _) = femor(&d, &["info", "g.h5"]);
    assert!(ok && out.contains("null space of dimension 0, 0 negative"), "{out}");
    let v = eigen_json(&d, &["--nev", "4", "--fix", "clamped"]);
    assert_eq!(v["mass_check_source"], "model file", "{v}");
    assert!(reference[5].abs() < 1.0 && reference[6] > 1e5, "{reference:?}");
    let l7 = reference[6];
    // inside the spectrum: the 4 nearest of 5e6 are λ₇ and 3 of the rigid-body modes,
    // which cut the 6-fold cluster: all 7 come back
    let sigma = 0.6 * l7;
    let v = eigen_json(&d, &["--nev", "4", "--shift", &format!("{sigma:e}")]);
    assert_nearest(&v, &reference[..20], sigma, 4);
    assert_eq!(floats(&v, "eigenvalues").len(), 7);
    assert!(v["notes"][0].as_str().unwrap().contains("6 rigid-body modes"), "{v}");
    // a shift between two elastic eigenvalues, far from the rigid cluster
    let sigma = 0.5 * (reference[12] + reference[13]);
    assert_nearest(&eigen_json(&d, &["--nev", "5", "--shift", &format!("{sigma:e}")]), &reference, sigma, 5);
    // the shift exactly at an eigenvalue: it is the nearest, found and proven
    let v = eigen_json(&d, &["--nev", "3", "--shift", &format!("{l7:e}")]);
    assert_nearest(&v, &reference[..20], l7, 3);
    assert!(floats(&v, "eigenvalues").iter().any(|&l| (l - l7).abs() < 1e-8 * l7));
    // a shift above the rigid-body modes is factored as given
    assert!(v["factor_shift"].as_f64().unwrap() > 0.0);
    // 0 on a free body (K singular): factored at the default shift, below the spectrum,
    // the rigid-body modes returned
    let v = eigen_json(&d, &["--nev", "2", "--shift", "0"]);
    assert_nearest(&v, &reference[..20], 0.0, 2);
    assert_eq!(floats(&v, "eigenvalues").len(), 6);
    assert_eq!(v["factor_shift"].as_f64(), Some(default_shift), "{v}");
    // −(2π·1 Hz)², just below the rigid-body modes: the same factor, the 12 lowest
    let sigma = -(2.0 * std::f64::consts::PI).powi(2);
    let v = eigen_json(&d, &["--nev", "12", "--shift", &format!("{sigma:e}")]);
    assert_nearest(&v, &reference[..20], sigma, 12);
    assert_eq!(v["factor_shift"].as_f64(), Some(default_shift), "{v}");

    // fewer than the rigid-body count: the cluster whole, and why
    let (ok, out, err) = femor(&d, &["eigen", "g.h5", "--nev", "3"]);
    assert!(ok, "{err}");
    assert!(out.contains("6 eigenpairs") && out.contains("cuts a cluster") && out.contains("ask for 6"), "{out}");
    // modal n below the rigid count is refused with what to ask for; reference modes 5 run
    let cfg = |n: usize, refs: usize| {
        format!("model = \"g.h5\"\n[[methods]]\nkind = \"modal\"\nn = {n}\n[tfc]\nenabled = false\nreference_modes = {refs}\n[output]\nfile = \"r.h5\"\n")
    };
    std::fs::write(d.join("run.toml"), cfg(3, 5)).unwrap();
    let (ok, _, err) = femor(&d, &["reduce", "run.toml"]);
    assert!(!ok && err.contains("n = 3 cuts the 6 rigid-body modes") && err.contains("n ≥ 6"), "{err}");
    std::fs::write(d.join("run.toml"), cfg(8, 5)).unwrap();
    let (ok, _, err) = femor(&d, &["reduce", "run.toml"]);
    assert!(ok, "{err}");

    // bad requests stop before any factorization, naming the option
    for (args, says) in [
        (&["--nev", "0"][..], "n_EV = 0"),
        (&["--nev", "4", "--block-size", "5"], "block size 5 exceeds n_EV = 4"),
        (&["--nev", "4", "--shift", "nan"], "finite"),
        (&["--nev", "4", "--shift", "inf"], "finite"),
        (&["--nev", "4", "--tol", "0"], "tolerance"),
        (&["--nev", "4", "--tol=-1e-8"], "tolerance"),
        (&["--nev", "100000"], "the problem has 5571 DOF"),
        (&["--nev", "5571"], "must be below n"),
    ] {
        let mut a = vec!["eigen", "g.h5"];
        a.extend_from_slice(args);
        let (ok, out, err) = femor(&d, &a);
        assert!(!ok && err.contains(says) && out.is_empty(), "{a:?}: {err}");
        assert!(!err.contains("factor"), "{a:?} reached a factorization: {err}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}
