//! distmat under `mpiexec -n 2, 3, 4` against dense serial references.

use std::time::Duration;

fn check(case: &str) {
    femor_tests::check_on_2_3_4_ranks(env!("CARGO_BIN_EXE_mpi-checks"), case, Duration::from_secs(120));
}

#[test]
fn comm_collectives() {
    check("comm");
}

#[test]
fn collectives_with_messages_in_small_chunks() {
    check("comm-small-chunks");
}

#[test]
fn spmm_matches_dense() {
    check("spmm");
}

#[test]
fn csr_operations_match_dense() {
    check("csr-ops");
}

#[test]
fn multivec_operations_match_dense() {
    check("multivec");
}

#[test]
fn bad_input_errors_on_every_rank() {
    check("bad-input");
}
