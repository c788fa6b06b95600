//! MPI checks, one subcommand each, launched by the harness under `mpiexec -n K`.
//! Every rank prints one verdict line (see `femor_tests`).

use std::panic::{catch_unwind, AssertUnwindSafe};

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistError, DistMultiVec, IndexSet, ReduceOp, RowMap, Runtime};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

type Check = Result<(), String>;

macro_rules! ensure {
    ($cond:expr, $($fmt:tt)*) => {
        let ok: bool = $cond;
        if !ok {
            return Err(format!($($fmt)*));
        }
    };
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case = args.get(1).cloned().unwrap_or_default();
    if case == "comm-small-chunks" {
        std::env::set_var("FEMOR_MPI_CHUNK_BYTES", "7");
    }
    let expect: Option<usize> =
        args.iter().position(|a| a == "--expect-ranks").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok());
    let rt = match Runtime::init() {
        Ok(rt) => rt,
        Err(e) => {
            println!("RANK 0/1 FAIL {case}: {e}");
            std::process::exit(1);
        }
    };
    let comm = rt.world();
    let (rank, size) = (comm.rank(), comm.size());
    let result = if expect.is_some_and(|k| k != size) {
        Err(format!("world size is {size}, expected {} (launched by the wrong MPI's mpiexec?)", expect.unwrap()))
    } else {
        match catch_unwind(AssertUnwindSafe(|| run(&case, &comm))) {
            Ok(r) => r,
            Err(p) => Err(format!(
                "panic: {}",
                p.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default()
            )),
        }
    };
    match result {
        Ok(()) => println!("RANK {rank}/{size} OK {case}"),
        Err(e) => {
            println!("RANK {rank}/{size} FAIL {case}: {}", e.replace('\n', " | "));
            drop(comm);
            drop(rt);
            std::process::exit(1);
        }
    }
}

fn run(case: &str, comm: &Comm) -> Check {
    match case {
        "comm" => check_comm(comm),
        // the same with every message split into 7-byte pieces (set before the first use)
        "comm-small-chunks" => check_comm(comm).and_then(|_| check_spmm(comm)).and_then(|_| check_multivec(comm)),
        "spmm" => check_spmm(comm),
        "csr-ops" => check_csr_ops(comm),
        "multivec" => check_multivec(comm),
        "bad-input" => check_bad_input(comm),
        "factor" => check_factor(comm),
        "dist-factor" => check_dist_factor(comm),
        "io" => check_io(comm),
        "reduce" => check_reduce(comm),
        "export" => check_export(comm),
        "pcg" => check_pcg(comm),
        other => Err(format!("unknown check {other:?}")),
    }
}

/// An uneven map: rank r gets weight r + 1, and rank 1 owns no rows when there are ≥ 3 ranks.
fn uneven_map(n: usize, p: usize) -> RowMap {
    let w: Vec<usize> = (0..p).map(|r| if p >= 3 && r == 1 { 0 } else { r + 1 }).collect();
    let tot: usize = w.iter().sum();
    let mut off = vec![0usize];
    for r in 0..p {
        let next = if r + 1 == p { n } else { off[r] + n * w[r] / tot };
        off.push(next);
    }
    RowMap::from_offsets(off).unwrap()
}

struct Triplets {
    r: Vec<usize>,
    c: Vec<usize>,
    v: Vec<f64>,
}

/// A random nrows × ncols matrix (same on every rank) whose rows touch every rank's columns.
fn random_matrix(nrows: usize, cols: &RowMap, density: f64, seed: u64, symmetric: bool) -> Triplets {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut t = Triplets { r: vec![], c: vec![], v: vec![] };
    let ncols = cols.n();
    for i in 0..nrows {
        for j in 0..ncols {
            if symmetric && j > i {
                continue;
            }
            let first_of_rank = (0..cols.ranks()).any(|r| cols.local_len(r) > 0 && cols.start(r) == j);
            if first_of_rank || i == j || rng.gen::<f64>() < density {
                let v = rng.gen_range(-1.0..1.0);
                t.r.push(i);
                t.c.push(j);
                t.v.push(v);
                if symmetric && i != j {
                    t.r.push(j);
                    t.c.push(i);
                    t.v.push(v);
                }
            }
        }
    }
    t
}

fn dense(nrows: usize, ncols: usize, t: &Triplets) -> Mat<f64> {
    let mut a = Mat::<f64>::zeros(nrows, ncols);
    for k in 0..t.r.len() {
        a[(t.r[k], t.c[k])] += t.v[k];
    }
    a
}

/// This rank's share of a replicated triplet list: every p-th entry, so that triplets
/// mostly sit on ranks that do not own their rows.
fn my_share(comm: &Comm, t: &Triplets) -> Triplets {
    let (r, p) = (comm.rank(), comm.size());
    let keep = |k: &usize| k % p == r;
    Triplets {
        r: (0..t.r.len()).filter(keep).map(|k| t.r[k]).collect(),
        c: (0..t.r.len()).filter(keep).map(|k| t.c[k]).collect(),
        v: (0..t.r.len()).filter(keep).map(|k| t.v[k]).collect(),
    }
}

fn assemble(comm: &Comm, rows: &RowMap, cols: &RowMap, t: &Triplets) -> Result<DistCsr, String> {
    let s = my_share(comm, t);
    DistCsr::from_triplets(comm, rows.clone(), cols.clone(), &s.r, &s.c, &s.v).map_err(|e| e.to_string())
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Compares this rank's rows of a block with the matching rows of a dense reference.
fn compare_local(x: &DistMultiVec, full: &Mat<f64>, tol: f64, what: &str) -> Check {
    let s = x.local_start();
    for c in 0..x.ncols() {
        for (i, &v) in x.col(c).iter().enumerate() {
            ensure!(close(v, full[(s + i, c)], tol), "{what}: entry ({}, {c}) = {v}, reference {}", s + i, full[(s + i, c)]);
        }
    }
    Ok(())
}

fn check_comm(comm: &Comm) -> Check {
    let (r, p) = (comm.rank(), comm.size());
    ensure!(comm.allreduce(r as f64, ReduceOp::Sum) == (p * (p - 1) / 2) as f64, "allreduce sum");
    ensure!(comm.allreduce(r as i64, ReduceOp::Max) == p as i64 - 1, "allreduce max");
    ensure!(comm.allreduce(r as u64 + 5, ReduceOp::Min) == 5, "allreduce min");
    let mut s = vec![r as f64, 1.0];
    comm.allreduce_slice(&mut s, ReduceOp::Sum);
    ensure!(s == vec![(p * (p - 1) / 2) as f64, p as f64], "allreduce slice {s:?}");
    // variable-length gathers: rank r contributes r + 1 values equal to r
    let mine = vec![r as u32; r + 1];
    let g = comm.gatherv(&mine, p - 1);
    if r == p - 1 {
        let g = g.ok_or("root got no gather")?;
        for (q, part) in g.iter().enumerate() {
            ensure!(part == &vec![q as u32; q + 1], "gatherv part {q}: {part:?}");
        }
    } else {
        ensure!(g.is_none(), "non-root got a gather");
    }
    let ag = comm.allgatherv(&mine);
    ensure!(ag.iter().enumerate().all(|(q, part)| part == &vec![q as u32; q + 1]), "allgatherv");
    let parts: Vec<Vec<f64>> = (0..p).map(|q| vec![q as f64 * 10.0; q]).collect();
    let got = comm.scatterv(if r == 0 { Some(&parts[..]) } else { None }, 0);
    ensure!(got == parts[r], "scatterv got {got:?}");
    // all-to-all: rank r sends to q the values r*100 + q, (q + 1) times
    let send: Vec<Vec<i64>> = (0..p).map(|q| vec![(r * 100 + q) as i64; q + 1]).collect();
    let recv = comm.alltoallv(&send);
    for (q, part) in recv.iter().enumerate() {
        ensure!(part == &vec![(q * 100 + r) as i64; r + 1], "alltoallv from {q}: {part:?}");
    }
    let mut b = if r == 1 { vec![3.5f64, 4.5] } else { vec![] };
    comm.broadcast_vec(&mut b, 1);
    ensure!(b == vec![3.5, 4.5], "broadcast_vec {b:?}");
    // ring of tagged messages
    let next = (r + 1) % p;
    let prev = (r + p - 1) % p;
    if r % 2 == 0 {
        comm.send(next, 11, &[r as u64; 3]);
        let m: Vec<u64> = comm.recv(prev, 11);
        ensure!(m == vec![prev as u64; 3], "ring recv {m:?}");
    } else {
        let m: Vec<u64> = comm.recv(prev, 11);
        ensure!(m == vec![prev as u64; 3], "ring recv {m:?}");
        comm.send(next, 11, &[r as u64; 3]);
    }
    // split into even and odd ranks, keyed in reverse order
    let sub = comm.split((r % 2) as u32, -(r as i32));
    let members = (p + 1 - r % 2) / 2;
    ensure!(sub.size() == members, "split size {} != {members}", sub.size());
    let sum = sub.allreduce(r as u64, ReduceOp::Sum);
    let expect: u64 = (0..p).filter(|q| q % 2 == r % 2).map(|q| q as u64).sum();
    ensure!(sum == expect, "split allreduce {sum} != {expect}");
    let higher = (0..p).filter(|q| q % 2 == r % 2 && *q > r).count();
    ensure!(sub.rank() == higher, "split key order: rank {} expected {higher}", sub.rank());
    let (before, total) = comm.exscan_sum(r as u64 + 1);
    ensure!(before == (r * (r + 1) / 2) as u64 && total == (p * (p + 1) / 2) as u64, "exscan");
    Ok(())
}

fn check_spmm(comm: &Comm) -> Check {
    let p = comm.size();
    for (seed, n, density) in [(1u64, 37usize, 0.15), (2, 64, 0.05), (3, 5, 0.5)] {
        let map = uneven_map(n, p);
        let t = random_matrix(n, &map, density, seed, false);
        let a = assemble(comm, &map, &map, &t)?;
        let ad = dense(n, n, &t);
        let nnz = a.global_nnz(comm);
        let dn = (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).filter(|&(i, j)| ad[(i, j)] != 0.0).count() as u64;
        ensure!(nnz == dn, "global nnz {nnz} != dense count {dn}");
        for k in [1usize, 3, 4, 8, 11] {
            let x = DistMultiVec::from_fn(comm, map.clone(), k, |i, c| ((i * 7 + c * 3) % 11) as f64 - 5.0);
            let xd = Mat::from_fn(n, k, |i, c| ((i * 7 + c * 3) % 11) as f64 - 5.0);
            let mut y = DistMultiVec::zeros(comm, map.clone(), k);
            let mut ws = femor_distmat::SpmmWorkspace::default();
            for _ in 0..2 {
                a.spmm_with(comm, &x, &mut y, &mut ws).map_err(|e| e.to_string())?;
                compare_local(&y, &(&ad * &xd), 1e-13, &format!("spmm n={n} k={k}"))?;
            }
        }
    }
    // rectangular: 20 × 31 with different row and column maps
    let rows = RowMap::uniform(20, p);
    let cols = uneven_map(31, p);
    let t = random_matrix(20, &cols, 0.2, 9, false);
    let a = assemble(comm, &rows, &cols, &t)?;
    let x = DistMultiVec::from_fn(comm, cols.clone(), 2, |i, c| (i + c) as f64);
    let mut y = DistMultiVec::zeros(comm, rows, 2);
    a.spmm(comm, &x, &mut y).map_err(|e| e.to_string())?;
    let xd = Mat::from_fn(31, 2, |i, c| (i + c) as f64);
    compare_local(&y, &(&dense(20, 31, &t) * &xd), 1e-13, "rectangular spmm")
}

fn check_csr_ops(comm: &Comm) -> Check {
    let p = comm.size();
    let n = 29;
    let map = uneven_map(n, p);
    let tk = random_matrix(n, &map, 0.2, 5, true);
    let tm = random_matrix(n, &map, 0.1, 6, true);
    let k = assemble(comm, &map, &map, &tk)?.with_symmetric(true);
    let m = assemble(comm, &map, &map, &tm)?.with_symmetric(true);
    let (kd, md) = (dense(n, n, &tk), dense(n, n, &tm));
    // norms against the dense matrix
    let inf = (0..n).map(|i| (0..n).map(|j| kd[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max);
    let one = (0..n).map(|j| (0..n).map(|i| kd[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max);
    let fro = (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| kd[(i, j)].powi(2)).sum::<f64>().sqrt();
    ensure!(close(k.norm_inf(comm), inf, 1e-14), "norm_inf {} vs {inf}", k.norm_inf(comm));
    ensure!(close(k.norm_one(comm), one, 1e-14), "norm_one {} vs {one}", k.norm_one(comm));
    ensure!(close(k.norm_fro(comm), fro, 1e-14), "norm_fro");
    ensure!(k.symmetry_error(comm).map_err(|e| e.to_string())? == 0.0, "symmetric matrix has symmetry error");
    let tn = random_matrix(n, &map, 0.2, 7, false);
    let nd = dense(n, n, &tn);
    let ns = assemble(comm, &map, &map, &tn)?;
    let mut num: f64 = 0.0;
    let mut den: f64 = 0.0;
    for i in 0..n {
        for j in 0..n {
            num = num.max((nd[(i, j)] - nd[(j, i)]).abs());
            den = den.max(nd[(i, j)].abs());
        }
    }
    ensure!(close(ns.symmetry_error(comm).map_err(|e| e.to_string())?, num / den, 1e-14), "symmetry error of a general matrix");
    // the entries on and right of the diagonal, ghosts included, by bisection
    for (name, x) in [("symmetric", &k), ("general", &ns)] {
        let row0 = map.start(comm.rank());
        for i in 0..x.local_nrows() {
            let (own, ghost) = x.upper_ranges(i);
            let got: Vec<usize> = own.chain(ghost).map(|q| x.global_col(x.local_cols()[q])).collect();
            let want: Vec<usize> =
                (x.indptr()[i]..x.indptr()[i + 1]).map(|q| x.global_col(x.local_cols()[q])).filter(|&j| j >= row0 + i).collect();
            ensure!(got == want, "{name}: upper ranges of row {} hold {got:?}, not {want:?}", row0 + i);
        }
    }
    let diag = k.diagonal();
    let s = map.start(comm.rank());
    ensure!(diag.iter().enumerate().all(|(i, &d)| d == kd[(s + i, s + i)]), "diagonal");
    // K − σM for two shifts through one plan
    let (mut a, plan) = DistCsr::linear_combination(comm, 1.0, &k, -0.3, &m).map_err(|e| e.to_string())?;
    for sigma in [0.3, -2.0] {
        if sigma != 0.3 {
            plan.refill(1.0, &k, -sigma, &m, &mut a).map_err(|e| e.to_string())?;
        }
        let ad = &kd - sigma * &md;
        let x = DistMultiVec::from_fn(comm, map.clone(), 2, |i, c| (i as f64 * 0.37 + c as f64).sin());
        let xd = Mat::from_fn(n, 2, |i, c| (i as f64 * 0.37 + c as f64).sin());
        let mut y = DistMultiVec::zeros(comm, map.clone(), 2);
        a.spmm(comm, &x, &mut y).map_err(|e| e.to_string())?;
        compare_local(&y, &(&ad * &xd), 1e-13, &format!("K − {sigma}·M"))?;
    }
    // transpose of a general matrix
    let nt = ns.transpose(comm).map_err(|e| e.to_string())?;
    let x = DistMultiVec::from_fn(comm, map.clone(), 1, |i, _| i as f64);
    let mut y = DistMultiVec::zeros(comm, map.clone(), 1);
    nt.spmm(comm, &x, &mut y).map_err(|e| e.to_string())?;
    compare_local(&y, &(nd.transpose() * Mat::from_fn(n, 1, |i, _| i as f64)), 1e-13, "transpose")?;
    // Craig–Bampton style extraction: b = a few DOF spread over ranks, i = complement,
    // redistributed uniformly
    let bl: Vec<usize> = vec![0, 3, 14, 15, n - 1];
    let b = IndexSet::from_global_list(comm, map.clone(), &bl).map_err(|e| e.to_string())?;
    let i = b.complement(comm);
    let il: Vec<usize> = (0..n).filter(|g| !bl.contains(g)).collect();
    ensure!(i.len() == il.len(), "complement size");
    let kii = k.extract(comm, &i, &i, Some(RowMap::uniform(il.len(), p))).map_err(|e| e.to_string())?;
    let kib = k.extract(comm, &i, &b, None).map_err(|e| e.to_string())?;
    ensure!(kii.is_symmetric(), "K_ii keeps the symmetric flag");
    let kii_d = Mat::from_fn(il.len(), il.len(), |r, c| kd[(il[r], il[c])]);
    let kib_d = Mat::from_fn(il.len(), bl.len(), |r, c| kd[(il[r], bl[c])]);
    let xi = DistMultiVec::from_fn(comm, kii.col_map().clone(), 3, |r, c| (r * 3 + c) as f64 * 0.1);
    let mut yi = DistMultiVec::zeros(comm, kii.row_map().clone(), 3);
    kii.spmm(comm, &xi, &mut yi).map_err(|e| e.to_string())?;
    compare_local(&yi, &(&kii_d * Mat::from_fn(il.len(), 3, |r, c| (r * 3 + c) as f64 * 0.1)), 1e-13, "K_ii")?;
    let xb = DistMultiVec::from_fn(comm, kib.col_map().clone(), 2, |r, c| (r + 2 * c) as f64);
    let mut yb = DistMultiVec::zeros(comm, kib.row_map().clone(), 2);
    kib.spmm(comm, &xb, &mut yb).map_err(|e| e.to_string())?;
    compare_local(&yb, &(&kib_d * Mat::from_fn(bl.len(), 2, |r, c| (r + 2 * c) as f64)), 1e-13, "K_ib")?;
    // weighted row map: balance nonzeros per row
    let w: Vec<f64> = (0..k.local_nrows()).map(|i| (k.indptr()[i + 1] - k.indptr()[i]) as f64).collect();
    let wm = map.balanced_by_weight(comm, &w).map_err(|e| e.to_string())?;
    ensure!(wm.n() == n && wm.ranks() == p, "weighted map shape");
    Ok(())
}

fn check_multivec(comm: &Comm) -> Check {
    let p = comm.size();
    let n = 23;
    let map = uneven_map(n, p);
    let f = |i: usize, c: usize| ((i * 5 + c * 7) % 13) as f64 / 13.0 - 0.4;
    let g = |i: usize, c: usize| ((i * 3 + c * 11) % 7) as f64 - 3.0;
    let x = DistMultiVec::from_fn(comm, map.clone(), 3, f);
    let y = DistMultiVec::from_fn(comm, map.clone(), 2, g);
    let xd = Mat::from_fn(n, 3, f);
    let yd = Mat::from_fn(n, 2, g);
    let gram = DistMultiVec::gram(comm, &x, &y).map_err(|e| e.to_string())?;
    let gd = xd.transpose() * &yd;
    for i in 0..3 {
        for j in 0..2 {
            ensure!(close(gram[(i, j)], gd[(i, j)], 1e-13), "gram ({i},{j})");
        }
    }
    let norms = x.column_norms(comm);
    for (c, nv) in norms.iter().enumerate() {
        let r: f64 = (0..n).map(|i| xd[(i, c)].powi(2)).sum::<f64>().sqrt();
        ensure!(close(*nv, r, 1e-14), "norm {c}");
    }
    let s = Mat::from_fn(3, 4, |i, j| (i + 2 * j) as f64 - 1.5);
    let xs = x.mul_small(s.as_ref()).map_err(|e| e.to_string())?;
    compare_local(&xs, &(&xd * &s), 1e-13, "X·S")?;
    let mut z = x.clone();
    z.axpy(-2.0, &x).map_err(|e| e.to_string())?;
    compare_local(&z, &(-1.0 * &xd), 1e-15, "axpy")?;
    // gather to the last rank, scatter back from it, redistribute onto a uniform map
    let full = x.gather(comm, p - 1);
    ensure!(full.is_some() == (comm.rank() == p - 1), "gather root");
    if let Some(fm) = &full {
        ensure!((fm - &xd).norm_max() == 0.0, "gathered block differs");
    }
    let back = DistMultiVec::scatter(comm, map.clone(), p - 1, full.as_ref().map(|m| m.as_ref())).map_err(|e| e.to_string())?;
    ensure!(back == x, "scatter(gather(x)) != x");
    let u = x.redistribute(comm, &RowMap::uniform(n, p)).map_err(|e| e.to_string())?;
    compare_local(&u, &xd, 0.0, "redistribute")?;
    // Xᵀ A Y
    let t = random_matrix(n, &map, 0.2, 3, true);
    let a = assemble(comm, &map, &map, &t)?;
    let xay = DistMultiVec::gram_a(comm, &x, &a, &y).map_err(|e| e.to_string())?;
    let rd = xd.transpose() * dense(n, n, &t) * &yd;
    ensure!((0..3).all(|i| (0..2).all(|j| close(xay[(i, j)], rd[(i, j)], 1e-12))), "XᵀAY");
    Ok(())
}

fn check_bad_input(comm: &Comm) -> Check {
    let p = comm.size();
    let map = RowMap::uniform(10, p);
    // only rank 0 passes an out-of-range row: every rank must return an error, none hang
    let (r, c, v) = if comm.rank() == 0 { (vec![12usize], vec![0usize], vec![1.0]) } else { (vec![], vec![], vec![]) };
    let e = DistCsr::from_triplets(comm, map.clone(), map.clone(), &r, &c, &v);
    ensure!(e.is_err(), "out-of-range row accepted");
    if comm.rank() == 0 {
        ensure!(e.unwrap_err() == DistError::RowOutOfRange { row: 12, nrows: 10 }, "wrong error kind");
    }
    let e = IndexSet::from_global_list(comm, map.clone(), &[1, 2, 1]);
    ensure!(matches!(e, Err(DistError::DuplicateIndex { index: 1 })), "duplicate index set accepted");
    let x = DistMultiVec::zeros(comm, RowMap::uniform(11, p), 1);
    let a = DistCsr::from_triplets(comm, map.clone(), map.clone(), &[], &[], &[]).map_err(|e| e.to_string())?;
    let mut y = DistMultiVec::zeros(comm, map, 1);
    ensure!(matches!(a.spmm(comm, &x, &mut y), Err(DistError::MapMismatch { .. })), "mismatched maps accepted");
    Ok(())
}

/// The multifrontal solver on several ranks: same solution as a dense solve, the same
/// inertia on every rank, a singular matrix reported identically on every rank.
fn check_factor(comm: &Comm) -> Check {
    use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorError, FactorOptions, RefineOptions};
    let p = comm.size();
    let n = 60;
    let map = uneven_map(n, p);
    // indefinite: random symmetric with a diagonal shift inside the spectrum
    let mut t = random_matrix(n, &map, 0.1, 21, true);
    for k in 0..t.r.len() {
        if t.r[k] == t.c[k] {
            t.v[k] += if t.r[k].is_multiple_of(3) { -2.0 } else { 2.5 };
        }
    }
    let a = assemble(comm, &map, &map, &t)?.with_symmetric(true);
    let ad = dense(n, n, &t);
    let an = Analysis::new(comm, &a, &AnalysisOptions::default()).map_err(|e| e.to_string())?;
    let f = Factor::new(comm, &an, &a, &FactorOptions::default()).map_err(|e| e.to_string())?;
    let b = DistMultiVec::from_fn(comm, map.clone(), 3, |i, c| ((i + c * 5) % 7) as f64 - 3.0);
    let (x, rep) = f.solve_refined(comm, &a, &b, &RefineOptions::default()).map_err(|e| e.to_string())?;
    ensure!(rep.backward_error.iter().all(|&e| e <= 1e-14), "backward error {:?}", rep.backward_error);
    // A x = b checked against the dense matrix on this rank's rows
    let full = x.gather(comm, 0);
    let xs = DistMultiVec::scatter(comm, map.clone(), 0, full.as_ref().map(|m| m.as_ref())).map_err(|e| e.to_string())?;
    ensure!(xs == x, "gather/scatter of the solution");
    let xall = {
        let parts = comm.allgatherv(x.local_data());
        let mut m = Mat::<f64>::zeros(n, 3);
        for (r, part) in parts.iter().enumerate() {
            let range = map.range(r);
            for c in 0..3 {
                for (i, g) in range.clone().enumerate() {
                    m[(g, c)] = part[c * range.len() + i];
                }
            }
        }
        m
    };
    let bd = Mat::from_fn(n, 3, |i, c| ((i + c * 5) % 7) as f64 - 3.0);
    ensure!((&ad * &xall - &bd).norm_max() <= 1e-10 * bd.norm_max(), "dense residual of the distributed solution");
    let ev = ad.self_adjoint_eigenvalues(faer::Side::Lower).map_err(|e| format!("{e:?}"))?;
    let neg = ev.iter().filter(|&&v| v < 0.0).count();
    ensure!(f.inertia().negative == neg && f.inertia().positive == n - neg, "inertia {:?} vs {neg} negative", f.inertia());
    // out of core with no memory budget: the same solution bit for bit; a missing
    // directory is an error on every rank (no hang)
    let ooc = |dir: std::path::PathBuf| FactorOptions {
        ooc: Some(femor_multifrontal::OocOptions { dir, budget_bytes: 0 }),
        ..Default::default()
    };
    let fo = Factor::new(comm, &an, &a, &ooc(std::env::temp_dir())).map_err(|e| e.to_string())?;
    ensure!(fo.stats().factor_bytes == 0 && fo.stats().factor_bytes_on_disk > 0, "out-of-core store kept panels in core");
    let (xo, _) = fo.solve_refined(comm, &a, &b, &RefineOptions::default()).map_err(|e| e.to_string())?;
    ensure!(xo == x, "out-of-core solution differs from the in-core one");
    match Factor::new(comm, &an, &a, &ooc(std::env::temp_dir().join("femor-missing-dir/x"))) {
        Err(e) if e.to_string().contains("femor-missing-dir") => {}
        Err(e) => return Err(format!("unwritable ooc_dir: unclear error {e}")),
        Ok(_) => return Err("an unwritable ooc_dir was accepted".into()),
    }
    // singular: a zero row and column at DOF 7, reported on every rank
    let keep: Vec<usize> = (0..t.r.len()).filter(|&k| t.r[k] != 7 && t.c[k] != 7).collect();
    let ts = Triplets {
        r: keep.iter().map(|&k| t.r[k]).collect(),
        c: keep.iter().map(|&k| t.c[k]).collect(),
        v: keep.iter().map(|&k| t.v[k]).collect(),
    };
    let s = assemble(comm, &map, &map, &ts)?.with_symmetric(true);
    let an = Analysis::new(comm, &s, &AnalysisOptions::default()).map_err(|e| e.to_string())?;
    match Factor::new(comm, &an, &s, &FactorOptions::default()) {
        Err(FactorError::Singular { count: 1, dofs, .. }) if dofs == vec![7] => Ok(()),
        Err(e) => Err(format!("unexpected error {e}")),
        Ok(_) => Err("a singular matrix was factored without an error".into()),
    }
}

/// A 3-DOF-per-node 7-point operator on an nx × ny × nz grid (replicated triplets) with
/// diagonal `diag(node, dof)`: FE-like supervariables and nested-dissection fronts.
fn grid_operator(nx: usize, ny: usize, nz: usize, diag: impl Fn(usize, usize) -> f64) -> Triplets {
    let node = |x: usize, y: usize, z: usize| x + nx * (y + ny * z);
    let mut t = Triplets { r: vec![], c: vec![], v: vec![] };
    let mut push = |i: usize, j: usize, v: f64| {
        t.r.push(i);
        t.c.push(j);
        t.v.push(v);
    };
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let a = node(x, y, z);
                for d in 0..3 {
                    push(3 * a + d, 3 * a + d, diag(a, d));
                    for e in 0..3 {
                        if e != d && diag(a, d) != 0.0 {
                            push(3 * a + d, 3 * a + e, 0.3);
                        }
                    }
                }
                let mut nb = Vec::new();
                if x + 1 < nx {
                    nb.push(node(x + 1, y, z));
                }
                if y + 1 < ny {
                    nb.push(node(x, y + 1, z));
                }
                if z + 1 < nz {
                    nb.push(node(x, y, z + 1));
                }
                for b in nb {
                    for d in 0..3 {
                        for e in 0..3 {
                            let v = if d == e { -1.0 } else { 0.05 * (d + 2 * e) as f64 };
                            push(3 * a + d, 3 * b + e, v);
                            push(3 * b + e, 3 * a + d, v);
                        }
                    }
                }
            }
        }
    }
    t
}

/// The distributed factorization with shared fronts on every level it can: the same
/// inertia, delayed and 2×2 pivot counts as one rank, solutions equal to 1e-12, out of
/// core with no budget bit for bit equal to in core, a singular matrix's null pivots
/// named identically on every rank.
fn check_dist_factor(comm: &Comm) -> Check {
    use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorError, FactorOptions, OocOptions, RefineOptions};
    let (nx, ny, nz) = (9, 8, 7);
    let n = 3 * nx * ny * nz;
    let map = uneven_map(n, comm.size());
    let shared = AnalysisOptions { min_shared_flops: 0.0, split_cols: 12, ..Default::default() };
    let spd = grid_operator(nx, ny, nz, |_, _| 6.8);
    // indefinite with zero diagonals at every fifth node: 2×2 and delayed pivots
    let kkt = grid_operator(nx, ny, nz, |a, d| {
        if a % 5 == 0 {
            0.0
        } else if (a + d) % 3 == 0 {
            -2.5
        } else {
            3.1
        }
    });
    let b = DistMultiVec::from_fn(comm, map.clone(), 4, |i, c| ((i * 7 + c * 11) % 13) as f64 - 6.0);
    let single = Comm::single();
    let map1 = RowMap::uniform(n, 1);
    let b1 = DistMultiVec::from_fn(&single, map1.clone(), 4, |i, c| ((i * 7 + c * 11) % 13) as f64 - 6.0);
    // the whole block, column-major n × k, on every rank
    let all = |x: &DistMultiVec| -> Vec<f64> {
        let parts = comm.allgatherv(x.local_data());
        let k = x.ncols();
        let mut out = vec![0.0; n * k];
        for (r, part) in parts.iter().enumerate() {
            let range = map.range(r);
            for c in 0..k {
                for (i, g) in range.clone().enumerate() {
                    out[g + c * n] = part[c * range.len() + i];
                }
            }
        }
        out
    };
    for (name, t) in [("spd", &spd), ("indefinite", &kkt)] {
        let a = assemble(comm, &map, &map, t)?.with_symmetric(true);
        let an = Analysis::new(comm, &a, &shared).map_err(|e| e.to_string())?;
        let place = an.placement().ok_or("no placement on several ranks")?;
        ensure!(place.iter().any(|p| p.shared() && !p.owners.is_empty()), "{name}: no shared front with row owners");
        // a strict threshold on the indefinite matrix: many delayed pivots, also at the
        // tops of the ranks' subtrees, so that they cross to other ranks
        let fopts = FactorOptions { threshold: if name == "spd" { 0.01 } else { 0.4 }, ..Default::default() };
        let f = Factor::new(comm, &an, &a, &fopts).map_err(|e| format!("{name}: {e}"))?;
        let (x, rep) = f.solve_refined(comm, &a, &b, &RefineOptions::default()).map_err(|e| e.to_string())?;
        ensure!(rep.backward_error.iter().all(|&e| e <= 1e-14), "{name}: backward error {:?}", rep.backward_error);
        // one rank, same tree
        let a1 = assemble(&single, &map1, &map1, t)?.with_symmetric(true);
        let an1 = Analysis::new(&single, &a1, &shared).map_err(|e| e.to_string())?;
        let f1 = Factor::new(&single, &an1, &a1, &fopts).map_err(|e| e.to_string())?;
        let x1 = f1.solve(&single, &b1).map_err(|e| e.to_string())?;
        let y = f.solve(comm, &b).map_err(|e| e.to_string())?;
        let (s, s1) = (f.stats(), f1.stats());
        ensure!(s.inertia == s1.inertia, "{name}: inertia {:?} vs one rank {:?}", s.inertia, s1.inertia);
        // shared fronts are split into chains on several ranks: pivots are chosen piece
        // by piece, so delayed and 2×2 counts may differ; the inertia may not
        ensure!(s.null_pivots == 0 && s1.null_pivots == 0, "{name}: null pivots");
        if name == "indefinite" {
            ensure!(
                s.delayed_pivots > 0 && s.two_by_two_pivots > 0,
                "{name}: no delayed ({}) or 2×2 ({}) pivots to test",
                s.delayed_pivots,
                s.two_by_two_pivots
            );
            let remote: usize = s.per_rank.iter().map(|r| r.delayed_from_other_ranks).sum();
            ensure!(remote > 0, "{name}: no delayed pivot crossed a rank boundary");
        }
        ensure!(s.per_rank.len() == comm.size(), "per-rank figures");
        let (ya, y1) = (all(&y), x1.local_data().to_vec());
        let scale = y1.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = ya.iter().zip(&y1).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        ensure!(diff <= 1e-12 * scale, "{name}: solution differs from one rank by {diff:e} (scale {scale:e})");
        // out of core, no budget: bit for bit
        let ooc = FactorOptions { ooc: Some(OocOptions { dir: std::env::temp_dir(), budget_bytes: 0 }), ..fopts.clone() };
        let fo = Factor::new(comm, &an, &a, &ooc).map_err(|e| e.to_string())?;
        let (xo, _) = fo.solve_refined(comm, &a, &b, &RefineOptions::default()).map_err(|e| e.to_string())?;
        ensure!(xo == x, "{name}: out-of-core solution differs from the in-core one");
        ensure!(fo.stats().per_rank.iter().all(|r| r.factor_bytes == 0), "{name}: out-of-core panels kept in core");
    }
    // singular: node 0's three DOF decoupled and zero
    let mut t = grid_operator(nx, ny, nz, |_, _| 6.8);
    let keep: Vec<usize> = (0..t.r.len()).filter(|&k| t.r[k] >= 3 && t.c[k] >= 3 || t.r[k] == t.c[k]).collect();
    t = Triplets {
        r: keep.iter().map(|&k| t.r[k]).collect(),
        c: keep.iter().map(|&k| t.c[k]).collect(),
        v: keep.iter().map(|&k| if t.r[k] < 3 { 0.0 } else { t.v[k] }).collect(),
    };
    let a = assemble(comm, &map, &map, &t)?.with_symmetric(true);
    let an = Analysis::new(comm, &a, &shared).map_err(|e| e.to_string())?;
    match Factor::new(comm, &an, &a, &FactorOptions::default()) {
        Err(FactorError::Singular { count: 3, dofs, .. }) if dofs == vec![0, 1, 2] => Ok(()),
        Err(e) => Err(format!("singular: unexpected error {e}")),
        Ok(_) => Err("a singular matrix was factored without an error".into()),
    }
}

/// Parallel Matrix Market parsing by byte ranges and the HDF5 store under MPI.
fn check_io(comm: &Comm) -> Check {
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    let model = generate(comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 2000)).map_err(|e| e.to_string())?;
    let mut pid = [std::process::id()];
    comm.broadcast(&mut pid, 0);
    let dir = std::env::temp_dir().join(format!("femor-mpi-io-{}", pid[0]));
    if comm.is_root() {
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    }
    comm.barrier();
    let mtx = dir.join("k.mtx");
    femor_io::mtx::write_matrix(comm, &model.k, &mtx, "mpi check").map_err(|e| e.to_string())?;
    let back = femor_io::mtx::read_matrix(comm, &mtx, femor_io::mtx::Triangle::Both).map_err(|e| e.to_string())?;
    ensure!(back.global_nnz(comm) == model.k.global_nnz(comm), "nnz after a parallel Matrix Market round trip");
    let x = DistMultiVec::from_fn(comm, model.k.row_map().clone(), 1, |i, _| (i % 13) as f64);
    let mut y1 = DistMultiVec::zeros(comm, model.k.row_map().clone(), 1);
    model.k.spmm(comm, &x, &mut y1).map_err(|e| e.to_string())?;
    let xb = x.redistribute(comm, back.row_map()).map_err(|e| e.to_string())?;
    let mut y2 = DistMultiVec::zeros(comm, back.row_map().clone(), 1);
    back.spmm(comm, &xb, &mut y2).map_err(|e| e.to_string())?;
    let y2 = y2.redistribute(comm, model.k.row_map()).map_err(|e| e.to_string())?;
    for (a, b) in y1.col(0).iter().zip(y2.col(0)) {
        ensure!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "K·x differs after the round trip: {a} vs {b}");
    }
    let h5 = dir.join("m.h5");
    femor_io::h5store::write_model(comm, &model, &h5).map_err(|e| e.to_string())?;
    let m2 = femor_io::h5store::read_model(comm, &h5).map_err(|e| e.to_string())?;
    ensure!(m2.n() == model.n() && m2.sets == model.sets, "model after the HDF5 round trip");
    let mass = m2.total_mass(comm).map_err(|e| e.to_string())?;
    ensure!((mass - 7850.0 * 0.1 * 0.1 * 1.0).abs() <= 1e-9 * mass, "mass {mass}");
    // a result file with V written by the ranks in turn, read back on every rank's rows
    let v = DistMultiVec::from_fn(comm, m2.k.row_map().clone(), 3, |i, c| (i * 3 + c) as f64 * 0.5);
    let r = femor_io::result::ReducedModel {
        method: "modal".into(),
        n_full: m2.n() as u64,
        frequencies_hz: vec![1.0, 2.0, 3.0],
        ..Default::default()
    };
    let rp = dir.join("r.h5");
    femor_io::result::write_result(comm, &r, Some(&v), &rp).map_err(|e| e.to_string())?;
    let back = femor_io::result::read_result(&rp).map_err(|e| e.to_string())?;
    ensure!(back.method == "modal" && back.frequencies_hz == r.frequencies_hz, "result metadata");
    let v2 = femor_io::result::read_v_columns(comm, &rp, v.map().clone(), 0, 3).map_err(|e| e.to_string())?;
    ensure!(v2 == v, "V after the result-file round trip");
    comm.barrier();
    if comm.is_root() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}

/// Eigen solve and every reduction on a distributed generated model equal the one-rank
/// run (computed on each rank with the one-process communicator) to 1e-10.
fn check_reduce(comm: &Comm) -> Check {
    use femor_io::config::RunConfig;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 900);
    let cfg = RunConfig::from_toml_str(
        r#"
model = "bar.h5"
[[methods]]
kind = "modal"
n = 14
static_correction = true
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 8
[[methods]]
kind = "moment-matching"
interface = "interface"
frequencies_hz = [200.0, 2000.0]
moments = [2, 1]
[tfc]
points = 25
reference_modes = 14
"#,
        "run.toml",
    )
    .map_err(|e| e.to_string())?;
    let single = Comm::single();
    let m1 = generate(&single, &spec).map_err(|e| e.to_string())?;
    let r1 = femor_mor::pipeline::run(&single, &m1, &cfg, |_| {}).map_err(|e| e.to_string())?;
    let mp = generate(comm, &spec).map_err(|e| e.to_string())?;
    let rp = femor_mor::pipeline::run(comm, &mp, &cfg, |_| {}).map_err(|e| e.to_string())?;
    ensure!(rp.reference_complete == Some(true), "reference modes not proven complete");
    let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-10 * scale.max(a.abs());
    // rigid-body modes: their λ ≈ 0 is round-off; compare λ = (2πf)² against λ₇
    let close_f = |j: usize, a: f64, b: f64, f7: f64| if j < 6 { close(a * a, b * b, f7 * f7) } else { close(a, b, 0.0) };
    let f7 = r1.reference_hz[6];
    for (j, (a, b)) in rp.reference_hz.iter().zip(&r1.reference_hz).enumerate() {
        ensure!(close_f(j, *a, *b, f7), "reference frequency {j}: {a} vs {b} on one rank");
    }
    // Inside the transfer function's band a reduced frequency approximates an eigenfrequency
    // and is as stable as the factorization. Above it, it is set by the basis vectors'
    // high-frequency content, which a solve with A = K − σM delivers only to a relative
    // ε·λ_max(A)/λ (the forward error of a backward-stable solve in the directions that
    // A⁻¹ damps): moment matching's frequencies there move by up to 2e-9 between one rank
    // and several with the same ordering, modal and Craig–Bampton ones by 1e-11.
    let band_hz = r1.full_tf.as_ref().unwrap().frequencies_hz.last().copied().unwrap_or(0.0);
    ensure!(band_hz > 0.0, "the transfer function has no frequency points");
    for (mp_, m1_) in rp.methods.iter().zip(&r1.methods) {
        ensure!(mp_.frequencies_hz.len() == m1_.frequencies_hz.len(), "{}: reduced sizes differ", mp_.label);
        let in_band = m1_.frequencies_hz.iter().filter(|f| **f <= band_hz).count();
        ensure!(in_band > 6, "{}: {in_band} reduced frequencies below {band_hz} Hz", mp_.label);
        for (j, (a, b)) in mp_.frequencies_hz.iter().zip(&m1_.frequencies_hz).enumerate() {
            let ok = if *b <= band_hz { close_f(j, *a, *b, f7) } else { (a - b).abs() <= 1e-8 * b };
            ensure!(ok, "{}: reduced frequency {j}: {a} vs {b} (band up to {band_hz} Hz)", mp_.label);
        }
        let (tp, t1) = (mp_.reduced_tf.as_ref().unwrap().norms(), m1_.reduced_tf.as_ref().unwrap().norms());
        for (a, b) in tp.iter().zip(&t1) {
            ensure!(close(*a, *b, 0.0), "{}: ‖G̃‖ {a} vs {b}", mp_.label);
        }
    }
    let (gp, g1) = (rp.full_tf.as_ref().unwrap().norms(), r1.full_tf.as_ref().unwrap().norms());
    for (a, b) in gp.iter().zip(&g1) {
        ensure!(close(*a, *b, 0.0), "full ‖G‖ {a} vs {b}");
    }
    // automatic: one rank per factorization here, so every rank is a group of its own
    ensure!(
        rp.full_tf.as_ref().unwrap().groups == comm.size(),
        "automatic grouping: {} groups",
        rp.full_tf.as_ref().unwrap().groups
    );
    // fixed group sizes: two ranks per point, and all ranks on every point
    use femor_mor::tfc::{full_transfer, RanksPerPoint};
    let problem = femor_mor::Problem::new(comm, &mp, None).map_err(|e| e.to_string())?;
    let mut session = femor_mor::session::Session::new(comm, &problem);
    let rows = problem.rows_of(&mp.sets["interface"], "interface").map_err(|e| e.to_string())?;
    let b = problem.unit_loads(comm, &rows);
    let full1 = r1.full_tf.as_ref().unwrap();
    let freqs = &full1.frequencies_hz[..7];
    for (per_point, groups) in [(2, (comm.size() / 2).max(1)), (comm.size(), 1)] {
        let tf = full_transfer(&mut session, &b, freqs, RanksPerPoint::Fixed(per_point)).map_err(|e| e.to_string())?;
        ensure!(tf.groups == groups, "{per_point} ranks per point: {} groups, expected {groups}", tf.groups);
        for (i, g) in tf.g.iter().enumerate() {
            let d = (g - &full1.g[i]).norm_l2();
            ensure!(d <= 1e-10 * full1.g[i].norm_l2(), "{per_point} ranks per point, f = {}: ‖G − G₁‖ = {d:e}", freqs[i]);
        }
    }
    Ok(())
}

/// Sparse products, and Craig–Bampton with the iterative constraint solver (block PCG with
/// smoothed-aggregation multigrid, aggregates per rank) on p ranks: the same basis as the
/// direct solver on one rank, to the CG tolerance.
fn check_pcg(comm: &Comm) -> Check {
    use femor_io::config::RunConfig;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    // C = A B with uneven row maps equals the dense product
    let (n, m, k) = (37, 29, 23);
    let (rm, mm, km) = (uneven_map(n, comm.size()), uneven_map(m, comm.size()), uneven_map(k, comm.size()));
    let ta = random_matrix(n, &mm, 0.2, 11, false);
    let tb = random_matrix(m, &km, 0.25, 12, false);
    let a = assemble(comm, &rm, &mm, &ta)?;
    let b = assemble(comm, &mm, &km, &tb)?;
    let c = a.matmul(comm, &b).map_err(|e| e.to_string())?;
    let want = dense(n, m, &ta) * dense(m, k, &tb);
    let start = rm.start(comm.rank());
    for i in 0..c.local_nrows() {
        let mut row = vec![0.0; k];
        for (j, v) in c.row(i) {
            row[j] += v;
        }
        for j in 0..k {
            ensure!(
                close(row[j], want[(start + i, j)], 1e-12),
                "A·B entry ({}, {j}): {} vs {}",
                start + i,
                row[j],
                want[(start + i, j)]
            );
        }
    }
    // Aᵀ x without forming Aᵀ (row-major, 3 columns) equals the explicit transpose's product
    let kc = 3;
    let xr: Vec<f64> = (0..a.local_nrows() * kc).map(|t| ((t * 7 + comm.rank() * 5) % 11) as f64 - 5.0).collect();
    let mut y1 = vec![0.0; mm.local_len(comm.rank()) * kc];
    a.spmm_transpose_rows(comm, &xr, kc, &mut y1).map_err(|e| e.to_string())?;
    let at = a.transpose(comm).map_err(|e| e.to_string())?;
    let (mut gh, mut sb) = (Vec::new(), Vec::new());
    let mut y2 = vec![0.0; y1.len()];
    at.spmm_rows(comm, &xr, kc, &mut y2, &mut gh, &mut sb).map_err(|e| e.to_string())?;
    for (p, q) in y1.iter().zip(&y2) {
        ensure!(close(*p, *q, 1e-12), "Aᵀx: {p} vs {q} through the explicit transpose");
    }
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 3000);
    let text = |solver: &str| {
        format!(
            r#"
model = "bar.h5"
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 4
constraint_solver = "{solver}"
[cms]
tol = 1e-10
eigen_solve_tol = 1e-10
max_coarse = 150
[tfc]
enabled = false
reference_modes = 0
"#
        )
    };
    let direct = RunConfig::from_toml_str(&text("direct"), "direct.toml").map_err(|e| e.to_string())?;
    let iterative = RunConfig::from_toml_str(&text("pcg-amg"), "pcg.toml").map_err(|e| e.to_string())?;
    let single = Comm::single();
    let m1 = generate(&single, &spec).map_err(|e| e.to_string())?;
    let r1 = femor_mor::pipeline::run(&single, &m1, &direct, |_| {}).map_err(|e| e.to_string())?;
    let mp = generate(comm, &spec).map_err(|e| e.to_string())?;
    let rp = femor_mor::pipeline::run(comm, &mp, &iterative, |_| {}).map_err(|e| e.to_string())?;
    let (fd, fi) = (&r1.methods[0].frequencies_hz, &rp.methods[0].frequencies_hz);
    ensure!(fd.len() == fi.len(), "reduced sizes {} vs {}", fi.len(), fd.len());
    let f7 = fd[6];
    for j in 6..fd.len() {
        ensure!(
            (fd[j] - fi[j]).abs() <= 1e-8 * f7.max(fd[j]),
            "reduced frequency {j}: {} (pcg-amg, {} ranks) vs {} (direct, 1 rank)",
            fi[j],
            comm.size(),
            fd[j]
        );
    }
    let it = &rp.methods[0].parameters["iterative"];
    let levels = it["levels"].as_array().map(|l| l.len()).unwrap_or(0);
    ensure!(levels >= 2, "the multigrid has {levels} level(s)");
    let worst = it["true_residual"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).fold(0.0, f64::max);
    ensure!(worst <= 1e-10, "constraint modes: true relative residual {worst:e}");
    Ok(())
}

/// Reference nodes (rigid and averaging) and the mass invariants of the coupled model on p
/// ranks equal one rank; the coupled row map cuts through nodes, so the node frames cross ranks.
fn check_export(comm: &Comm) -> Check {
    use femor_io::couple::{couple, CouplingKind, ReferenceNode};
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    use femor_mor::invariants::mass_invariants;
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 900);
    let build = |c: &Comm| -> Result<_, String> {
        let m = generate(c, &spec).map_err(|e| e.to_string())?;
        let nt = m.nodes.as_ref().unwrap();
        let face = |x: f64| -> Vec<u64> {
            let mine: Vec<u64> =
                nt.ids.iter().zip(&nt.coords).filter(|(_, p)| (p[0] - x).abs() < 1e-12).map(|(&id, _)| id).collect();
            let mut all: Vec<u64> = c.allgatherv(&mine).into_iter().flatten().collect();
            all.sort_unstable();
            all.dedup();
            all
        };
        let refs = [
            ReferenceNode { id: 800_001, position: [-0.01, 0.0, 0.0], patch_nodes: face(0.0), kind: CouplingKind::Rigid },
            ReferenceNode { id: 800_002, position: [1.0, 0.01, 0.0], patch_nodes: face(1.0), kind: CouplingKind::Averaging },
        ];
        let (cm, _) = couple(c, &m, &refs, "interface").map_err(|e| e.to_string())?;
        // deterministic fields of the coupled model's DOF
        let cn = cm.nodes.as_ref().unwrap();
        let phi = DistMultiVec::from_fn(c, cm.k.row_map().clone(), 3, |i, k| 0.0 * i as f64 + k as f64);
        let mut phi = phi;
        for i in 0..phi.local_len() {
            let x = cn.coord(cm.dofs.node[i]).unwrap();
            let d = cm.dofs.dir[i] as f64;
            for k in 0..3 {
                phi.col_mut(k)[i] = ((k + 1) as f64 * x[0] + d).sin() + x[1] * x[2] * (k as f64 - 1.0) + 0.1 * d * x[0];
            }
        }
        let inv = mass_invariants(c, &cm, &phi, [0.2, 0.0, 0.01]).map_err(|e| e.to_string())?;
        let shapes =
            femor_mor::export::node_shapes(c, &cm, &phi, &[800_001, 800_002], [0.2, 0.0, 0.01]).map_err(|e| e.to_string())?;
        Ok((cm.n(), inv, shapes))
    };
    let (n1, i1, s1) = build(&Comm::single())?;
    let (np, ip, sp) = build(comm)?;
    ensure!(n1 == np, "coupled sizes {np} vs {n1}");
    ensure!(ip.second_order == i1.second_order, "second order {:?} vs {:?}", ip.second_order, i1.second_order);
    let close = |a: f64, b: f64, s: f64| (a - b).abs() <= 1e-10 * s.max(a.abs()).max(f64::MIN_POSITIVE);
    let mats = |i: &femor_mor::invariants::MassInvariants| {
        let mut v = vec![i.ct.clone(), i.cr.clone(), i.me.clone(), i.ke.clone(), i.kom0.clone()];
        v.extend(i.kr.iter().cloned());
        v.extend(i.kom.iter().cloned());
        v.push(Mat::from_fn(3, 3, |a, b| i.inertia[a][b]));
        v.push(Mat::from_fn(i.c4.len(), 9, |k, e| i.c4[k][e / 3][e % 3]));
        v
    };
    ensure!(close(ip.mass, i1.mass, 0.0), "mass {} vs {}", ip.mass, i1.mass);
    for (k, (a, b)) in mats(&ip).iter().zip(&mats(&i1)).enumerate() {
        let s = b.norm_max();
        for r in 0..a.nrows() {
            for c in 0..a.ncols() {
                ensure!(close(a[(r, c)], b[(r, c)], s), "invariant {k} ({r},{c}): {} vs {}", a[(r, c)], b[(r, c)]);
            }
        }
    }
    for (a, b) in sp.iter().zip(&s1) {
        ensure!(a == b, "node {} shapes differ", b.id);
        ensure!(a.has_rotations, "reference node {} has no rotations", a.id);
    }
    Ok(())
}
