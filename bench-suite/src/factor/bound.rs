//! The rate an assembly tree allows: every front at faer's best GEMM rate for its shape.

use std::time::Instant;

use faer::{Mat, Par};
use serde_json::{json, Value};

/// faer's dense GEMM rate (GFLOP/s) for n × n matrices with the current thread count.
pub fn gemm_rate(n: usize, reps: usize) -> f64 {
    let a = Mat::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 13) as f64);
    let b = Mat::<f64>::from_fn(n, n, |i, j| ((i + 2 * j) % 11) as f64);
    let mut c = Mat::<f64>::zeros(n, n);
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(2) {
        let t = Instant::now();
        faer::linalg::matmul::matmul(c.as_mut(), faer::Accum::Replace, a.as_ref(), b.as_ref(), 1.0, Par::rayon(0));
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&c);
    2.0 * (n as f64).powi(3) / best / 1e9
}

/// Bucket of a front dimension: exact to 16, then 8 buckets per octave (≤ 12.5 % wide).
pub(super) fn shape_bucket(x: usize) -> usize {
    if x <= 16 {
        return x;
    }
    let shift = x.ilog2() - 3;
    x >> shift << shift
}

/// Best seconds of `f` over at least 5 ms in all and at least two calls, or one call of over
/// 20 ms (at most 200 calls): the 421 k-DOF model's large fronts timed twice took a minute.
pub(super) fn best_seconds(mut f: impl FnMut()) -> f64 {
    let (mut best, mut total, mut calls) = (f64::INFINITY, 0.0, 0);
    while (calls < 2 && total < 20e-3) || (total < 5e-3 && calls < 200) {
        let t = Instant::now();
        f();
        let s = t.elapsed().as_secs_f64();
        best = best.min(s);
        total += s;
        calls += 1;
    }
    best
}

/// faer's best GEMM rate (GFLOP/s) on all threads for C (m × m) += A (m × k) B (k × m): one
/// GEMM on every thread, or one sequential GEMM per thread side by side, whichever is faster.
pub(super) fn shape_gemm_rate(m: usize, k: usize) -> f64 {
    let threads = rayon::current_num_threads().max(1);
    let a = Mat::<f64>::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 13) as f64 * 0.1);
    let b = Mat::<f64>::from_fn(k, m, |i, j| ((i + 2 * j) % 11) as f64 * 0.1);
    let mut cs: Vec<Mat<f64>> = (0..threads).map(|_| Mat::zeros(m, m)).collect();
    let flops = 2.0 * (m * m * k) as f64;
    let one = best_seconds(|| {
        faer::linalg::matmul::matmul(cs[0].as_mut(), faer::Accum::Add, a.as_ref(), b.as_ref(), 1.0, Par::rayon(0))
    });
    let side_by_side = best_seconds(|| {
        use rayon::prelude::*;
        cs.par_iter_mut()
            .for_each(|c| faer::linalg::matmul::matmul(c.as_mut(), faer::Accum::Add, a.as_ref(), b.as_ref(), 1.0, Par::Seq))
    });
    std::hint::black_box(&cs);
    (flops / one).max(threads as f64 * flops / side_by_side) / 1e9
}

/// An upper bound on the numeric phase's rate for this assembly tree on this machine: every
/// front's flops at faer's best GEMM rate for its bounding shape (m rows, k fully summed
/// columns: an m × k by k × m product, shapes bucketed 8 per octave and timed at the
/// bucket's largest m and k), on every thread at once, with assembly, pivoting and copies
/// free. GFLOP/s, the seconds it implies, and the share of the flops in fronts of ≤ 1000 rows.
pub fn shape_bound(sym: &femor_multifrontal::Symbolic) -> Value {
    use std::collections::BTreeMap;
    // bucket → (largest m, largest k, flops)
    let mut buckets: BTreeMap<(usize, usize), (usize, usize, f64)> = BTreeMap::new();
    let (mut total, mut small) = (0.0, 0.0);
    for f in &sym.fronts {
        let (m, k) = (f.ncols() + f.nrows_below(), f.ncols());
        if k == 0 {
            continue;
        }
        let fl = femor_multifrontal::symbolic::front_flops(m, k);
        let e = buckets.entry((shape_bucket(m), shape_bucket(k))).or_insert((0, 0, 0.0));
        (e.0, e.1, e.2) = (e.0.max(m), e.1.max(k), e.2 + fl);
        total += fl;
        if m <= 1000 {
            small += fl;
        }
    }
    let t = Instant::now();
    let seconds: f64 = buckets.values().map(|&(m, k, fl)| fl / (shape_gemm_rate(m, k) * 1e9)).sum();
    json!({"gflops": total / seconds / 1e9, "seconds": seconds, "flops": total, "buckets": buckets.len(),
        "flop_share_fronts_le_1000_rows": small / total, "measured_in_s": t.elapsed().as_secs_f64()})
}
