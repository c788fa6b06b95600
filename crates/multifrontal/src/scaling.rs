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
/// integer power took ≈ 30 ns a row, 2 ms of the 33 k model's factorization).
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

#[cfg(test)]
mod tests {
    use super::*;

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
