//! No command writes over one of its inputs, and an interrupted write leaves no file:
//! outputs equal to an input (by path, link or inode) are refused before any work and the
//! input stays as it was; SIGTERM or SIGINT during a write removes the temporary file; a
//! later write removes stale temporaries of dead processes.

use std::path::{Path, PathBuf};
use std::process::Command;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// `femor args…` in `dir`, one process: exit status and stderr.
fn femor(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(FEMOR).current_dir(dir).args(args).env("FEMOR_MPI", "never").output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("femor-outputs-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Asserts that the command fails naming the refusal and leaves `input` byte for byte.
fn refused(dir: &Path, args: &[&str], input: &str) {
    let before = std::fs::read(dir.join(input)).unwrap();
    let (ok, err) = femor(dir, args);
    assert!(!ok && err.contains("refusing to overwrite"), "{args:?}: {err}");
    assert_eq!(std::fs::read(dir.join(input)).unwrap(), before, "{args:?} changed {input}");
}

#[test]
fn outputs_equal_to_an_input_are_refused_on_every_writing_command() {
    let d = scratch("refuse");
    let (ok, err) = femor(&d, &["generate", "--shape", "bar", "--dofs", "1500", "-o", "g.h5"]);
    assert!(ok, "{err}");
    std::os::unix::fs::symlink(d.join("g.h5"), d.join("link.h5")).unwrap();
    std::fs::hard_link(d.join("g.h5"), d.join("hard.h5")).unwrap();
    let config = |out: &str| {
        format!("model = \"g.h5\"\n[[methods]]\nkind = \"modal\"\nn = 8\n[tfc]\nenabled = false\n[output]\nfile = \"{out}\"\nwrite_v = true\n")
    };
    for out in ["g.h5", "./g.h5", "link.h5", "hard.h5", "run.toml"] {
        std::fs::write(d.join("run.toml"), config(out)).unwrap();
        refused(&d, &["reduce", "run.toml"], "g.h5");
    }
    std::fs::write(d.join("run.toml"), config("r.h5")).unwrap();
    let (ok, err) = femor(&d, &["reduce", "run.toml"]);
    assert!(ok, "{err}");
    for out in ["g.h5", "r.h5", "link.h5"] {
        refused(&d, &["export", "g.h5", "r.h5", "--format", "h5", "--out", out], "r.h5");
        refused(&d, &["export", "g.h5", "r.h5", "--format", "sid", "--nodes", "", "--out", out], "g.h5");
    }
    // a result is compared only with the model it was reduced from (same DOF count, other stiffness here)
    let (ok, err) = femor(&d, &["generate", "--shape", "bar", "--dofs", "1500", "--young", "70e9", "-o", "al.h5"]);
    assert!(ok, "{err}");
    for cmd in [
        &["tfc", "al.h5", "r.h5", "--points", "3"][..],
        &["export", "al.h5", "r.h5", "--format", "h5", "--nodes", "", "--out", "x.h5"],
    ] {
        let (ok, err) = femor(&d, cmd);
        assert!(
            !ok && err.contains("was reduced from another model than al.h5") && err.contains("fingerprint"),
            "{cmd:?}: {err}"
        );
    }
    let (ok, err) = femor(&d, &["tfc", "g.h5", "r.h5", "--points", "3"]);
    assert!(ok, "{err}");
    refused(&d, &["couple", "g.h5", "--out", "hard.h5", "--ref", "900001,0,0,0,rbe2,ball:0.01"], "g.h5");
    refused(&d, &["tfc", "g.h5", "r.h5", "--csv", "r.h5"], "r.h5");
    refused(&d, &["factor", "g.h5", "--rss-trace", "g.h5"], "g.h5");
    std::fs::write(d.join("K.mtx"), "%%MatrixMarket matrix coordinate real symmetric\n2 2 3\n1 1 2\n2 1 -1\n2 2 2\n").unwrap();
    std::fs::write(d.join("M.mtx"), "%%MatrixMarket matrix coordinate real symmetric\n2 2 2\n1 1 1\n2 2 1\n").unwrap();
    for out in ["K.mtx", "M.mtx", "./K.mtx"] {
        refused(&d, &["import", "--k", "K.mtx", "--m", "M.mtx", "-o", out], "K.mtx");
    }
    let (ok, err) = femor(&d, &["import", "--k", "K.mtx", "--m", "M.mtx", "-o", "km.h5"]);
    assert!(ok, "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// `femor generate` of `dofs` DOF to `out` in `dir`, stopped by `signal` once its
/// temporary file exists: the exit status's signal and the files left.
fn interrupt_generate(dir: &Path, dofs: &str, signal: &str) -> (Option<i32>, Vec<String>) {
    use std::os::unix::process::ExitStatusExt;
    let mut child = Command::new(FEMOR)
        .current_dir(dir)
        .args(["generate", "--dofs", dofs, "-o", "big.h5"])
        .env("FEMOR_MPI", "never")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let has_temp = || std::fs::read_dir(dir).unwrap().flatten().any(|e| e.file_name().to_string_lossy().contains(".tmp."));
    while !has_temp() && start.elapsed().as_secs() < 120 {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let _ = Command::new("kill").args([signal, &child.id().to_string()]).status();
    let status = child.wait().unwrap();
    let left = std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    (status.signal(), left)
}

#[test]
fn an_interrupted_write_leaves_no_file_and_stale_temporaries_are_removed() {
    let d = scratch("signal");
    for (signal, number) in [("-TERM", libc_sig::TERM), ("-INT", libc_sig::INT)] {
        let (sig, left) = interrupt_generate(&d, "400000", signal);
        // a run too quick to catch would have written big.h5 whole: that is fine as well
        if sig.is_some() {
            assert_eq!(sig, Some(number), "{signal}");
            assert!(left.is_empty(), "{signal} left {left:?}");
        } else {
            assert_eq!(left, vec!["big.h5".to_string()], "{signal}");
            std::fs::remove_file(d.join("big.h5")).unwrap();
        }
    }
    // a temporary of a process that no longer runs is removed by the next write
    std::fs::write(d.join("g.h5.tmp.2147483646"), b"stale").unwrap();
    let (ok, err) = femor(&d, &["generate", "--shape", "bar", "--dofs", "1500", "-o", "g.h5"]);
    assert!(ok, "{err}");
    assert!(!d.join("g.h5.tmp.2147483646").exists() && d.join("g.h5").exists());
    std::fs::remove_dir_all(&d).unwrap();
}

/// Signal numbers of Linux.
mod libc_sig {
    pub const INT: i32 = 2;
    pub const TERM: i32 = 15;
}
