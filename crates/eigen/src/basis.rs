//! A basis of vectors: block orthogonalization in the M- (or Euclidean) inner product.
//!
//! [`Orthogonalizer::project_out`] is block classical Gram–Schmidt against an existing
//! orthonormal basis with one re-orthogonalization when the DGKS criterion asks for it
//! (a column lost more than 1 − η of its norm, η = 1/√2); [`Orthogonalizer::orthonormalize`]
//! is SVQB applied twice inside the new block, rank-revealing: (nearly) dependent columns
//! are deflated and the returned R has fewer rows than the block has columns.

use std::time::Instant;

use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec, SpmmWorkspace};

use crate::EigenError;

/// The inner product ⟨x, y⟩ = xᵀ B y of a basis.
#[derive(Clone, Copy)]
pub enum InnerProduct<'a> {
    /// B = I
    Euclidean,
    /// B = M (symmetric positive semi-definite)
    Matrix(&'a DistCsr),
}

/// Block Gram–Schmidt and SVQB with deflation, counting its time.
pub struct Orthogonalizer<'a> {
    ip: InnerProduct<'a>,
    /// DGKS: re-orthogonalize when a column keeps less than η of its norm
    pub eta: f64,
    /// a column whose norm after projection is below this fraction of its norm before is
    /// dependent on the basis and deflated
    pub deflation_tol: f64,
    ws: SpmmWorkspace,
    /// seconds spent here
    pub time_s: f64,
    /// products with B
    pub n_products: usize,
}

/// W ≈ Q R with Q orthonormal (r columns) and R r × k.
pub struct Orthonormalized {
    pub q: DistMultiVec,
    pub r: Mat<f64>,
    /// B·Q from the last pass's product (scaled with Q), when asked for
    /// ([`Orthogonalizer::orthonormalize_with_image`]; the shift-invert operator applies M
    /// to the newest block); `None` otherwise and for B = I
    pub bq: Option<DistMultiVec>,
}

impl<'a> Orthogonalizer<'a> {
    pub fn new(ip: InnerProduct<'a>) -> Orthogonalizer<'a> {
        Orthogonalizer {
            ip,
            eta: std::f64::consts::FRAC_1_SQRT_2,
            deflation_tol: 1e-10,
            ws: SpmmWorkspace::default(),
            time_s: 0.0,
            n_products: 0,
        }
    }

    pub fn inner_product(&self) -> InnerProduct<'a> {
        self.ip
    }

    /// B X. Collective.
    pub fn apply_b(&mut self, comm: &Comm, x: &DistMultiVec) -> Result<DistMultiVec, EigenError> {
        match self.ip {
            InnerProduct::Euclidean => Ok(x.clone()),
            InnerProduct::Matrix(b) => {
                let mut y = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
                b.spmm_with(comm, x, &mut y, &mut self.ws)?;
                self.n_products += x.ncols();
                Ok(y)
            }
        }
    }

    /// The B-norms of the columns of X. Collective.
    pub fn norms(&mut self, comm: &Comm, x: &DistMultiVec) -> Result<Vec<f64>, EigenError> {
        let bx = self.apply_b(comm, x)?;
        Ok(DistMultiVec::column_dots(comm, x, &bx)?.into_iter().map(|d| d.max(0.0).sqrt()).collect())
    }

    /// XᵀBY. Collective.
    pub fn gram(&mut self, comm: &Comm, x: &DistMultiVec, y: &DistMultiVec) -> Result<Mat<f64>, EigenError> {
        let by = self.apply_b(comm, y)?;
        Ok(DistMultiVec::gram(comm, x, &by)?)
    }

    /// W ← (I − V VᵀB) W for a B-orthonormal V, twice when DGKS asks; returns the
    /// coefficients H = VᵀBW (summed over both passes) and the B-norms of W's columns
    /// before the projection. Collective.
    pub fn project_out(
        &mut self,
        comm: &Comm,
        v: &DistMultiVec,
        w: &mut DistMultiVec,
    ) -> Result<(Mat<f64>, Vec<f64>), EigenError> {
        let t = Instant::now();
        let k = w.ncols();
        let bw = self.apply_b(comm, w)?;
        let before: Vec<f64> = DistMultiVec::column_dots(comm, w, &bw)?.into_iter().map(|d| d.max(0.0)).collect();
        let mut h = Mat::<f64>::zeros(v.ncols(), k);
        if v.ncols() > 0 {
            let h1 = DistMultiVec::gram(comm, v, &bw)?;
            w.add_mul_small(-1.0, v, h1.as_ref())?;
            // Pythagoras in the B-norm: what is left of each column after the first pass
            let redo = (0..k).any(|c| {
                let lost: f64 = (0..v.ncols()).map(|i| h1[(i, c)] * h1[(i, c)]).sum();
                before[c] - lost < self.eta * self.eta * before[c]
            });
            h += &h1;
            if redo {
                let bw2 = self.apply_b(comm, w)?;
                let h2 = DistMultiVec::gram(comm, v, &bw2)?;
                w.add_mul_small(-1.0, v, h2.as_ref())?;
                h += &h2;
            }
        }
        self.time_s += t.elapsed().as_secs_f64();
        Ok((h, before.into_iter().map(f64::sqrt).collect()))
    }

    /// W = Q R, Q B-orthonormal, by SVQB twice. Columns whose B-norm is below
    /// `deflation_tol` × `reference` (their norm before projection; `None`: their own
    /// largest) or that are numerically dependent inside the block are deflated. Collective.
    pub fn orthonormalize(
        &mut self,
        comm: &Comm,
        w: &DistMultiVec,
        reference: Option<&[f64]>,
    ) -> Result<Orthonormalized, EigenError> {
        self.orthonormalize_impl(comm, w, reference, false)
    }

    /// [`Orthogonalizer::orthonormalize`], also returning B·Q (from the last pass's
    /// product, at the cost of one more tall-by-small product; `None` for B = I).
    /// Collective.
    pub fn orthonormalize_with_image(
        &mut self,
        comm: &Comm,
        w: &DistMultiVec,
        reference: Option<&[f64]>,
    ) -> Result<Orthonormalized, EigenError> {
        self.orthonormalize_impl(comm, w, reference, true)
    }

    fn orthonormalize_impl(
        &mut self,
        comm: &Comm,
        w: &DistMultiVec,
        reference: Option<&[f64]>,
        want_image: bool,
    ) -> Result<Orthonormalized, EigenError> {
        let t = Instant::now();
        let k = w.ncols();
        let mut q = w.clone();
        let mut r = Mat::<f64>::identity(k, k);
        let mut last_bq = None;
        // twice also for one column: after a projection with heavy cancellation the first
        // norm carries the M-norm's rounding (one pass made rank counts disagree at 1e-10)
        let passes = 2;
        for pass in 0..passes {
            let bq = self.apply_b(comm, &q)?;
            let mut g = DistMultiVec::gram(comm, &q, &bq)?;
            symmetrize(&mut g);
            let kq = q.ncols();
            let d: Vec<f64> = (0..kq).map(|c| g[(c, c)].max(0.0).sqrt()).collect();
            let dmax = d.iter().cloned().fold(0.0, f64::max);
            // the first pass drops columns that lost (almost) everything in the projection
            let keep_col: Vec<bool> = (0..kq)
                .map(|c| {
                    let refn = match (pass, reference) {
                        (0, Some(rf)) => rf[c],
                        _ => dmax,
                    };
                    d[c] > self.deflation_tol * refn && d[c] > 0.0
                })
                .collect();
            let dinv: Vec<f64> = (0..kq).map(|c| if keep_col[c] { 1.0 / d[c] } else { 0.0 }).collect();
            let gs = Mat::<f64>::from_fn(kq, kq, |i, j| g[(i, j)] * dinv[i] * dinv[j]);
            let evd = gs.self_adjoint_eigen(Side::Lower).map_err(|e| EigenError::Dense(format!("{e:?}")))?;
            let s = evd.S().column_vector();
            let u = evd.U();
            let smax = (0..kq).map(|i| s[i]).fold(0.0, f64::max);
            // eigenvalues of the scaled Gram matrix are squared singular values
            let kept: Vec<usize> = (0..kq).filter(|&i| smax > 0.0 && s[i] > 1e-14 * smax).collect();
            let rk = kept.len();
            // Q_new = Q D U_k Λ_k^{-1/2};   Q = Q_new Λ_k^{1/2} U_kᵀ D⁻¹
            let t_mat = Mat::<f64>::from_fn(kq, rk, |i, j| dinv[i] * u[(i, kept[j])] / s[kept[j]].sqrt());
            let r_step =
                Mat::<f64>::from_fn(rk, kq, |i, j| if keep_col[j] { s[kept[i]].sqrt() * u[(j, kept[i])] * d[j] } else { 0.0 });
            q = q.mul_small(t_mat.as_ref())?;
            if want_image && matches!(self.ip, InnerProduct::Matrix(_)) && pass + 1 == passes {
                last_bq = Some(bq.mul_small(t_mat.as_ref())?);
            }
            r = &r_step * &r;
        }
        self.time_s += t.elapsed().as_secs_f64();
        Ok(Orthonormalized { q, r, bq: last_bq })
    }
}

/// G ← (G + Gᵀ)/2.
pub fn symmetrize(g: &mut Mat<f64>) {
    let n = g.nrows();
    for i in 0..n {
        for j in 0..i {
            let a = 0.5 * (g[(i, j)] + g[(j, i)]);
            g[(i, j)] = a;
            g[(j, i)] = a;
        }
    }
}

/// Deterministic pseudo-random block: entry (i, c) depends only on the global row i, the
/// column c and the seed, so that every rank count gives the same vectors.
pub fn random_block(comm: &Comm, map: &femor_distmat::RowMap, k: usize, seed: u64) -> DistMultiVec {
    DistMultiVec::from_fn(comm, map.clone(), k, |i, c| {
        let mut z = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (c as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9) ^ seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    })
}
