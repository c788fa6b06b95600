//! Small helpers at the application edge: peak memory, timing, JSON output, progress.

use std::time::Instant;

use femor_distmat::Comm;

/// Peak resident set size of this process in bytes (VmHWM), 0 where unknown.
pub fn peak_rss_bytes() -> u64 {
    status_bytes("VmHWM:")
}

/// Returns freed heap pages to the system (glibc keeps them otherwise): called between
/// phases so that a phase's transient buffers do not raise the next phase's resident set.
pub fn release_free_memory() {
    // SAFETY: malloc_trim only releases free heap pages
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Resident set size of this process now in bytes (VmRSS), 0 where unknown.
pub fn rss_bytes() -> u64 {
    status_bytes("VmRSS:")
}

/// A kB field of /proc/self/status in bytes, 0 where unknown.
fn status_bytes(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with(field)).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse::<u64>().ok())
        })
        .map(|kb| kb * 1024)
        .unwrap_or(0)
}

/// Peak RSS of every rank, gathered on all ranks (one entry per rank).
pub fn peak_rss_per_rank(comm: &Comm) -> Vec<u64> {
    comm.allgatherv(&[peak_rss_bytes()]).into_iter().map(|v| v[0]).collect()
}

/// Seconds since `t`.
pub fn secs(t: Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

/// Prints one JSON object on stdout from rank 0 (the `--json` contract).
pub fn print_json(comm: &Comm, v: &serde_json::Value) {
    if comm.is_root() {
        println!("{}", serde_json::to_string_pretty(v).expect("JSON values always serialize"));
    }
}

/// A spinner on stderr for rank 0 (hidden when stderr is not a terminal).
pub fn spinner(comm: &Comm, msg: &str) -> indicatif::ProgressBar {
    if !comm.is_root() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new_spinner();
    pb.set_style(indicatif::ProgressStyle::with_template("{spinner} {elapsed:>4} {msg}").expect("valid template"));
    pb.set_message(msg.to_string());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb
}

/// Median and (min, max) spread of repeated measurements.
pub fn median_spread(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = s.len();
    let med = if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) };
    (med, s[0], s[n - 1])
}

/// Human-readable bytes.
pub fn fmt_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1024.0 * 1024.0 * 1024.0 {
        format!("{:.2} GiB", b / (1024.0 * 1024.0 * 1024.0))
    } else if b >= 1024.0 * 1024.0 {
        format!("{:.1} MiB", b / (1024.0 * 1024.0))
    } else {
        format!("{:.0} KiB", b / 1024.0)
    }
}

/// Threads per core that `--threads` may ask for: beyond a few per core more threads only
/// add switching and memory (a thread's stack and scratch), never speed.
pub const MAX_THREADS_PER_CORE: usize = 8;

/// Sets the size of the global rayon pool (`None`: all cores), refusing 0 and more than
/// [`MAX_THREADS_PER_CORE`] per core of this machine.
pub fn set_threads(threads: Option<usize>) -> anyhow::Result<()> {
    if let Some(t) = threads {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let max = MAX_THREADS_PER_CORE * cores;
        if t == 0 {
            anyhow::bail!("--threads must be at least 1");
        }
        if t > max {
            anyhow::bail!("--threads {t}: at most {max} ({MAX_THREADS_PER_CORE} per core of the {cores} this machine has)");
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .map_err(|e| anyhow::anyhow!("--threads {t}: cannot start the thread pool: {e}"))?;
    }
    Ok(())
}

/// Bytes of memory this machine has available now (`MemAvailable` of /proc/meminfo);
/// None where it cannot be read.
pub fn available_memory_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib: u64 = s.lines().find(|l| l.starts_with("MemAvailable:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses work whose blocks of vectors alone would not fit: `what` needs `bytes` (all
/// ranks of a node together, at worst), and the machine has less available.
pub fn check_fits(what: &str, bytes: u128) -> anyhow::Result<()> {
    if let Some(avail) = available_memory_bytes() {
        if bytes > avail as u128 {
            anyhow::bail!(
                "{what} need {} and this machine has {} available",
                fmt_bytes(bytes.min(u64::MAX as u128) as u64),
                fmt_bytes(avail)
            );
        }
    }
    Ok(())
}

/// Writes a file atomically (temp file beside it, then rename): never a half-written output.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    Ok(femor_io::paths::write_atomic(path, bytes)?)
}

/// Resident memory over time, sampled on a background thread (every 20 ms) from
/// /proc/self/statm, with named marks at phase boundaries: the data of the
/// memory-over-time plots.
pub struct RssTrace {
    start: Instant,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    samples: std::sync::Arc<std::sync::Mutex<Vec<(f64, u64)>>>,
    marks: Vec<(f64, String)>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Resident bytes from /proc/self/statm (cheaper than status), 0 where unknown.
fn statm_rss() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()))
        .map(|pages| pages * 4096)
        .unwrap_or(0)
}

impl RssTrace {
    pub fn start() -> RssTrace {
        let start = Instant::now();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let samples = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (st, sm) = (stop.clone(), samples.clone());
        let thread = std::thread::spawn(move || {
            while !st.load(std::sync::atomic::Ordering::Relaxed) {
                let v = (start.elapsed().as_secs_f64(), statm_rss());
                sm.lock().unwrap_or_else(|e| e.into_inner()).push(v);
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        });
        RssTrace { start, stop, samples, marks: Vec::new(), thread: Some(thread) }
    }

    /// Marks the start of a phase.
    pub fn mark(&mut self, name: &str) {
        self.marks.push((self.start.elapsed().as_secs_f64(), name.to_string()));
    }

    /// Stops sampling; the trace as JSON ({"samples": [[s, bytes]…], "marks": [[s, name]…]}).
    pub fn finish(mut self) -> serde_json::Value {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let mut samples = std::mem::take(&mut *self.samples.lock().unwrap_or_else(|e| e.into_inner()));
        samples.push((self.start.elapsed().as_secs_f64(), statm_rss()));
        serde_json::json!({"samples": samples, "marks": self.marks})
    }
}

/// Every rank's trace, gathered on rank 0 (`None` elsewhere). Collective.
pub fn gather_traces(comm: &Comm, trace: serde_json::Value) -> Option<Vec<serde_json::Value>> {
    let bytes = serde_json::to_vec(&trace).expect("JSON values always serialize");
    comm.gatherv(&bytes, 0).map(|parts| parts.iter().map(|b| serde_json::from_slice(b).expect("written above")).collect())
}

/// Whether `e` is another rank's error passed on to this one (that rank prints it).
pub fn found_by_other_rank(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        matches!(c.downcast_ref::<femor_io::IoError>(), Some(femor_io::IoError::OnOtherRank { .. }))
            || matches!(
                c.downcast_ref::<femor_multifrontal::FactorError>(),
                Some(femor_multifrontal::FactorError::OnOtherRank { .. })
            )
    })
}

/// Factors M once (inertia only) and keeps what it says in the model, so that the model
/// file carries it and no eigensolve factors M again; returns the seconds it took.
/// Collective.
pub fn add_mass_facts(comm: &Comm, model: &mut femor_io::FeModel) -> anyhow::Result<f64> {
    let t = Instant::now();
    let mc = femor_eigen::mass_check_alone(comm, &model.k, &model.m, &Default::default())?;
    model.mass_facts = Some(femor_io::model::MassFacts {
        null_dimension: mc.null_dimension,
        negative_eigenvalues: mc.negative_eigenvalues,
        null_pivot_dofs: mc.null_pivot_dofs,
    });
    Ok(secs(t))
}
