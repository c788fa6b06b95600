//! The triangular solves L D Lᵀ x = b, front by front, with independent subtrees of the
//! assembly tree on separate threads.
//!
//! A solve reads every panel of L twice (forward, backward) and does little arithmetic
//! per entry, so it is bound by memory bandwidth; one thread does not reach the machine's
//! bandwidth, several do. The tree is cut into [`SolveSplit`]: disjoint subtrees whose
//! pivot rows form contiguous ranges of the permuted numbering (postorder), plus the
//! "top" fronts above them. In the forward pass each subtree works on its own rows and
//! sums what it sends to the top rows it touches (those of its root's front) in a private
//! buffer (the buffers are added afterwards); the top fronts then run in order. The
//! backward pass runs the top first, then every subtree again on its own rows, reading the
//! (final) top rows from a shared copy. Each row is written by exactly one task, so the
//! result does not depend on the thread count.
//!
//! Panels come through [`FactorStore::stream`] in the order each task needs them, so an
//! out-of-core store reads ahead for every subtree (and the arithmetic, hence the result,
//! is the same in core and out of core).
//!
//! The right-hand sides are solved on in the caller's column-major storage (n × k), each
//! column permuted in place to the factor's numbering through one column of scratch, so a
//! solve holds no second n × k block; a subtree's rows are one contiguous range of every
//! column.

use faer::{MatMut, Par};
use rayon::prelude::*;

use crate::error::FactorError;
use crate::forward_kernel::forward_update;
use crate::front_ldlt::Pivot;
use crate::store::{FactorStore, FrontFactor};
use crate::symbolic::Symbolic;

/// Subtrees solved in parallel and the fronts above them.
#[derive(Clone, Debug, Default)]
pub struct SolveSplit {
    /// (first front, last front + 1, first row, last row + 1) of each subtree: its fronts
    /// are a contiguous postorder range and its pivot rows a contiguous range
    pub subtrees: Vec<(usize, usize, usize, usize)>,
    /// fronts not in any subtree, in postorder
    pub top: Vec<usize>,
    /// rows eliminated by top fronts (ascending), and each row's slot among them
    pub top_rows: Vec<usize>,
    slot: Vec<u32>,
    /// per subtree: the top slots its fronts update in the forward pass (ascending), and
    /// for every top slot its place among them (`u32::MAX`: not touched); the subtree's
    /// private sums cover these rows only, not all the top rows
    touched: Vec<Vec<u32>>,
    place: Vec<Vec<u32>>,
}

/// Cuts the tree into about `4 × threads` subtrees by repeatedly opening the heaviest one
/// (by factor entries) into its children; `None` when one thread would do all the work
/// anyway (a single subtree, or the top holding most of the factor).
pub fn split_tree(sym: &Symbolic, threads: usize) -> Option<SolveSplit> {
    let nf = sym.fronts.len();
    if threads < 2 || nf < 2 {
        return None;
    }
    // weight (entries of L) and first front of every subtree, children before parents
    let mut weight = vec![0.0f64; nf];
    let mut first = (0..nf).collect::<Vec<_>>();
    for s in 0..nf {
        let f = &sym.fronts[s];
        let m = (f.ncols() + f.rows.len()) as f64;
        weight[s] += m * f.ncols() as f64;
        if let Some(p) = f.parent {
            let w = weight[s];
            weight[p] += w;
            first[p] = first[p].min(first[s]);
        }
    }
    let total: f64 = (0..nf).filter(|&s| sym.fronts[s].parent.is_none()).map(|s| weight[s]).sum();
    let mut open: Vec<usize> = (0..nf).filter(|&s| sym.fronts[s].parent.is_none()).collect();
    let mut top = Vec::new();
    let target = 4 * threads;
    while open.len() < target {
        let (i, &heaviest) = open.iter().enumerate().max_by(|a, b| weight[*a.1].total_cmp(&weight[*b.1]))?;
        if sym.fronts[heaviest].children.is_empty() {
            break;
        }
        open.swap_remove(i);
        top.push(heaviest);
        open.extend(sym.fronts[heaviest].children.iter().copied());
    }
    let top_weight: f64 = top.iter().map(|&s| weight[s] - sym.fronts[s].children.iter().map(|&c| weight[c]).sum::<f64>()).sum();
    if open.len() < 2 || top_weight > 0.5 * total {
        return None;
    }
    let mut subtrees: Vec<(usize, usize, usize, usize)> = Vec::with_capacity(open.len());
    for &r in &open {
        let (f0, f1) = (first[r], r + 1);
        let (lo, hi) = (sym.fronts[f0].col_start, sym.fronts[r].col_end);
        // postorder numbering: the subtree's fronts and columns are contiguous ranges
        let cols: usize = (f0..f1).map(|s| sym.fronts[s].ncols()).sum();
        if cols != hi - lo || (f0..f1).any(|s| sym.fronts[s].col_start < lo || sym.fronts[s].col_end > hi) {
            return None;
        }
        subtrees.push((f0, f1, lo, hi));
    }
    subtrees.sort_unstable();
    top.sort_unstable();
    let mut in_subtree = vec![false; sym.n];
    for &(_, _, lo, hi) in &subtrees {
        in_subtree[lo..hi].iter_mut().for_each(|b| *b = true);
    }
    let top_rows: Vec<usize> = (0..sym.n).filter(|&r| !in_subtree[r]).collect();
    let mut slot = vec![u32::MAX; sym.n];
    for (t, &r) in top_rows.iter().enumerate() {
        slot[r] = t as u32;
    }
    let (touched, place) = subtrees
        .iter()
        .map(|&(f0, f1, _, _)| {
            let mut place = vec![u32::MAX; top_rows.len()];
            let mut touched: Vec<u32> = Vec::new();
            for f in &sym.fronts[f0..f1] {
                for &r in &f.rows {
                    let t = slot[r as usize];
                    if t != u32::MAX && place[t as usize] == u32::MAX {
                        place[t as usize] = 0;
                        touched.push(t);
                    }
                }
            }
            touched.sort_unstable();
            for (q, &t) in touched.iter().enumerate() {
                place[t as usize] = q as u32;
            }
            (touched, place)
        })
        .unzip();
    Some(SolveSplit { subtrees, top, top_rows, slot, touched, place })
}

impl SolveSplit {
    /// Rows of all the subtrees' private sums together (each subtree sums the top rows it
    /// touches, not all of them): the forward pass's scratch is this × k values.
    pub fn sum_rows(&self) -> usize {
        self.touched.iter().map(Vec::len).sum()
    }
}

/// Where a front finds the values of its rows: this task's own rows, from `lo` on (one
/// slice of each column of the permuted n × k block), and, for the others, a side buffer
/// indexed by top slot, row-major (forward: this task's accumulated updates; backward: the
/// final values).
struct Rows<'a> {
    own: Vec<&'a mut [f64]>,
    lo: usize,
    k: usize,
    side: Side<'a>,
    slot: &'a [u32],
}

enum Side<'a> {
    /// nothing outside the own rows (the whole block is own)
    None,
    /// a row-major block of every slot
    Acc(&'a mut [f64]),
    /// a subtree's sums for the top rows it touches: slot t is row `place[t]` of the
    /// row-major block
    Sums(&'a mut [f64], &'a [u32]),
    Read(&'a [f64]),
}

/// A stretch of a front's index list: positions `at..at + len` hold the consecutive rows
/// `row..row + len`, all of them this task's own rows or none.
#[derive(Clone, Copy, Debug)]
struct Run {
    at: u32,
    row: u32,
    len: u32,
    own: bool,
}

impl Rows<'_> {
    /// Cuts `index` into maximal [`Run`]s. A front's pivot rows and the rows it shares
    /// with each ancestor mostly come in long stretches, so the copies below move whole
    /// slices of a column instead of one value per row.
    fn runs(&self, index: &[u32], runs: &mut Vec<Run>) {
        runs.clear();
        let (lo, hi) = (self.lo, self.lo + self.own.first().map_or(0, |c| c.len()));
        for (p, &r) in index.iter().enumerate() {
            let own = (lo..hi).contains(&(r as usize));
            match runs.last_mut() {
                Some(u) if u.row + u.len == r && u.own == own => u.len += 1,
                _ => runs.push(Run { at: p as u32, row: r, len: 1, own }),
            }
        }
    }

    /// Where the side buffer holds column `c` of row `r` (a row outside this task's range).
    fn side_at(&self, r: u32, c: usize) -> usize {
        let t = self.slot[r as usize] as usize;
        match &self.side {
            Side::Sums(_, place) => place[t] as usize * self.k + c,
            Side::Acc(_) | Side::Read(_) => t * self.k + c,
            Side::None => unreachable!("row {r} outside a full block"),
        }
    }

    /// The side buffer's values (empty for a full block).
    fn side(&self) -> &[f64] {
        match &self.side {
            Side::None => &[],
            Side::Acc(a) | Side::Sums(a, _) => a,
            Side::Read(a) => a,
        }
    }

    /// The side buffer, to be written: the forward pass's only.
    fn side_mut(&mut self) -> &mut [f64] {
        match &mut self.side {
            Side::Acc(a) | Side::Sums(a, _) => a,
            Side::None | Side::Read(_) => unreachable!("the backward pass writes only its own rows"),
        }
    }

    /// Copies the rows of `runs` (a front's m-row index list) of every column into the
    /// column-major m × k block `buf`: the own rows as slices of the column, the others
    /// from the side buffer.
    fn gather(&self, runs: &[Run], m: usize, buf: &mut Vec<f64>) {
        buf.clear();
        buf.reserve(m * self.k);
        let side = self.side();
        for c in 0..self.k {
            for u in runs {
                if u.own {
                    let r = u.row as usize - self.lo;
                    buf.extend_from_slice(&self.own[c][r..r + u.len as usize]);
                } else {
                    buf.extend((u.row..u.row + u.len).map(|r| side[self.side_at(r, c)]));
                }
            }
        }
    }

    /// Writes the first `rows` positions of the column-major m-row block `buf` back
    /// (`runs`: the front's index list, cut by [`Rows::runs`]).
    fn scatter(&mut self, runs: &[Run], rows: usize, buf: &[f64], m: usize) {
        for c in 0..self.k {
            for u in runs.iter().take_while(|u| (u.at as usize) < rows) {
                let (at, len) = (u.at as usize, (u.len as usize).min(rows - u.at as usize));
                let src = &buf[c * m + at..c * m + at + len];
                if u.own {
                    let r = u.row as usize - self.lo;
                    self.own[c][r..r + len].copy_from_slice(src);
                    continue;
                }
                for (r, &v) in (u.row..).zip(src) {
                    let i = self.side_at(r, c);
                    self.side_mut()[i] = v;
                }
            }
        }
    }
}

/// A solve task's dense scratch: a front's rows of the right-hand sides, one unpacked
/// diagonal block and the runs of the front's index list.
#[derive(Default)]
pub(crate) struct Scratch {
    rows: Vec<f64>,
    diag: Vec<f64>,
    runs: Vec<Run>,
}

/// Forward step and D of one front: y₁ = L₁₁⁻¹ y₁, y₂ −= L₂₁ y₁, then y₁ = D⁻¹ y₁.
fn forward_front(p: &FrontFactor, x: &mut Rows<'_>, scratch: &mut Scratch) {
    let Scratch { rows: buf, diag, runs } = scratch;
    let (m, ne, k) = (p.m(), p.ne, x.k);
    if ne == 0 {
        return;
    }
    x.runs(&p.index, runs);
    x.gather(runs, m, buf);
    {
        let mut y = MatMut::from_column_major_slice_mut(&mut buf[..], m, k);
        // block by block: y_b = L_bb⁻¹ y_b, then every row below gets −L_·b y_b
        for b in p.blocks() {
            let (j0, w) = (b.j0, b.w);
            let (mut yb, below) = y.as_mut().subrows_mut(j0, m - j0).split_at_row_mut(w);
            let l_bb = b.unpack_diag(diag);
            faer::linalg::triangular_solve::solve_unit_lower_triangular_in_place(l_bb, yb.as_mut(), Par::Seq);
            if m > j0 + w {
                forward_update(b.below, yb.as_ref(), below);
            }
        }
        let mut y1 = y.subrows_mut(0, ne);
        let mut q = 0;
        for piv in p.d.blocks() {
            match piv {
                Pivot::One(d) => {
                    for c in 0..k {
                        let v = &mut y1[(q, c)];
                        *v = if d != 0.0 { *v / d } else { 0.0 };
                    }
                    q += 1;
                }
                Pivot::Two([a, b, d]) => {
                    let det = a * d - b * b;
                    for c in 0..k {
                        let (u, v) = (y1[(q, c)], y1[(q + 1, c)]);
                        y1[(q, c)] = (d * u - b * v) / det;
                        y1[(q + 1, c)] = (a * v - b * u) / det;
                    }
                    q += 2;
                }
            }
        }
    }
    x.scatter(runs, m, buf, m);
}

/// Backward step of one front: y₁ −= L₂₁ᵀ y₂, y₁ = L₁₁⁻ᵀ y₁ (writes its pivot rows only).
fn backward_front(p: &FrontFactor, x: &mut Rows<'_>, scratch: &mut Scratch) {
    let Scratch { rows: buf, diag, runs } = scratch;
    let (m, ne, k) = (p.m(), p.ne, x.k);
    if ne == 0 {
        return;
    }
    x.runs(&p.index, runs);
    x.gather(runs, m, buf);
    {
        let mut y = MatMut::from_column_major_slice_mut(&mut buf[..], m, k);
        // blocks in reverse: the rows below a block are final (later pivots) or given
        let blocks: Vec<_> = p.blocks().collect();
        for b in blocks.iter().rev() {
            let (j0, w) = (b.j0, b.w);
            let (mut yb, below) = y.as_mut().subrows_mut(j0, m - j0).split_at_row_mut(w);
            if m > j0 + w {
                faer::linalg::matmul::matmul(yb.as_mut(), faer::Accum::Add, b.below.transpose(), below.as_ref(), -1.0, Par::Seq);
            }
            let l_bb = b.unpack_diag(diag);
            faer::linalg::triangular_solve::solve_unit_upper_triangular_in_place(l_bb.transpose(), yb.as_mut(), Par::Seq);
        }
    }
    x.scatter(runs, ne, buf, m);
}

/// Forward step of one front on the row-major block `xl` of the rows a rank touches:
/// row r of the permuted system is row `slot[r]` of `xl`.
pub(crate) fn forward_on(p: &FrontFactor, xl: &mut [f64], slot: &[u32], k: usize, buf: &mut Scratch) {
    forward_front(p, &mut Rows { own: Vec::new(), lo: 0, k, side: Side::Acc(xl), slot }, buf);
}

/// Backward step of one front on the block `xl` (see [`forward_on`]).
pub(crate) fn backward_on(p: &FrontFactor, xl: &mut [f64], slot: &[u32], k: usize, buf: &mut Scratch) {
    backward_front(p, &mut Rows { own: Vec::new(), lo: 0, k, side: Side::Acc(xl), slot }, buf);
}

/// Each subtree's own rows of every column of the column-major n × k block `xp`, as
/// disjoint slices (subtrees in row order, then columns).
fn own_slices<'a>(subtrees: &[(usize, usize, usize, usize)], xp: &'a mut [f64], n: usize) -> Vec<Vec<&'a mut [f64]>> {
    let mut out: Vec<Vec<&'a mut [f64]>> = subtrees.iter().map(|_| Vec::new()).collect();
    for col in xp.chunks_exact_mut(n.max(1)) {
        let mut rest = col;
        let mut at = 0;
        for (t, &(_, _, lo, hi)) in subtrees.iter().enumerate() {
            let (_, tail) = rest.split_at_mut(lo - at);
            let (mine, tail) = tail.split_at_mut(hi - lo);
            out[t].push(mine);
            rest = tail;
            at = hi;
        }
    }
    out
}

/// All n rows of every column of the column-major n × k block `xp`.
fn whole(xp: &mut [f64], n: usize) -> Vec<&mut [f64]> {
    xp.chunks_exact_mut(n.max(1)).collect()
}

/// Solves L D Lᵀ x = b in place on the permuted, column-major n × k block `xp`.
pub fn solve_permuted(
    sym: &Symbolic,
    store: &dyn FactorStore,
    split: Option<&SolveSplit>,
    xp: &mut [f64],
    k: usize,
) -> Result<(), FactorError> {
    let n = sym.n;
    let nf = sym.fronts.len();
    if n == 0 || k == 0 {
        return Ok(());
    }
    let mut buf = Scratch::default();
    let Some(sp) = split else {
        // one pass each way in factorization order, the panels streamed in as needed
        let mut x = Rows { own: whole(xp, n), lo: 0, k, side: Side::None, slot: &[] };
        for p in store.stream((0..nf).collect()) {
            forward_front(&*p?, &mut x, &mut buf);
        }
        for p in store.stream((0..nf).rev().collect()) {
            backward_front(&*p?, &mut x, &mut buf);
        }
        return Ok(());
    };
    // forward in the subtrees, each summing what it sends to the top rows it touches in
    // a buffer of its own; the sums are added in subtree order, so that the result does
    // not depend on which thread finished first
    let sums: Vec<Vec<f64>> = own_slices(&sp.subtrees, xp, n)
        .into_par_iter()
        .zip(sp.subtrees.par_iter().zip(&sp.place))
        .zip(&sp.touched)
        .map(|((own, (&(f0, f1, lo, _), place)), touched)| -> Result<Vec<f64>, FactorError> {
            let mut sums = vec![0.0; touched.len() * k];
            let mut buf = Scratch::default();
            let mut x = Rows { own, lo, k, side: Side::Sums(&mut sums, place), slot: &sp.slot };
            for p in store.stream((f0..f1).collect()) {
                forward_front(&*p?, &mut x, &mut buf);
            }
            Ok(sums)
        })
        .collect::<Result<_, _>>()?;
    for (sum, touched) in sums.iter().zip(&sp.touched) {
        for (q, &t) in touched.iter().enumerate() {
            let r = sp.top_rows[t as usize];
            for c in 0..k {
                xp[r + c * n] += sum[q * k + c];
            }
        }
    }
    drop(sums);
    let mut x = Rows { own: whole(xp, n), lo: 0, k, side: Side::None, slot: &[] };
    for p in store.stream(sp.top.clone()) {
        forward_front(&*p?, &mut x, &mut buf);
    }
    for p in store.stream(sp.top.iter().rev().copied().collect()) {
        backward_front(&*p?, &mut x, &mut buf);
    }
    drop(x);
    // backward in the subtrees, reading the final top rows from a (row-major) copy
    let top_vals: Vec<f64> = sp.top_rows.iter().flat_map(|&r| (0..k).map(move |c| r + c * n)).map(|i| xp[i]).collect();
    own_slices(&sp.subtrees, xp, n).into_par_iter().zip(sp.subtrees.par_iter()).try_for_each(|(own, &(f0, f1, lo, _))| {
        let mut buf = Scratch::default();
        let mut x = Rows { own, lo, k, side: Side::Read(&top_vals), slot: &sp.slot };
        for p in store.stream((f0..f1).rev().collect()) {
            backward_front(&*p?, &mut x, &mut buf);
        }
        Ok::<(), FactorError>(())
    })
}
