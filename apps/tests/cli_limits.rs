//! Resource requests beyond the machine stop at once with a clear error, before any work:
//! a thread count far above the cores, right-hand sides that cannot fit in memory.

use std::process::Command;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// `femor args…` in one process: exit status and stderr.
fn femor(args: &[&str]) -> (bool, String) {
    let out = Command::new(FEMOR).args(args).env("FEMOR_MPI", "never").output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn thread_counts_and_right_hand_sides_beyond_the_machine_are_refused() {
    let dir = std::env::temp_dir().join(format!("femor-limits-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("bar.h5");
    let m = model.to_str().unwrap();
    let (ok, err) = femor(&["generate", "--shape", "bar", "--element", "hex20", "--dofs", "3000", "-o", m]);
    assert!(ok, "generate: {err}");
    let start = std::time::Instant::now();
    let (ok, err) = femor(&["factor", m, "--threads", "100000"]);
    assert!(!ok && err.contains("--threads 100000: at most"), "{err}");
    let (ok, err) = femor(&["factor", m, "--nrhs", "100000000"]);
    assert!(!ok && err.contains("--nrhs 100000000") && err.contains("available"), "{err}");
    assert!(start.elapsed().as_secs() < 60, "the refusals took {:?}", start.elapsed());
    // within the limits the same command runs
    let (ok, err) = femor(&["factor", m, "--shift", "-1000", "--threads", "2", "--nrhs", "4"]);
    assert!(ok, "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
