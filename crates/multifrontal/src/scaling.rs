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
            let f = 2f64.powi(-(r.log2() / 2.0).round() as i32);
            if f != 1.0 {
                done = false;
                *si *= f;
            }
        }
    }
    done
}

/// Scales the stored lower triangle in place: aᵢⱼ ← sᵢ aᵢⱼ sⱼ.
pub fn apply(p: &LowerPattern, s: &[f64], values: &mut [f64]) {
    for c in 0..p.n {
        for k in p.colptr[c]..p.colptr[c + 1] {
            values[k] *= s[c] * s[p.rowidx[k]];
        }
    }
}
