//! The `femor` command line: generate, import and inspect models, factor, reduce, bench.
//!
//! Every subcommand runs unchanged under `mpiexec -n K`; with `--json` it prints one JSON
//! object on stdout (rank 0) and logs on stderr.

mod bench;
mod cmd_couple;
mod cmd_demo;
mod cmd_eigen;
mod cmd_export;
mod cmd_factor;
mod cmd_generate;
mod cmd_import;
mod cmd_info;
mod cmd_plan;
mod cmd_reduce;
mod cmd_tfc;
mod reduce_out;
mod util;

use anyhow::Result;
use clap::{Parser, Subcommand};
use femor_distmat::Runtime;

#[derive(Parser)]
#[command(name = "femor", version, about = "Model order reduction of large FE models for multibody simulation", long_about = None)]
struct Cli {
    /// Log level for stderr (error, warn, info, debug, trace); also RUST_LOG.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a 3D elasticity model (bar, plate, crankshaft) into an HDF5 model file.
    Generate(cmd_generate::Args),
    /// Import Matrix Market or CalculiX files into an HDF5 model file.
    Import(cmd_import::Args),
    /// Factor A = K − λM, solve random right-hand sides, refine, report the figures.
    Factor(cmd_factor::Args),
    /// Predict factor size, flops and peak memory per rank for several rank counts.
    Plan(cmd_plan::Args),
    /// Lowest (or nearest-σ) eigenpairs with true residuals and the inertia completeness check.
    Eigen(cmd_eigen::Args),
    /// Reduce a model as configured (modal, Craig–Bampton, moment matching) with transfer-function errors.
    Reduce(cmd_reduce::Args),
    /// Transfer-function error of a stored reduced model against the full model.
    Tfc(cmd_tfc::Args),
    /// Add interface reference nodes (6 DOF) tied to surface patches (RBE2- or RBE3-like).
    Couple(cmd_couple::Args),
    /// Export a reduced body: SID for multibody codes, or HDF5 / Matrix Market + JSON.
    Export(cmd_export::Args),
    /// Sizes, nonzeros, symmetry error, sets, mass and bounding box of a model file.
    Info(cmd_info::Args),
    /// The main job on a built-in model (what `make demo` runs).
    Demo(cmd_demo::Args),
    /// Run a benchmark suite and record its figures under bench/.
    Bench(bench::Args),
    /// Internal: one benchmark worker run (launched by `femor bench`, possibly under mpiexec).
    #[command(hide = true)]
    BenchWorker(bench::WorkerArgs),
}

fn main() {
    // Blocks of 4 MiB and more (panels, contribution blocks, messages) get their own
    // mappings, returned to the system when freed: glibc's adaptive threshold would
    // otherwise move them into the heap after the first free, where a factorization's
    // freed panels stay resident (out of core, that is most of its memory).
    // FEMOR_MMAP_THRESHOLD (bytes; 0: glibc's adaptive default) trades that against the
    // page faults of fresh mappings.
    let threshold = match std::env::var("FEMOR_MMAP_THRESHOLD") {
        Err(_) => 4 << 20,
        Ok(v) => v.trim().parse::<i32>().ok().filter(|&t| t >= 0).unwrap_or_else(|| {
            eprintln!("femor: FEMOR_MMAP_THRESHOLD={v:?} is not a byte count (0 … 2147483647; 0: glibc's adaptive default)");
            std::process::exit(2)
        }),
    };
    if threshold > 0 {
        // SAFETY: mallopt only changes allocator parameters, before any thread starts
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, threshold);
        }
    }
    let cli = Cli::parse();
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).init();
    let rt = match mpi_wanted().and_then(|launched| Runtime::init_if(launched).map_err(|e| e.to_string())) {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("femor: {e}");
            std::process::exit(2);
        }
    };
    let comm = rt.world();
    let result: Result<()> = match cli.command {
        Command::Generate(a) => cmd_generate::run(&comm, a),
        Command::Import(a) => cmd_import::run(&comm, a),
        Command::Factor(a) => cmd_factor::run(&comm, a),
        Command::Plan(a) => cmd_plan::run(&comm, a),
        Command::Eigen(a) => cmd_eigen::run(&comm, a),
        Command::Reduce(a) => cmd_reduce::run(&comm, a),
        Command::Tfc(a) => cmd_tfc::run(&comm, a),
        Command::Export(a) => cmd_export::run(&comm, a),
        Command::Couple(a) => cmd_couple::run(&comm, a),
        Command::Info(a) => cmd_info::run(&comm, a),
        Command::Demo(a) => cmd_demo::run(&comm, &rt, a),
        Command::Bench(a) => bench::run(&comm, a),
        Command::BenchWorker(a) => bench::worker(&comm, a),
    };
    if let Err(e) = result {
        // every rank reports; the message carries the file, line or DOF
        eprintln!("femor: error (rank {}): {e:#}", comm.rank());
        drop(comm);
        drop(rt);
        std::process::exit(1);
    }
}

/// Whether to initialize MPI: `FEMOR_MPI=auto` (the default) when an MPI launcher started
/// this process, `always` or `never` to decide regardless.
fn mpi_wanted() -> std::result::Result<bool, String> {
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
