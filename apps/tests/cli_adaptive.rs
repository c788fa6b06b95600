//! `femor reduce --target-error ε --band F1,F2` end to end: a certified body and its
//! certificate in the result file, a target not met within the size cap (best model
//! written, non-zero exit, `--allow-partial`), `femor tfc --certificate`, and bad requests
//! refused before any work.

use std::path::{Path, PathBuf};
use std::process::Command;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

fn femor(dir: &Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(FEMOR).current_dir(dir).args(args).env("FEMOR_MPI", "never").output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("femor-adaptive-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const RUN: &str = "model = \"g.h5\"\n[[methods]]\nkind = \"modal\"\nn = 8\n[tfc]\npoints = 40\nf_max_hz = 2000.0\nreference_modes = 0\n[output]\nfile = \"r.h5\"\n";

#[test]
fn a_target_error_gives_a_certified_body_or_an_honest_failure() {
    let d = scratch("cli");
    let (ok, _, err) = femor(&d, &["generate", "--shape", "bar", "--dofs", "1500", "-o", "g.h5"]);
    assert!(ok, "{err}");
    std::fs::write(d.join("run.toml"), RUN).unwrap();
    let (ok, out, err) = femor(&d, &["reduce", "run.toml", "--target-error", "1e-4", "--band", "0,2000", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let m = &v["methods"][0];
    assert_eq!(m["kind"], "adaptive", "the command line replaces the configured methods");
    assert_eq!(m["parameters"]["status"], "certified");
    assert!(m["tf_error"]["max_off_resonance"].as_f64().unwrap() <= 1e-4, "{m}");
    for key in ["factorizations", "time_s", "expansion_hz", "check_error", "basis_parts"] {
        assert!(!m["parameters"][key].is_null(), "{key} in the JSON");
    }
    let written = v["written"][0].as_str().unwrap().to_string();
    // the certificate chart from femor tfc, and a refusal where no result has one
    let (ok, out, err) =
        femor(&d, &["tfc", "g.h5", &written, "--f-max", "2000", "--points", "30", "--certificate", "--plot-dir", "plots"]);
    assert!(ok, "{err}{out}");
    let stem = Path::new(&written).file_stem().unwrap().to_string_lossy().into_owned();
    assert!(d.join("plots").join(format!("certificate-{stem}.svg")).is_file());
    std::fs::write(d.join("modal.toml"), RUN.replace("r.h5", "modal.h5")).unwrap();
    let (ok, _, err) = femor(&d, &["reduce", "modal.toml"]);
    assert!(ok, "{err}");
    let (ok, _, err) = femor(&d, &["tfc", "g.h5", "modal.h5", "--f-max", "2000", "--certificate"]);
    assert!(!ok && err.contains("none of the result files is an adaptive reduction"), "{err}");
    // a cap too small: the best model is written and the exit status says it
    std::fs::write(d.join("cap.toml"), RUN.replace("r.h5", "cap.h5")).unwrap();
    let args = ["reduce", "cap.toml", "--target-error", "1e-9", "--band", "0,2000", "--max-size", "30"];
    let (ok, _, err) = femor(&d, &args);
    assert!(!ok && err.contains("NOT met") && err.contains("--allow-partial"), "{err}");
    assert!(d.join("cap.h5").is_file(), "the best model is written");
    let (ok, _, err) = femor(&d, &[&args[..], &["--allow-partial"]].concat());
    assert!(ok, "{err}");
    // bad requests stop before any work, naming what is wrong
    for (extra, what) in [
        (&["--target-error", "0", "--band", "0,100"][..], "must lie in (0, 1)"),
        (&["--target-error", "1e-3", "--band", "100,50"][..], "0 ≤ f1 < f2"),
        (&["--target-error", "1e-3", "--band", "0,1e12"][..], "above the highest frequency"),
        (&["--target-error", "1e-3", "--band", "0,100", "--max-size", "3"][..], "below the 24 inputs"),
    ] {
        let (ok, _, err) = femor(&d, &[&["reduce", "run.toml"][..], extra].concat());
        assert!(!ok && err.contains(what), "{extra:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
