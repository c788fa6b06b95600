//! Assembly of a front: A's entries of its own columns and the extend-add of its
//! children's contribution blocks.

use femor_distmat::DistCsr;

use crate::isa::multiversion;
use crate::symbolic::{Front, Symbolic};

/// A front's Schur complement waiting for its parent: index list (final positions,
/// delayed variables first) and the lower triangle packed by columns (column j holds rows
/// j..k): half the memory of a square block, and no page is touched that is never read.
pub(crate) struct ContributionBlock {
    pub(crate) index: Vec<usize>,
    pub(crate) delayed: usize,
    pub(crate) data: Vec<f64>,
}

/// Entries of a packed lower triangle of order k.
pub(crate) fn packed_len(k: usize) -> usize {
    k * (k + 1) / 2
}

/// Offset of column j in a packed lower triangle of order k.
#[inline(always)]
pub(crate) fn packed_col(k: usize, j: usize) -> usize {
    j * (2 * k - j + 1) / 2
}

impl ContributionBlock {
    /// Entry (i, j), i ≥ j.
    #[inline]
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        self.data[packed_col(self.index.len(), j) + (i - j)]
    }

    /// Column j, rows j..k.
    #[inline(always)]
    pub(crate) fn col(&self, j: usize) -> &[f64] {
        let k = self.index.len();
        &self.data[packed_col(k, j)..packed_col(k, j) + (k - j)]
    }

    pub(crate) fn bytes(&self) -> u64 {
        (8 * packed_len(self.index.len())) as u64
    }
}

/// Frees every thread's scratch (after a factorization: the solves and everything after
/// them should not carry it).
pub(crate) fn release_thread_buffers() {
    let clear = || {
        SLOTS.with(|p| drop(std::mem::take(&mut *p.borrow_mut())));
        crate::front_ldlt::release_work();
    };
    rayon::broadcast(|_| clear());
    clear();
}

multiversion! {
    /// Builds the front's columns from ncol on and adds every child's contribution block
    /// into them, column by column: column c zeroed (beyond the own columns, which hold
    /// A's entries already) and then each block's column that lands on c added, run by run
    /// (`pos`: the front's row of each of a block's rows, increasing; `ends`: its runs).
    /// Compiled for each level of `isa`: most runs are short (about 15 rows).
    pub(super) fn extend_add_in_order / extend_add_in_order_at(
        fm: &mut [f64],
        m: usize,
        ncol: usize,
        cbs: &[ContributionBlock],
        maps: &[Vec<usize>],
        run_ends: &[Vec<usize>],
    ) {
        let mut next = vec![0usize; cbs.len()];
        for c in 0..m {
            let col = &mut fm[c * m..(c + 1) * m];
            if c >= ncol {
                col[c..].fill(0.0);
            }
            for (((cb, pos), ends), b) in cbs.iter().zip(maps).zip(run_ends).zip(next.iter_mut()) {
                if *b < pos.len() && pos[*b] == c {
                    let src = cb.col(*b);
                    let mut t = *b;
                    while t < pos.len() {
                        let e = ends[t];
                        let dst = &mut col[pos[t]..pos[t] + (e - t)];
                        for (d, &v) in dst.iter_mut().zip(&src[t - *b..e - *b]) {
                            *d += v;
                        }
                        t = e;
                    }
                    *b += 1;
                }
            }
        }
    }
}

/// For each t, the end of the run of consecutive positions that holds `pos[t]`: `pos[t..e]`
/// is `pos[t]`, `pos[t] + 1`, … for e = `ends[t]`.
pub(super) fn run_ends(pos: &[usize]) -> Vec<usize> {
    let mut ends = vec![pos.len(); pos.len()];
    for t in (0..pos.len().saturating_sub(1)).rev() {
        ends[t] = if pos[t + 1] == pos[t] + 1 { ends[t + 1] } else { t + 1 };
    }
    ends
}

multiversion! {
    /// Adds A's entries of the front's own columns, read from A's rows (column c of the
    /// permuted lower triangle is row perm[c] of A from position c on), into the front `fm`
    /// of order m whose variables are `index` (`ndel` of them, after the own columns, are
    /// children's delayed ones). Compiled for each level of `isa`.
    ///
    /// Each entry costs one lookup: A's column j (original numbering, one rank: no ghosts)
    /// reads j's [`Slot`], whose key says at once whether j is a variable of this front at
    /// or below the column and where. Going through the final numbering instead (j's
    /// number, compared with c, then its position) took three dependent loads an entry.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn assemble_rows / assemble_rows_at(
        sym: &Symbolic,
        f: &Front,
        a: &DistCsr,
        scale: &[f64],
        index: &[usize],
        ndel: usize,
        fm: &mut [f64],
        m: usize,
    ) {
        debug_assert!(a.ghosts().is_empty(), "A's rows are all on this rank");
        let (indptr, cols, vals) = (a.indptr(), a.local_cols(), a.values());
        let ncol = f.ncols();
        SLOTS.with(|t| {
            let mut t = t.borrow_mut();
            let hi = u64::from(t.next_front(sym.n)) << 32;
            let slots = &mut t.slots;
            // the own columns and the rows below; the delayed variables' entries were
            // added in the fronts where they were own columns, so they get no slot
            for (t, &v) in index.iter().enumerate() {
                if t < ncol || t >= ncol + ndel {
                    let o = sym.perm[v];
                    slots[o] = Slot { key: hi | t as u64, scale: if scale.is_empty() { 1.0 } else { scale[o] } };
                }
            }
            // a plain slice from here: through the RefCell its pointer and length would be
            // loaded again after every store into the front
            let slots: &[Slot] = slots;
            for c in 0..ncol {
                let o = sym.perm[f.col_start + c];
                let dst = &mut fm[c * m..][..m];
                let so = if scale.is_empty() { 1.0 } else { scale[o] };
                // positions c..m of this front: keys lo..lo + span
                let (lo, span) = (hi | c as u64, (m - c) as u64);
                for k in indptr[o]..indptr[o + 1] {
                    let sl = slots[cols[k] as usize];
                    let d = sl.key.wrapping_sub(lo);
                    if d < span {
                        dst[c + d as usize] += vals[k] * so * sl.scale;
                    }
                }
            }
        });
    }
}

/// A variable's place in the front being assembled on this thread: `key` holds the
/// front's stamp (high 32 bits) and the variable's position in it (low 32); `scale` its
/// equilibration factor (1 without), read with the key.
#[derive(Clone, Copy, Default)]
struct Slot {
    key: u64,
    scale: f64,
}

/// This thread's slots, one per variable (original numbering), and the stamp of its
/// current front.
#[derive(Default)]
struct Slots {
    stamp: u32,
    slots: Vec<Slot>,
}

impl Slots {
    /// The stamp of the next front, with a slot for each of n variables: a key of an
    /// earlier front never matches it (after 2³² fronts every key is cleared; the
    /// cleared key 0 matches none).
    fn next_front(&mut self, n: usize) -> u32 {
        if self.slots.len() < n {
            self.slots.resize(n, Slot::default());
        }
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.slots.fill(Slot::default());
            self.stamp = 1;
        }
        self.stamp
    }
}

thread_local! {
    /// This thread's [`Slots`].
    static SLOTS: std::cell::RefCell<Slots> = std::cell::RefCell::new(Slots::default());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_front_stamp_never_meets_an_earlier_key_even_after_wrapping() {
        let mut t = Slots::default();
        assert_eq!(t.next_front(3), 1);
        t.slots[1].key = (1 << 32) | 2;
        assert_eq!((t.next_front(5), t.slots.len()), (2, 5));
        // the last stamp before the counter wraps, then a key that the first stamp after
        // it would match if it were not cleared
        t.stamp = u32::MAX - 1;
        assert_eq!(t.next_front(5), u32::MAX);
        t.slots[4].key = (1 << 32) | 3;
        assert_eq!(t.next_front(5), 1);
        assert!(t.slots.iter().all(|s| s.key == 0), "cleared at the wrap");
    }
}
