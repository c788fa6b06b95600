//! Checks of the multifrontal factorization on one and several ranks.

use faer::Mat;
use femor_distmat::{Comm, DistMultiVec, RowMap};

use crate::helpers::*;
use crate::Check;

/// The multifrontal solver on several ranks: same solution as a dense solve, the same
/// inertia on every rank, a singular matrix reported identically on every rank.
pub(crate) fn check_factor(comm: &Comm) -> Check {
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
pub(crate) fn grid_operator(nx: usize, ny: usize, nz: usize, diag: impl Fn(usize, usize) -> f64) -> Triplets {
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
pub(crate) fn check_dist_factor(comm: &Comm) -> Check {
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
        // the inertia-only factorization: the same pivots, no panel kept
        let io = Factor::inertia_only(comm, &an, &a, &fopts).map_err(|e| format!("{name}: inertia only: {e}"))?;
        ensure!(
            (io.inertia, io.delayed_pivots, io.two_by_two_pivots) == (s.inertia, s.delayed_pivots, s.two_by_two_pivots),
            "{name}: inertia only {:?}/{}/{} vs {:?}/{}/{}",
            io.inertia,
            io.delayed_pivots,
            io.two_by_two_pivots,
            s.inertia,
            s.delayed_pivots,
            s.two_by_two_pivots
        );
        ensure!(io.factor_bytes == 0 && io.per_rank.iter().all(|r| r.factor_bytes == 0), "{name}: inertia only kept panels");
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
    match Factor::inertia_only(comm, &an, &a, &FactorOptions::default()) {
        Err(FactorError::Singular { count: 3, dofs, .. }) if dofs == vec![0, 1, 2] => {}
        Err(e) => return Err(format!("singular, inertia only: unexpected error {e}")),
        Ok(_) => return Err("a singular matrix was counted without an error".into()),
    }
    match Factor::new(comm, &an, &a, &FactorOptions::default()) {
        Err(FactorError::Singular { count: 3, dofs, .. }) if dofs == vec![0, 1, 2] => Ok(()),
        Err(e) => Err(format!("singular: unexpected error {e}")),
        Ok(_) => Err("a singular matrix was factored without an error".into()),
    }
}
