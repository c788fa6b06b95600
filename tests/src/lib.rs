//! The MPI test harness: launches a check binary under `mpiexec -n K`, collects each
//! rank's verdict line and turns a failure on any rank into a test failure that quotes it.
//!
//! MPI can be initialized only once per process, so every MPI check is a subcommand of
//! one binary (`mpi-checks`) launched in its own processes. Each rank prints exactly one
//! line `RANK r/K OK <case>` or `RANK r/K FAIL <case>: <message>`; the harness demands K
//! OK lines with distinct ranks and the expected world size, so a binary started by the
//! wrong implementation's `mpiexec` (K one-rank singletons) is caught.
//!
//! Which launcher: `$FEMOR_MPIEXEC` if set, else `mpiexec.mpich` (what the build links,
//! see `.cargo/config.toml`), else `mpiexec`. Open MPI launchers get
//! `--allow-run-as-root --oversubscribe`.

pub mod fuzz;
pub mod stability;

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The launcher program and the flags it needs.
pub fn launcher() -> (String, Vec<String>) {
    let prog = std::env::var("FEMOR_MPIEXEC").ok().filter(|s| !s.is_empty()).unwrap_or_else(|| {
        if which("mpiexec.mpich") {
            "mpiexec.mpich".into()
        } else {
            "mpiexec".into()
        }
    });
    let version = Command::new(&prog)
        .arg("--version")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr))
        .unwrap_or_default();
    let mut flags = Vec::new();
    if version.contains("Open MPI") || version.contains("OpenRTE") {
        flags.push("--allow-run-as-root".into());
        flags.push("--oversubscribe".into());
    }
    (prog, flags)
}

fn which(prog: &str) -> bool {
    std::env::var_os("PATH").map(|p| std::env::split_paths(&p).any(|d| d.join(prog).is_file())).unwrap_or(false)
}

/// What a launched program left: `None` for the status when it ran past the timeout (and
/// was killed), with everything it printed.
pub struct Launched {
    pub status: Option<std::process::ExitStatus>,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `bin args…` under the launcher on `ranks` ranks (one thread each), killing it after
/// `timeout`: the harness of the check binary and of the command-line tests.
pub fn launch(bin: &str, ranks: usize, args: &[&str], timeout: Duration) -> Result<Launched, String> {
    let (prog, flags) = launcher();
    let mut cmd = Command::new(&prog);
    cmd.args(&flags).arg("-n").arg(ranks.to_string()).arg(bin).args(args);
    cmd.env("RAYON_NUM_THREADS", "1").stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().map_err(|e| format!("cannot start {prog}: {e} (run scripts/bootstrap, or set FEMOR_MPIEXEC)"))?;
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().map_err(|e| e.to_string())? {
            break Some(s);
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Ok(Launched { status, stdout: t_out.join().unwrap_or_default(), stderr: t_err.join().unwrap_or_default() })
}

/// Runs `bin args…` on `ranks` ranks; `Ok(stdout)` when every rank reported OK.
pub fn run_mpi(bin: &str, ranks: usize, args: &[&str], timeout: Duration) -> Result<String, String> {
    let rank_arg = ranks.to_string();
    let mut all: Vec<&str> = args.to_vec();
    all.extend(["--expect-ranks", &rank_arg]);
    let Launched { status, stdout, stderr } = launch(bin, ranks, &all, timeout)?;
    let case = args.first().copied().unwrap_or("");
    let Some(status) = status else {
        return Err(format!(
            "{case} on {ranks} ranks did not finish in {timeout:?} (hang?)\nstdout:\n{stdout}\nstderr:\n{stderr}"
        ));
    };
    let fails: Vec<&str> = stdout.lines().filter(|l| l.starts_with("RANK") && l.contains(" FAIL ")).collect();
    if !fails.is_empty() {
        return Err(format!("{case} failed on {} of {ranks} ranks:\n{}\nstderr:\n{stderr}", fails.len(), fails.join("\n")));
    }
    let mut seen = vec![false; ranks];
    for l in stdout.lines().filter(|l| l.starts_with("RANK") && l.contains(" OK ")) {
        let rk = l.split_whitespace().nth(1).unwrap_or("");
        let (r, k) = rk.split_once('/').unwrap_or(("", ""));
        match (r.parse::<usize>(), k.parse::<usize>()) {
            (Ok(r), Ok(k)) if k == ranks && r < ranks => seen[r] = true,
            _ => {
                return Err(format!(
                    "{case}: unexpected verdict line {l:?} (world size mismatch: wrong mpiexec for the linked MPI?)"
                ))
            }
        }
    }
    if !status.success() || seen.iter().any(|s| !s) {
        return Err(format!(
            "{case} on {ranks} ranks: exit {status}, verdicts from ranks {:?}\nstdout:\n{stdout}\nstderr:\n{stderr}",
            seen.iter().enumerate().filter(|e| *e.1).map(|e| e.0).collect::<Vec<_>>()
        ));
    }
    Ok(stdout)
}

/// Runs `case` of the `mpi-checks` binary `bin` on 2, 3 and 4 ranks; panics with the
/// failing ranks' messages.
pub fn check_on_2_3_4_ranks(bin: &str, case: &str, timeout: Duration) {
    for ranks in [2, 3, 4] {
        if let Err(e) = run_mpi(bin, ranks, &[case], timeout) {
            panic!("{e}");
        }
    }
}
