//! Small inner kernels shared by the sparse products and the smoothers, and the choice of
//! the instruction set they run with.
//!
//! ```
//! use femor_distmat::kernels::accumulate_rows;
//! // rows 0 and 2 of a 3 × 2 row-major block, weighted 2 and −1
//! let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
//! assert_eq!(accumulate_rows::<2>(&[0, 2], &[2.0, -1.0], &x, 2, 0, 0), [-3.0, -2.0]);
//! ```
//!
//! The kernels are plain loops over fixed-width accumulators (kept in registers);
//! callers compile them once per instruction set with `#[target_feature]` and pick the
//! widest the processor has at run time ([`simd_level`]), so one binary runs everywhere
//! and uses AVX-512 where it exists. Additions happen in the same order on every path:
//! the results are bitwise the same.

/// The widest vector instruction set available.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimdLevel {
    Avx512,
    Avx2,
    Baseline,
}

/// What this processor offers (cached by the standard library's detection).
#[inline]
pub fn simd_level() -> SimdLevel {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return SimdLevel::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            return SimdLevel::Avx2;
        }
    }
    SimdLevel::Baseline
}

/// Raw pointer that rayon tasks may share when each writes disjoint rows of one buffer.
#[derive(Clone, Copy)]
pub struct SharedRows(pub *mut f64);
unsafe impl Send for SharedRows {}
unsafe impl Sync for SharedRows {}

impl SharedRows {
    /// Through a method, so closures capture the whole (Sync) wrapper, not the raw field.
    #[inline]
    pub fn get(self) -> *mut f64 {
        self.0
    }
}

/// The accumulator width for the `rem` columns still to do: 16, 8, 4 or 1.
#[inline]
pub fn block_width(rem: usize) -> usize {
    match rem {
        16.. => 16,
        8.. => 8,
        4.. => 4,
        _ => 1,
    }
}

/// Σₑ `vals[e] · x[(cols[e] − shift)·k + c0 .. + W]`: W columns of a weighted sum of rows of
/// a row-major block with k columns. Even and odd entries go to separate accumulators
/// (summed at the end), so two chains of dependent additions run at once.
#[inline(always)]
pub fn accumulate_rows<const W: usize>(cols: &[u32], vals: &[f64], x: &[f64], k: usize, c0: usize, shift: usize) -> [f64; W] {
    let mut even = [0.0f64; W];
    let mut odd = [0.0f64; W];
    let row = |j: u32| -> &[f64; W] {
        let base = (j as usize - shift) * k + c0;
        x[base..base + W].try_into().unwrap()
    };
    let pairs = cols.len() / 2;
    for p in 0..pairs {
        let (j0, j1) = (cols[2 * p], cols[2 * p + 1]);
        let (v0, v1) = (vals[2 * p], vals[2 * p + 1]);
        let (x0, x1) = (row(j0), row(j1));
        for q in 0..W {
            even[q] += v0 * x0[q];
            odd[q] += v1 * x1[q];
        }
    }
    if cols.len() % 2 == 1 {
        let j = cols[cols.len() - 1];
        let v = vals[cols.len() - 1];
        let xr = row(j);
        for q in 0..W {
            even[q] += v * xr[q];
        }
    }
    for q in 0..W {
        even[q] += odd[q];
    }
    even
}
