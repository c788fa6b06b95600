//! The `femor` command line: generate, import and inspect models, factor, reduce, bench.
//!
//! Every subcommand runs unchanged under `mpiexec -n K`; with `--json` it prints one JSON
//! object on stdout (rank 0) and logs on stderr.

mod cert_plot;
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
mod tf_out;

/// Large blocks in their own huge-page mappings (see `femor_cli::alloc`).
#[global_allocator]
static ALLOC: femor_cli::alloc::MappedLarge = femor_cli::alloc::MappedLarge;

use anyhow::Result;
use clap::{Parser, Subcommand};
use femor_cli::{startup, util};

#[derive(Parser)]
#[command(name = "femor", version, about = "Model order reduction of large FE models for multibody simulation", long_about = None)]
struct Cli {
    /// Log level for stderr (error, warn, info, debug, trace); also RUST_LOG.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

/// `femor bench …`: everything after `bench` goes to the `femor-bench` binary.
#[derive(clap::Args)]
struct BenchArgs {
    /// Suites and options of `femor-bench` (`femor bench --help` lists them)
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a 3D elasticity model (bar, plate, crankshaft) into an HDF5 model file.
    Generate(cmd_generate::Args),
    /// Import Matrix Market, CalculiX, Nastran OP4, Harwell–Boeing or Abaqus files into an HDF5 model file.
    Import(Box<cmd_import::Args>),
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
    /// Run benchmark suites and record their figures under bench/ (runs `femor-bench`).
    #[command(disable_help_flag = true)]
    Bench(BenchArgs),
}

fn main() {
    startup::set_mmap_threshold("femor");
    let cli = Cli::parse();
    startup::init_logging(&cli.log);
    if !matches!(cli.command, Command::Bench(_)) {
        // an interrupted write leaves no temporary file (bench execs femor-bench instead)
        startup::remove_temps_on_signal();
    }
    let rt = startup::runtime("femor");
    let comm = rt.world();
    // a panic on one rank ends every rank instead of leaving them in a collective
    femor_distmat::abort::abort_on_panic(&comm);
    let result: Result<()> = match cli.command {
        Command::Generate(a) => cmd_generate::run(&comm, a),
        Command::Import(a) => cmd_import::run(&comm, *a),
        Command::Factor(a) => cmd_factor::run(&comm, a),
        Command::Plan(a) => cmd_plan::run(&comm, a),
        Command::Eigen(a) => cmd_eigen::run(&comm, a),
        Command::Reduce(a) => cmd_reduce::run(&comm, a),
        Command::Tfc(a) => cmd_tfc::run(&comm, a),
        Command::Export(a) => cmd_export::run(&comm, a),
        Command::Couple(a) => cmd_couple::run(&comm, a),
        Command::Info(a) => cmd_info::run(&comm, a),
        Command::Demo(a) => cmd_demo::run(&comm, &rt, a),
        Command::Bench(a) => {
            drop(comm);
            drop(rt);
            std::process::exit(run_bench(&a.args));
        }
    };
    if let Err(e) = result {
        // the rank that found the cause reports it (file, line or DOF); the ranks that
        // stop because of it stay quiet, so that a job prints each error once
        if !util::found_by_other_rank(&e) {
            if comm.size() > 1 {
                eprintln!("femor: error (rank {}): {e:#}", comm.rank());
            } else {
                eprintln!("femor: error: {e:#}");
            }
        }
        // a rank that stops alone would wait in MPI_Finalize for the others forever
        femor_distmat::abort::abort_unless_ended_within(&comm, std::time::Duration::from_secs(10), 1);
        drop(comm);
        drop(rt);
        std::process::exit(1);
    }
}

/// Runs the `femor-bench` binary beside this one (or on PATH) with `args` and returns its
/// exit status.
fn run_bench(args: &[String]) -> i32 {
    let beside = std::env::current_exe().ok().map(|e| e.with_file_name("femor-bench")).filter(|p| p.is_file());
    let exe = beside.unwrap_or_else(|| "femor-bench".into());
    match std::process::Command::new(&exe).args(args).status() {
        Ok(s) => s.code().unwrap_or(1),
        Err(e) => {
            eprintln!(
                "femor: cannot start {} ({e}): the benchmarks are the femor-bench binary of the workspace (`cargo build --release --workspace --bins`)",
                exe.display()
            );
            1
        }
    }
}
