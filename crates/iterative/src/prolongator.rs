//! Prolongators of smoothed aggregation and the Galerkin coarse operator.
//!
//! The tentative prolongator P₀ restricts the near-null space B to each aggregate and
//! orthonormalizes it there (B_a = Q_a R_a): P₀ = blockdiag(Q_a) reproduces B exactly
//! (P₀ R = B), and R becomes the coarse level's near-null space. One damped Jacobi step
//! P = (I − ω D⁻¹A) P₀, ω = 4/(3ρ(D⁻¹A)), smooths its columns so that the coarse space
//! approximates the low-energy modes well; A_c = Pᵀ A P.

use femor_distmat::{Comm, DistCsr, DistMultiVec, ReduceOp, RowMap, SpmmWorkspace};

use crate::aggregate::Aggregates;
use crate::nullspace::NodeBlocks;
use crate::IterError;

/// The tentative prolongator of one level and what the next level inherits.
pub struct Tentative {
    pub p: DistCsr,
    /// the coarse near-null space R (coarse rows × columns of B)
    pub coarse_null: DistMultiVec,
    /// one coarse node per aggregate
    pub coarse_blocks: NodeBlocks,
}

/// Relative size below which a near-null-space column of an aggregate counts as
/// dependent on the previous ones (an aggregate of one node cannot hold six motions).
const DEPENDENT: f64 = 1e-10;

/// P₀ and R from the aggregates of this rank's nodes. Collective.
pub fn tentative_prolongator(
    comm: &Comm,
    fine_map: &RowMap,
    blocks: &NodeBlocks,
    aggs: &Aggregates,
    null: &DistMultiVec,
) -> Result<Tentative, IterError> {
    let nloc = blocks.nrows();
    let nb = null.ncols();
    // the local rows of each aggregate
    let mut agg_ptr = vec![0usize; aggs.count + 1];
    for v in 0..blocks.count() {
        agg_ptr[aggs.of_node[v] as usize + 1] += blocks.ptr[v + 1] - blocks.ptr[v];
    }
    for a in 0..aggs.count {
        agg_ptr[a + 1] += agg_ptr[a];
    }
    let mut agg_rows = vec![0usize; nloc];
    let mut fill = agg_ptr.clone();
    for v in 0..blocks.count() {
        let a = aggs.of_node[v] as usize;
        for i in blocks.ptr[v]..blocks.ptr[v + 1] {
            agg_rows[fill[a]] = i;
            fill[a] += 1;
        }
    }
    // per aggregate: Q (its rows × k) and R (k × nb) by modified Gram–Schmidt, twice
    let mut q_of_row: Vec<Vec<f64>> = vec![Vec::new(); nloc];
    let mut coarse_cols_of_row: Vec<std::ops::Range<usize>> = vec![0..0; nloc];
    let mut r_blocks: Vec<Vec<[f64; 8]>> = Vec::with_capacity(aggs.count);
    let mut coarse_ptr = vec![0usize];
    if nb > 8 {
        return Err(IterError::Invalid(format!("a near-null space of {nb} columns (at most 8 supported)")));
    }
    for a in 0..aggs.count {
        let rows = &agg_rows[agg_ptr[a]..agg_ptr[a + 1]];
        let m = rows.len();
        let mut cols: Vec<Vec<f64>> = (0..nb).map(|c| rows.iter().map(|&i| null.col(c)[i]).collect()).collect();
        let mut q: Vec<Vec<f64>> = Vec::new();
        // r[j][c]: coefficient of q_j in column c
        let mut r: Vec<[f64; 8]> = Vec::new();
        for c in 0..nb {
            let norm0 = cols[c].iter().map(|x| x * x).sum::<f64>().sqrt();
            let mut coef = vec![0.0; q.len()];
            for _pass in 0..2 {
                for (j, qj) in q.iter().enumerate() {
                    let d: f64 = qj.iter().zip(&cols[c]).map(|(x, y)| x * y).sum();
                    coef[j] += d;
                    for (y, x) in cols[c].iter_mut().zip(qj) {
                        *y -= d * x;
                    }
                }
            }
            for (j, &cj) in coef.iter().enumerate() {
                r[j][c] = cj;
            }
            let norm = cols[c].iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm0 > 0.0 && norm > DEPENDENT * norm0 && q.len() < m {
                let qc: Vec<f64> = cols[c].iter().map(|x| x / norm).collect();
                let mut rc = [0.0; 8];
                rc[c] = norm;
                r.push(rc);
                q.push(qc);
            }
        }
        let k = q.len();
        let c0 = *coarse_ptr.last().unwrap();
        for (t, &i) in rows.iter().enumerate() {
            q_of_row[i] = q.iter().map(|qj| qj[t]).collect();
            coarse_cols_of_row[i] = c0..c0 + k;
        }
        coarse_ptr.push(c0 + k);
        r_blocks.push(r);
    }
    let n_coarse_local = *coarse_ptr.last().unwrap();
    let coarse_map = RowMap::from_local_lens(comm, n_coarse_local);
    let cstart = coarse_map.start(comm.rank());
    let mut indptr = vec![0usize];
    let mut gcols = Vec::with_capacity(nloc * nb);
    let mut vals = Vec::with_capacity(nloc * nb);
    for i in 0..nloc {
        for (t, c) in coarse_cols_of_row[i].clone().enumerate() {
            gcols.push(cstart + c);
            vals.push(q_of_row[i][t]);
        }
        indptr.push(gcols.len());
    }
    let p = DistCsr::from_local_rows(comm, fine_map.clone(), coarse_map.clone(), indptr, gcols, vals)?;
    let mut cdata = vec![0.0; n_coarse_local * nb];
    for (a, r) in r_blocks.iter().enumerate() {
        for (j, rj) in r.iter().enumerate() {
            for c in 0..nb {
                cdata[coarse_ptr[a] + j + c * n_coarse_local] = rj[c];
            }
        }
    }
    let coarse_null = DistMultiVec::from_local(comm, coarse_map, nb, cdata)?;
    Ok(Tentative { p, coarse_null, coarse_blocks: NodeBlocks { ptr: coarse_ptr } })
}

/// The inverse of A's diagonal; a non-positive entry is an error naming its row.
pub fn inverse_diagonal(comm: &Comm, a: &DistCsr) -> Result<Vec<f64>, IterError> {
    let d = a.diagonal();
    let start = a.row_map().start(comm.rank());
    let bad = d.iter().position(|&x| x.is_nan() || x <= 0.0);
    let ok = comm.all_ok(bad.is_none());
    if let Some(i) = bad {
        return Err(IterError::NotPositiveDiagonal { row: start + i, value: d[i] });
    }
    if !ok {
        return Err(IterError::Invalid("another rank holds a non-positive diagonal entry".into()));
    }
    Ok(d.iter().map(|x| 1.0 / x).collect())
}

/// An estimate of λ_max(D⁻¹A) from the power method (Rayleigh quotients xᵀAx / xᵀDx, a
/// lower bound that converges from below). Collective.
pub fn estimate_lambda_max(comm: &Comm, a: &DistCsr, inv_diag: &[f64], iterations: usize) -> Result<f64, IterError> {
    let map = a.row_map().clone();
    // a fixed pseudo-random start, the same for any number of ranks
    let mut x = DistMultiVec::from_fn(comm, map.clone(), 1, |i, _| {
        let h = (i as u64 ^ 0x9e37_79b9_7f4a_7c15).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        ((h >> 11) as f64 / (1u64 << 53) as f64) + 0.5
    });
    let mut ax = DistMultiVec::zeros(comm, map.clone(), 1);
    let mut ws = SpmmWorkspace::default();
    let mut lambda = 0.0;
    for _ in 0..iterations.max(1) {
        a.spmm_with(comm, &x, &mut ax, &mut ws)?;
        let xax: f64 = x.col(0).iter().zip(ax.col(0)).map(|(p, q)| p * q).sum();
        let xdx: f64 = x.col(0).iter().zip(inv_diag).map(|(p, d)| p * p / d).sum();
        let (xax, xdx) = (comm.allreduce(xax, ReduceOp::Sum), comm.allreduce(xdx, ReduceOp::Sum));
        if xdx <= 0.0 {
            break;
        }
        lambda = xax / xdx;
        // x ← D⁻¹ A x, normalized
        for (p, (q, d)) in x.col_mut(0).iter_mut().zip(ax.col(0).iter().zip(inv_diag)) {
            *p = q * d;
        }
        let nrm = x.column_norms(comm)[0];
        if nrm == 0.0 {
            break;
        }
        x.scale(1.0 / nrm);
    }
    Ok(lambda)
}

/// P = (I − ω D⁻¹A) P₀. Collective.
pub fn smooth_prolongator(comm: &Comm, a: &DistCsr, inv_diag: &[f64], omega: f64, p0: &DistCsr) -> Result<DistCsr, IterError> {
    let mut ap = a.matmul(comm, p0)?;
    let s: Vec<f64> = inv_diag.iter().map(|d| -omega * d).collect();
    ap.scale_rows(&s);
    let (p, _) = DistCsr::linear_combination(comm, 1.0, p0, 1.0, &ap)?;
    Ok(p)
}

/// A_c = Pᵀ A P, made exactly symmetric ((C + Cᵀ)/2 removes the rounding asymmetry),
/// and R = Pᵀ. Collective.
pub fn galerkin(comm: &Comm, a: &DistCsr, p: &DistCsr) -> Result<(DistCsr, DistCsr), IterError> {
    let ap = a.matmul(comm, p)?;
    let r = p.transpose(comm)?;
    let c = r.matmul(comm, &ap)?;
    drop(ap);
    let ct = c.transpose(comm)?;
    let (sym, _) = DistCsr::linear_combination(comm, 0.5, &c, 0.5, &ct)?;
    Ok((sym.with_symmetric(true), r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregate::{aggregate, strong_node_graph};
    use crate::testing::laplace;

    #[test]
    fn tentative_prolongator_reproduces_the_near_null_space() {
        let comm = Comm::single();
        let n = 20;
        let a = laplace(&comm, n);
        let blocks = NodeBlocks::uniform(n, 1);
        let g = strong_node_graph(&a, &blocks, 0.0);
        let aggs = aggregate(&g);
        // constants and linears
        let null = DistMultiVec::from_fn(&comm, a.row_map().clone(), 2, |i, c| if c == 0 { 1.0 } else { i as f64 });
        let t = tentative_prolongator(&comm, a.row_map(), &blocks, &aggs, &null).unwrap();
        // P₀ R = B
        let mut pr = DistMultiVec::zeros(&comm, a.row_map().clone(), 2);
        t.p.spmm(&comm, &t.coarse_null, &mut pr).unwrap();
        for c in 0..2 {
            for i in 0..n {
                assert!((pr.col(c)[i] - null.col(c)[i]).abs() < 1e-12);
            }
        }
        // orthonormal columns: P₀ᵀP₀ = I
        let pt = t.p.transpose(&comm).unwrap();
        let ptp = pt.matmul(&comm, &t.p).unwrap();
        for i in 0..ptp.nrows() {
            for (j, v) in ptp.row(i) {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-12);
            }
        }
        // λ_max(D⁻¹A) of the 1D Laplacian is just below 2
        let dinv = inverse_diagonal(&comm, &a).unwrap();
        let lam = estimate_lambda_max(&comm, &a, &dinv, 60).unwrap();
        assert!(lam > 1.9 && lam < 2.0, "{lam}");
        // the Galerkin operator is symmetric positive definite and smaller
        let p = smooth_prolongator(&comm, &a, &dinv, 4.0 / 3.0 / lam, &t.p).unwrap();
        let (ac, _) = galerkin(&comm, &a, &p).unwrap();
        assert_eq!(ac.nrows(), t.coarse_null.nrows());
        assert_eq!(ac.nrows(), 2 * aggs.count);
        assert!(ac.symmetry_error(&comm).unwrap() == 0.0);
    }
}
