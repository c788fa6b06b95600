//! The forward solve's update y₂ −= L₂₁ y₁ of one panel block, with L₂₁ streamed from
//! memory once.
//!
//! Why not faer's GEMM: the solve does 2k flops per entry of L (k right-hand sides, e.g.
//! 24), so it is bound by how fast L arrives. L₂₁ is a tall column-major block of up to 64
//! columns; a GEMM kernel reading it unpacked walks 64 columns at once, more streams than
//! the hardware prefetcher follows. This kernel takes 8 rows of every column at a time,
//! keeps 8 × 6 sums in registers per group of 6 right-hand sides, and prefetches the rows
//! 32 ahead in every column itself, so L arrives at a rate closer to the memory's (the
//! comparison: docs/performance-notes.md; `femor bench factor` times the solves). The
//! backward update y₁ −= L₂₁ᵀ y₂ reads each column of L₂₁ as one stream already, and
//! faer's GEMM is as fast there as a kernel of ours.
//!
//! Each entry of y₂ is summed over the columns in order, the same whatever the thread
//! count. Without AVX2 and FMA the update is faer's GEMM.

use faer::{MatMut, MatRef, Par};

/// y₂ −= l · y₁ (l: r × w, y₁: w × k, y₂: r × k).
pub fn forward_update(l: MatRef<'_, f64>, y1: MatRef<'_, f64>, mut y2: MatMut<'_, f64>) {
    let (r, w, k) = (l.nrows(), l.ncols(), y1.ncols());
    assert!(
        y1.nrows() == w && y2.nrows() == r && y2.ncols() == k,
        "forward_update: shapes {r}×{w}, {}×{k}, {}×{}",
        y1.nrows(),
        y2.nrows(),
        y2.ncols()
    );
    if r == 0 || w == 0 || k == 0 {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        // column-major with unit row stride (a single column's stride is never used)
        let dense = |rs: isize, cs: isize, rows: usize, cols: usize| rs == 1 && (cols <= 1 || (cs >= 0 && cs as usize >= rows));
        if dense(l.row_stride(), l.col_stride(), r, w)
            && dense(y1.row_stride(), y1.col_stride(), w, k)
            && dense(y2.row_stride(), y2.col_stride(), r, k)
            && std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
        {
            let o = avx::Operands {
                l: l.as_ptr(),
                ls: l.col_stride() as usize,
                y1: y1.as_ptr(),
                y1s: y1.col_stride() as usize,
                y2: y2.as_ptr_mut(),
                y2s: y2.col_stride() as usize,
                r,
                w,
                k,
            };
            // SAFETY: the features were detected; every access is inside the three views
            // (row stride 1, column strides ≥ the row counts), and y₂ is a view of its own
            // (a MatMut), so it overlaps neither l nor y₁.
            unsafe { avx::update(o) };
            return;
        }
    }
    faer::linalg::matmul::matmul(y2.as_mut(), faer::Accum::Add, l, y1, -1.0, Par::Seq);
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;

    /// Rows ahead that each column's prefetch reaches (measured best at 32–64).
    const AHEAD: usize = 32;

    /// The operands as raw column-major storage: L (r × w, column stride `ls`), y₁
    /// (w × k, `y1s`) and y₂ (r × k, `y2s`).
    #[derive(Clone, Copy)]
    pub(super) struct Operands {
        pub l: *const f64,
        pub ls: usize,
        pub y1: *const f64,
        pub y1s: usize,
        pub y2: *mut f64,
        pub y2s: usize,
        pub r: usize,
        pub w: usize,
        pub k: usize,
    }

    /// y₂ −= L y₁.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn update(o: Operands) {
        let strips = o.r / 8;
        for s in 0..strips {
            let r0 = 8 * s;
            if r0 + AHEAD + 8 <= o.r {
                for j in 0..o.w {
                    _mm_prefetch::<_MM_HINT_T0>(o.l.add(j * o.ls + r0 + AHEAD).cast());
                }
            }
            each_group::<2>(o, r0);
        }
        let mut r0 = 8 * strips;
        if r0 + 4 <= o.r {
            each_group::<1>(o, r0);
            r0 += 4;
        }
        for i in r0..o.r {
            for c in 0..o.k {
                let mut sum = 0.0;
                for j in 0..o.w {
                    sum += *o.l.add(j * o.ls + i) * *o.y1.add(c * o.y1s + j);
                }
                *o.y2.add(c * o.y2s + i) -= sum;
            }
        }
    }

    /// The rows r0..r0 + 4V of y₂, in groups of (at most) 6 right-hand sides.
    #[inline(always)]
    unsafe fn each_group<const V: usize>(o: Operands, r0: usize) {
        let mut c0 = 0;
        while c0 < o.k {
            let nc = (o.k - c0).min(6);
            match nc {
                6 => rows_by::<V, 6>(o, r0, c0),
                5 => rows_by::<V, 5>(o, r0, c0),
                4 => rows_by::<V, 4>(o, r0, c0),
                3 => rows_by::<V, 3>(o, r0, c0),
                2 => rows_by::<V, 2>(o, r0, c0),
                _ => rows_by::<V, 1>(o, r0, c0),
            }
            c0 += nc;
        }
    }

    /// y₂[r0..r0 + 4V, c0..c0 + C] −= L[r0..r0 + 4V, :] · y₁[:, c0..c0 + C], the sums in
    /// V × C registers.
    #[inline(always)]
    unsafe fn rows_by<const V: usize, const C: usize>(o: Operands, r0: usize, c0: usize) {
        let mut acc = [[_mm256_setzero_pd(); C]; V];
        for j in 0..o.w {
            let p = o.l.add(j * o.ls + r0);
            let mut x = [_mm256_setzero_pd(); V];
            for v in 0..V {
                x[v] = _mm256_loadu_pd(p.add(4 * v));
            }
            for c in 0..C {
                let b = _mm256_broadcast_sd(&*o.y1.add((c0 + c) * o.y1s + j));
                for v in 0..V {
                    acc[v][c] = _mm256_fmadd_pd(x[v], b, acc[v][c]);
                }
            }
        }
        for c in 0..C {
            let q = o.y2.add((c0 + c) * o.y2s + r0);
            for v in 0..V {
                _mm256_storeu_pd(q.add(4 * v), _mm256_sub_pd(_mm256_loadu_pd(q.add(4 * v)), acc[v][c]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the module docs describe, run.
    #[test]
    fn the_module_example_runs() {
        use faer::Mat;
        let l = Mat::from_fn(37, 5, |i, j| (i + 2 * j) as f64);
        let y1 = Mat::from_fn(5, 3, |i, j| (i * j) as f64 - 1.0);
        let mut y2 = Mat::<f64>::zeros(37, 3);
        forward_update(l.as_ref(), y1.as_ref(), y2.as_mut());
        assert_eq!(y2[(4, 2)], -(0..5).map(|j| (4 + 2 * j) as f64 * (2 * j) as f64 - (4 + 2 * j) as f64).sum::<f64>());
    }
    use faer::Mat;

    /// The kernel against faer's GEMM on every remainder of rows (0..8 past the strips)
    /// and right-hand sides (groups of 6), on a strided y₂ view.
    #[test]
    fn forward_update_equals_the_gemm() {
        for r in [0usize, 1, 3, 4, 7, 8, 12, 45, 77] {
            for w in [1usize, 5, 64] {
                for k in [1usize, 5, 6, 7, 13, 24] {
                    let l = Mat::from_fn(r, w, |i, j| ((i * 31 + j * 17) % 23) as f64 / 7.0 - 1.5);
                    let y1 = Mat::from_fn(w, k, |i, j| ((i * 13 + j * 7) % 19) as f64 / 5.0 - 1.0);
                    let start = Mat::from_fn(r + 3, k, |i, j| ((i + 3 * j) % 11) as f64);
                    let mut ours = start.clone();
                    let mut gemm = start.clone();
                    forward_update(l.as_ref(), y1.as_ref(), ours.as_mut().subrows_mut(2, r));
                    faer::linalg::matmul::matmul(
                        gemm.as_mut().subrows_mut(2, r),
                        faer::Accum::Add,
                        l.as_ref(),
                        y1.as_ref(),
                        -1.0,
                        Par::Seq,
                    );
                    let scale = 1.0 + start.norm_max() + w as f64 * 6.0;
                    let err = (&ours - &gemm).norm_max();
                    assert!(err <= 1e-13 * scale, "r {r} w {w} k {k}: {err}");
                    // rows outside the view untouched
                    for c in 0..k {
                        for i in [0, 1, r + 2] {
                            assert_eq!(ours[(i, c)], start[(i, c)], "r {r} w {w} k {k}: row {i} touched");
                        }
                    }
                }
            }
        }
    }
}
