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

/// Rows per task of [`tall_update`]: 8 rows per register tile, a block of every column
/// of X in L2.
const TALL_ROWS: usize = 512;

/// C ← C + X S for column-major X (n × j) and C (n × k), both of leading dimension n, and
/// a small S given row-major (`s[l·k + c]`). Row blocks run in parallel; inside, tiles of
/// 8 rows × 8 columns of C stay in registers while the j columns of X pass (one load per
/// 8 multiply-adds), so X streams from memory once at a tall-and-skinny product's
/// bandwidth. Each entry of C gets the same sum in the same order on every thread count
/// and instruction set.
pub fn tall_update(c: &mut [f64], x: &[f64], n: usize, j: usize, k: usize, s: &[f64]) {
    use rayon::prelude::*;
    assert!(c.len() >= n * k && x.len() >= n * j && s.len() >= j * k, "tall_update: block sizes");
    let cp = SharedRows(c.as_mut_ptr());
    let blocks = n.div_ceil(TALL_ROWS);
    let min_len = if n * j * k < 1 << 18 { blocks.max(1) } else { 1 };
    let level = simd_level();
    (0..blocks).into_par_iter().with_min_len(min_len).for_each(|b| {
        let r0 = b * TALL_ROWS;
        let r1 = (r0 + TALL_ROWS).min(n);
        // SAFETY: the instruction set was detected; rows r0..r1 of C belong to this task
        unsafe {
            match level {
                #[cfg(target_arch = "x86_64")]
                SimdLevel::Avx512 => tall_avx512(cp, x, n, j, k, s, r0, r1),
                #[cfg(target_arch = "x86_64")]
                SimdLevel::Avx2 => tall_avx2(cp, x, n, j, k, s, r0, r1),
                _ => tall_body(cp, x, n, j, k, s, r0, r1),
            }
        }
    });
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tall_avx512(c: SharedRows, x: &[f64], n: usize, j: usize, k: usize, s: &[f64], r0: usize, r1: usize) {
    tall_body(c, x, n, j, k, s, r0, r1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn tall_avx2(c: SharedRows, x: &[f64], n: usize, j: usize, k: usize, s: &[f64], r0: usize, r1: usize) {
    tall_body(c, x, n, j, k, s, r0, r1)
}

/// Rows r0..r1 of [`tall_update`]: 8 × W tiles, then the remaining rows one by one.
/// Safety: the caller owns rows r0..r1 of C.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tall_body(c: SharedRows, x: &[f64], n: usize, j: usize, k: usize, s: &[f64], r0: usize, r1: usize) {
    let mut c0 = 0;
    while c0 < k {
        let w = (k - c0).min(8);
        match w {
            8 => tall_tile::<8>(c, x, n, j, k, s, r0, r1, c0),
            4..=7 => {
                tall_tile::<4>(c, x, n, j, k, s, r0, r1, c0);
                c0 += 4;
                continue;
            }
            _ => tall_tile::<1>(c, x, n, j, k, s, r0, r1, c0),
        }
        c0 += if w == 8 { 8 } else { 1 };
    }
}

/// Columns c0..c0+W of C over rows r0..r1. Safety: as [`tall_body`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tall_tile<const W: usize>(
    c: SharedRows,
    x: &[f64],
    n: usize,
    j: usize,
    k: usize,
    s: &[f64],
    r0: usize,
    r1: usize,
    c0: usize,
) {
    let cbase = c.get();
    let tiles_end = r0 + (r1 - r0) / 8 * 8;
    // X's columns in groups of 8 over the row block (few streams for the prefetchers), the
    // 8 × W tile of C loaded, updated by the group and stored back
    let mut l0 = 0;
    while l0 < j {
        let l1 = (l0 + 8).min(j);
        let mut r = r0;
        while r < tiles_end {
            let mut acc = [[0.0f64; 8]; W];
            for (q, a) in acc.iter_mut().enumerate() {
                a.copy_from_slice(std::slice::from_raw_parts(cbase.add((c0 + q) * n + r), 8));
            }
            for l in l0..l1 {
                let xv: &[f64; 8] = x[l * n + r..l * n + r + 8].try_into().unwrap();
                let sl = &s[l * k + c0..l * k + c0 + W];
                for (a, &sv) in acc.iter_mut().zip(sl) {
                    for i in 0..8 {
                        a[i] += sv * xv[i];
                    }
                }
            }
            for (q, a) in acc.iter().enumerate() {
                std::slice::from_raw_parts_mut(cbase.add((c0 + q) * n + r), 8).copy_from_slice(a);
            }
            r += 8;
        }
        l0 = l1;
    }
    let mut r = tiles_end;
    while r < r1 {
        for q in 0..W {
            let mut a = 0.0;
            for l in 0..j {
                a += s[l * k + c0 + q] * x[l * n + r];
            }
            *cbase.add((c0 + q) * n + r) += a;
        }
        r += 1;
    }
}

/// Rows per task of the transposes.
const TRANSPOSE_ROWS: usize = 1024;

/// The row-major copy `r` (n × k, `r[i·k + c]`) of a column-major block `c` of leading
/// dimension n. Row blocks run in parallel.
pub fn columns_to_rows(c: &[f64], n: usize, k: usize, r: &mut [f64]) {
    use rayon::prelude::*;
    assert!(c.len() >= n * k && r.len() >= n * k, "columns_to_rows: block sizes");
    r[..n * k].par_chunks_mut(TRANSPOSE_ROWS * k.max(1)).enumerate().for_each(|(b, dst)| {
        let r0 = b * TRANSPOSE_ROWS;
        let rows = dst.len() / k.max(1);
        for col in 0..k {
            let src = &c[col * n + r0..col * n + r0 + rows];
            for (i, &v) in src.iter().enumerate() {
                dst[i * k + col] = v;
            }
        }
    });
}

/// The column-major copy `c` (leading dimension n) of a row-major block `r` (n × k).
/// Row blocks run in parallel.
pub fn rows_to_columns(r: &[f64], n: usize, k: usize, c: &mut [f64]) {
    use rayon::prelude::*;
    assert!(c.len() >= n * k && r.len() >= n * k, "rows_to_columns: block sizes");
    let cp = SharedRows(c.as_mut_ptr());
    let blocks = n.div_ceil(TRANSPOSE_ROWS);
    (0..blocks).into_par_iter().for_each(|b| {
        let r0 = b * TRANSPOSE_ROWS;
        let r1 = (r0 + TRANSPOSE_ROWS).min(n);
        for col in 0..k {
            // SAFETY: rows r0..r1 of every column belong to this task; c holds n·k values
            let dst = unsafe { std::slice::from_raw_parts_mut(cp.get().add(col * n + r0), r1 - r0) };
            for (i, d) in dst.iter_mut().enumerate() {
                *d = r[(r0 + i) * k + col];
            }
        }
    });
}

#[cfg(test)]
mod tests {
    /// The two transposes undo each other and put every entry where the layouts say.
    #[test]
    fn transposes_move_every_entry_to_its_place() {
        for (n, k) in [(0, 3), (1, 1), (1023, 4), (2500, 16), (3001, 7)] {
            let c: Vec<f64> = (0..n * k).map(|i| i as f64).collect();
            let mut r = vec![0.0; n * k];
            super::columns_to_rows(&c, n, k, &mut r);
            for i in 0..n {
                for col in 0..k {
                    assert_eq!(r[i * k + col], c[col * n + i], "({n}, {k}) at ({i}, {col})");
                }
            }
            let mut back = vec![0.0; n * k];
            super::rows_to_columns(&r, n, k, &mut back);
            assert_eq!(back, c, "({n}, {k})");
        }
    }

    /// The tiled product against a plain triple loop on shapes that exercise every tile
    /// width and the remainder rows, on one and several threads.
    #[test]
    fn tall_update_equals_the_plain_product() {
        for (n, j, k) in [(1, 1, 1), (7, 3, 2), (1500, 13, 8), (2053, 9, 13), (4100, 120, 5), (999, 0, 3)] {
            let x: Vec<f64> = (0..n * j).map(|i| ((i * 37 % 101) as f64 - 50.0) / 7.0).collect();
            let s: Vec<f64> = (0..j * k).map(|i| ((i * 11 % 23) as f64 - 11.0) / 3.0).collect();
            let c0: Vec<f64> = (0..n * k).map(|i| (i % 5) as f64).collect();
            let mut c = c0.clone();
            super::tall_update(&mut c, &x, n, j, k, &s);
            for col in 0..k {
                for r in 0..n {
                    let want = c0[col * n + r] + (0..j).map(|l| x[l * n + r] * s[l * k + col]).sum::<f64>();
                    let got = c[col * n + r];
                    assert!((got - want).abs() <= 1e-12 * (1.0 + want.abs()), "({n}, {j}, {k}) at ({r}, {col}): {got} vs {want}");
                }
            }
            let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
            let mut c1 = c0.clone();
            one.install(|| super::tall_update(&mut c1, &x, n, j, k, &s));
            assert_eq!(c1, c, "({n}, {j}, {k}): the thread count changed the sums");
        }
    }
}
