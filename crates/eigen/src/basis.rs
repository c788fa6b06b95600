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
    /// seconds of those products (also inside `time_s` where a step made them)
    pub time_products_s: f64,
}

/// W ≈ Q R with Q orthonormal (r columns) and R r × k.
pub struct Orthonormalized {
    pub q: DistMultiVec,
    pub r: Mat<f64>,
    /// B·Q from the last pass's product (transformed with Q), when asked for
    /// ([`Orthogonalizer::orthonormalize_with_image`] with B = M,
    /// [`Orthogonalizer::orthonormalize_imaged`]); `None` otherwise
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
            time_products_s: 0.0,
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
                let t = Instant::now();
                let mut y = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
                b.spmm_with(comm, x, &mut y, &mut self.ws)?;
                self.n_products += x.ncols();
                self.time_products_s += t.elapsed().as_secs_f64();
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
            h += &h1;
            if self.needs_redo(&h1, &before) {
                let bw2 = self.apply_b(comm, w)?;
                let h2 = DistMultiVec::gram(comm, v, &bw2)?;
                w.add_mul_small(-1.0, v, h2.as_ref())?;
                h += &h2;
            }
        }
        self.time_s += t.elapsed().as_secs_f64();
        Ok((h, before.into_iter().map(f64::sqrt).collect()))
    }

    /// [`Orthogonalizer::project_out`] with the B-images kept: `bv` = B·V and `bw` = B·W
    /// on entry, and BW ← BW − BV·H with W. Without a DGKS redo the update is accurate (W
    /// kept at least η of its norm) and no product with B is made; a redo takes a fresh
    /// product, since after heavy cancellation the updated image has lost its relative
    /// accuracy. Collective.
    pub fn project_out_imaged(
        &mut self,
        comm: &Comm,
        v: &DistMultiVec,
        bv: &DistMultiVec,
        w: &mut DistMultiVec,
        bw: &mut DistMultiVec,
    ) -> Result<(Mat<f64>, Vec<f64>), EigenError> {
        let t = Instant::now();
        let k = w.ncols();
        let before: Vec<f64> = DistMultiVec::column_dots(comm, w, bw)?.into_iter().map(|d| d.max(0.0)).collect();
        let mut h = Mat::<f64>::zeros(v.ncols(), k);
        if v.ncols() > 0 {
            let h1 = DistMultiVec::gram(comm, v, bw)?;
            w.add_mul_small(-1.0, v, h1.as_ref())?;
            h += &h1;
            if self.needs_redo(&h1, &before) {
                *bw = self.apply_b(comm, w)?;
                let h2 = DistMultiVec::gram(comm, v, bw)?;
                w.add_mul_small(-1.0, v, h2.as_ref())?;
                bw.add_mul_small(-1.0, bv, h2.as_ref())?;
                h += &h2;
            } else {
                bw.add_mul_small(-1.0, bv, h1.as_ref())?;
            }
        }
        self.time_s += t.elapsed().as_secs_f64();
        Ok((h, before.into_iter().map(f64::sqrt).collect()))
    }

    /// DGKS by Pythagoras in the B-norm: whether a column kept less than η of its norm
    /// (squared norms `before`) after the projection with coefficients `h`.
    fn needs_redo(&self, h: &Mat<f64>, before: &[f64]) -> bool {
        (0..h.ncols()).any(|c| {
            let lost: f64 = (0..h.nrows()).map(|i| h[(i, c)] * h[(i, c)]).sum();
            before[c] - lost < self.eta * self.eta * before[c]
        })
    }

    /// [`Orthogonalizer::orthonormalize`] from W and its image `bw` = B·W, returning B·Q.
    /// The first pass uses `bw`; the second reuses the first pass's updated image when
    /// that pass was well conditioned (the scaled Gram matrix's smallest kept eigenvalue
    /// at least η⁴ = 1/4 of its largest, so the update amplifies rounding at most
    /// twofold), and makes a fresh product otherwise. Collective.
    pub fn orthonormalize_imaged(
        &mut self,
        comm: &Comm,
        w: &DistMultiVec,
        bw: DistMultiVec,
        reference: Option<&[f64]>,
    ) -> Result<Orthonormalized, EigenError> {
        self.orthonormalize_impl(comm, w, Some(bw), reference, true)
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
        self.orthonormalize_impl(comm, w, None, reference, false)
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
        self.orthonormalize_impl(comm, w, None, reference, true)
    }

    fn orthonormalize_impl(
        &mut self,
        comm: &Comm,
        w: &DistMultiVec,
        image: Option<DistMultiVec>,
        reference: Option<&[f64]>,
        want_image: bool,
    ) -> Result<Orthonormalized, EigenError> {
        let t = Instant::now();
        let k = w.ncols();
        let imaged = image.is_some();
        let mut q = w.clone();
        let mut r = Mat::<f64>::identity(k, k);
        let mut last_bq = None;
        // B·Q for the next pass, where it is known
        let mut next_bq = image;
        // twice also for one column: after a projection with heavy cancellation the first
        // norm carries the M-norm's rounding (one pass made rank counts disagree at 1e-10)
        let passes = 2;
        for pass in 0..passes {
            let bq = match next_bq.take() {
                Some(bq) => bq,
                None => self.apply_b(comm, &q)?,
            };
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
            let last = pass + 1 == passes;
            let smin = kept.iter().map(|&i| s[i]).fold(f64::INFINITY, f64::min);
            let well_conditioned = rk > 0 && smin >= self.eta.powi(4) * smax;
            if last && (imaged || (want_image && matches!(self.ip, InnerProduct::Matrix(_)))) {
                last_bq = Some(bq.mul_small(t_mat.as_ref())?);
            } else if !last && imaged && well_conditioned {
                next_bq = Some(bq.mul_small(t_mat.as_ref())?);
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
