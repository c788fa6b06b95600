//! MPI checks, one subcommand each, launched by the harness under `mpiexec -n K`.
//! Every rank prints one verdict line (see `femor_tests`).

use std::panic::{catch_unwind, AssertUnwindSafe};

use femor_distmat::{Comm, Runtime};

type Check = Result<(), String>;

macro_rules! ensure {
    ($cond:expr, $($fmt:tt)*) => {
        let ok: bool = $cond;
        if !ok {
            return Err(format!($($fmt)*));
        }
    };
}

mod distmat;
mod eigen;
mod helpers;
mod pipeline;
mod solver;

use distmat::*;
use eigen::*;
use pipeline::*;
use solver::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case = args.get(1).cloned().unwrap_or_default();
    if case == "comm-small-chunks" {
        std::env::set_var("FEMOR_MPI_CHUNK_BYTES", "7");
    }
    let expect: Option<usize> =
        args.iter().position(|a| a == "--expect-ranks").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok());
    let rt = match Runtime::init() {
        Ok(rt) => rt,
        Err(e) => {
            println!("RANK 0/1 FAIL {case}: {e}");
            std::process::exit(1);
        }
    };
    let comm = rt.world();
    let (rank, size) = (comm.rank(), comm.size());
    let result = if expect.is_some_and(|k| k != size) {
        Err(format!("world size is {size}, expected {} (launched by the wrong MPI's mpiexec?)", expect.unwrap()))
    } else {
        match catch_unwind(AssertUnwindSafe(|| run(&case, &comm))) {
            Ok(r) => r,
            Err(p) => Err(format!(
                "panic: {}",
                p.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default()
            )),
        }
    };
    match result {
        Ok(()) => println!("RANK {rank}/{size} OK {case}"),
        Err(e) => {
            println!("RANK {rank}/{size} FAIL {case}: {}", e.replace('\n', " | "));
            drop(comm);
            drop(rt);
            std::process::exit(1);
        }
    }
}

fn run(case: &str, comm: &Comm) -> Check {
    match case {
        "comm" => check_comm(comm),
        // the same with every message split into 7-byte pieces (set before the first use)
        "comm-small-chunks" => check_comm(comm).and_then(|_| check_spmm(comm)).and_then(|_| check_multivec(comm)),
        "spmm" => check_spmm(comm),
        "csr-ops" => check_csr_ops(comm),
        "multivec" => check_multivec(comm),
        "bad-input" => check_bad_input(comm),
        "factor" => check_factor(comm),
        "dist-factor" => check_dist_factor(comm),
        "eigen" => check_eigen(comm),
        "io" => check_io(comm),
        "reduce" => check_reduce(comm),
        "export" => check_export(comm),
        "pcg" => check_pcg(comm),
        "mtx-ranges" => check_mtx_ranges(comm),
        "panic-one-rank" => check_panic_one_rank(comm),
        other => Err(format!("unknown check {other:?}")),
    }
}
