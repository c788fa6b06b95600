//! Damped transfer functions with Rayleigh damping D = αM + βK:
//! G(f) = C(K + iωD − ω²M)⁻¹B, complex.
//!
//! femor's multifrontal LDLᵀ is real. For the full model, A = A_r + iA_i with
//! A_r = K − ω²M and A_i = ωD (both symmetric) is solved through its real equivalent of
//! order 2N, the symmetric indefinite
//! [[A_r, A_i], [A_i, −A_r]] [x_r; −x_i] = [b; 0],
//! stored with the two parts of each DOF next to each other, so that its graph is K's with
//! every entry a 2 × 2 block (METIS orders it as it orders K). Its factor holds four times
//! K − ω²M's entries and costs about eight times its flops; it is factored once per
//! frequency with one analysis. The reduced model is solved dense in the same real form.
//!
//! ```
//! use faer::Mat;
//! use femor_mor::damped::{damped_reduced_transfer, Rayleigh};
//! // one DOF: k = 4, m = 1, d = β k: G = 1/(k − ω² m + iωβk)
//! let d = Rayleigh::new(0.0, 0.01).unwrap();
//! let one = |x: f64| Mat::from_fn(1, 1, |_, _| x);
//! let f = 0.2;
//! let g = damped_reduced_transfer(&one(4.0), &one(1.0), &one(1.0), &one(1.0), &[f], &d);
//! let w = 2.0 * std::f64::consts::PI * f;
//! let (re, im) = (4.0 - w * w, w * 0.04);
//! let den = re * re + im * im;
//! assert!((g.g[0][(0, 0)] - re / den).abs() < 1e-14 && (g.g_im[0][(0, 0)] + im / den).abs() < 1e-14);
//! ```

use std::time::Instant;

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
use femor_eigen::ShiftedMatrix;
use femor_multifrontal::{Analysis, Factor};

use crate::session::Session;
use crate::tfc::TransferFunction;
use crate::MorError;

/// Rayleigh damping D = αM + βK.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Rayleigh {
    pub alpha: f64,
    pub beta: f64,
}

impl Rayleigh {
    /// Checks α, β ≥ 0, finite, not both 0.
    pub fn new(alpha: f64, beta: f64) -> Result<Rayleigh, String> {
        if !(alpha.is_finite() && beta.is_finite() && alpha >= 0.0 && beta >= 0.0) {
            return Err(format!("the coefficients α = {alpha}, β = {beta} must be finite and ≥ 0"));
        }
        if alpha == 0.0 && beta == 0.0 {
            return Err("α = β = 0 is no damping: leave the damping out".into());
        }
        Ok(Rayleigh { alpha, beta })
    }
}

/// The real equivalent [[A_r, A_i], [A_i, −A_r]] of A_r + iA_i, interleaved per DOF, on a
/// row map of twice the rows of each rank. A_r and A_i share their pattern. Collective.
fn real_equivalent(comm: &Comm, ar: &DistCsr, ai: &DistCsr) -> Result<DistCsr, MorError> {
    let n2 = RowMap::from_offsets(ar.row_map().offsets().iter().map(|&o| 2 * o).collect())?;
    let nloc = ar.local_nrows();
    let mut indptr = Vec::with_capacity(2 * nloc + 1);
    indptr.push(0);
    let mut cols = Vec::with_capacity(4 * ar.local_nnz());
    let mut vals = Vec::with_capacity(4 * ar.local_nnz());
    for i in 0..nloc {
        let row: Vec<(usize, f64, f64)> = ar.row(i).zip(ai.row(i)).map(|((j, r), (_, m))| (j, r, m)).collect();
        for &(j, r, m) in &row {
            cols.extend([2 * j, 2 * j + 1]);
            vals.extend([r, m]);
        }
        indptr.push(cols.len());
        for &(j, r, m) in &row {
            cols.extend([2 * j, 2 * j + 1]);
            vals.extend([m, -r]);
        }
        indptr.push(cols.len());
    }
    Ok(DistCsr::from_local_rows(comm, n2.clone(), n2, indptr, cols, vals)?.with_symmetric(true))
}

/// The full model's damped transfer function at `freqs` (Cᵀ = `ct`; `None`: C = Bᵀ):
/// one factorization of the real equivalent per point, all on one analysis. Collective.
pub fn damped_full_transfer(
    session: &mut Session<'_>,
    b: &DistMultiVec,
    ct: Option<&DistMultiVec>,
    freqs: &[f64],
    d: &Rayleigh,
) -> Result<TransferFunction, MorError> {
    let comm = session.comm;
    let (k, m) = (&session.problem.k, &session.problem.m);
    let t = Instant::now();
    let mut ar = ShiftedMatrix::new(comm, k, m, 0.0)?;
    let mut ai = ShiftedMatrix::new(comm, k, m, 0.0)?;
    let (nloc, p) = (b.local_len(), b.ncols());
    let map2 = RowMap::from_offsets(b.map().offsets().iter().map(|&o| 2 * o).collect())?;
    // right-hand side [b; 0], interleaved
    let mut rhs = vec![0.0; 2 * nloc * p];
    for c in 0..p {
        for (i, &x) in b.col(c).iter().enumerate() {
            rhs[c * 2 * nloc + 2 * i] = x;
        }
    }
    let rhs = DistMultiVec::from_local(comm, map2, p, rhs)?;
    let mut analysis: Option<Analysis> = None;
    let (mut g, mut g_im) = (Vec::new(), Vec::new());
    for &f in freqs {
        let w = 2.0 * std::f64::consts::PI * f;
        ar.set_shift(k, m, w * w)?;
        ai.refill(k, m, w * d.beta, w * d.alpha)?;
        let a2 = real_equivalent(comm, &ar.a, &ai.a)?;
        if analysis.is_none() {
            analysis = Some(Analysis::new(comm, &a2, &session.analysis_opts)?);
        }
        let factor = Factor::new(comm, analysis.as_ref().unwrap(), &a2, &session.factor_opts).map_err(|e| match e {
            femor_multifrontal::FactorError::Singular { count, .. } => MorError::AtEigenfrequency {
                f_hz: f,
                sigma: w * w,
                null_pivots: count,
                hint: "; the damped operator is singular there (α = β = 0 on a rigid-body mode at 0 Hz?)".into(),
            },
            e => MorError::Factor(e),
        })?;
        session.timings.factorizations += 1;
        let y = factor.solve(comm, &rhs)?;
        let (mut xr, mut xi) = (DistMultiVec::zeros(comm, b.map().clone(), p), DistMultiVec::zeros(comm, b.map().clone(), p));
        for c in 0..p {
            let yc = y.col(c);
            for (i, (r, m)) in xr.col_mut(c).iter_mut().zip(xi.col_mut(c).iter_mut()).enumerate() {
                *r = yc[2 * i];
                *m = -yc[2 * i + 1];
            }
        }
        let out = ct.unwrap_or(b);
        g.push(DistMultiVec::gram(comm, out, &xr)?);
        g_im.push(DistMultiVec::gram(comm, out, &xi)?);
    }
    Ok(TransferFunction {
        frequencies_hz: freqs.to_vec(),
        g,
        g_im,
        time_s: t.elapsed().as_secs_f64(),
        groups: 1,
        factorizations: freqs.len(),
    })
}

/// The reduced model's damped transfer function G̃ = Cr(Kr + iω(αMr + βKr) − ω²Mr)⁻¹Br,
/// solved in the real form [[A_r, −A_i], [A_i, A_r]] [x_r; x_i] = [Br; 0].
pub fn damped_reduced_transfer(
    kr: &Mat<f64>,
    mr: &Mat<f64>,
    br: &Mat<f64>,
    cr: &Mat<f64>,
    freqs: &[f64],
    d: &Rayleigh,
) -> TransferFunction {
    let t = Instant::now();
    let (n, p) = (kr.nrows(), br.ncols());
    let (mut g, mut g_im) = (Vec::new(), Vec::new());
    let rhs = Mat::from_fn(2 * n, p, |i, c| if i < n { br[(i, c)] } else { 0.0 });
    for &f in freqs {
        let w = 2.0 * std::f64::consts::PI * f;
        let re = |i: usize, j: usize| kr[(i, j)] - w * w * mr[(i, j)];
        let im = |i: usize, j: usize| w * (d.alpha * mr[(i, j)] + d.beta * kr[(i, j)]);
        let a = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
            (true, true) => re(i, j),
            (true, false) => -im(i, j - n),
            (false, true) => im(i - n, j),
            (false, false) => re(i - n, j - n),
        });
        let x = faer::linalg::solvers::Solve::solve(&a.partial_piv_lu(), &rhs);
        g.push(cr * x.subrows(0, n));
        g_im.push(cr * x.subrows(n, n));
    }
    TransferFunction { frequencies_hz: freqs.to_vec(), g, g_im, time_s: t.elapsed().as_secs_f64(), groups: 1, factorizations: 0 }
}
