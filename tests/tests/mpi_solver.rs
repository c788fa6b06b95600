//! The multifrontal solver and the parallel readers under `mpiexec -n 2, 3, 4`.

use std::time::Duration;

fn check(case: &str) {
    femor_tests::check_on_2_3_4_ranks(env!("CARGO_BIN_EXE_mpi-checks"), case, Duration::from_secs(180));
}

#[test]
fn factor_and_solve_on_several_ranks() {
    check("factor");
}

#[test]
fn distributed_factorization_with_shared_fronts_equals_one_rank() {
    check("dist-factor");
}

#[test]
fn eigenvalues_on_several_ranks_equal_one_rank_to_1e_12_and_are_complete() {
    check("eigen");
}

#[test]
fn matrix_market_and_hdf5_in_parallel() {
    check("io");
}

#[test]
fn eigen_and_every_reduction_equal_one_rank() {
    check("reduce");
}

#[test]
fn reference_nodes_and_mass_invariants_equal_one_rank() {
    check("export");
}

#[test]
fn pcg_amg_craig_bampton_on_several_ranks_equals_the_direct_one() {
    check("pcg");
}
