//! Process start-up shared by `femor` and `femor-bench`: the allocator's mapping
//! threshold, the stderr log and the decision whether to initialize MPI.

use femor_distmat::Runtime;

/// Gives blocks of 4 MiB and more (panels, contribution blocks, messages, blocks of
/// vectors) their own mappings, returned to the system when freed: glibc's adaptive
/// threshold would otherwise move them into the heap after the first free, where a
/// factorization's freed panels stay resident (out of core, that is most of its memory).
/// The binaries' allocator ([`crate::alloc::MappedLarge`]) maps them with huge pages, which
/// makes the page faults of fresh mappings cheap; glibc maps what reaches it from the same
/// size. `FEMOR_MMAP_THRESHOLD` (bytes; 0: glibc's adaptive default for every block) sets
/// the size. Call it before any thread starts.
pub fn set_mmap_threshold(program: &str) {
    let threshold = match std::env::var("FEMOR_MMAP_THRESHOLD") {
        Err(_) => 4 << 20,
        Ok(v) => v.trim().parse::<i32>().ok().filter(|&t| t >= 0).unwrap_or_else(|| {
            eprintln!("{program}: FEMOR_MMAP_THRESHOLD={v:?} is not a byte count (0 … 2147483647; 0: glibc's adaptive default)");
            std::process::exit(2)
        }),
    };
    crate::alloc::set_threshold(threshold as usize);
    if threshold > 0 {
        // SAFETY: mallopt only changes allocator parameters, before any thread starts
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, threshold);
        }
    }
}

/// Logs to stderr at `level` (error, warn, info, debug, trace), or as `RUST_LOG` says.
pub fn init_logging(level: &str) {
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).init();
}

/// The MPI runtime (or the one-process one), initialized as `FEMOR_MPI` says; exits with
/// status 2 and the reason when that is impossible.
pub fn runtime(program: &str) -> Runtime {
    match mpi_wanted().and_then(|launched| Runtime::init_if(launched).map_err(|e| e.to_string())) {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("{program}: {e}");
            std::process::exit(2);
        }
    }
}

/// Whether to initialize MPI: `FEMOR_MPI=auto` (the default) when an MPI launcher started
/// this process, `always` or `never` to decide regardless.
fn mpi_wanted() -> Result<bool, String> {
    let launched = || femor_distmat::comm::started_by_mpi_launcher(|v| std::env::var(v).ok());
    match std::env::var("FEMOR_MPI").as_deref().map(str::trim) {
        Err(_) | Ok("auto") => Ok(launched()),
        Ok("always") => Ok(true),
        Ok("never") => {
            if launched() {
                Err("FEMOR_MPI=never, but an MPI launcher started this process (every rank would run alone)".into())
            } else {
                Ok(false)
            }
        }
        Ok(v) => Err(format!("FEMOR_MPI={v:?} is not one of auto, always, never")),
    }
}

/// On SIGINT, SIGTERM or SIGHUP: removes the temporary files of the writes in progress
/// ([`femor_io::paths::remove_pending`]), then ends the process by that signal (its exit
/// status says which). The signals are blocked in every thread and taken by one waiting
/// thread, so call this before any other thread starts, and not in a process that execs
/// another program (the blocked mask would pass on to it).
pub fn remove_temps_on_signal() {
    const SIGNALS: [libc::c_int; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];
    // SAFETY: plain sigset operations on a local set; the mask is set before other threads
    // exist, so every thread started later inherits it
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for s in SIGNALS {
            libc::sigaddset(&mut set, s);
        }
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        set
    };
    let waiter = move || loop {
        let mut sig: libc::c_int = 0;
        // SAFETY: sigwait on the set blocked above
        if unsafe { libc::sigwait(&set, &mut sig) } != 0 {
            continue;
        }
        let removed = femor_io::paths::remove_pending();
        if removed > 0 {
            eprintln!("femor: interrupted; removed {removed} unfinished output file(s)");
        }
        // SAFETY: restore the default action and deliver the signal to this thread, which
        // ends the process as the signal would have
        unsafe {
            libc::signal(sig, libc::SIG_DFL);
            libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
            libc::raise(sig);
        }
    };
    if std::thread::Builder::new().name("femor-signals".into()).spawn(waiter).is_err() {
        // no waiting thread: unblock, so that a signal still ends the process
        // SAFETY: as above
        unsafe {
            libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
        }
    }
}
