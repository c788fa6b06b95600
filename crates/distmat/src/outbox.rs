//! Messages on their way: the buffers of non-blocking sends, kept until MPI has
//! delivered them.

/// Messages posted with [`Comm::post`](crate::Comm::post) that may still be on their way: their buffers live
/// here until MPI has delivered them. [`Comm::flush`](crate::Comm::flush) waits for all of them; dropping a
/// non-empty outbox waits too, so no buffer is ever freed under MPI's feet.
#[derive(Default)]
pub struct Outbox {
    #[cfg(feature = "mpi")]
    pub(crate) pending: Vec<PendingSend>,
}

#[cfg(feature = "mpi")]
pub(crate) struct PendingSend {
    pub(crate) requests: Vec<mpi::request::Request<'static, [u8], mpi::request::StaticScope>>,
    /// the leaked buffers behind the requests, freed once they completed
    pub(crate) buffers: Vec<*mut [u64]>,
}

#[cfg(feature = "mpi")]
impl PendingSend {
    /// Tests the requests; true (and the buffers freed) when all completed.
    fn test(&mut self) -> bool {
        let mut left = Vec::new();
        for r in self.requests.drain(..) {
            if let Err(r) = r.test() {
                left.push(r);
            }
        }
        self.requests = left;
        if self.requests.is_empty() {
            self.free();
            true
        } else {
            false
        }
    }
    pub(crate) fn wait(&mut self) {
        for r in self.requests.drain(..) {
            r.wait();
        }
        self.free();
    }
    fn free(&mut self) {
        for b in self.buffers.drain(..) {
            // SAFETY: each pointer came from Box::leak in `Comm::post`, and every request
            // reading it has completed
            unsafe { drop(Box::from_raw(b)) };
        }
    }
}

impl Outbox {
    /// Messages not yet known to be delivered.
    pub fn len(&self) -> usize {
        #[cfg(feature = "mpi")]
        {
            self.pending.len()
        }
        #[cfg(not(feature = "mpi"))]
        0
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Frees the buffers of messages already delivered.
    pub fn progress(&mut self) {
        #[cfg(feature = "mpi")]
        self.pending.retain_mut(|p| !p.test());
    }
}

impl Drop for Outbox {
    fn drop(&mut self) {
        #[cfg(feature = "mpi")]
        for p in &mut self.pending {
            p.wait();
        }
    }
}
