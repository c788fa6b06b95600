//! Smoothers: a few cheap iterations x ← x + S(b − A x) that damp the high-frequency error
//! the coarse levels cannot see.
//!
//! *Symmetric Gauss–Seidel* (damped, forward then backward sweep): within a thread's block
//! of rows and within a rank the sweep uses the newest values; across thread blocks and
//! across ranks it uses the values from the start of the sweep (processor-block
//! Gauss–Seidel, as Ifpack2's "relaxation: symmetric Gauss-Seidel"). The block boundaries
//! are fixed at set-up, so the forward and backward sweeps are each other's adjoints and
//! the smoother is symmetric — what CG needs of a preconditioner. Rows coupled to other
//! blocks divide by the ℓ1-augmented diagonal a_ii + Σ_{j outside} |a_ij| (the ℓ1
//! Gauss–Seidel of Baker, Falgout, Kolev and Yang): the Jacobi-like coupling between
//! blocks alone can make the symmetric sweep indefinite for elasticity, the ℓ1 term keeps
//! it convergent for every SPD matrix and any number of threads and ranks.
//!
//! *Chebyshev*: the polynomial in D⁻¹A that is smallest on [λ_max/ratio, λ_max]; only
//! products with A, so it runs at the speed of SpMM on any number of threads and ranks.

use rayon::prelude::*;

use femor_distmat::kernels::{accumulate_rows, block_width, simd_level, SharedRows, SimdLevel};
use femor_distmat::{Comm, DistCsr};

use crate::block::{spmm, ProductSpace, RowBlock};
use crate::IterError;

/// Which smoother, with its parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SmootherKind {
    /// `sweeps` symmetric sweeps (each forward then backward), relaxation factor `damping`
    SymmetricGaussSeidel { sweeps: usize, damping: f64 },
    /// a Chebyshev polynomial of `degree` on [λ_max/`ratio`, λ_max] of D⁻¹A
    Chebyshev { degree: usize, ratio: f64 },
}

impl Default for SmootherKind {
    fn default() -> Self {
        SmootherKind::Chebyshev { degree: 2, ratio: 20.0 }
    }
}

/// A smoother set up for one level's matrix.
pub struct Smoother {
    kind: SmootherKind,
    inv_diag: Vec<f64>,
    /// the upper end of the Chebyshev interval (λ_max estimate with a 10 % margin)
    lambda_max: f64,
    /// row boundaries of the thread blocks of Gauss–Seidel
    blocks: Vec<usize>,
    /// Gauss–Seidel: 1 / (a_ii + Σ_{j in another block or rank} |a_ij|)
    inv_l1_diag: Vec<f64>,
    /// Gauss–Seidel, per row: where its entries switch from columns before its block to
    /// inside it, to after it, to ghosts (columns are ascending, owned before ghosts)
    segments: Vec<[u32; 3]>,
    ws: ProductSpace,
    /// scratch kept between applications: A x, the Chebyshev direction, ghost rows,
    /// the start-of-sweep copy, the send buffer
    ax: Option<RowBlock>,
    dir: Vec<f64>,
    ghost: Vec<f64>,
    old: Vec<f64>,
    send: Vec<f64>,
}

impl Smoother {
    /// `lambda_max`: an estimate of λ_max(D⁻¹A) (from the prolongator's power method).
    pub fn new(kind: SmootherKind, a: &DistCsr, inv_diag: Vec<f64>, lambda_max: f64) -> Result<Smoother, IterError> {
        match kind {
            SmootherKind::SymmetricGaussSeidel { sweeps, damping } => {
                if sweeps == 0 || !(damping > 0.0 && damping < 2.0) {
                    return Err(IterError::Invalid(format!(
                        "symmetric Gauss–Seidel needs at least one sweep and a damping in (0, 2); got {sweeps} and {damping}"
                    )));
                }
            }
            SmootherKind::Chebyshev { degree, ratio } => {
                if degree == 0 || ratio.is_nan() || ratio <= 1.0 {
                    return Err(IterError::Invalid(format!(
                        "the Chebyshev smoother needs a degree ≥ 1 and an eigenvalue ratio > 1; got {degree} and {ratio}"
                    )));
                }
            }
        }
        let n = a.local_nrows();
        let t = rayon::current_num_threads().max(1);
        // blocks of at least 4096 rows: smaller ones cost more in lost coupling than they gain
        let nb = t.min(n.div_ceil(4096)).max(1);
        let blocks: Vec<usize> = (0..=nb).map(|b| b * n / nb).collect();
        let inv_l1_diag = if matches!(kind, SmootherKind::SymmetricGaussSeidel { .. }) {
            let n_own = a.n_owned_cols();
            let mut out = Vec::with_capacity(n);
            for t in 0..nb {
                let (r0, r1) = (blocks[t], blocks[t + 1]);
                for i in r0..r1 {
                    let off: f64 = (a.indptr()[i]..a.indptr()[i + 1])
                        .filter(|&e| {
                            let l = a.local_cols()[e] as usize;
                            l >= n_own || l < r0 || l >= r1
                        })
                        .map(|e| a.values()[e].abs())
                        .sum();
                    out.push(1.0 / (1.0 / inv_diag[i] + off));
                }
            }
            out
        } else {
            Vec::new()
        };
        let mut segments = Vec::new();
        if matches!(kind, SmootherKind::SymmetricGaussSeidel { .. }) {
            let n_own = a.n_owned_cols() as u32;
            segments.reserve(n);
            for t in 0..nb {
                let (r0, r1) = (blocks[t] as u32, blocks[t + 1] as u32);
                for i in blocks[t]..blocks[t + 1] {
                    let (p, q) = (a.indptr()[i], a.indptr()[i + 1]);
                    let cols = &a.local_cols()[p..q];
                    let s1 = cols.partition_point(|&l| l < r0);
                    let s2 = cols.partition_point(|&l| l < r1);
                    let s3 = cols.partition_point(|&l| l < n_own);
                    segments.push([(p + s1) as u32, (p + s2) as u32, (p + s3) as u32]);
                }
            }
            if a.local_nnz() > u32::MAX as usize {
                return Err(IterError::Invalid("Gauss–Seidel: more than 2^32 entries on one rank".into()));
            }
        }
        Ok(Smoother {
            kind,
            inv_diag,
            lambda_max: 1.1 * lambda_max,
            blocks,
            inv_l1_diag,
            segments,
            ws: ProductSpace::default(),
            ax: None,
            dir: Vec::new(),
            ghost: Vec::new(),
            old: Vec::new(),
            send: Vec::new(),
        })
    }

    pub fn kind(&self) -> SmootherKind {
        self.kind
    }

    /// Improves x for A x = b; `zero_start`: x is zero on entry (saves a product). Collective.
    pub fn smooth(
        &mut self,
        comm: &Comm,
        a: &DistCsr,
        b: &RowBlock,
        x: &mut RowBlock,
        zero_start: bool,
    ) -> Result<(), IterError> {
        match self.kind {
            SmootherKind::SymmetricGaussSeidel { sweeps, damping } => {
                for _ in 0..sweeps {
                    self.gauss_seidel(comm, a, b, x, damping, false);
                    self.gauss_seidel(comm, a, b, x, damping, true);
                }
            }
            SmootherKind::Chebyshev { degree, ratio } => self.chebyshev(comm, a, b, x, degree, ratio, zero_start)?,
        }
        Ok(())
    }

    /// One damped Gauss–Seidel sweep, forward or backward.
    fn gauss_seidel(&mut self, comm: &Comm, a: &DistCsr, b: &RowBlock, x: &mut RowBlock, omega: f64, backward: bool) {
        let k = x.ncols();
        let ng = a.ghosts().len();
        let mut ghost = std::mem::take(&mut self.ghost);
        let mut send = std::mem::take(&mut self.send);
        let mut old = std::mem::take(&mut self.old);
        ghost.resize(ng * k, 0.0);
        a.import_plan().import_rows(comm, x.data(), k, &mut ghost, &mut send, || ());
        if self.blocks.len() > 2 {
            old.clear();
            old.extend_from_slice(x.data());
        }
        let ptr = SharedRows(x.data_mut().as_mut_ptr());
        let level = simd_level();
        let this = &*self;
        (0..self.blocks.len() - 1).into_par_iter().for_each(|t| {
            let sweep = GsSweep { a, k, b: b.data(), old: &old, ghost: &ghost, x: ptr, omega, smoother: this, t };
            // SAFETY: the instruction set was detected; block t's rows belong to this task
            unsafe {
                match level {
                    #[cfg(target_arch = "x86_64")]
                    SimdLevel::Avx512 => sweep.run_avx512(backward),
                    #[cfg(target_arch = "x86_64")]
                    SimdLevel::Avx2 => sweep.run_avx2(backward),
                    _ => sweep.run(backward),
                }
            }
        });
        self.ghost = ghost;
        self.send = send;
        self.old = old;
    }

    /// x ← x + p(D⁻¹A) D⁻¹(b − A x) with the Chebyshev polynomial of the interval.
    #[allow(clippy::too_many_arguments)]
    fn chebyshev(
        &mut self,
        comm: &Comm,
        a: &DistCsr,
        b: &RowBlock,
        x: &mut RowBlock,
        degree: usize,
        ratio: f64,
        zero_start: bool,
    ) -> Result<(), IterError> {
        let (lmax, lmin) = (self.lambda_max, self.lambda_max / ratio);
        let theta = 0.5 * (lmax + lmin);
        let delta = 0.5 * (lmax - lmin);
        let sigma = theta / delta;
        let mut rho = 1.0 / sigma;
        let k = x.ncols();
        let mut ax = RowBlock::reuse(&mut self.ax, x, k);
        let mut d = std::mem::take(&mut self.dir);
        d.resize(x.data().len(), 0.0);
        let dinv = &self.inv_diag;
        // d = D⁻¹(b − A x)/θ
        if zero_start {
            ax.data_mut().fill(0.0);
        } else {
            spmm(comm, a, x, &mut ax, &mut self.ws)?;
        }
        let bd = b.data();
        rows_apply(&mut d, k, |i, e, di| *di = dinv[i] * (bd[e] - ax.data()[e]) / theta);
        add_to(x.data_mut(), &d);
        for _ in 1..degree {
            let rho_new = 1.0 / (2.0 * sigma - rho);
            spmm(comm, a, x, &mut ax, &mut self.ws)?;
            let (c1, c2) = (rho_new * rho, 2.0 * rho_new / delta);
            rows_apply(&mut d, k, |i, e, di| *di = c1 * *di + c2 * dinv[i] * (bd[e] - ax.data()[e]));
            add_to(x.data_mut(), &d);
            rho = rho_new;
        }
        self.ax = Some(ax);
        self.dir = d;
        Ok(())
    }
}

/// Applies `f(row, flat index, entry)` to a row-major block in parallel.
fn rows_apply(d: &mut [f64], k: usize, f: impl Fn(usize, usize, &mut f64) + Sync) {
    if k == 0 {
        return;
    }
    const ROWS: usize = 512;
    d.par_chunks_mut(k * ROWS).enumerate().for_each(|(c, chunk)| {
        for (r, row) in chunk.chunks_mut(k).enumerate() {
            let i = c * ROWS + r;
            for (q, di) in row.iter_mut().enumerate() {
                f(i, i * k + q, di);
            }
        }
    });
}

/// One thread block's part of a Gauss–Seidel sweep.
struct GsSweep<'s> {
    a: &'s DistCsr,
    k: usize,
    b: &'s [f64],
    old: &'s [f64],
    ghost: &'s [f64],
    x: SharedRows,
    omega: f64,
    smoother: &'s Smoother,
    t: usize,
}

impl GsSweep<'_> {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn run_avx512(&self, backward: bool) {
        self.run(backward)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, backward: bool) {
        self.run(backward)
    }

    #[inline(always)]
    fn run(&self, backward: bool) {
        let (r0, r1) = (self.smoother.blocks[self.t], self.smoother.blocks[self.t + 1]);
        if backward {
            for i in (r0..r1).rev() {
                self.row(i, r0, r1);
            }
        } else {
            for i in r0..r1 {
                self.row(i, r0, r1);
            }
        }
    }

    /// x_i += ω (b_i − Σ_j a_ij x_j) / d_i with the newest values inside the block.
    #[inline(always)]
    fn row(&self, i: usize, r0: usize, r1: usize) {
        let (a, k) = (self.a, self.k);
        let n_own = a.n_owned_cols();
        let seg = &self.smoother.segments[i];
        let (e0, e1, e2, e3, e4) = (a.indptr()[i], seg[0] as usize, seg[1] as usize, seg[2] as usize, a.indptr()[i + 1]);
        let cols = a.local_cols();
        let vals = a.values();
        let f = self.omega * self.smoother.inv_l1_diag[i];
        // SAFETY: rows r0..r1 are written by this task only; the shared view ends before
        // the write of row i
        let current = unsafe { std::slice::from_raw_parts(self.x.get().add(r0 * k) as *const f64, (r1 - r0) * k) };
        let mut c0 = 0;
        while c0 < k {
            let w = block_width(k - c0);
            let mut acc = [0.0f64; 16];
            macro_rules! sum {
                ($w:literal) => {{
                    let mut s = [0.0f64; $w];
                    let parts: [(&[f64], usize, usize, usize); 4] =
                        [(self.old, 0, e0, e1), (current, r0, e1, e2), (self.old, 0, e2, e3), (self.ghost, n_own, e3, e4)];
                    for (src, shift, p, q) in parts {
                        if p < q {
                            let v = accumulate_rows::<$w>(&cols[p..q], &vals[p..q], src, k, c0, shift);
                            for t in 0..$w {
                                s[t] += v[t];
                            }
                        }
                    }
                    acc[..$w].copy_from_slice(&s);
                }};
            }
            match w {
                16 => sum!(16),
                8 => sum!(8),
                4 => sum!(4),
                _ => sum!(1),
            }
            // SAFETY: row i is in this task's block
            let xi = unsafe { std::slice::from_raw_parts_mut(self.x.get().add(i * k + c0), w) };
            for q in 0..w {
                xi[q] += f * (self.b[i * k + c0 + q] - acc[q]);
            }
            c0 += w;
        }
    }
}

fn add_to(x: &mut [f64], d: &[f64]) {
    x.par_iter_mut().zip(d.par_iter()).with_min_len(4096).for_each(|(a, b)| *a += b);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::laplace;
    use femor_distmat::DistMultiVec;

    /// The smoothers reduce the A-norm of the error and are symmetric operators
    /// (yᵀ S x = xᵀ S y for x ↦ S b the smoother applied to a zero initial guess).
    #[test]
    fn smoothers_reduce_the_error_and_are_symmetric() {
        let comm = Comm::single();
        let n = 300;
        let a = laplace(&comm, n);
        let dinv: Vec<f64> = vec![0.5; n];
        for kind in [
            SmootherKind::SymmetricGaussSeidel { sweeps: 2, damping: 1.0 },
            SmootherKind::SymmetricGaussSeidel { sweeps: 1, damping: 0.6 },
            SmootherKind::Chebyshev { degree: 3, ratio: 20.0 },
        ] {
            let mut s = Smoother::new(kind, &a, dinv.clone(), 2.0).unwrap();
            // error reduction from a random initial guess for b = 0
            let b = RowBlock::zeros(&comm, a.row_map().clone(), 2);
            let x0 = DistMultiVec::from_fn(&comm, a.row_map().clone(), 2, |i, c| ((i * 7 + c * 3) % 11) as f64 - 5.0);
            let e0 = DistMultiVec::gram_a(&comm, &x0, &a, &x0).unwrap()[(0, 0)];
            let mut x = RowBlock::from_multivec(&x0);
            s.smooth(&comm, &a, &b, &mut x, false).unwrap();
            let x1 = x.to_multivec(&comm).unwrap();
            let e1 = DistMultiVec::gram_a(&comm, &x1, &a, &x1).unwrap()[(0, 0)];
            assert!(e1 < 0.5 * e0, "{kind:?}: {e0} → {e1}");
            // symmetry
            let u = RowBlock::from_multivec(&DistMultiVec::from_fn(&comm, a.row_map().clone(), 1, |i, _| (i as f64).sin()));
            let v = RowBlock::from_multivec(&DistMultiVec::from_fn(&comm, a.row_map().clone(), 1, |i, _| (0.3 * i as f64).cos()));
            let mut su = RowBlock::zeros(&comm, a.row_map().clone(), 1);
            let mut sv = RowBlock::zeros(&comm, a.row_map().clone(), 1);
            s.smooth(&comm, &a, &u, &mut su, true).unwrap();
            s.smooth(&comm, &a, &v, &mut sv, true).unwrap();
            let l = RowBlock::gram(&comm, &v, &su)[(0, 0)];
            let r = RowBlock::gram(&comm, &u, &sv)[(0, 0)];
            // SGS with several sweeps from a zero start is symmetric as well
            assert!((l - r).abs() < 1e-10 * l.abs().max(1.0), "{kind:?}: {l} vs {r}");
        }
        assert!(Smoother::new(SmootherKind::SymmetricGaussSeidel { sweeps: 0, damping: 1.0 }, &a, dinv.clone(), 2.0).is_err());
        assert!(Smoother::new(SmootherKind::Chebyshev { degree: 2, ratio: 0.5 }, &a, dinv, 2.0).is_err());
    }
}
