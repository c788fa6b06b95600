//! The communicator: one type over rsmpi's communicators and a one-process stand-in.
//!
//! ```
//! use femor_distmat::comm::{Comm, ReduceOp};
//! let comm = Comm::single();
//! assert_eq!(comm.size(), 1);
//! assert_eq!(comm.allreduce(2.5_f64, ReduceOp::Sum), 2.5);
//! let parts = comm.alltoallv(&[vec![1_u64, 2, 3]]);
//! assert_eq!(parts, vec![vec![1, 2, 3]]);
//! ```
//!
//! Everything that talks between ranks goes through [`Comm`]; libraries take a `&Comm`
//! argument and never reach for a global world communicator. Data crosses as raw bytes
//! of [`bytemuck::Pod`] types, so any plain struct can be exchanged without registering an
//! MPI datatype; reductions are typed ([`Reducible`]).
//!
//! MPI is initialized with `Threading::Funneled`: rayon threads compute, the thread that
//! called [`Runtime::init`] is the only one that talks.

use bytemuck::Pod;
use std::collections::VecDeque;
use std::sync::Mutex;

use crate::error::CommError;
pub use crate::launcher::{started_by_mpi_launcher, LAUNCHER_VARIABLES};
use crate::outbox::Outbox;
#[cfg(feature = "mpi")]
use crate::outbox::PendingSend;

/// Reduction operators for [`Comm::allreduce`] and [`Comm::allreduce_slice`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    Sum,
    Max,
    Min,
}

/// Scalar types that can be reduced across ranks.
#[cfg(feature = "mpi")]
pub trait Reducible: Pod + PartialOrd + std::ops::Add<Output = Self> + mpi::datatype::Equivalence {}
/// Scalar types that can be reduced across ranks.
#[cfg(not(feature = "mpi"))]
pub trait Reducible: Pod + PartialOrd + std::ops::Add<Output = Self> {}

impl Reducible for f64 {}
impl Reducible for i64 {}
impl Reducible for u64 {}

/// Owns the MPI environment (or nothing, for one process); MPI is finalized when dropped.
pub struct Runtime {
    #[cfg(feature = "mpi")]
    universe: Option<mpi::environment::Universe>,
}

impl Runtime {
    /// Initializes MPI (funneled threading) when built with MPI, else a one-process runtime.
    ///
    /// Only the first call in a process can succeed: MPI cannot be initialized twice.
    pub fn init() -> Result<Runtime, CommError> {
        #[cfg(feature = "mpi")]
        {
            let (universe, provided) =
                mpi::initialize_with_threading(mpi::Threading::Funneled).ok_or(CommError::AlreadyInitialized)?;
            if provided < mpi::Threading::Funneled {
                return Err(CommError::ThreadingLevel(format!("{provided:?}")));
            }
            Ok(Runtime { universe: Some(universe) })
        }
        #[cfg(not(feature = "mpi"))]
        {
            Ok(Runtime {})
        }
    }

    /// Initializes MPI only when `launched` (see [`started_by_mpi_launcher`]), else the
    /// one-process runtime.
    ///
    /// A process started on its own is one rank either way; initializing MPI for it only
    /// costs about 10 MB of resident memory (the shared-memory and network modules) and
    /// the start-up time, which a single-rank run compared with a sequential solver should
    /// not carry. This is what MUMPS's sequential `libmpiseq` gives its users.
    pub fn init_if(launched: bool) -> Result<Runtime, CommError> {
        if launched {
            Runtime::init()
        } else {
            Ok(Runtime::single())
        }
    }

    /// A one-process runtime that never touches MPI.
    pub fn single() -> Runtime {
        Runtime {
            #[cfg(feature = "mpi")]
            universe: None,
        }
    }

    /// The world communicator of this runtime.
    pub fn world(&self) -> Comm {
        #[cfg(feature = "mpi")]
        if let Some(u) = &self.universe {
            return Comm { inner: Inner::Mpi(u.world()) };
        }
        Comm::single()
    }

    /// Name and version of the MPI library linked, or "none".
    pub fn library_version(&self) -> String {
        #[cfg(feature = "mpi")]
        if self.universe.is_some() {
            return mpi::environment::library_version().unwrap_or_else(|_| "unknown MPI".into());
        }
        "none (one-process communicator)".into()
    }
}

enum Inner {
    /// One process; messages to self wait in a queue of (tag, bytes).
    Single(Mutex<VecDeque<(i32, Vec<u8>)>>),
    #[cfg(feature = "mpi")]
    Mpi(mpi::topology::SimpleCommunicator),
}

/// A communicator: the group of ranks that take part in a collective operation.
pub struct Comm {
    inner: Inner,
}

impl std::fmt::Debug for Comm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Comm(rank {} of {})", self.rank(), self.size())
    }
}

/// Largest message in bytes one MPI call can carry with `int` counts.
#[cfg(feature = "mpi")]
const MAX_MPI_BYTES: usize = i32::MAX as usize;

/// Size of the pieces large messages travel in (below MPI's `int` count limit);
/// `FEMOR_MPI_CHUNK_BYTES` lowers it so that tests exercise the chunked path.
#[cfg(feature = "mpi")]
fn chunk_bytes() -> usize {
    static CHUNK: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CHUNK.get_or_init(|| {
        std::env::var("FEMOR_MPI_CHUNK_BYTES").ok().and_then(|v| v.parse().ok()).filter(|&v| v > 0).unwrap_or(1 << 30)
    })
}

/// Tag of the point-to-point messages behind the variable-size collectives (the
/// collectives run in the same order on every rank, and MPI keeps messages between two
/// ranks with one tag in order, so consecutive collectives never mix).
#[cfg(feature = "mpi")]
const COLLECTIVE_TAG: i32 = 0x7f00;

#[cfg(feature = "mpi")]
fn to_count(bytes: usize) -> i32 {
    assert!(bytes <= MAX_MPI_BYTES, "message of {bytes} bytes exceeds the MPI int count limit (2 GiB)");
    bytes as i32
}

#[cfg(feature = "mpi")]
fn displacements(counts: &[i32]) -> Vec<i32> {
    let mut d = Vec::with_capacity(counts.len());
    let mut acc: usize = 0;
    for &c in counts {
        d.push(to_count(acc));
        acc += c as usize;
    }
    d
}

/// Copies bytes into a fresh, correctly aligned `Vec<T>`.
fn vec_from_bytes<T: Pod>(bytes: &[u8]) -> Vec<T> {
    let n = bytes.len() / std::mem::size_of::<T>().max(1);
    let mut v = vec![T::zeroed(); n];
    bytemuck::cast_slice_mut::<T, u8>(&mut v).copy_from_slice(&bytes[..n * std::mem::size_of::<T>()]);
    v
}

impl Comm {
    /// A one-process communicator (rank 0 of 1), for unit tests and MPI-less builds.
    pub fn single() -> Comm {
        Comm { inner: Inner::Single(Mutex::new(VecDeque::new())) }
    }

    /// Whether messages go through MPI (false: the one-process communicator).
    pub fn is_mpi(&self) -> bool {
        !matches!(self.inner, Inner::Single(_))
    }

    /// This process's rank in the communicator.
    pub fn rank(&self) -> usize {
        match &self.inner {
            Inner::Single(_) => 0,
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::Communicator;
                c.rank() as usize
            }
        }
    }

    /// Number of ranks in the communicator.
    pub fn size(&self) -> usize {
        match &self.inner {
            Inner::Single(_) => 1,
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::Communicator;
                c.size() as usize
            }
        }
    }

    /// True on rank 0.
    pub fn is_root(&self) -> bool {
        self.rank() == 0
    }

    /// Waits until every rank has arrived.
    pub fn barrier(&self) {
        #[cfg(feature = "mpi")]
        if let Inner::Mpi(c) = &self.inner {
            use mpi::traits::*;
            c.barrier();
        }
    }

    /// Overwrites `buf` on every rank with its contents on `root` (same length everywhere).
    pub fn broadcast<T: Pod>(&self, buf: &mut [T], root: usize) {
        #[cfg(feature = "mpi")]
        if let Inner::Mpi(c) = &self.inner {
            use mpi::traits::*;
            let bytes: &mut [u8] = bytemuck::cast_slice_mut(buf);
            for chunk in bytes.chunks_mut(MAX_MPI_BYTES) {
                c.process_at_rank(root as i32).broadcast_into(chunk);
            }
        }
        let _ = (buf, root);
    }

    /// Broadcasts a vector whose length only `root` knows.
    pub fn broadcast_vec<T: Pod>(&self, v: &mut Vec<T>, root: usize) {
        let mut len = [v.len() as u64];
        self.broadcast(&mut len, root);
        v.resize(len[0] as usize, T::zeroed());
        self.broadcast(v.as_mut_slice(), root);
    }

    /// Reduces one value over all ranks; every rank gets the result.
    pub fn allreduce<T: Reducible>(&self, x: T, op: ReduceOp) -> T {
        let mut b = [x];
        self.allreduce_slice(&mut b, op);
        b[0]
    }

    /// Element-wise reduction of `buf` over all ranks, in place.
    pub fn allreduce_slice<T: Reducible>(&self, buf: &mut [T], op: ReduceOp) {
        #[cfg(feature = "mpi")]
        if std::any::TypeId::of::<T>() == std::any::TypeId::of::<u64>() && op != ReduceOp::Sum {
            // MPICH compares MPI_UINT64_T as signed in MIN and MAX (u64::MAX came out below
            // 1): the order of u64 is that of i64 after flipping the top bit, and i64 is
            // compared right everywhere
            const TOP: u64 = 1 << 63;
            let words: &mut [u64] = bytemuck::cast_slice_mut(buf);
            let mut ordered: Vec<i64> = words.iter().map(|&w| (w ^ TOP) as i64).collect();
            self.allreduce_slice(&mut ordered, op);
            for (w, v) in words.iter_mut().zip(ordered) {
                *w = v as u64 ^ TOP;
            }
            return;
        }
        #[cfg(feature = "mpi")]
        if let Inner::Mpi(c) = &self.inner {
            use mpi::collective::SystemOperation;
            use mpi::traits::*;
            let send = buf.to_vec();
            let o = match op {
                ReduceOp::Sum => SystemOperation::sum(),
                ReduceOp::Max => SystemOperation::max(),
                ReduceOp::Min => SystemOperation::min(),
            };
            c.all_reduce_into(&send[..], buf, o);
        }
        let _ = (buf, op);
    }

    /// Gathers each rank's slice on `root`: `Some(parts)` there (parts\[r\] from rank r), `None` elsewhere.
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn gatherv<T: Pod>(&self, local: &[T], root: usize) -> Option<Vec<Vec<T>>> {
        match &self.inner {
            Inner::Single(_) => Some(vec![local.to_vec()]),
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::*;
                let proc = c.process_at_rank(root as i32);
                let my = [local.len() as u64];
                if self.rank() == root {
                    let mut counts = vec![0u64; self.size()];
                    proc.gather_into_root(&my[..], &mut counts[..]);
                    let mut parts: Vec<Vec<T>> = counts.iter().map(|&n| vec![T::zeroed(); n as usize]).collect();
                    parts[root].copy_from_slice(local);
                    let mut recvs: Vec<(usize, &mut [u8])> = parts
                        .iter_mut()
                        .enumerate()
                        .filter(|(r, p)| *r != root && !p.is_empty())
                        .map(|(r, p)| (r, bytemuck::cast_slice_mut::<T, u8>(p)))
                        .collect();
                    self.exchange_chunked(&[], &mut recvs, COLLECTIVE_TAG);
                    Some(parts)
                } else {
                    proc.gather_into(&my[..]);
                    let bytes: &[u8] = bytemuck::cast_slice(local);
                    let sends: Vec<(usize, &[u8])> = if bytes.is_empty() { vec![] } else { vec![(root, bytes)] };
                    self.exchange_chunked(&sends, &mut [], COLLECTIVE_TAG);
                    None
                }
            }
        }
    }

    /// Point-to-point exchange of byte messages of any size: each message travels in
    /// chunks below MPI's `int` count limit. Both sides know every message's length.
    #[cfg(feature = "mpi")]
    fn exchange_chunked(&self, sends: &[(usize, &[u8])], recvs: &mut [(usize, &mut [u8])], tag: i32) {
        let s: Vec<(usize, &[u8])> = sends.iter().flat_map(|(d, b)| b.chunks(chunk_bytes()).map(move |c| (*d, c))).collect();
        let mut r: Vec<(usize, &mut [u8])> =
            recvs.iter_mut().flat_map(|(src, b)| b.chunks_mut(chunk_bytes()).map(move |c| (*src, c))).collect();
        self.exchange(&s, &mut r, tag, || ());
    }

    /// Gathers each rank's slice on every rank (parts\[r\] from rank r).
    pub fn allgatherv<T: Pod>(&self, local: &[T]) -> Vec<Vec<T>> {
        match &self.inner {
            Inner::Single(_) => vec![local.to_vec()],
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::datatype::PartitionMut;
                use mpi::traits::*;
                let bytes: &[u8] = bytemuck::cast_slice(local);
                let total = self.allreduce(bytes.len() as u64, ReduceOp::Sum);
                if total as usize >= chunk_bytes() {
                    // too large for one MPI call: gather to rank 0, then broadcast each part
                    let mut parts = self.gatherv(local, 0).unwrap_or_else(|| vec![Vec::new(); self.size()]);
                    for p in parts.iter_mut() {
                        self.broadcast_vec(p, 0);
                    }
                    return parts;
                }
                let mut counts = vec![0i32; self.size()];
                c.all_gather_into(&[to_count(bytes.len())][..], &mut counts[..]);
                let displs = displacements(&counts);
                let total: usize = counts.iter().map(|&x| x as usize).sum();
                let mut recv = vec![0u8; total];
                {
                    let mut part = PartitionMut::new(&mut recv[..], &counts[..], &displs[..]);
                    c.all_gather_varcount_into(bytes, &mut part);
                }
                split_parts(&recv, &counts)
            }
        }
    }

    /// Sends `parts[r]` from `root` to rank r; every rank returns its own part.
    /// `parts` is read on `root` only (pass `None` elsewhere).
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn scatterv<T: Pod>(&self, parts: Option<&[Vec<T>]>, root: usize) -> Vec<T> {
        match &self.inner {
            Inner::Single(_) => parts.map(|p| p[0].clone()).unwrap_or_default(),
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::*;
                let proc = c.process_at_rank(root as i32);
                let mut my = [0u64];
                if self.rank() == root {
                    let parts = parts.expect("scatterv: root must pass the parts");
                    assert_eq!(parts.len(), self.size(), "scatterv: one part per rank");
                    let counts: Vec<u64> = parts.iter().map(|p| p.len() as u64).collect();
                    proc.scatter_into_root(&counts[..], &mut my[..]);
                    let sends: Vec<(usize, &[u8])> = parts
                        .iter()
                        .enumerate()
                        .filter(|(r, p)| *r != root && !p.is_empty())
                        .map(|(r, p)| (r, bytemuck::cast_slice::<T, u8>(p)))
                        .collect();
                    self.exchange_chunked(&sends, &mut [], COLLECTIVE_TAG);
                    parts[root].clone()
                } else {
                    proc.scatter_into(&mut my[..]);
                    let mut v = vec![T::zeroed(); my[0] as usize];
                    if !v.is_empty() {
                        self.exchange_chunked(&[], &mut [(root, bytemuck::cast_slice_mut::<T, u8>(&mut v))], COLLECTIVE_TAG);
                    }
                    v
                }
            }
        }
    }

    /// Personalized all-to-all: `send[r]` goes to rank r; returns what each rank sent here.
    pub fn alltoallv<T: Pod>(&self, send: &[Vec<T>]) -> Vec<Vec<T>> {
        assert_eq!(send.len(), self.size(), "alltoallv: one send buffer per rank");
        match &self.inner {
            Inner::Single(_) => vec![send[0].clone()],
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::*;
                let me = self.rank();
                let scounts: Vec<u64> = send.iter().map(|p| p.len() as u64).collect();
                let mut rcounts = vec![0u64; self.size()];
                c.all_to_all_into(&scounts[..], &mut rcounts[..]);
                let mut out: Vec<Vec<T>> = rcounts.iter().map(|&n| vec![T::zeroed(); n as usize]).collect();
                out[me].copy_from_slice(&send[me]);
                let sends: Vec<(usize, &[u8])> = send
                    .iter()
                    .enumerate()
                    .filter(|(r, p)| *r != me && !p.is_empty())
                    .map(|(r, p)| (r, bytemuck::cast_slice::<T, u8>(p)))
                    .collect();
                let mut recvs: Vec<(usize, &mut [u8])> = out
                    .iter_mut()
                    .enumerate()
                    .filter(|(r, p)| *r != me && !p.is_empty())
                    .map(|(r, p)| (r, bytemuck::cast_slice_mut::<T, u8>(p)))
                    .collect();
                self.exchange_chunked(&sends, &mut recvs, COLLECTIVE_TAG);
                out
            }
        }
    }

    /// Sends `data` to rank `dest` with `tag` (blocking until the buffer may be reused).
    pub fn send<T: Pod>(&self, dest: usize, tag: i32, data: &[T]) {
        match &self.inner {
            Inner::Single(q) => {
                assert_eq!(dest, 0, "send: rank {dest} does not exist in a one-process communicator");
                q.lock().unwrap().push_back((tag, bytemuck::cast_slice(data).to_vec()));
            }
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::*;
                let bytes: &[u8] = bytemuck::cast_slice(data);
                to_count(bytes.len());
                c.process_at_rank(dest as i32).send_with_tag(bytes, tag);
            }
        }
    }

    /// Receives a message of any length from rank `src` with `tag`.
    pub fn recv<T: Pod>(&self, src: usize, tag: i32) -> Vec<T> {
        match &self.inner {
            Inner::Single(q) => {
                assert_eq!(src, 0, "recv: rank {src} does not exist in a one-process communicator");
                let mut q = q.lock().unwrap();
                let pos = q
                    .iter()
                    .position(|(t, _)| *t == tag)
                    .expect("recv on one process: no message with this tag was sent (would deadlock)");
                let (_, bytes) = q.remove(pos).unwrap();
                vec_from_bytes(&bytes)
            }
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::*;
                let (msg, status) = c.process_at_rank(src as i32).matched_probe_with_tag(tag);
                let nbytes = status.count(u8::equivalent_datatype()) as usize;
                let mut v = vec![T::zeroed(); nbytes / std::mem::size_of::<T>().max(1)];
                msg.matched_receive_into(bytemuck::cast_slice_mut::<T, u8>(&mut v));
                v
            }
        }
    }

    /// Neighbour exchange: posts all `sends` and `recvs` (rank, buffer) at once, runs
    /// `overlap` while the messages travel, then waits. Receive buffers must have the exact
    /// size of the matching message. This is how a halo exchange hides behind local work.
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn exchange<T: Pod, R>(
        &self,
        sends: &[(usize, &[T])],
        recvs: &mut [(usize, &mut [T])],
        tag: i32,
        overlap: impl FnOnce() -> R,
    ) -> R {
        match &self.inner {
            Inner::Single(_) => {
                // Only self-messages are possible: copy them in order.
                for ((sd, sb), (rs, rb)) in sends.iter().zip(recvs.iter_mut()) {
                    assert!(*sd == 0 && *rs == 0);
                    rb.copy_from_slice(sb);
                }
                overlap()
            }
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::request::{scope, WaitGuard};
                use mpi::traits::*;
                scope(|sc| {
                    let mut guards = Vec::with_capacity(sends.len() + recvs.len());
                    for (src, buf) in recvs.iter_mut() {
                        let b: &mut [u8] = bytemuck::cast_slice_mut(buf);
                        to_count(b.len());
                        guards.push(WaitGuard::from(c.process_at_rank(*src as i32).immediate_receive_into_with_tag(sc, b, tag)));
                    }
                    for (dest, buf) in sends.iter() {
                        let b: &[u8] = bytemuck::cast_slice(buf);
                        to_count(b.len());
                        guards.push(WaitGuard::from(c.process_at_rank(*dest as i32).immediate_send_with_tag(sc, b, tag)));
                    }
                    let r = overlap();
                    drop(guards);
                    r
                })
            }
        }
    }

    /// Splits into sub-communicators: ranks with equal `color` form one, ordered by `key`
    /// (ties by old rank).
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn split(&self, color: u32, key: i32) -> Comm {
        match &self.inner {
            Inner::Single(_) => Comm::single(),
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::topology::Color;
                use mpi::traits::*;
                let sub = c
                    .split_by_color_with_key(Color::with_value(color as i32), key)
                    .expect("split with a defined color always yields a communicator");
                Comm { inner: Inner::Mpi(sub) }
            }
        }
    }

    /// Exclusive prefix sum of `x` over ranks (rank 0 gets 0) and the total.
    pub fn exscan_sum(&self, x: u64) -> (u64, u64) {
        let all = self.allgatherv(&[x]);
        let mut before = 0;
        let mut total = 0;
        for (r, p) in all.iter().enumerate() {
            if r < self.rank() {
                before += p[0];
            }
            total += p[0];
        }
        (before, total)
    }

    /// True if every rank passes `ok`; use before a collective that a failed rank would skip.
    pub fn all_ok(&self, ok: bool) -> bool {
        self.allreduce(if ok { 0u64 } else { 1u64 }, ReduceOp::Max) == 0
    }

    /// The lowest rank whose `failure` is `Some`, with its message, on every rank; None when
    /// no rank failed. Collective: every rank calls it, failed or not, so that the ranks
    /// agree on an outcome before a collective that a failed rank would skip.
    pub fn first_failure(&self, failure: Option<&str>) -> Option<(usize, String)> {
        let mine = if failure.is_some() { self.rank() as u64 } else { u64::MAX };
        let first = self.allreduce(mine, ReduceOp::Min);
        if first == u64::MAX {
            return None;
        }
        let first = first as usize;
        let mut message = if first == self.rank() { failure.unwrap_or_default().as_bytes().to_vec() } else { Vec::new() };
        self.broadcast_vec(&mut message, first);
        Some((first, String::from_utf8_lossy(&message).into_owned()))
    }
}

impl Comm {
    /// Posts `words` to rank `dest` with `tag` and returns at once (a non-blocking send
    /// that owns its buffer). Large messages travel in chunks behind an 8-byte length;
    /// [`Comm::recv_words`] reassembles them. Posting never waits for the receiver, so
    /// ranks that send to each other before receiving cannot deadlock.
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn post(&self, outbox: &mut Outbox, dest: usize, tag: i32, words: Vec<u64>) {
        match &self.inner {
            Inner::Single(q) => {
                assert_eq!(dest, 0, "post: rank {dest} does not exist in a one-process communicator");
                q.lock().unwrap().push_back((tag, bytemuck::cast_slice(&words).to_vec()));
            }
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::request::StaticScope;
                use mpi::traits::*;
                let head: *mut [u64] = Box::into_raw(vec![words.len() as u64 * 8].into_boxed_slice());
                let body: *mut [u64] = Box::into_raw(words.into_boxed_slice());
                // SAFETY: both allocations stay alive (leaked) until `PendingSend::free`,
                // which runs only after every request reading them has completed
                let (head_bytes, body_bytes): (&'static [u8], &'static [u8]) =
                    unsafe { (bytemuck::cast_slice(&*head), bytemuck::cast_slice(&*body)) };
                let p = c.process_at_rank(dest as i32);
                let mut requests = vec![p.immediate_send_with_tag(StaticScope, head_bytes, tag)];
                for chunk in body_bytes.chunks(chunk_bytes()) {
                    requests.push(p.immediate_send_with_tag(StaticScope, chunk, tag));
                }
                let buffers = vec![head, body];
                outbox.pending.push(PendingSend { requests, buffers });
                outbox.progress();
            }
        }
    }

    /// Waits until every message of `outbox` has been delivered.
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn flush(&self, outbox: &mut Outbox) {
        #[cfg(feature = "mpi")]
        for mut p in outbox.pending.drain(..) {
            p.wait();
        }
    }

    /// Receives one message posted with [`Comm::post`] by rank `src` with `tag`.
    pub fn recv_words(&self, src: usize, tag: i32) -> Vec<u64> {
        match &self.inner {
            Inner::Single(_) => self.recv::<u64>(src, tag),
            #[cfg(feature = "mpi")]
            Inner::Mpi(c) => {
                use mpi::traits::*;
                let len: Vec<u8> = self.recv(src, tag);
                let nbytes = u64::from_le_bytes(len[..8].try_into().expect("an 8-byte length header")) as usize;
                let mut v = vec![0u64; nbytes / 8];
                let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut v);
                for chunk in bytes.chunks_mut(chunk_bytes()) {
                    let (msg, status) = c.process_at_rank(src as i32).matched_probe_with_tag(tag);
                    let got = status.count(u8::equivalent_datatype()) as usize;
                    assert_eq!(got, chunk.len(), "message chunk of {got} bytes where {} were expected", chunk.len());
                    msg.matched_receive_into(chunk);
                }
                v
            }
        }
    }
}

#[cfg(feature = "mpi")]
fn split_parts<T: Pod>(recv: &[u8], counts: &[i32]) -> Vec<Vec<T>> {
    let mut out = Vec::with_capacity(counts.len());
    let mut off = 0usize;
    for &c in counts {
        let c = c as usize;
        out.push(vec_from_bytes(&recv[off..off + c]));
        off += c;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_collectives_are_identities() {
        let c = Comm::single();
        assert_eq!(c.rank(), 0);
        assert_eq!(c.allreduce(3i64, ReduceOp::Max), 3);
        let mut v = vec![1.0, 2.0];
        c.allreduce_slice(&mut v, ReduceOp::Sum);
        assert_eq!(v, vec![1.0, 2.0]);
        assert_eq!(c.gatherv(&[1u32, 2], 0), Some(vec![vec![1, 2]]));
        assert_eq!(c.allgatherv(&[5u8]), vec![vec![5]]);
        assert_eq!(c.scatterv(Some(&[vec![7u16]]), 0), vec![7]);
        assert_eq!(c.exscan_sum(4), (0, 4));
        let mut bv = vec![1.5f64];
        c.broadcast_vec(&mut bv, 0);
        assert_eq!(bv, vec![1.5]);
    }

    #[test]
    fn single_send_recv_by_tag() {
        let c = Comm::single();
        c.send(0, 7, &[1.0f64, 2.0]);
        c.send(0, 3, &[9u32]);
        assert_eq!(c.recv::<u32>(0, 3), vec![9]);
        assert_eq!(c.recv::<f64>(0, 7), vec![1.0, 2.0]);
    }

    #[test]
    fn single_post_and_recv_words() {
        let c = Comm::single();
        let mut out = Outbox::default();
        c.post(&mut out, 0, 5, vec![1, 2, 3]);
        c.post(&mut out, 0, 5, vec![]);
        c.flush(&mut out);
        assert_eq!(c.recv_words(0, 5), vec![1, 2, 3]);
        assert_eq!(c.recv_words(0, 5), Vec::<u64>::new());
    }

    #[test]
    fn single_exchange_runs_overlap() {
        let c = Comm::single();
        let s = [1.0f64, 2.0];
        let mut r = [0.0f64; 2];
        let x = c.exchange(&[(0, &s[..])], &mut [(0, &mut r[..])], 1, || 42);
        assert_eq!(x, 42);
        assert_eq!(r, s);
    }
}
