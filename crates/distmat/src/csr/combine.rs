//! Linear combinations αA + βB over the union of the patterns, and the plan that refills
//! them.

use rayon::prelude::*;

use super::matrix::DistCsr;
use crate::comm::Comm;
use crate::error::DistError;

const NONE: usize = usize::MAX;

impl DistCsr {
    /// For each stored entry of this matrix, the index of the same entry in `b` (or `NONE`);
    /// `None` when `b` has an entry outside this matrix's pattern. Local (no messages).
    pub(super) fn places_of(&self, b: &DistCsr) -> Option<Vec<usize>> {
        let mut pos = vec![NONE; self.local_nnz()];
        let mut row: Vec<(usize, usize)> = Vec::new();
        for i in 0..self.local_nrows() {
            row.clear();
            row.extend((self.indptr[i]..self.indptr[i + 1]).map(|k| (self.global_col(self.cols[k]), k)));
            row.sort_unstable();
            for kb in b.indptr[i]..b.indptr[i + 1] {
                let g = b.global_col(b.cols[kb]);
                let t = row.binary_search_by_key(&g, |e| e.0).ok()?;
                pos[row[t].1] = kb;
            }
        }
        Some(pos)
    }

    /// αA + βB over the union of the patterns, and the plan that refills it for new α, β
    /// (how A = K − σM is formed once and updated for every shift). Collective.
    pub fn linear_combination(
        comm: &Comm,
        alpha: f64,
        a: &DistCsr,
        beta: f64,
        b: &DistCsr,
    ) -> Result<(DistCsr, CombinationPlan), DistError> {
        if a.row_map != b.row_map || a.col_map != b.col_map {
            return Err(DistError::MapMismatch { what: "αA + βB needs A and B distributed alike".into() });
        }
        // K and M of one mesh share their pattern, or M's lies inside K's: then C keeps A's
        // pattern, and a map of places (one index per entry of C, more than C's own column
        // index) is needed for B's entries at most
        let b_in_a =
            if a.indptr == b.indptr && a.cols == b.cols && a.ghosts == b.ghosts { Some(None) } else { a.places_of(b).map(Some) };
        if comm.all_ok(b_in_a.is_some()) {
            let b_pos = b_in_a.unwrap_or_default();
            let plan = CombinationPlan { a_nnz: a.local_nnz(), b_nnz: b.local_nnz(), a_pos: None, b_pos };
            let mut c = a.clone().with_symmetric(a.symmetric && b.symmetric);
            plan.refill(alpha, a, beta, b, &mut c)?;
            return Ok((c, plan));
        }
        let nloc = a.local_nrows();
        let mut indptr = vec![0usize; nloc + 1];
        let mut gcols = Vec::with_capacity(a.local_nnz().max(b.local_nnz()));
        let mut ra: Vec<(usize, usize)> = Vec::new();
        let mut rb: Vec<(usize, usize)> = Vec::new();
        for i in 0..nloc {
            ra.clear();
            rb.clear();
            ra.extend((a.indptr[i]..a.indptr[i + 1]).map(|k| (a.global_col(a.cols[k]), k)));
            rb.extend((b.indptr[i]..b.indptr[i + 1]).map(|k| (b.global_col(b.cols[k]), k)));
            ra.sort_unstable();
            rb.sort_unstable();
            let (mut p, mut q) = (0, 0);
            while p < ra.len() || q < rb.len() {
                let ca = ra.get(p).map(|e| e.0).unwrap_or(usize::MAX);
                let cb = rb.get(q).map(|e| e.0).unwrap_or(usize::MAX);
                let c = ca.min(cb);
                gcols.push(c);
                if ca == c {
                    p += 1;
                }
                if cb == c {
                    q += 1;
                }
            }
            indptr[i + 1] = gcols.len();
        }
        let nnz = gcols.len();
        let c = DistCsr::from_local_rows(comm, a.row_map.clone(), a.col_map.clone(), indptr, gcols, vec![0.0; nnz])?;
        // where each stored entry of C comes from in A and B
        let mut a_pos = vec![NONE; nnz];
        let mut b_pos = vec![NONE; nnz];
        for i in 0..nloc {
            ra.clear();
            rb.clear();
            ra.extend((a.indptr[i]..a.indptr[i + 1]).map(|k| (a.global_col(a.cols[k]), k)));
            rb.extend((b.indptr[i]..b.indptr[i + 1]).map(|k| (b.global_col(b.cols[k]), k)));
            ra.sort_unstable();
            rb.sort_unstable();
            for k in c.indptr[i]..c.indptr[i + 1] {
                let g = c.global_col(c.cols[k]);
                if let Ok(t) = ra.binary_search_by_key(&g, |e| e.0) {
                    a_pos[k] = ra[t].1;
                }
                if let Ok(t) = rb.binary_search_by_key(&g, |e| e.0) {
                    b_pos[k] = rb[t].1;
                }
            }
        }
        let plan = CombinationPlan { a_nnz: a.local_nnz(), b_nnz: b.local_nnz(), a_pos: Some(a_pos), b_pos: Some(b_pos) };
        let mut c = c.with_symmetric(a.symmetric && b.symmetric);
        plan.refill(alpha, a, beta, b, &mut c)?;
        Ok((c, plan))
    }
}

/// Positions that refill αA + βB into the union pattern without searching.
#[derive(Clone, Debug)]
pub struct CombinationPlan {
    pub(super) a_nnz: usize,
    pub(super) b_nnz: usize,
    /// where each entry of C comes from in A and in B (`NONE`: not there); `None` where C
    /// has that matrix's pattern (entry k of C is its entry k)
    pub(super) a_pos: Option<Vec<usize>>,
    pub(super) b_pos: Option<Vec<usize>>,
}

impl CombinationPlan {
    /// c ← αA + βB in place (A, B must be the matrices the plan was made from).
    pub fn refill(&self, alpha: f64, a: &DistCsr, beta: f64, b: &DistCsr, c: &mut DistCsr) -> Result<(), DistError> {
        let c_nnz = self.a_pos.as_ref().map_or(self.a_nnz, Vec::len);
        if a.local_nnz() != self.a_nnz || b.local_nnz() != self.b_nnz || c.local_nnz() != c_nnz {
            return Err(DistError::DimMismatch {
                what: "matrices differ from the ones the combination plan was built for".into(),
            });
        }
        let term = |pos: &Option<Vec<usize>>, m: &DistCsr, k: usize| match pos {
            None => m.vals[k],
            Some(p) if p[k] == NONE => 0.0,
            Some(p) => m.vals[p[k]],
        };
        c.vals.par_iter_mut().enumerate().with_min_len(4096).for_each(|(k, v)| {
            *v = alpha * term(&self.a_pos, a, k) + beta * term(&self.b_pos, b, k);
        });
        Ok(())
    }
}
