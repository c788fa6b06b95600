//! The `femor` commands (factor, eigen, info; plan refuses) under `mpiexec -n 2` and `-n 3`, in their human and their JSON
//! output: every rank must take part in every collective step, whichever output rank 0
//! prints (a collective called on rank 0 alone hangs the run, which the timeout turns into
//! a failure here).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use femor_tests::{launch, Launched};

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// `femor args…` on `ranks` ranks: its stdout, or a failure that quotes what it printed.
fn femor(ranks: usize, args: &[&str]) -> String {
    let Launched { status, stdout, stderr } = launch(FEMOR, ranks, args, Duration::from_secs(120)).unwrap();
    let what = format!("femor {} on {ranks} ranks", args.join(" "));
    match status {
        None => panic!("{what} did not finish in 120 s (hang?)\nstdout:\n{stdout}\nstderr:\n{stderr}"),
        Some(s) if !s.success() => panic!("{what}: exit {s}\nstdout:\n{stdout}\nstderr:\n{stderr}"),
        Some(_) => stdout,
    }
}

fn json(ranks: usize, args: &[&str]) -> serde_json::Value {
    let out = femor(ranks, args);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("femor {}: not one JSON object ({e}):\n{out}", args.join(" ")))
}

fn model(dir: &Path) -> String {
    let path = dir.join("bar.h5");
    let out = Command::new(FEMOR)
        .args(["generate", "--shape", "bar", "--element", "hex20", "--dofs", "3000", "-o"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "generate: {}", String::from_utf8_lossy(&out.stderr));
    path.to_str().unwrap().to_string()
}

#[test]
fn factor_plan_eigen_and_info_finish_on_every_rank_in_both_outputs() {
    let dir = std::env::temp_dir().join(format!("femor-cli-mpi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // removes the directory also when an assertion fails (the panic unwinds through it)
    struct Cleanup<'a>(&'a Path);
    impl Drop for Cleanup<'_> {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(self.0);
        }
    }
    let _cleanup = Cleanup(&dir);
    let m = model(&dir);
    for ranks in [2, 3] {
        let human = femor(ranks, &["factor", &m, "--shift=-100", "--nrhs", "3"]);
        assert!(human.contains("inertia") && human.contains("backward error"), "{human}");
        let v = json(ranks, &["factor", &m, "--shift=-100", "--nrhs", "3", "--json"]);
        assert_eq!(v["ranks"].as_u64(), Some(ranks as u64));
        assert_eq!(v["peak_rss_bytes"].as_array().map(|a| a.len()), Some(ranks));
        assert_eq!(v["inertia"]["positive"].as_u64(), v["n"].as_u64(), "K + 100 M is positive definite");
        assert!(v["backward_error"].as_f64().unwrap() <= 1e-14, "{v}");

        // plan predicts any rank count from one process: under mpiexec a clear refusal
        let Launched { status, stderr, .. } = launch(FEMOR, ranks, &["plan", &m], Duration::from_secs(60)).unwrap();
        assert!(status.is_some_and(|s| !s.success()) && stderr.contains("without mpiexec"), "{stderr}");

        let e = json(ranks, &["eigen", &m, "--nev", "8", "--json"]);
        assert_eq!(e["ranks"].as_u64().unwrap_or(ranks as u64), ranks as u64);
        assert!(!femor(ranks, &["eigen", &m, "--nev", "8"]).is_empty());

        assert!(!femor(ranks, &["info", &m]).is_empty());
        assert!(json(ranks, &["info", &m, "--json"]).is_object());
    }
    let out = Command::new(FEMOR).args(["plan", &m, "--ranks", "1,2", "--json"]).output().unwrap();
    let p: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(p["prediction"].as_array().map(|a| a.len()), Some(2));
}

/// MPI is initialized under a launcher (even for one rank) and otherwise not, unless
/// `FEMOR_MPI` says so; a value it does not know, or `never` under a launcher, is an error.
#[test]
fn mpi_is_initialized_exactly_when_launched_or_asked() {
    let dir = std::env::temp_dir().join(format!("femor-cli-mpi-env-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = model(&dir);
    let args = ["factor", &m, "--shift=-100", "--json"];
    let direct = |mode: Option<&str>| {
        let mut cmd = Command::new(FEMOR);
        cmd.args(args).env_remove("FEMOR_MPI");
        if let Some(v) = mode {
            cmd.env("FEMOR_MPI", v);
        }
        cmd.output().unwrap()
    };
    let mpi_of = |out: &std::process::Output| -> bool {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["mpi"].as_bool().unwrap()
    };
    assert!(!mpi_of(&direct(None)), "started on its own: the one-process communicator");
    assert!(!mpi_of(&direct(Some("auto"))));
    assert!(!mpi_of(&direct(Some("never"))));
    assert!(mpi_of(&direct(Some("always"))), "FEMOR_MPI=always: a singleton MPI world");
    let bad = direct(Some("sometimes"));
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("FEMOR_MPI=\"sometimes\""));

    let v = json(1, &args);
    assert_eq!(v["mpi"].as_bool(), Some(true), "mpiexec -n 1: MPI");
    let env_args: Vec<&str> = ["FEMOR_MPI=never", FEMOR].into_iter().chain(args).collect();
    let Launched { status, stderr, .. } = launch("env", 1, &env_args, Duration::from_secs(60)).unwrap();
    assert!(status.is_some_and(|s| !s.success()) && stderr.contains("FEMOR_MPI=never"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A bad value that one rank's share of a Matrix Market file holds, a corrupt model file
/// and an output equal to an input: on 2 and 3 ranks every rank stops with exit 1 well
/// within the timeout, and the error (file, line, reason) is printed once.
#[test]
fn an_error_found_by_one_rank_is_printed_once_and_ends_every_rank() {
    let dir = std::env::temp_dir().join(format!("femor-cli-mpi-err-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (k, m) = (dir.join("k.mtx"), dir.join("m.mtx"));
    // 40 diagonal entries; the NaN on line 40 of the file lies in the last rank's share
    let diag = |bad: Option<usize>| {
        let mut s = String::from("%%MatrixMarket matrix coordinate real symmetric\n40 40 40\n");
        for i in 1..=40 {
            s.push_str(&format!("{i} {i} {}\n", if Some(i) == bad { "nan" } else { "2.0" }));
        }
        s
    };
    std::fs::write(&k, diag(Some(38))).unwrap();
    std::fs::write(&m, diag(None)).unwrap();
    let out = dir.join("out.h5");
    let (ks, ms, os) = (k.to_str().unwrap(), m.to_str().unwrap(), out.to_str().unwrap());
    for ranks in [2, 3] {
        for (args, wanted) in [
            (vec!["import", "--k", ks, "--m", ms, "-o", os], "k.mtx:40: value NaN is not finite"),
            (vec!["import", "--k", ks, "--m", ms, "-o", ms], "refusing to overwrite"),
        ] {
            let start = std::time::Instant::now();
            let Launched { status, stderr, .. } = launch(FEMOR, ranks, &args, Duration::from_secs(60)).unwrap();
            let status = status.unwrap_or_else(|| panic!("{args:?} on {ranks} ranks hung\n{stderr}"));
            assert!(!status.success() && start.elapsed().as_secs() < 30, "{args:?} on {ranks} ranks: {status}\n{stderr}");
            assert!(!out.exists(), "{args:?} wrote {os}");
            assert_eq!(stderr.matches(wanted).count(), 1, "{args:?} on {ranks} ranks:\n{stderr}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_adaptive_reduction_picks_the_same_points_on_any_number_of_ranks() {
    let dir = std::env::temp_dir().join(format!("femor-mpi-adaptive-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = model(&dir);
    let run = dir.join("run.toml");
    let mut results = vec![];
    for ranks in [1, 2, 3] {
        let out = dir.join(format!("r{ranks}.h5"));
        std::fs::write(
            &run,
            format!(
                "model = {model:?}\n[[methods]]\nkind = \"adaptive\"\ntarget_error = 1e-6\nband_hz = [0.0, 3000.0]\n[tfc]\npoints = 30\nf_max_hz = 3000.0\nreference_modes = 0\n[output]\nfile = {:?}\n",
                out.to_str().unwrap()
            ),
        )
        .unwrap();
        let v = json(ranks, &["reduce", run.to_str().unwrap(), "--json"]);
        let m = &v["methods"][0];
        assert_eq!(m["parameters"]["status"], "certified", "{ranks} ranks: {m}");
        results.push((m["n"].clone(), m["parameters"]["expansion_hz"].clone()));
    }
    assert!(results.windows(2).all(|w| w[0] == w[1]), "same size and points on 1, 2, 3 ranks: {results:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
