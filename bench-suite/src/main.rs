//! `femor-bench` (also `femor bench …`): benchmark suites whose figures are written to
//! `bench/results/*.json` and rendered into `bench/RESULTS.md` (regenerated from the JSON,
//! never hand-edited).
//!
//! The driver runs each measurement in a worker process (`femor-bench worker …`), on one
//! rank with all threads and under `mpiexec -n 2` with one thread per rank, so that MPI
//! initialization stays one per process and layouts are compared in the same run; whole
//! jobs run as `femor` commands (the binary beside this one), each in its own process,
//! and the peers as the scripts of `../shared/peers/`.

mod adaptive;
mod eigen;
mod eigen_large;
mod eigen_peers;
mod export;
mod factor;
mod fuzz;
mod import;
mod import_formats;
mod ooc;
mod pcg;
mod reduce;
mod scaling;
mod spmm;
mod stability;
mod stability_peers;
mod tf_scale;

/// Large blocks in their own huge-page mappings (see `femor_cli::alloc`).
#[global_allocator]
static ALLOC: femor_cli::alloc::MappedLarge = femor_cli::alloc::MappedLarge;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use clap::Parser;
use femor_cli::{startup, util};
use femor_distmat::Comm;
use serde_json::{json, Value};

#[derive(Parser)]
#[command(name = "femor-bench", version, about = "femor's benchmark suites, side by side with the peer solvers")]
struct Cli {
    #[command(flatten)]
    args: Args,
}

#[derive(Parser)]
#[command(name = "femor-bench worker", about = "one benchmark worker run (launched by the driver, possibly under mpiexec)")]
struct WorkerCli {
    #[command(flatten)]
    args: WorkerArgs,
}

fn main() {
    startup::set_mmap_threshold("femor-bench");
    let argv: Vec<String> = std::env::args().collect();
    // `femor-bench worker …` is one measurement; anything else is the driver
    let is_worker = argv.get(1).is_some_and(|a| a == "worker");
    let (worker_args, driver_args) = if is_worker {
        let rest = std::iter::once("femor-bench worker".to_string()).chain(argv[2..].iter().cloned());
        (Some(WorkerCli::parse_from(rest).args), None)
    } else {
        (None, Some(Cli::parse().args))
    };
    startup::init_logging("info");
    let rt = startup::runtime("femor-bench");
    let comm = rt.world();
    femor_distmat::abort::abort_on_panic(&comm);
    let result = match (worker_args, driver_args) {
        (Some(w), _) => worker(&comm, w),
        (None, Some(a)) => run(&comm, a),
        (None, None) => unreachable!("one of the two was parsed"),
    };
    if let Err(e) = result {
        eprintln!("femor-bench: error (rank {}): {e:#}", comm.rank());
        drop(comm);
        drop(rt);
        std::process::exit(1);
    }
}

pub const SUITES: &[&str] = &[
    "spmm",
    "factor",
    "ooc",
    "import",
    "eigen",
    "reduce",
    "adaptive",
    "adaptive-large",
    "export",
    "stability",
    "pcg",
    "scaling",
    "fuzz",
];

#[derive(clap::Args)]
pub struct Args {
    /// Suites to run (default: all): spmm, factor, ooc, import, eigen, reduce, adaptive, adaptive-large, export, stability, pcg, scaling
    suites: Vec<String>,
    /// A suite to run, the same as naming it (`--suite stability`); repeatable
    #[arg(long = "suite", value_name = "SUITE")]
    suite_flags: Vec<String>,
    /// Small models, finishes in minutes (the smoke test of `make test`)
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The sizes recorded in bench/RESULTS.md
    #[arg(long)]
    full: bool,
    /// Run everything but write nothing
    #[arg(long)]
    discard: bool,
    /// Repetitions of each timing (the median and spread are reported)
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Output directory
    #[arg(long, default_value = "bench")]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct WorkerArgs {
    pub suite: String,
    #[arg(long)]
    pub dofs: usize,
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Write the matrices and right-hand sides for the peer solvers under this directory
    #[arg(long)]
    pub peer_inputs: Option<PathBuf>,
}

/// The largest shared model's directory (beside the clone, as CI provides it).
pub const SHARED_MODEL: &str = "../shared/models/crankshaft-s";

/// The import of the shared model when it is present: K and M, and with `full` also the
/// node coordinates, the DOF table and the interface set.
pub fn shared_model_spec(full: bool) -> Option<femor_io::import::MtxImport> {
    let d = Path::new(SHARED_MODEL);
    if !d.is_dir() {
        return None;
    }
    let mut spec = femor_io::import::MtxImport { k: d.join("K.mtx.gz"), m: d.join("M.mtx.gz"), ..Default::default() };
    if full {
        spec.nodes = Some(d.join("nodes.csv"));
        spec.dofs = Some(d.join("dofs.csv"));
        spec.sets = vec![("interface".into(), d.join("interface.txt"))];
    }
    Some(spec)
}

/// One layout of ranks × threads for a worker run.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    pub ranks: usize,
    pub threads: usize,
}

impl Layout {
    pub fn label(&self) -> String {
        format!(
            "{} rank{} × {} thread{}",
            self.ranks,
            if self.ranks > 1 { "s" } else { "" },
            self.threads,
            if self.threads > 1 { "s" } else { "" }
        )
    }
}

/// The `femor` binary beside this one, in `layout`, logging warnings only: a whole job
/// in its own process, as a user runs it.
pub fn femor_command(layout: Layout) -> Result<Command> {
    let exe = std::env::current_exe().context("locating the femor-bench binary")?.with_file_name("femor");
    anyhow::ensure!(
        exe.is_file(),
        "{} is missing: build the workspace's binaries (cargo build --release --workspace --bins)",
        exe.display()
    );
    let mut cmd = launched(&exe, layout);
    cmd.arg("--log").arg("warn");
    Ok(cmd)
}

/// `exe` in `layout`: under the MPI launcher with `-n ranks` when there are several, and
/// `RAYON_NUM_THREADS` set to the layout's threads.
fn launched(exe: &Path, layout: Layout) -> Command {
    let mut cmd = if layout.ranks > 1 {
        let (prog, flags) = femor_tests::launcher();
        let mut c = Command::new(prog);
        c.args(flags).arg("-n").arg(layout.ranks.to_string()).arg(exe);
        c
    } else {
        Command::new(exe)
    };
    cmd.env("RAYON_NUM_THREADS", layout.threads.to_string()).env("RUST_LOG", "warn");
    cmd
}

/// Runs the worker for `suite` in `layout` and returns the JSON it printed.
pub fn run_worker(layout: Layout, suite: &str, extra: &[String]) -> Result<Value> {
    let exe = std::env::current_exe().context("locating the femor-bench binary")?;
    let mut cmd = launched(&exe, layout);
    cmd.arg("worker").arg(suite).args(extra);
    let out = cmd.output().with_context(|| format!("starting the {suite} worker"))?;
    if !out.status.success() {
        bail!("{suite} worker ({}) failed: {}\n{}", layout.label(), out.status, String::from_utf8_lossy(&out.stderr));
    }
    let s = String::from_utf8_lossy(&out.stdout);
    let v: Value = serde_json::from_str(s.trim()).with_context(|| format!("parsing the {suite} worker output: {s}"))?;
    let ranks = v["ranks"].as_u64().unwrap_or(0) as usize;
    if ranks != layout.ranks {
        bail!("{suite} worker ran on {ranks} ranks, expected {} (mpiexec of another MPI?)", layout.ranks);
    }
    Ok(v)
}

/// Size of the last-level cache as the kernel reports it (e.g. "480M"), or "unknown".
pub fn llc_size() -> String {
    (0..8)
        .rev()
        .find_map(|i| std::fs::read_to_string(format!("/sys/devices/system/cpu/cpu0/cache/index{i}/size")).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// Facts about this machine for the record.
pub fn machine() -> Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| s.lines().next().and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse::<u64>().ok()))
        .unwrap_or(0)
        * 1024;
    json!({"cpu": cpu, "last_level_cache": llc_size(), "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1), "memory_bytes": mem, "os": std::env::consts::OS})
}

fn commit() -> String {
    Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

fn run(comm: &Comm, a: Args) -> Result<()> {
    if comm.size() > 1 {
        bail!("run `femor-bench` (`femor bench`) without mpiexec: it launches its own MPI runs");
    }
    let named: Vec<String> = a.suites.iter().chain(&a.suite_flags).cloned().collect();
    let suites: Vec<String> = if named.is_empty() { SUITES.iter().map(|s| s.to_string()).collect() } else { named };
    for s in &suites {
        if !SUITES.contains(&s.as_str()) {
            bail!("unknown suite {s:?}; suites: {}", SUITES.join(", "));
        }
    }
    let mode = if a.quick { "quick" } else { "full" };
    let reps = a.reps.max(if a.quick { 1 } else { 3 });
    let expected: Vec<Option<f64>> = suites.iter().map(|s| recorded_duration(&a.out, s, mode)).collect();
    let progress = SuiteProgress::start(&suites, &expected);
    for (i, suite) in suites.iter().enumerate() {
        progress.begin(i);
        let t_suite = std::time::Instant::now();
        eprintln!("femor bench: suite {suite} ({mode}, {reps} repetitions) — {}", progress.status());
        let (figures, markdown) = match suite.as_str() {
            "spmm" => spmm::drive(a.quick, reps)?,
            "factor" => factor::drive(a.quick, reps)?,
            "import" => import::drive(a.quick, reps)?,
            "eigen" => eigen::drive(a.quick, reps)?,
            "reduce" => reduce::drive(a.quick, reps)?,
            "adaptive" => adaptive::drive(a.quick, false)?,
            "adaptive-large" => adaptive::drive(a.quick, true)?,
            "ooc" => ooc::drive(a.quick, reps)?,
            "export" => export::drive(a.quick, reps)?,
            "stability" => stability::drive(a.quick, reps)?,
            "pcg" => pcg::drive(a.quick, reps)?,
            "scaling" => scaling::drive(a.quick, reps)?,
            "fuzz" => fuzz::drive(a.quick, reps)?,
            _ => unreachable!(),
        };
        if let (Some(svg), false) = (figures["pareto_svg"].as_str(), a.quick || a.discard) {
            std::fs::create_dir_all(&a.out)?;
            write_atomic(&a.out.join("reduce-pareto.svg"), svg.as_bytes())?;
            write_atomic(&a.out.join("reduce-pareto.png"), &femor_cli::plot::svg_to_png(svg, 2.0)?)?;
        }
        for (key, file) in [
            ("memory_svg", "scaling-memory"),
            ("strong_svg", "scaling-strong"),
            ("adaptive_svg", "reduce-adaptive"),
            ("adaptive_large_svg", "reduce-adaptive-large"),
        ] {
            if let (Some(svg), false) = (figures[key].as_str(), a.quick || a.discard) {
                std::fs::create_dir_all(&a.out)?;
                write_atomic(&a.out.join(format!("{file}.svg")), svg.as_bytes())?;
                write_atomic(&a.out.join(format!("{file}.png")), &femor_cli::plot::svg_to_png(svg, 2.0)?)?;
            }
        }
        let mut figures = figures;
        if let Some(o) = figures.as_object_mut() {
            // the plots are files beside the report, not part of its JSON
            for key in ["memory_svg", "strong_svg", "adaptive_svg", "adaptive_large_svg"] {
                o.remove(key);
            }
        }
        let result = json!({
            "suite": suite, "mode": mode, "machine": machine(), "commit": commit(),
            "date": femor_io::utc_now(), "duration_s": t_suite.elapsed().as_secs_f64(),
            "figures": figures, "markdown": markdown,
        });
        if a.discard {
            eprintln!("{markdown}");
            eprintln!("femor bench: --discard: nothing written");
            continue;
        }
        let dir = a.out.join("results");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let file = dir.join(format!("{suite}-{mode}.json"));
        write_atomic(&file, serde_json::to_string_pretty(&result)?.as_bytes())?;
        eprintln!("femor bench: wrote {}", file.display());
    }
    progress.finish();
    if !a.discard {
        render_report(&a.out)?;
    }
    Ok(())
}

/// How long `suite` took when it was last recorded in `mode` (its result file's
/// `duration_s`), the basis of the ETA.
fn recorded_duration(out: &Path, suite: &str, mode: &str) -> Option<f64> {
    let text = std::fs::read_to_string(out.join("results").join(format!("{suite}-{mode}.json"))).ok()?;
    serde_json::from_str::<Value>(&text).ok()?["duration_s"].as_f64()
}

/// The suites' progress: a bar on a terminal (suites done, elapsed, the suite running and
/// the time left by the last recorded durations), a status line in each suite's heading.
struct SuiteProgress {
    names: Vec<String>,
    expected: Vec<Option<f64>>,
    bar: indicatif::ProgressBar,
    started: std::time::Instant,
    state: std::sync::Arc<std::sync::Mutex<(usize, std::time::Instant)>>,
    ticker: Option<(std::sync::mpsc::Sender<()>, std::thread::JoinHandle<()>)>,
}

impl SuiteProgress {
    fn start(names: &[String], expected: &[Option<f64>]) -> SuiteProgress {
        let bar = indicatif::ProgressBar::new(names.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("femor bench [{bar:20}] {pos}/{len} suites, {elapsed} elapsed, {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        let now = std::time::Instant::now();
        let mut p = SuiteProgress {
            names: names.to_vec(),
            expected: expected.to_vec(),
            bar,
            started: now,
            state: std::sync::Arc::new(std::sync::Mutex::new((0, now))),
            ticker: None,
        };
        if !p.bar.is_hidden() {
            let (tx, rx) = std::sync::mpsc::channel::<()>();
            let (bar, state, names, expected) = (p.bar.clone(), p.state.clone(), p.names.clone(), p.expected.clone());
            let h = std::thread::spawn(move || {
                while rx.recv_timeout(std::time::Duration::from_secs(1)) == Err(std::sync::mpsc::RecvTimeoutError::Timeout) {
                    let (i, since) = *state.lock().expect("progress state");
                    bar.set_message(eta_text(&names, &expected, i, since.elapsed().as_secs_f64()));
                }
            });
            p.ticker = Some((tx, h));
        }
        p
    }

    fn begin(&self, i: usize) {
        *self.state.lock().expect("progress state") = (i, std::time::Instant::now());
        self.bar.set_position(i as u64);
        self.bar.set_message(eta_text(&self.names, &self.expected, i, 0.0));
    }

    /// "suite k/N, elapsed, ETA" for the log, terminal or not.
    fn status(&self) -> String {
        let (i, since) = *self.state.lock().expect("progress state");
        format!(
            "{}/{} suites, {} elapsed, {}",
            i + 1,
            self.names.len(),
            fmt_duration(self.started.elapsed().as_secs_f64()),
            eta_text(&self.names, &self.expected, i, since.elapsed().as_secs_f64())
        )
    }

    fn finish(mut self) {
        if let Some((tx, h)) = self.ticker.take() {
            drop(tx);
            let _ = h.join();
        }
        self.bar.finish_and_clear();
        eprintln!("femor bench: {} suites in {}", self.names.len(), fmt_duration(self.started.elapsed().as_secs_f64()));
    }
}

/// The time left while suite `i` has run `done` seconds: its recorded duration less what it
/// has run, plus the recorded durations of the suites after it; suites without a record are
/// named instead of guessed.
pub fn eta_text(names: &[String], expected: &[Option<f64>], i: usize, done: f64) -> String {
    let mut left = 0.0;
    let mut unknown = Vec::new();
    for (k, (name, e)) in names.iter().zip(expected).enumerate().skip(i) {
        match e {
            Some(d) if k == i => left += (d - done).max(0.0),
            Some(d) => left += d,
            None => unknown.push(name.as_str()),
        }
    }
    let running = names.get(i).map(String::as_str).unwrap_or("");
    if unknown.is_empty() {
        format!("{running} running, ETA {}", fmt_duration(left))
    } else if left == 0.0 {
        format!("{running} running, ETA unknown (no recorded duration for {})", unknown.join(", "))
    } else {
        format!("{running} running, ETA ≥ {} (no recorded duration for {})", fmt_duration(left), unknown.join(", "))
    }
}

fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

use util::write_atomic;

/// Regenerates `RESULTS.md` from every full-suite result file.
fn render_report(out: &Path) -> Result<()> {
    let dir = out.join("results");
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    entries.sort();
    let mut md = String::from("# femor benchmark results\n\nGenerated by `femor bench` (the `femor-bench` binary) from `bench/results/*.json`; do not edit by hand.\nRatios are measured side by side in one run; times are medians of the stated repetitions with their (min–max) spread.\n");
    for p in entries {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&p)?).with_context(|| format!("parsing {}", p.display()))?;
        md.push_str(&format!(
            "\n## Suite `{}` ({})\n\nCommit {}, {}, on {} ({} cores, {}).\n\n{}\n",
            v["suite"].as_str().unwrap_or(""),
            v["mode"].as_str().unwrap_or(""),
            v["commit"].as_str().unwrap_or(""),
            v["date"].as_str().unwrap_or(""),
            v["machine"]["cpu"].as_str().unwrap_or(""),
            v["machine"]["cores"],
            util::fmt_bytes(v["machine"]["memory_bytes"].as_u64().unwrap_or(0)),
            v["markdown"].as_str().unwrap_or("")
        ));
    }
    write_atomic(&out.join("RESULTS.md"), md.as_bytes())
}

fn worker(comm: &Comm, a: WorkerArgs) -> Result<()> {
    let v = match a.suite.as_str() {
        "spmm" => spmm::worker(comm, a.dofs, a.reps)?,
        "factor" => factor::worker(comm, a.dofs, a.reps, a.peer_inputs.as_deref())?,
        "import" => import::worker(comm, a.dofs, a.reps)?,
        "ooc-incore" => ooc::worker(comm, a.dofs, a.reps, false)?,
        "ooc-disk" => ooc::worker(comm, a.dofs, a.reps, true)?,
        "pcg-direct" => pcg::worker(comm, a.dofs, a.reps, false)?,
        "pcg-amg" => pcg::worker(comm, a.dofs, a.reps, true)?,
        "adaptive" => adaptive::worker(comm, a.dofs)?,
        s => bail!("unknown worker suite {s:?}"),
    };
    util::print_json(comm, &v);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::eta_text;

    #[test]
    fn eta_counts_what_is_left_and_names_suites_without_a_record() {
        let names: Vec<String> = ["spmm", "factor", "ooc"].iter().map(|s| s.to_string()).collect();
        // 100 s into a 300 s suite, then 60 s: 260 s left
        assert_eq!(eta_text(&names, &[Some(50.0), Some(300.0), Some(60.0)], 1, 100.0), "factor running, ETA 4m20s");
        // a suite overrunning its record adds nothing negative
        assert_eq!(eta_text(&names, &[None, Some(10.0), Some(60.0)], 1, 100.0), "factor running, ETA 1m00s");
        let t = eta_text(&names, &[Some(5.0), None, Some(7200.0)], 0, 0.0);
        assert_eq!(t, "spmm running, ETA ≥ 2h00m (no recorded duration for factor)");
        let t = eta_text(&names, &[None, None, None], 1, 3.0);
        assert_eq!(t, "factor running, ETA unknown (no recorded duration for factor, ooc)");
    }
}
