//! `femor export --format exudyn` taken into Exudyn (PyPI `exudyn`, in the `.venv` that
//! `scripts/bootstrap` makes): the shared crankshaft is imported from its CalculiX deck
//! (with its elements), reduced by Craig–Bampton and exported with its surface;
//! `fixtures/exudyn_check.py` loads it with `python/femor_exudyn.py` and checks the
//! invariants against Exudyn's own, the free body's eigenvalues, a pendulum's energy and a
//! rendering of the surface. Bad requests stop with a clear error and write nothing.

use std::path::Path;
use std::process::Command;

mod common;
use common::*;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// `femor args…` in `dir`: exit status, stdout and stderr.
fn femor(dir: &Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(FEMOR).current_dir(dir).args(args).env("FEMOR_MPI", "never").output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let (good, out, err) = femor(dir, args);
    assert!(good, "femor {args:?} failed:\n{err}");
    out
}

fn refused(dir: &Path, args: &[&str], out: &str, needles: &[&str]) {
    let (good, _, err) = femor(dir, args);
    assert!(!good, "femor {args:?} should fail");
    for n in needles {
        assert!(err.contains(n), "femor {args:?}: {n:?} not in\n{err}");
    }
    assert!(!dir.join(out).exists(), "femor {args:?} left {out}");
}

#[test]
fn craig_bampton_body_runs_in_exudyn() {
    let d = std::env::temp_dir().join(format!("femor-exudyn-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let s = shared();
    let (job, inp, set) = (s.join("job_mat"), s.join("job_mat.inp"), format!("interface={}", s.join("interface.txt").display()));
    ok(&d, &["import", "--calculix", job.to_str().unwrap(), "--inp", inp.to_str().unwrap(), "--set", &set, "-o", "cs.h5"]);
    std::fs::write(
        d.join("run.toml"),
        "model = \"cs.h5\"\n[[methods]]\nkind = \"craig-bampton\"\ninterface = \"interface\"\nn = 10\n\
         [tfc]\npoints = 4\nreference_modes = 6\n[output]\nfile = \"cb.h5\"\nwrite_v = true\n",
    )
    .unwrap();
    ok(&d, &["reduce", "run.toml"]);
    let out = ok(&d, &["export", "cs.h5", "cb.h5", "--format", "exudyn", "--surface", "--out", "body.h5", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    // 24 constraint + 10 fixed-interface modes, less the 6 rigid-body motions
    assert_eq!((v["nq"].as_u64(), v["dropped_rigid_modes"].as_u64()), (Some(28), Some(6)), "{v}");
    let png = d.join("surface.png");
    let check = Command::new(python())
        .arg(root().join("apps/tests/fixtures/exudyn_check.py"))
        .args([d.join("body.h5"), d.join("cs.h5"), d.join("cb.h5"), png.clone()])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "exudyn_check.py:\n{said}\n{}", String::from_utf8_lossy(&check.stderr));
    assert!(said.contains("OK") && png.metadata().unwrap().len() > 10_000, "{said}");

    // a femor couple model: its 6-DOF reference nodes become Exudyn markers
    let refs = ["--ref", "900001,0.016,0,0,rbe3,ball:0.0305", "--ref", "900002,0.408,0,0,rbe3,ball:0.0305"];
    ok(&d, &[&["couple", "cs.h5", "--out", "csr.h5"][..], &refs[..]].concat());
    std::fs::write(
        d.join("runr.toml"),
        std::fs::read_to_string(d.join("run.toml")).unwrap().replace("cs.h5", "csr.h5").replace("cb.h5", "cbr.h5"),
    )
    .unwrap();
    ok(&d, &["reduce", "runr.toml"]);
    let out = ok(&d, &["export", "csr.h5", "cbr.h5", "--format", "exudyn", "--surface", "--out", "bodyr.h5", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    // 2 × 6 reference DOF + 10 fixed-interface modes, less the 6 rigid-body motions
    assert_eq!(v["nq"].as_u64(), Some(16), "{v}");
    let check = Command::new(python())
        .arg(root().join("apps/tests/fixtures/exudyn_check.py"))
        .args(["--coupled".as_ref(), d.join("bodyr.h5").as_os_str(), "900001".as_ref()])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success() && said.contains("OK"),
        "exudyn_check.py --coupled:\n{said}\n{}",
        String::from_utf8_lossy(&check.stderr)
    );

    // bad requests
    refused(
        &d,
        &["export", "cs.h5", "cb.h5", "--format", "exudyn", "--markers", "nosuch", "--out", "x.h5"],
        "x.h5",
        &["no DOF set \"nosuch\"", "interface"],
    );
    refused(
        &d,
        &["export", "cs.h5", "cb.h5", "--format", "exudyn", "--node-ids", "987654321", "--out", "x.h5"],
        "x.h5",
        &["987654321", "not in the model"],
    );
    refused(
        &d,
        &["export", "cs.h5", "cb.h5", "--format", "exudyn", "--keep-rigid", "--out", "x.h5"],
        "x.h5",
        &["rigid-body motion"],
    );
    let (k, m) = (s.join("K.mtx.gz"), s.join("M.mtx.gz"));
    let (nodes, dofs) = (s.join("nodes.csv"), s.join("dofs.csv"));
    ok(
        &d,
        &[
            "import",
            "--k",
            k.to_str().unwrap(),
            "--m",
            m.to_str().unwrap(),
            "--nodes",
            nodes.to_str().unwrap(),
            "--dofs",
            dofs.to_str().unwrap(),
            "--set",
            &set,
            "-o",
            "bare.h5",
        ],
    );
    refused(
        &d,
        &["export", "bare.h5", "cb.h5", "--format", "exudyn", "--surface", "--out", "x.h5"],
        "x.h5",
        &["bare.h5", "connectivity"],
    );
    refused(&d, &["export", "nosuch.h5", "cb.h5", "--format", "exudyn", "--out", "x.h5"], "x.h5", &["nosuch.h5"]);
    ok(&d, &["generate", "--dofs", "3000", "-o", "bar.h5"]);
    refused(&d, &["export", "bar.h5", "cb.h5", "--format", "exudyn", "--out", "x.h5"], "x.h5", &["cb.h5", "bar.h5"]);
    std::fs::remove_dir_all(&d).unwrap();
}
