//! The predictions from the fronts: factor size, flops, the active memory of a
//! traversal, and sums over subtrees.

use super::types::{front_flops, Front, Prediction, Symbolic};
use crate::panel::trapezoid_entries;

/// Factor size, flops and the active memory of a sequential postorder traversal.
pub(super) fn predict(fronts: &[Front], nsv: usize) -> Prediction {
    let mut p = Prediction { n_fronts: fronts.len(), n_supervariables: nsv, ..Default::default() };
    for f in fronts {
        let (c, r) = (f.ncols(), f.nrows_below());
        let m = c + r;
        p.factor_entries += trapezoid_entries(m, c);
        p.flops += front_flops(m, c);
        p.factor_bytes += crate::panel::panel_bytes(m, c);
        p.max_front = p.max_front.max(m);
    }
    p.peak_active_bytes = active_peak(fronts);
    p
}

/// Bytes of the dense frontal matrix of a front of order m, as the numeric phase holds it.
pub(crate) fn front_bytes(m: usize) -> u64 {
    (8 * m * m) as u64
}

/// Bytes of the contribution block of r rows a front leaves (packed lower triangle).
pub(crate) fn cb_bytes(r: usize) -> u64 {
    (4 * r * (r + 1)) as u64
}

/// The first front of each front's subtree: in postorder a subtree is `first[s]..=s`.
pub(crate) fn subtree_first(fronts: &[Front]) -> Vec<usize> {
    let mut first: Vec<usize> = (0..fronts.len()).collect();
    for s in 0..fronts.len() {
        if let Some(p) = fronts[s].parent {
            first[p] = first[p].min(first[s]);
        }
    }
    first
}

/// The peak bytes of frontal matrices plus contribution blocks in a sequential traversal of
/// postordered fronts (a whole forest, or one subtree: its descendants precede it
/// contiguously), as the numeric phase holds them: a front beside its children's blocks,
/// then beside its own block while that is copied out.
pub(crate) fn active_peak(fronts: &[Front]) -> u64 {
    let mut stack: Vec<u64> = Vec::new(); // CB bytes on the stack
    let (mut on_stack, mut peak) = (0u64, 0u64);
    for f in fronts {
        let (c, r) = (f.ncols(), f.nrows_below());
        let front = front_bytes(c + r);
        peak = peak.max(on_stack + front);
        for _ in &f.children {
            on_stack -= stack.pop().unwrap_or(0);
        }
        let cb = if f.parent.is_some() { cb_bytes(r) } else { 0 };
        peak = peak.max(on_stack + front + cb);
        if f.parent.is_some() {
            stack.push(cb);
            on_stack += cb;
        }
    }
    peak
}

/// Sums of a per-front quantity over each front's subtree (the front and all its
/// descendants; fronts are in postorder).
pub(crate) fn subtree_sums(sym: &Symbolic, own: impl Fn(&Front) -> f64) -> Vec<f64> {
    let mut w = vec![0.0; sym.fronts.len()];
    for (s, f) in sym.fronts.iter().enumerate() {
        w[s] += own(f);
        if let Some(p) = f.parent {
            let v = w[s];
            w[p] += v;
        }
    }
    w
}

/// Subtree flops: the front's own elimination plus all its descendants'.
pub(crate) fn subtree_flops(sym: &Symbolic) -> Vec<f64> {
    subtree_sums(sym, |f| front_flops(f.ncols() + f.rows.len(), f.ncols()))
}
