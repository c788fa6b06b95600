//! Suite `spmm`: SpMM effective bandwidth on a 3D elasticity matrix against a STREAM
//! triad measured in the same run, on 1 rank × 2 threads and 2 ranks × 1 thread.

use std::time::Instant;

use anyhow::Result;
use femor_distmat::{Comm, DistMultiVec, ReduceOp, SpmmWorkspace};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use rayon::prelude::*;
use serde_json::{json, Value};

use super::{run_worker, Layout};
use crate::util::median_spread;

const KS: [usize; 3] = [1, 8, 24];

/// STREAM triad a = b + s·c over `n` doubles per rank, all ranks at once; returns the
/// aggregate bytes/s of the best of `reps` (STREAM's convention, 3 × 8 bytes per entry).
fn triad(comm: &Comm, n: usize, reps: usize) -> f64 {
    let b = vec![1.0f64; n];
    let c = vec![2.0f64; n];
    let mut a = vec![0.0f64; n];
    let mut best = 0.0f64;
    for _ in 0..reps.max(3) {
        comm.barrier();
        let t = Instant::now();
        a.par_chunks_mut(1 << 16).zip(b.par_chunks(1 << 16)).zip(c.par_chunks(1 << 16)).for_each(|((a, b), c)| {
            for i in 0..a.len() {
                a[i] = b[i] + 3.0 * c[i];
            }
        });
        let dt = comm.allreduce(t.elapsed().as_secs_f64(), ReduceOp::Max);
        best = best.max(24.0 * n as f64 * comm.size() as f64 / dt);
    }
    std::hint::black_box(&a);
    best
}

pub fn worker(comm: &Comm, dofs: usize, reps: usize) -> Result<Value> {
    let model = generate(comm, &GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, dofs))?;
    let k = &model.k;
    let n = k.nrows();
    let nnz = k.global_nnz(comm);
    // 3 × 512 MiB per rank: larger than the last-level cache, so this is memory bandwidth
    let bw = triad(comm, 1 << 26, reps);
    let mut per_k = Vec::new();
    for &kk in &KS {
        let x = DistMultiVec::from_fn(comm, k.row_map().clone(), kk, |i, c| ((i + 7 * c) % 23) as f64 - 11.0);
        let mut y = DistMultiVec::zeros(comm, k.row_map().clone(), kk);
        let mut ws = SpmmWorkspace::default();
        k.spmm_with(comm, &x, &mut y, &mut ws)?;
        // enough products per repetition for ≥ ~0.2 s
        let iters = (2e8 / (nnz as f64 * kk as f64)).ceil().max(3.0) as usize;
        let mut times = Vec::new();
        for _ in 0..reps {
            comm.barrier();
            let t = Instant::now();
            for _ in 0..iters {
                k.spmm_with(comm, &x, &mut y, &mut ws)?;
            }
            times.push(comm.allreduce(t.elapsed().as_secs_f64(), ReduceOp::Max) / iters as f64);
        }
        let (med, lo, hi) = median_spread(&times);
        // streamed once: values (8 B) and column indices (4 B) per entry, two row
        // pointers per row, x read and y written once per column
        let bytes = 12.0 * nnz as f64 + 16.0 * n as f64 + 16.0 * (n * kk) as f64;
        per_k.push(json!({"k": kk, "time_s": med, "time_min_s": lo, "time_max_s": hi, "bytes": bytes,
            "bandwidth_bytes_per_s": bytes / med, "fraction_of_triad": bytes / med / bw,
            "gflops": 2.0 * nnz as f64 * kk as f64 / med / 1e9}));
    }
    Ok(json!({"ranks": comm.size(), "threads": rayon::current_num_threads(), "n": n, "nnz": nnz,
        "triad_bytes_per_s": bw, "spmm": per_k, "peak_rss_bytes": crate::util::peak_rss_per_rank(comm)}))
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    // ≥ 10 M nonzeros, and a matrix larger than the last-level cache (480 MiB on the
    // machines here), so that memory is what is measured: ~600 k DOF, ~45 M nonzeros
    let dofs = if quick { 20_000 } else { 600_000 };
    let layouts = [Layout { ranks: 1, threads: 2 }, Layout { ranks: 2, threads: 1 }];
    let extra = vec!["--dofs".to_string(), dofs.to_string(), "--reps".into(), reps.to_string()];
    let mut runs = Vec::new();
    let mut md = String::new();
    for l in layouts {
        eprintln!("  spmm: {} …", l.label());
        let v = run_worker(l, "spmm", &extra)?;
        runs.push(json!({"layout": l.label(), "result": v}));
    }
    let first = &runs[0]["result"];
    md.push_str(&format!(
        "SpMM Y = K·X on a generated tet10 crankshaft, n = {}, {} stored nonzeros (both triangles). Effective bandwidth counts the matrix (12 B per entry, 16 B per row) and X, Y once; the STREAM triad (a = b + s·c, 2^26 doubles per array and rank, larger than the last-level cache of {} ) runs in the same process.\n\n",
        first["n"], first["nnz"], super::llc_size()
    ));
    md.push_str("| layout | k | time per product (s) | spread | GB/s | triad GB/s | fraction of triad | GFLOP/s |\n|---|---:|---:|---|---:|---:|---:|---:|\n");
    for r in &runs {
        let res = &r["result"];
        for s in res["spmm"].as_array().unwrap() {
            md.push_str(&format!(
                "| {} | {} | {:.4e} | {:.3e}–{:.3e} | {:.2} | {:.2} | {:.0} % | {:.2} |\n",
                r["layout"].as_str().unwrap(),
                s["k"],
                s["time_s"].as_f64().unwrap(),
                s["time_min_s"].as_f64().unwrap(),
                s["time_max_s"].as_f64().unwrap(),
                s["bandwidth_bytes_per_s"].as_f64().unwrap() / 1e9,
                res["triad_bytes_per_s"].as_f64().unwrap() / 1e9,
                100.0 * s["fraction_of_triad"].as_f64().unwrap(),
                s["gflops"].as_f64().unwrap()
            ));
        }
    }
    let rss: Vec<String> = runs
        .iter()
        .map(|r| {
            format!(
                "{}: {}",
                r["layout"].as_str().unwrap(),
                r["result"]["peak_rss_bytes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|b| crate::util::fmt_bytes(b.as_u64().unwrap()))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
        .collect();
    md.push_str(&format!("\nPeak RSS per rank — {}.\n", rss.join("; ")));
    Ok((json!({"dofs_target": dofs, "runs": runs}), md))
}
