//! Checks of femor-distmat: collectives, SpMM, CSR operations, multivectors, bad input.

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistError, DistMultiVec, IndexSet, ReduceOp, RowMap};

use crate::helpers::*;
use crate::Check;

pub(crate) fn check_comm(comm: &Comm) -> Check {
    let (r, p) = (comm.rank(), comm.size());
    ensure!(comm.allreduce(r as f64, ReduceOp::Sum) == (p * (p - 1) / 2) as f64, "allreduce sum");
    ensure!(comm.allreduce(r as i64, ReduceOp::Max) == p as i64 - 1, "allreduce max");
    ensure!(comm.allreduce(r as u64 + 5, ReduceOp::Min) == 5, "allreduce min");
    // the whole range of u64, sentinels included
    let big = if r == 0 { u64::MAX } else { r as u64 };
    ensure!(comm.allreduce(big, ReduceOp::Min) == if p > 1 { 1 } else { u64::MAX }, "allreduce min over u64::MAX");
    ensure!(comm.allreduce((1u64 << 63) + r as u64, ReduceOp::Max) == (1 << 63) + p as u64 - 1, "allreduce max above 2^63");
    ensure!(comm.allreduce(if r + 1 == p { u64::MAX } else { 3 }, ReduceOp::Max) == u64::MAX, "allreduce max to u64::MAX");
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

pub(crate) fn check_spmm(comm: &Comm) -> Check {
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

pub(crate) fn check_csr_ops(comm: &Comm) -> Check {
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

pub(crate) fn check_multivec(comm: &Comm) -> Check {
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

pub(crate) fn check_bad_input(comm: &Comm) -> Check {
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

/// A panic on one rank ends every rank: the last rank panics while the others wait in a
/// barrier it never reaches (the harness checks that the job ends, and how).
pub(crate) fn check_panic_one_rank(comm: &Comm) -> Check {
    femor_distmat::abort::abort_on_panic(comm);
    if comm.rank() + 1 == comm.size() {
        panic!("injected panic on rank {}", comm.rank());
    }
    comm.barrier();
    Err("the barrier returned although a rank had panicked".into())
}
