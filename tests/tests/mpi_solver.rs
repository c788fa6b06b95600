//! The multifrontal solver and the parallel readers under `mpiexec -n 2, 3, 4`.

use std::time::Duration;

fn check(case: &str) {
    for ranks in [2, 3, 4] {
        if let Err(e) = femor_tests::run_mpi(env!("CARGO_BIN_EXE_mpi-checks"), ranks, &[case], Duration::from_secs(180)) {
            panic!("{e}");
        }
    }
}

#[test]
fn factor_and_solve_on_several_ranks() {
    check("factor");
}

#[test]
fn matrix_market_and_hdf5_in_parallel() {
    check("io");
}
