//! The pool of frontal-matrix and contribution-block buffers one factorization's threads
//! share.

use std::sync::atomic::{AtomicUsize, Ordering as AtomicOrdering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::pages::{huge_vec, PageBuffer};

/// The frontal-matrix and contribution-block buffers of one factorization, shared by its
/// threads for reuse: fresh pages cost this machine more (page faults, zeroing by the
/// kernel) than the arithmetic of most fronts, and a buffer left with a thread that has
/// gone idle near the root would only add to the peak.
pub(crate) struct Buffers {
    /// idle frontal-matrix buffers, each with the moment it was given back
    fronts: Mutex<Vec<(PageBuffer, Instant)>>,
    blocks: Mutex<Vec<Vec<f64>>>,
    /// fronts being worked on now
    busy: AtomicUsize,
    /// bytes the block pool may keep
    block_bytes: usize,
    /// how long the front buffers must have been idle for a front alone to let them go
    idle: Duration,
}

impl Buffers {
    pub(crate) fn new(threads: usize) -> Buffers {
        Buffers {
            fronts: Mutex::new(Vec::new()),
            blocks: Mutex::new(Vec::new()),
            busy: AtomicUsize::new(0),
            block_bytes: POOL_BYTES * threads.max(1),
            idle: IDLE,
        }
    }

    /// A buffer with room for a frontal matrix of `len` entries (its contents are
    /// whatever was there): the smallest that fits, else the largest, grown in place of
    /// its mapping (the pages it has keep their place, no copy). A front that starts while
    /// no other is being worked on and no buffer has come back for [`IDLE`] (the top of
    /// the tree) lets the other idle buffers go. Without the second condition a thread
    /// that was merely between two fronts would lose its buffer and fault a new one in.
    pub(crate) fn take_front(&self, len: usize) -> PageBuffer {
        let alone = self.busy.fetch_add(1, AtomicOrdering::SeqCst) == 0;
        let mut pool = lock(&self.fronts);
        let fit = pool.iter().enumerate().filter(|(_, (b, _))| b.len() >= len).min_by_key(|(_, (b, _))| b.len());
        let pick = fit.or_else(|| pool.iter().enumerate().max_by_key(|(_, (b, _))| b.len())).map(|(i, _)| i);
        let mut v = pick.map(|i| pool.swap_remove(i).0).unwrap_or_default();
        // another thread that gave a buffer back just now is between two fronts of its
        // subtree, not idle: letting its buffer go would only make it fault in a new one
        let settled = alone && {
            let now = Instant::now();
            pool.iter().all(|(_, given)| now - *given >= self.idle)
        };
        if settled {
            pool.clear();
        }
        drop(pool);
        if settled {
            self.trim_blocks(POOL_BYTES);
        }
        v.grow(len);
        v
    }

    /// Gives back a frontal-matrix buffer from [`Buffers::take_front`].
    pub(crate) fn give_front(&self, v: PageBuffer) {
        let given = Instant::now();
        lock(&self.fronts).push((v, given));
        self.busy.fetch_sub(1, AtomicOrdering::SeqCst);
    }

    /// An empty buffer with room for `len` entries from the block pool, or a new one.
    pub(crate) fn take_block(&self, len: usize) -> Vec<f64> {
        let found = {
            let mut p = lock(&self.blocks);
            let best =
                p.iter().enumerate().filter(|(_, b)| b.capacity() >= len).min_by_key(|(_, b)| b.capacity()).map(|(i, _)| i);
            best.map(|i| p.swap_remove(i))
        };
        let mut v = found.unwrap_or_else(|| huge_vec(len));
        v.clear();
        v
    }

    /// Returns a buffer to the block pool (bounded, so the pool never hoards memory).
    pub(crate) fn give_block(&self, v: Vec<f64>) {
        let mut p = lock(&self.blocks);
        let held: usize = p.iter().map(|b| b.capacity()).sum();
        if p.len() < 64 && (held + v.capacity()) * 8 <= self.block_bytes {
            p.push(v);
        }
    }

    /// Lets the smallest pooled blocks go until the pool holds at most `bytes`.
    fn trim_blocks(&self, bytes: usize) {
        let mut p = lock(&self.blocks);
        p.sort_unstable_by_key(|b| std::cmp::Reverse(b.capacity()));
        let mut held = 0;
        p.retain(|b| {
            held += b.capacity() * 8;
            held <= bytes
        });
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// How long a frontal-matrix buffer must have been idle before a front that starts alone
/// lets it go: far longer than a thread takes from one front to the next, far shorter than
/// a front at the top of the tree takes.
const IDLE: Duration = Duration::from_millis(1);

/// Bytes of contribution-block buffers kept for reuse, per thread.
const POOL_BYTES: usize = 64 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    fn pooled(b: &Buffers) -> Vec<usize> {
        let mut v: Vec<usize> = lock(&b.fronts).iter().map(|(p, _)| p.len()).collect();
        v.sort_unstable();
        v
    }

    /// Two fronts' buffers, a big and a small one, given back to the pool, and their lengths.
    fn two_given_back(b: &Buffers) -> (usize, usize) {
        let (big, small) = (b.take_front(1 << 16), b.take_front(1 << 10));
        let lens = (big.len(), small.len());
        b.give_front(big);
        b.give_front(small);
        lens
    }

    #[test]
    fn a_front_alone_lets_the_buffers_go_only_once_none_came_back_lately() {
        // alone, and the big buffer counts as just given back (its thread may be between
        // two fronts): it stays; the small front takes the smallest buffer that fits
        let b = Buffers { idle: Duration::from_secs(3600), ..Buffers::new(2) };
        let (big, small) = two_given_back(&b);
        let f = b.take_front(1 << 10);
        assert_eq!((f.len(), pooled(&b)), (small, vec![big]));
        // alone, and nothing came back lately: the idle buffers go
        let b = Buffers { idle: Duration::ZERO, ..Buffers::new(2) };
        let (_, small) = two_given_back(&b);
        let f = b.take_front(1 << 10);
        assert_eq!((f.len(), pooled(&b)), (small, vec![]));
        // another front being worked on: nothing goes, however long idle
        let b = Buffers { idle: Duration::ZERO, ..Buffers::new(2) };
        let busy = b.take_front(1);
        let (big, small) = two_given_back(&b);
        let f = b.take_front(1 << 10);
        assert_eq!((f.len(), pooled(&b)), (small, vec![big]));
        drop(busy);
    }
}
