//! The dense kernel of a front alone: the partial LDLᵀ of an m × m symmetric frontal matrix
//! with `nfs` fully summed columns, against faer's GEMM in the same process — the part of the
//! numeric phase's distance to the GEMM rate that lies in the front kernel itself.
//!
//! ```text
//! cargo run --release -p femor-multifrontal --example front_ldlt -- [m nfs threads reps block]
//! ```

use faer::{Mat, Par};
use femor_multifrontal::front_ldlt::{factor_front, PivotParams};
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("integer arguments")).collect();
    let m = args.first().copied().unwrap_or(3000);
    let nfs = args.get(1).copied().unwrap_or(m / 2).min(m);
    let threads = args.get(2).copied().unwrap_or(2);
    let reps = args.get(3).copied().unwrap_or(3);
    // panel width; 0: the default by the front's order
    let params = PivotParams { block: args.get(4).copied().unwrap_or(0), ..PivotParams::default() };
    let par = if threads > 1 { Par::rayon(threads) } else { Par::Seq };
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().ok();

    // a diagonally dominant symmetric matrix (1×1 pivots only), deterministic
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut a = vec![0.0; m * m];
    for j in 0..m {
        for i in j..m {
            a[i + j * m] = if i == j { m as f64 } else { next() };
        }
    }
    // flops of the partial factorization, as the analysis counts them
    let flops = femor_multifrontal::symbolic::front_flops(m, nfs);
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let mut f = a.clone();
        let mut perm: Vec<usize> = (0..m).collect();
        let t = Instant::now();
        let res = factor_front(&mut f, m, nfs, &mut perm, &params, par);
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(res.ne, nfs);
    }
    let n = 2000;
    // best of at most three: many repetitions are for small fronts, not for this GEMM
    let gemm = gemm_seconds(n, n, reps.min(3), faer::Accum::Replace, par);
    // the GEMM of the front's own shape, C (m × m) += A (m × nfs) B (nfs × m): the rate a
    // kernel casting all of this front's work as one product could reach
    let shape = gemm_seconds(m, nfs, reps, faer::Accum::Add, par);
    let (rate, peak) = (flops / best * 1e-9, 2.0 * (n as f64).powi(3) / gemm * 1e-9);
    let shape = 2.0 * (m * m * nfs) as f64 / shape * 1e-9;
    println!(
        "m {m} nfs {nfs} threads {threads}: front {best:.3} s, {rate:.1} GFLOP/s; GEMM {peak:.1} GFLOP/s, of the front's shape {shape:.1}; front / GEMM {:.0} %, / shape's GEMM {:.0} %",
        100.0 * rate / peak,
        100.0 * rate / shape
    );
}

/// Best seconds over `reps` calls of faer's GEMM C (m × m) ← A (m × k) B (k × m).
fn gemm_seconds(m: usize, k: usize, reps: usize, accum: faer::Accum, par: Par) -> f64 {
    let (x, y) = (Mat::<f64>::from_fn(m, k, |i, j| (i + j) as f64 * 1e-3), Mat::<f64>::from_fn(k, m, |i, j| (i * j % 7) as f64));
    let mut z = Mat::<f64>::zeros(m, m);
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        faer::linalg::matmul::matmul(z.as_mut(), accum, x.as_ref(), y.as_ref(), 1.0, par);
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}
