//! A panic on one rank ends every rank.
//!
//! Without it, a rank that panics unwinds into `MPI_Finalize` (or exits) while the other
//! ranks wait in their next collective for a partner that never comes: the job hangs
//! until its wall-clock limit. [`abort_on_panic`] installs a panic hook that names the rank,
//! reports the panic as usual and calls `MPI_Abort`, which ends the whole job.
//!
//! ```
//! use femor_distmat::{abort::abort_on_panic, Comm};
//! // one process: nothing to end, the hook stays as it was
//! abort_on_panic(&Comm::single());
//! ```

use crate::comm::Comm;

/// Exit status of a job ended by a panic on one of its ranks.
pub const PANIC_EXIT_CODE: i32 = 101;

/// Makes a panic on this rank end every rank of the job (`MPI_Abort` on the world
/// communicator, after the usual report), when `comm` runs under MPI with more than one
/// rank; otherwise leaves the panic hook alone. Call it once, right after the runtime is
/// initialized, on the world communicator.
pub fn abort_on_panic(comm: &Comm) {
    if !comm.is_mpi() || comm.size() < 2 {
        return;
    }
    let (rank, size) = (comm.rank(), comm.size());
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        // this line first: a launcher may stop forwarding output once the job aborts
        eprintln!("rank {rank} of {size} panicked: ending every rank (MPI_Abort)");
        previous(info);
        abort_world(PANIC_EXIT_CODE);
    }));
}

/// Ends every rank of the job with exit status `code` unless this process has ended
/// within `grace`: for a rank that stops on an error while the others may still wait in a
/// collective (its `MPI_Finalize` would wait for them forever). Under MPI with more than
/// one rank only; a watchdog thread does it.
pub fn abort_unless_ended_within(comm: &Comm, grace: std::time::Duration, code: i32) {
    if !comm.is_mpi() || comm.size() < 2 {
        return;
    }
    let rank = comm.rank();
    let watchdog = move || {
        std::thread::sleep(grace);
        eprintln!(
            "rank {rank}: the other ranks did not stop within {grace:?} of this one's error; ending every rank (MPI_Abort)"
        );
        abort_world(code);
    };
    if std::thread::Builder::new().name("femor-exit-watchdog".into()).spawn(watchdog).is_err() {
        abort_world(code);
    }
}

/// Ends every rank of the job.
fn abort_world(code: i32) {
    #[cfg(feature = "mpi")]
    // SAFETY: called only where MPI was initialized (`Comm::is_mpi`); MPI_Abort ends the
    // job's processes and does not return
    unsafe {
        mpi::ffi::MPI_Abort(mpi::ffi::RSMPI_COMM_WORLD, code);
    }
    std::process::exit(code);
}
