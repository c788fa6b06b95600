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

use femor_distmat::{Comm, DistCsr, DistMultiVec, SpmmWorkspace};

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
    ws: SpmmWorkspace,
}

/// Raw pointer shared by the thread blocks of a sweep, each writing only its own rows.
#[derive(Clone, Copy)]
struct RowsPtr(*mut f64);
unsafe impl Send for RowsPtr {}
unsafe impl Sync for RowsPtr {}
impl RowsPtr {
    fn get(self) -> *mut f64 {
        self.0
    }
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
        Ok(Smoother { kind, inv_diag, lambda_max: 1.1 * lambda_max, blocks, inv_l1_diag, ws: SpmmWorkspace::default() })
    }

    pub fn kind(&self) -> SmootherKind {
        self.kind
    }

    /// Improves x for A x = b (x may start as zero). Collective.
    pub fn smooth(&mut self, comm: &Comm, a: &DistCsr, b: &DistMultiVec, x: &mut DistMultiVec) -> Result<(), IterError> {
        match self.kind {
            SmootherKind::SymmetricGaussSeidel { sweeps, damping } => {
                for _ in 0..sweeps {
                    self.gauss_seidel(comm, a, b, x, damping, false);
                    self.gauss_seidel(comm, a, b, x, damping, true);
                }
            }
            SmootherKind::Chebyshev { degree, ratio } => self.chebyshev(comm, a, b, x, degree, ratio)?,
        }
        Ok(())
    }

    /// One damped Gauss–Seidel sweep, forward or backward.
    fn gauss_seidel(&mut self, comm: &Comm, a: &DistCsr, b: &DistMultiVec, x: &mut DistMultiVec, omega: f64, backward: bool) {
        let k = x.ncols();
        let ld = x.local_len();
        let n_own = a.n_owned_cols();
        let ng = a.ghosts().len();
        let mut ghost = vec![0.0; ng * k];
        let (mut s, mut r) = (Vec::new(), Vec::new());
        a.import_plan().import_cols(comm, x.local_data(), ld, k, &mut ghost, &mut s, &mut r, || ());
        let old: Vec<f64> = if self.blocks.len() > 2 { x.local_data().to_vec() } else { Vec::new() };
        let ptr = RowsPtr(x.local_data_mut().as_mut_ptr());
        let bd = b.local_data();
        let inv_diag = &self.inv_l1_diag;
        let blocks = &self.blocks;
        (0..blocks.len() - 1).into_par_iter().for_each(|t| {
            let (r0, r1) = (blocks[t], blocks[t + 1]);
            let xp = ptr.get();
            let mut acc = [0.0f64; 32];
            let mut row = |i: usize| {
                let mut c0 = 0;
                while c0 < k {
                    let w = (k - c0).min(32);
                    for (c, s) in acc[..w].iter_mut().enumerate() {
                        *s = bd[i + (c0 + c) * ld];
                    }
                    for e in a.indptr()[i]..a.indptr()[i + 1] {
                        let l = a.local_cols()[e] as usize;
                        let v = a.values()[e];
                        if l >= n_own {
                            let g = l - n_own;
                            for (c, s) in acc[..w].iter_mut().enumerate() {
                                *s -= v * ghost[g + (c0 + c) * ng];
                            }
                        } else if l >= r0 && l < r1 {
                            // SAFETY: rows r0..r1 belong to this task alone
                            for (c, s) in acc[..w].iter_mut().enumerate() {
                                *s -= v * unsafe { *xp.add(l + (c0 + c) * ld) };
                            }
                        } else {
                            for (c, s) in acc[..w].iter_mut().enumerate() {
                                *s -= v * old[l + (c0 + c) * ld];
                            }
                        }
                    }
                    let f = omega * inv_diag[i];
                    for (c, s) in acc[..w].iter().enumerate() {
                        // SAFETY: row i is in this task's block
                        unsafe { *xp.add(i + (c0 + c) * ld) += f * s };
                    }
                    c0 += w;
                }
            };
            if backward {
                (r0..r1).rev().for_each(&mut row);
            } else {
                (r0..r1).for_each(&mut row);
            }
        });
    }

    /// x ← x + p(D⁻¹A) D⁻¹(b − A x) with the Chebyshev polynomial of the interval.
    fn chebyshev(
        &mut self,
        comm: &Comm,
        a: &DistCsr,
        b: &DistMultiVec,
        x: &mut DistMultiVec,
        degree: usize,
        ratio: f64,
    ) -> Result<(), IterError> {
        let (lmax, lmin) = (self.lambda_max, self.lambda_max / ratio);
        let theta = 0.5 * (lmax + lmin);
        let delta = 0.5 * (lmax - lmin);
        let sigma = theta / delta;
        let mut rho = 1.0 / sigma;
        let k = x.ncols();
        let n = x.local_len();
        let mut ax = DistMultiVec::zeros(comm, x.map().clone(), k);
        let mut d = vec![0.0; n * k];
        let dinv = &self.inv_diag;
        // d = D⁻¹(b − A x)/θ
        a.spmm_with(comm, x, &mut ax, &mut self.ws)?;
        par_rows(&mut d, n, |i, c, di| *di = dinv[i] * (b.local_data()[i + c * n] - ax.local_data()[i + c * n]) / theta);
        add_to(x.local_data_mut(), &d);
        for _ in 1..degree {
            let rho_new = 1.0 / (2.0 * sigma - rho);
            a.spmm_with(comm, x, &mut ax, &mut self.ws)?;
            let (c1, c2) = (rho_new * rho, 2.0 * rho_new / delta);
            par_rows(&mut d, n, |i, c, di| {
                *di = c1 * *di + c2 * dinv[i] * (b.local_data()[i + c * n] - ax.local_data()[i + c * n])
            });
            add_to(x.local_data_mut(), &d);
            rho = rho_new;
        }
        Ok(())
    }
}

/// Applies `f(row, column, entry)` to a column-major block in parallel.
fn par_rows(d: &mut [f64], n: usize, f: impl Fn(usize, usize, &mut f64) + Sync) {
    if n == 0 {
        return;
    }
    d.par_chunks_mut(n).enumerate().for_each(|(c, col)| {
        for (i, di) in col.iter_mut().enumerate() {
            f(i, c, di);
        }
    });
}

fn add_to(x: &mut [f64], d: &[f64]) {
    x.par_iter_mut().zip(d.par_iter()).for_each(|(a, b)| *a += b);
}

#[cfg(test)]
mod tests {
    use super::*;
    use femor_distmat::RowMap;

    fn laplace(comm: &Comm, n: usize) -> DistCsr {
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        for i in 0..n {
            r.push(i);
            c.push(i);
            v.push(2.0);
            if i + 1 < n {
                r.extend([i, i + 1]);
                c.extend([i + 1, i]);
                v.extend([-1.0, -1.0]);
            }
        }
        let map = RowMap::uniform(n, comm.size());
        DistCsr::from_triplets(comm, map.clone(), map, &r, &c, &v).unwrap().with_symmetric(true)
    }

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
            let b = DistMultiVec::zeros(&comm, a.row_map().clone(), 2);
            let mut x = DistMultiVec::from_fn(&comm, a.row_map().clone(), 2, |i, c| ((i * 7 + c * 3) % 11) as f64 - 5.0);
            let e0 = DistMultiVec::gram_a(&comm, &x, &a, &x).unwrap()[(0, 0)];
            s.smooth(&comm, &a, &b, &mut x).unwrap();
            let e1 = DistMultiVec::gram_a(&comm, &x, &a, &x).unwrap()[(0, 0)];
            assert!(e1 < 0.5 * e0, "{kind:?}: {e0} → {e1}");
            // symmetry
            let u = DistMultiVec::from_fn(&comm, a.row_map().clone(), 1, |i, _| (i as f64).sin());
            let v = DistMultiVec::from_fn(&comm, a.row_map().clone(), 1, |i, _| (0.3 * i as f64).cos());
            let mut su = DistMultiVec::zeros(&comm, a.row_map().clone(), 1);
            let mut sv = DistMultiVec::zeros(&comm, a.row_map().clone(), 1);
            s.smooth(&comm, &a, &u, &mut su).unwrap();
            s.smooth(&comm, &a, &v, &mut sv).unwrap();
            let l = DistMultiVec::gram(&comm, &v, &su).unwrap()[(0, 0)];
            let r = DistMultiVec::gram(&comm, &u, &sv).unwrap()[(0, 0)];
            // SGS with several sweeps from a zero start is symmetric as well
            assert!((l - r).abs() < 1e-10 * l.abs().max(1.0), "{kind:?}: {l} vs {r}");
        }
        assert!(Smoother::new(SmootherKind::SymmetricGaussSeidel { sweeps: 0, damping: 1.0 }, &a, dinv.clone(), 2.0).is_err());
        assert!(Smoother::new(SmootherKind::Chebyshev { degree: 2, ratio: 0.5 }, &a, dinv, 2.0).is_err());
    }
}
