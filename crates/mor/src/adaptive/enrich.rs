//! The reference model of the error estimate: the basis V enriched with the full
//! model's solutions X_c = (K − ω_c²M)⁻¹B at the check points. Their part Q = X_c − VVᵀMX_c
//! M-orthogonal to V is kept explicitly, with its images MQ and KQ, and updated as V grows
//! (a new block ΔV, M-orthonormal and M-orthogonal to V, only takes its own part out), so
//! no step multiplies K or M by the whole basis again.

use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec};

use crate::MorError;

/// A complement column below this fraction of its original M-norm lies in span V (for
/// collocated outputs the TF error it stands for is of the order of its square); smaller
/// ones make W a model of noise directions, whose spurious poles the estimate would chase.
const DROP: f64 = 1e-6;
/// A column whose M-norm fell below this fraction of its norm when its images were last
/// computed gets them recomputed: updated by cancellation, they would no longer belong to
/// it (and W would not be a Galerkin model of any subspace).
const REANCHOR: f64 = 1e-3;
/// Directions of the scaled complement Gram matrix below this eigenvalue are dependent.
const GRAM_TOL: f64 = 1e-8;

/// Q = (I − VVᵀM)X_c with MQ and KQ.
pub struct Enrichment {
    q: DistMultiVec,
    mq: DistMultiVec,
    kq: DistMultiVec,
    /// M-norms of the columns of X_c
    norm0: Vec<f64>,
    /// M-norms of the columns when their images were last computed
    anchor: Vec<f64>,
}

/// The reduced matrices of the reference model W = [V, QZ] (QZ M-orthonormal).
pub struct Reference {
    pub kr: Mat<f64>,
    pub br: Mat<f64>,
    pub cr: Mat<f64>,
}

impl Enrichment {
    /// From the solutions `x` (N × m) and the basis `v` with its images `mv` = MV and
    /// `kv` = KV. Collective.
    pub fn new(
        comm: &Comm,
        k: &DistCsr,
        m: &DistCsr,
        x: DistMultiVec,
        v: &DistMultiVec,
        mv: &DistMultiVec,
        kv: &DistMultiVec,
    ) -> Result<Enrichment, MorError> {
        let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        m.spmm(comm, &x, &mut mx)?;
        let mut kx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        k.spmm(comm, &x, &mut kx)?;
        let norm0: Vec<f64> = DistMultiVec::column_dots(comm, &x, &mx)?.into_iter().map(|d| d.max(0.0).sqrt()).collect();
        let anchor = norm0.clone();
        let mut e = Enrichment { q: x, mq: mx, kq: kx, norm0, anchor };
        e.project(comm, v, mv, kv)?;
        Ok(e)
    }

    /// Adds solutions `x` (N × p) at a new check point: their part M-orthogonal to the
    /// M-orthonormal `v`, with fresh images. Collective.
    pub fn add(&mut self, comm: &Comm, k: &DistCsr, m: &DistCsr, x: DistMultiVec, v: &DistMultiVec) -> Result<(), MorError> {
        let mut x = x;
        let mut orth = femor_eigen::Orthogonalizer::new(femor_eigen::InnerProduct::Matrix(m));
        let (_, before) = orth.project_out(comm, v, &mut x)?;
        orth.project_out(comm, v, &mut x)?;
        let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        m.spmm(comm, &x, &mut mx)?;
        let mut kx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        k.spmm(comm, &x, &mut kx)?;
        let now: Vec<f64> = DistMultiVec::column_dots(comm, &x, &mx)?.into_iter().map(|d| d.max(0.0).sqrt()).collect();
        self.q.append(&x)?;
        self.mq.append(&mx)?;
        self.kq.append(&kx)?;
        self.norm0.extend(before);
        self.anchor.extend(now);
        Ok(())
    }

    /// Q ← Q − ΔV(ΔVᵀMQ) with the images, twice (one pass loses the orthogonality that
    /// cancellation leaves). Collective.
    pub fn project(&mut self, comm: &Comm, dv: &DistMultiVec, mdv: &DistMultiVec, kdv: &DistMultiVec) -> Result<(), MorError> {
        if dv.ncols() == 0 {
            return Ok(());
        }
        for _ in 0..2 {
            let c = DistMultiVec::gram(comm, dv, &self.mq)?;
            self.q.add_mul_small(-1.0, dv, c.as_ref())?;
            self.mq.add_mul_small(-1.0, mdv, c.as_ref())?;
            self.kq.add_mul_small(-1.0, kdv, c.as_ref())?;
        }
        Ok(())
    }

    /// Recomputes MQ and KQ of the columns that shrank below [`REANCHOR`] of their anchor
    /// (and are still kept). Collective.
    pub fn reanchor(&mut self, comm: &Comm, k: &DistCsr, m: &DistCsr) -> Result<(), MorError> {
        let norms: Vec<f64> =
            DistMultiVec::column_dots(comm, &self.q, &self.mq)?.into_iter().map(|d| d.max(0.0).sqrt()).collect();
        let cols: Vec<usize> =
            (0..norms.len()).filter(|&i| norms[i] < REANCHOR * self.anchor[i] && norms[i] > DROP * self.norm0[i]).collect();
        if cols.is_empty() {
            return Ok(());
        }
        let x = self.q.select_columns(&cols);
        let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        m.spmm(comm, &x, &mut mx)?;
        let mut kx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        k.spmm(comm, &x, &mut kx)?;
        for (c, &i) in cols.iter().enumerate() {
            self.mq.col_mut(i).copy_from_slice(mx.col(c));
            self.kq.col_mut(i).copy_from_slice(kx.col(c));
        }
        let fresh = DistMultiVec::column_dots(comm, &x, &mx)?;
        for (c, &i) in cols.iter().enumerate() {
            self.anchor[i] = fresh[c].max(0.0).sqrt();
        }
        Ok(())
    }

    /// W's Kr, Br, Cr from V's (`kr`, `br`, `cr`), the inputs `b` and outputs `ct` (Cᵀ;
    /// `None`: C = Bᵀ). Collective.
    pub fn reference(
        &self,
        comm: &Comm,
        v: &DistMultiVec,
        (kr, br, cr): (&Mat<f64>, &Mat<f64>, &Mat<f64>),
        b: &DistMultiVec,
        ct: Option<&DistMultiVec>,
    ) -> Result<Reference, MorError> {
        let z = self.orthonormalizer(comm)?;
        let n = kr.nrows();
        let w = z.ncols();
        let kvq = DistMultiVec::gram(comm, v, &self.kq)? * &z;
        let kqq = z.transpose() * DistMultiVec::gram(comm, &self.q, &self.kq)? * &z;
        let bq = z.transpose() * DistMultiVec::gram(comm, &self.q, b)?;
        let cq = DistMultiVec::gram(comm, ct.unwrap_or(b), &self.q)? * &z;
        let kw = Mat::from_fn(n + w, n + w, |i, j| match (i < n, j < n) {
            (true, true) => kr[(i, j)],
            (true, false) => kvq[(i, j - n)],
            (false, true) => kvq[(j, i - n)],
            (false, false) => 0.5 * (kqq[(i - n, j - n)] + kqq[(j - n, i - n)]),
        });
        let p = br.ncols();
        let bw = Mat::from_fn(n + w, p, |i, j| if i < n { br[(i, j)] } else { bq[(i - n, j)] });
        let q = cr.nrows();
        let cw = Mat::from_fn(q, n + w, |i, j| if j < n { cr[(i, j)] } else { cq[(i, j - n)] });
        Ok(Reference { kr: kw, br: bw, cr: cw })
    }

    /// Z with QZ M-orthonormal: the columns still outside span V scaled to unit M-norm,
    /// then the dependent directions of their Gram matrix dropped. Collective.
    fn orthonormalizer(&self, comm: &Comm) -> Result<Mat<f64>, MorError> {
        let g = DistMultiVec::gram(comm, &self.q, &self.mq)?;
        let keep: Vec<usize> = (0..g.nrows()).filter(|&i| g[(i, i)].max(0.0).sqrt() > DROP * self.norm0[i]).collect();
        let m = g.nrows();
        if keep.is_empty() {
            return Ok(Mat::zeros(m, 0));
        }
        let s: Vec<f64> = keep.iter().map(|&i| 1.0 / g[(i, i)].sqrt()).collect();
        let l = keep.len();
        let gs = Mat::from_fn(l, l, |a, c| {
            let (i, j) = (keep[a], keep[c]);
            0.5 * (g[(i, j)] + g[(j, i)]) * s[a] * s[c]
        });
        let evd = gs.self_adjoint_eigen(Side::Lower).map_err(|e| MorError::Invalid(format!("reference model: {e:?}")))?;
        let lam: Vec<f64> = (0..l).map(|i| evd.S().column_vector()[i]).collect();
        let top = lam.iter().cloned().fold(0.0, f64::max);
        let dirs: Vec<usize> = (0..l).filter(|&i| lam[i] > GRAM_TOL * top).collect();
        let u = evd.U();
        Ok(Mat::from_fn(m, dirs.len(), |i, c| match keep.iter().position(|&k| k == i) {
            Some(a) => s[a] * u[(a, dirs[c])] / lam[dirs[c]].sqrt(),
            None => 0.0,
        }))
    }
}
