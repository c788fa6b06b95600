//! Symmetric equilibration: S = diag(s) with every row of S A S having its largest entry
//! near 1 (Ruiz's iteration, rounded to powers of two so that scaling is exact).
//!
//! ```
//! use femor_multifrontal::scaling::{apply, equilibrate};
//! use femor_multifrontal::symbolic::LowerPattern;
//! // [[4e6, 1e3], [1e3, 1]] stored as its lower triangle by columns
//! let p = LowerPattern { n: 2, colptr: vec![0, 2, 3], rowidx: vec![0, 1, 1] };
//! let mut v = vec![4e6, 1e3, 1.0];
//! let s = equilibrate(&p, &v);
//! apply(&p, &s, &mut v);
//! assert!(v.iter().all(|x| x.abs() <= 2.0) && v[0] >= 0.5);
//! ```
//!
//! Why: a pivot test relative to max|aᵢⱼ| of the whole matrix cannot tell a DOF of a
//! material 1e9 times softer, or of a 1e3-thin element, from a null pivot; after
//! equilibration every DOF is measured against its own row. Sylvester's law keeps the
//! inertia, and A⁻¹ = S (S A S)⁻¹ S.

use crate::numeric::Par;
use femor_distmat::{Comm, DistCsr};
use rayon::prelude::*;

use crate::isa::multiversion;
use crate::symbolic::LowerPattern;

/// Ruiz passes at most (each halves the log-distance of every row maximum from 1).
pub(crate) const MAX_PASSES: usize = 20;

/// The scaling s (one entry per row, powers of two) of the symmetric matrix whose lower
/// triangle `values` are stored in `p`. Rows without entries keep s = 1.
pub fn equilibrate(p: &LowerPattern, values: &[f64]) -> Vec<f64> {
    let n = p.n;
    let mut s = vec![1.0f64; n];
    let mut rmax = vec![0.0f64; n];
    for _ in 0..MAX_PASSES {
        rmax.iter_mut().for_each(|r| *r = 0.0);
        for c in 0..n {
            for k in p.colptr[c]..p.colptr[c + 1] {
                let r = p.rowidx[k];
                let w = values[k].abs() * s[c] * s[r];
                rmax[c] = rmax[c].max(w);
                rmax[r] = rmax[r].max(w);
            }
        }
        if ruiz_step(&mut s, &rmax) {
            break;
        }
    }
    s
}

/// One pass of Ruiz's iteration: sᵢ ← sᵢ / √(row max), rounded to a power of two so that
/// the scaled values are exact. True when no entry changed (converged).
pub(crate) fn ruiz_step(s: &mut [f64], rmax: &[f64]) -> bool {
    let mut done = true;
    for (si, &r) in s.iter_mut().zip(rmax) {
        if r > 0.0 && r.is_finite() {
            let q = half_log2_rounded(r);
            if q != 0 {
                done = false;
                *si *= pow2(-q);
            }
        }
    }
    done
}

/// round(log₂(r) / 2), halves away from zero, for a positive finite r: from r's binary
/// exponent e and whether r is a power of two, exactly (a library log₂, a rounding and an
/// integer power cost a visible part of a small model's factorization:
/// docs/performance-notes.md).
fn half_log2_rounded(r: f64) -> i32 {
    if r < f64::MIN_POSITIVE {
        // subnormal: no exponent field to read
        return (r.log2() / 2.0).round() as i32;
    }
    let bits = r.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i32 - 1023;
    let power_of_two = bits & ((1u64 << 52) - 1) == 0;
    // log₂ r ∈ [e, e + 1): an even e rounds down to e / 2; an odd one is a half at r = 2^e,
    // which rounds away from zero, and above it rounds up
    if e % 2 == 0 {
        e / 2
    } else if e > 0 || !power_of_two {
        (e + 1) / 2
    } else {
        (e - 1) / 2
    }
}

/// 2^q, exactly.
fn pow2(q: i32) -> f64 {
    if (-1022..=1023).contains(&q) {
        f64::from_bits(((q + 1023) as u64) << 52)
    } else {
        2f64.powi(q)
    }
}

/// Scales the stored lower triangle in place: aᵢⱼ ← sᵢ aᵢⱼ sⱼ.
pub fn apply(p: &LowerPattern, s: &[f64], values: &mut [f64]) {
    for c in 0..p.n {
        for k in p.colptr[c]..p.colptr[c + 1] {
            values[k] *= s[c] * s[p.rowidx[k]];
        }
    }
}

/// Largest |aᵢⱼ s_i s_j| by Ruiz's iteration on the distributed rows (the same passes and
/// powers of two as [`equilibrate`] on a bare lower pattern): the scaling
/// of this rank's rows, on one rank and on several, with the largest scaled magnitude of
/// this rank's rows on the way. `par`: [`Par::Rayon`] runs the passes on the threads of the
/// current rayon pool. Collective.
///
/// A holds both triangles, so each row's maximum is a gather over that row alone: no
/// column maxima to scatter and send back to their owners, and rows independent on every
/// thread. A scatter over the upper triangle (each entry also raising its column's
/// maximum) is bound by that read-modify-write chain and does not gain from more threads
/// (docs/performance-notes.md).
pub fn distributed_equilibration(comm: &Comm, a: &DistCsr, par: Par) -> Equilibration {
    let nl = a.local_nrows();
    debug_assert_eq!(a.n_owned_cols(), nl, "a square matrix distributed like its rows");
    // every scaled entry is in its row's maximum, so with s unchanged the largest row
    // maximum is the largest scaled magnitude
    let largest = |rmax: &[f64]| rmax.iter().fold(0.0f64, |m, &v| m.max(v));
    let mut s = vec![1.0f64; nl];
    for _ in 0..MAX_PASSES {
        let rmax = scaled_row_maxima(comm, a, &s, par);
        let local_max = largest(&rmax);
        let done = ruiz_step(&mut s, &rmax);
        if comm.all_ok(done) {
            return Equilibration { scale: s, local_max };
        }
    }
    let local_max = largest(&scaled_row_maxima(comm, a, &s, par));
    Equilibration { scale: s, local_max }
}

/// max_j |aᵢⱼ| s_i s_j of each local row i (s: this rank's rows; the ghost columns' s
/// imported). Collective.
fn scaled_row_maxima(comm: &Comm, a: &DistCsr, s: &[f64], par: Par) -> Vec<f64> {
    let (indptr, cols, vals) = (a.indptr(), a.local_cols(), a.values());
    // the owned columns' s, then the ghosts' (a local column index reads it directly)
    let mut sx = s.to_vec();
    sx.extend(a.import_plan().import(comm, s));
    let mut out = vec![0.0; s.len()];
    let rows = RowsOf { indptr, cols, vals, s, sx: &sx };
    if par != Par::Seq {
        out.par_chunks_mut(ROW_MAXIMA_CHUNK).enumerate().for_each(|(c, out)| row_maxima(rows, c * ROW_MAXIMA_CHUNK, out));
    } else {
        row_maxima(rows, 0, &mut out);
    }
    out
}

/// Rows per task of the equilibration's maxima.
const ROW_MAXIMA_CHUNK: usize = 256;

/// A's local rows in CSR form with a scaling: s of the rows, sx of every local column.
#[derive(Clone, Copy)]
struct RowsOf<'a> {
    indptr: &'a [usize],
    cols: &'a [u32],
    vals: &'a [f64],
    s: &'a [f64],
    sx: &'a [f64],
}

multiversion! {
    /// max_j |aᵢⱼ| s_i s_j of the rows first.. into `out`, one row per entry. Compiled
    /// for each level of `isa`: the gathers of s_j and the maxima take most of a
    /// factorization's equilibration.
    fn row_maxima / row_maxima_at(a: RowsOf<'_>, first: usize, out: &mut [f64]) {
        for (t, o) in out.iter_mut().enumerate() {
            let i = first + t;
            let si = a.s[i];
            let (c, v) = (&a.cols[a.indptr[i]..a.indptr[i + 1]], &a.vals[a.indptr[i]..a.indptr[i + 1]]);
            // four maxima side by side: one chain of maxima waits for each compare; a NaN
            // is passed over, as by `f64::max` (its compare is false), in one instruction
            let up = |m: f64, w: f64| if w > m { w } else { m };
            let mut acc = [0.0f64; 4];
            let (c4, v4) = (c.chunks_exact(4), v.chunks_exact(4));
            let (ct, vt) = (c4.remainder(), v4.remainder());
            for (c, v) in c4.zip(v4) {
                for l in 0..4 {
                    acc[l] = up(acc[l], v[l].abs() * si * a.sx[c[l] as usize]);
                }
            }
            for (&c, &v) in ct.iter().zip(vt) {
                acc[0] = up(acc[0], v.abs() * si * a.sx[c as usize]);
            }
            *o = up(up(acc[0], acc[1]), up(acc[2], acc[3]));
        }
    }
}

/// A symmetric scaling and the largest magnitude it leaves on this rank.
#[derive(Clone, Debug, PartialEq)]
pub struct Equilibration {
    /// s, one entry per local row (powers of two)
    pub scale: Vec<f64>,
    /// max |s_i aᵢⱼ s_j| over this rank's entries on and right of the diagonal
    pub local_max: f64,
}

/// max |s_i aᵢⱼ s_j| over this rank's entries on and right of the diagonal (`ghost_scale`:
/// s of the ghost columns; `s` empty: max |aᵢⱼ|).
pub(crate) fn scaled_upper_max(a: &DistCsr, s: &[f64], ghost_scale: &[f64]) -> f64 {
    let n_own = a.n_owned_cols();
    let (cols, vals) = (a.local_cols(), a.values());
    (0..a.local_nrows())
        .into_par_iter()
        .map(|i| {
            let (own, ghost) = a.upper_ranges(i);
            own.chain(ghost)
                .map(|k| {
                    let l = cols[k] as usize;
                    let v = vals[k].abs();
                    if s.is_empty() {
                        v
                    } else {
                        v * s[i] * if l < n_own { s[l] } else { ghost_scale[l - n_own] }
                    }
                })
                .fold(0.0f64, f64::max)
        })
        .reduce(|| 0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_row_maxima_are_the_same_on_every_level() {
        use crate::isa::{levels, Level};
        // rows of 0–37 entries (every tail length of the four lanes), a NaN in one
        let n = 300;
        let mut indptr = vec![0usize];
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        for i in 0..n {
            for t in 0..i % 38 {
                cols.push(((i * 31 + t * 17) % n) as u32);
                vals.push(if i == 77 && t == 5 { f64::NAN } else { ((i * 7 + t * 13) % 29) as f64 - 14.5 });
            }
            indptr.push(cols.len());
        }
        let s: Vec<f64> = (0..n).map(|i| 2f64.powi((i % 9) as i32 - 4)).collect();
        let rows = RowsOf { indptr: &indptr, cols: &cols, vals: &vals, s: &s, sx: &s };
        let mut base = vec![0.0; n];
        row_maxima_at(Level::Base, rows, 0, &mut base);
        let want =
            |i: usize| (indptr[i]..indptr[i + 1]).map(|k| vals[k].abs() * s[i] * s[cols[k] as usize]).fold(0.0f64, f64::max);
        assert!((0..n).all(|i| base[i] == want(i)), "baseline against the plain fold");
        for l in levels() {
            let mut out = vec![0.0; n - 10];
            row_maxima_at(l, rows, 10, &mut out);
            assert!(out.iter().zip(&base[10..]).all(|(a, b)| a.to_bits() == b.to_bits()), "{l:?}");
        }
    }

    /// The exponent arithmetic equals the library's log₂ and rounding wherever that log₂ is
    /// exact (powers of two and their neighbourhoods far from them), halves included.
    #[test]
    fn half_log2_from_the_exponent_equals_the_rounded_logarithm() {
        let want = |r: f64| (r.log2() / 2.0).round() as i32;
        for e in -1074..=1023 {
            // 2^e exactly, subnormals included
            let p = if e < -1022 { f64::from_bits(1u64 << (e + 1074)) } else { f64::from_bits(((e + 1023) as u64) << 52) };
            assert_eq!(half_log2_rounded(p), want(p), "2^{e}");
            for f in [1.1, 1.414, 1.415, 1.5, 1.9] {
                let r = p * f;
                if r.is_finite() && r > 0.0 {
                    assert_eq!(half_log2_rounded(r), want(r), "{f} · 2^{e}");
                }
            }
        }
        for q in [-1074, -1060, -1023, -1022, -3, 0, 5, 1023] {
            assert_eq!(pow2(q), 2f64.powi(q), "2^{q}");
        }
    }
}
