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

#[test]
fn matrix_market_reads_alike_on_any_rank_count() {
    check("mtx-ranges");
}

/// A panic on one rank ends the job on every rank, soon, with a non-zero status and the
/// panic's message, instead of leaving the others waiting in a collective.
#[test]
fn a_panic_on_one_rank_ends_every_rank() {
    for ranks in [2, 3] {
        let start = std::time::Instant::now();
        let r = femor_tests::launch(env!("CARGO_BIN_EXE_mpi-checks"), ranks, &["panic-one-rank"], Duration::from_secs(60))
            .unwrap_or_else(|e| panic!("{e}"));
        let Some(status) = r.status else {
            panic!("{ranks} ranks: the job still ran 60 s after a panic\nstderr:\n{}", r.stderr);
        };
        assert!(!status.success(), "{ranks} ranks: exit {status} after a panic");
        assert!(start.elapsed() < Duration::from_secs(30), "{ranks} ranks: {:?} to end the job", start.elapsed());
        assert!(
            r.stderr.contains("injected panic") && r.stderr.contains("ending every rank"),
            "{ranks} ranks: stderr\n{}",
            r.stderr
        );
        assert!(!r.stdout.contains(" OK "), "{ranks} ranks: a rank reported success\n{}", r.stdout);
    }
}
