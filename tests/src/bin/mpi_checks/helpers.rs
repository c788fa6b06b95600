//! Shared pieces of the checks: maps, random matrices and their dense references.

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::Check;

/// An uneven map: rank r gets weight r + 1, and rank 1 owns no rows when there are ≥ 3 ranks.
pub(crate) fn uneven_map(n: usize, p: usize) -> RowMap {
    let w: Vec<usize> = (0..p).map(|r| if p >= 3 && r == 1 { 0 } else { r + 1 }).collect();
    let tot: usize = w.iter().sum();
    let mut off = vec![0usize];
    for r in 0..p {
        let next = if r + 1 == p { n } else { off[r] + n * w[r] / tot };
        off.push(next);
    }
    RowMap::from_offsets(off).unwrap()
}

pub(crate) struct Triplets {
    pub(crate) r: Vec<usize>,
    pub(crate) c: Vec<usize>,
    pub(crate) v: Vec<f64>,
}

/// A random nrows × ncols matrix (same on every rank) whose rows touch every rank's columns.
pub(crate) fn random_matrix(nrows: usize, cols: &RowMap, density: f64, seed: u64, symmetric: bool) -> Triplets {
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

pub(crate) fn dense(nrows: usize, ncols: usize, t: &Triplets) -> Mat<f64> {
    let mut a = Mat::<f64>::zeros(nrows, ncols);
    for k in 0..t.r.len() {
        a[(t.r[k], t.c[k])] += t.v[k];
    }
    a
}

/// This rank's share of a replicated triplet list: every p-th entry, so that triplets
/// mostly sit on ranks that do not own their rows.
pub(crate) fn my_share(comm: &Comm, t: &Triplets) -> Triplets {
    let (r, p) = (comm.rank(), comm.size());
    let keep = |k: &usize| k % p == r;
    Triplets {
        r: (0..t.r.len()).filter(keep).map(|k| t.r[k]).collect(),
        c: (0..t.r.len()).filter(keep).map(|k| t.c[k]).collect(),
        v: (0..t.r.len()).filter(keep).map(|k| t.v[k]).collect(),
    }
}

pub(crate) fn assemble(comm: &Comm, rows: &RowMap, cols: &RowMap, t: &Triplets) -> Result<DistCsr, String> {
    let s = my_share(comm, t);
    DistCsr::from_triplets(comm, rows.clone(), cols.clone(), &s.r, &s.c, &s.v).map_err(|e| e.to_string())
}

pub(crate) fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Compares this rank's rows of a block with the matching rows of a dense reference.
pub(crate) fn compare_local(x: &DistMultiVec, full: &Mat<f64>, tol: f64, what: &str) -> Check {
    let s = x.local_start();
    for c in 0..x.ncols() {
        for (i, &v) in x.col(c).iter().enumerate() {
            ensure!(close(v, full[(s + i, c)], tol), "{what}: entry ({}, {c}) = {v}, reference {}", s + i, full[(s + i, c)]);
        }
    }
    Ok(())
}
