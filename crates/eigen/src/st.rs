//! The spectral transformation: shift-invert S = (K − σM)⁻¹M with A = K − σM factored once.
//!
//! Eigenpairs K φ = λ M φ become S φ = θ φ with θ = 1/(λ − σ): the eigenvalues nearest σ
//! are the largest |θ|, well separated, which is what a Krylov method finds first. S is
//! self-adjoint in the M-inner product, so the projected problem is symmetric.

use std::time::Instant;

use femor_distmat::{CombinationPlan, Comm, DistCsr, DistMultiVec, SpmmWorkspace};
use femor_multifrontal::{Analysis, Factor, FactorOptions, FactorStats};

use crate::EigenError;

/// Where an operator application spends its time, and how often it ran.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct OperatorStats {
    /// columns solved with the factorization
    pub n_solves: usize,
    /// seconds in triangular solves
    pub time_solve_s: f64,
    /// seconds in products with M
    pub time_spmm_s: f64,
}

/// Something that maps a block of vectors to a block of vectors (a linear operator).
pub trait Operator {
    /// Y = op(X). Collective.
    fn apply(&mut self, comm: &Comm, x: &DistMultiVec) -> Result<DistMultiVec, EigenError>;
    fn stats(&self) -> &OperatorStats;
}

/// The shifted matrix A = K − σM, formed once on the union pattern and refilled per σ.
pub struct ShiftedMatrix {
    pub a: DistCsr,
    plan: CombinationPlan,
    pub sigma: f64,
    /// numeric factorizations made from this matrix (checks, slices, windows included)
    pub factorizations: std::cell::Cell<usize>,
}

impl ShiftedMatrix {
    /// A = K − σM. Collective.
    pub fn new(comm: &Comm, k: &DistCsr, m: &DistCsr, sigma: f64) -> Result<ShiftedMatrix, EigenError> {
        let (a, plan) = DistCsr::linear_combination(comm, 1.0, k, -sigma, m)?;
        Ok(ShiftedMatrix { a, plan, sigma, factorizations: Default::default() })
    }

    /// Refills A = αK + βM in place (the pattern and every index map stay).
    pub fn refill(&mut self, k: &DistCsr, m: &DistCsr, alpha: f64, beta: f64) -> Result<(), EigenError> {
        self.plan.refill(alpha, k, beta, m, &mut self.a)?;
        if alpha == 1.0 {
            self.sigma = -beta;
        }
        Ok(())
    }

    /// Refills A = K − σM.
    pub fn set_shift(&mut self, k: &DistCsr, m: &DistCsr, sigma: f64) -> Result<(), EigenError> {
        self.refill(k, m, 1.0, -sigma)
    }

    /// Factors the current values with the given analysis of this pattern. Collective.
    pub fn factor(&self, comm: &Comm, analysis: &Analysis, opts: &FactorOptions) -> Result<Factor, EigenError> {
        self.factorizations.set(self.factorizations.get() + 1);
        Factor::new(comm, analysis, &self.a, opts).map_err(|e| EigenError::factor(self.sigma, e))
    }

    /// The figures of the factorization of the current values (inertia, null pivots)
    /// without keeping the factor ([`Factor::inertia_only`]). Collective.
    pub fn inertia(&self, comm: &Comm, analysis: &Analysis, opts: &FactorOptions) -> Result<FactorStats, EigenError> {
        self.factorizations.set(self.factorizations.get() + 1);
        Factor::inertia_only(comm, analysis, &self.a, opts).map_err(|e| EigenError::factor(self.sigma, e))
    }

    /// Factors K − σM at the target σ or, where σ is an eigenvalue (the factor is singular),
    /// just below it: at σ − δ with δ = 10⁻⁶, 10⁻⁵, … 10⁻² of max(|σ|, 10⁻⁶·‖K‖₁/‖M‖₁), the
    /// first that factors; the eigenvalue at σ is then the one nearest the factor's shift.
    /// Returns the factor and its shift (`self` is left filled at it). Collective.
    #[allow(clippy::too_many_arguments)]
    pub fn factor_near(
        &mut self,
        comm: &Comm,
        k: &DistCsr,
        m: &DistCsr,
        analysis: &Analysis,
        opts: &FactorOptions,
        target: f64,
    ) -> Result<(Factor, f64), EigenError> {
        if !target.is_finite() {
            return Err(EigenError::Invalid(format!("the shift must be a finite number, got {target}")));
        }
        self.set_shift(k, m, target)?;
        let first = match self.factor(comm, analysis, opts) {
            Ok(f) => return Ok((f, target)),
            Err(e @ EigenError::Factor { source: femor_multifrontal::FactorError::Singular { .. }, .. }) => e,
            Err(e) => return Err(e),
        };
        let mn = m.norm_one(comm);
        let scale = if mn > 0.0 { k.norm_one(comm) / mn } else { 1.0 };
        let base = target.abs().max(1e-6 * scale);
        for p in 0..5 {
            let s = target - 1e-6 * 10f64.powi(p) * base;
            self.set_shift(k, m, s)?;
            match self.factor(comm, analysis, opts) {
                Ok(f) => {
                    tracing::info!("K − σM is singular at σ = {target:e} (an eigenvalue): factored at {s:e} instead");
                    return Ok((f, s));
                }
                Err(EigenError::Factor { source: femor_multifrontal::FactorError::Singular { .. }, .. }) => {}
                Err(e) => return Err(e),
            }
        }
        Err(first)
    }

    /// Factors K − σM for the pairs nearest `target`: a target at or below 0 asks, for a
    /// positive semi-definite K, for the lowest n_EV, and they are computed at the default
    /// shift ([`crate::default_shift`]) instead; the factor proves that shift below the
    /// spectrum (no negative pivot), otherwise it is released and the target factored
    /// ([`ShiftedMatrix::factor_near`]). A shift just below the rigid-body modes (such as
    /// −(2π·1 Hz)²) would make their |θ| dwarf the rest's, whose residuals then stall at
    /// the round-off of the Krylov relation (docs/eigen.md). The pairs are still chosen
    /// nearest the target and proven complete around it (the driver's
    /// [`crate::DriverOptions::target`]). Returns the factor and its shift. Collective.
    #[allow(clippy::too_many_arguments)]
    pub fn factor_for_target(
        &mut self,
        comm: &Comm,
        k: &DistCsr,
        m: &DistCsr,
        analysis: &Analysis,
        opts: &FactorOptions,
        target: f64,
    ) -> Result<(Factor, f64), EigenError> {
        // a NaN or infinite target is refused by factor_near
        if target.is_finite() && target <= 0.0 {
            let below = crate::default_shift(comm, k, m);
            if below != target {
                let (f, s) = self.factor_near(comm, k, m, analysis, opts, below)?;
                if f.stats().static_pivots == 0 && f.inertia().negative == 0 {
                    tracing::info!(
                        "the target σ = {target:e} lies at or below the spectrum: factored at {s:e} (below the spectrum too)"
                    );
                    return Ok((f, s));
                }
                drop(f);
            }
        }
        self.factor_near(comm, k, m, analysis, opts, target)
    }
}

/// X = (K − σM)⁻¹ B by some means other than a factorization (e.g. preconditioned CG).
pub trait LinearSolve {
    /// Solves (K − σM) X = B to the solver's tolerance. Collective.
    fn solve(&mut self, comm: &Comm, b: &DistMultiVec) -> Result<DistMultiVec, EigenError>;
}

/// How the shift-invert operator solves with K − σM.
enum Solver<'a> {
    Factor(&'a Factor),
    Other(&'a mut dyn LinearSolve),
}

/// S = (K − σM)⁻¹ M through a multifrontal factor of K − σM (or another solver: an
/// iterative one makes the spectral transformation inexact, so its tolerance must be well
/// below the eigen tolerance, and no inertia is available to prove completeness).
pub struct ShiftInvert<'a> {
    m: &'a DistCsr,
    solver: Solver<'a>,
    sigma: f64,
    ws: SpmmWorkspace,
    stats: OperatorStats,
}

impl<'a> ShiftInvert<'a> {
    /// `factor` must be the factorization of K − σM.
    pub fn new(m: &'a DistCsr, factor: &'a Factor, sigma: f64) -> ShiftInvert<'a> {
        ShiftInvert { m, solver: Solver::Factor(factor), sigma, ws: SpmmWorkspace::default(), stats: OperatorStats::default() }
    }

    /// S with the solves done by `solver`, which must solve with K − σM.
    pub fn with_solver(m: &'a DistCsr, solver: &'a mut dyn LinearSolve, sigma: f64) -> ShiftInvert<'a> {
        ShiftInvert { m, solver: Solver::Other(solver), sigma, ws: SpmmWorkspace::default(), stats: OperatorStats::default() }
    }

    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The factorization, when the operator solves with one.
    pub fn factor(&self) -> Option<&Factor> {
        match &self.solver {
            Solver::Factor(f) => Some(f),
            Solver::Other(_) => None,
        }
    }

    /// λ = σ + 1/θ: the eigenvalue of (K, M) of an eigenvalue θ of S.
    pub fn back_transform(&self, theta: f64) -> f64 {
        self.sigma + 1.0 / theta
    }

    /// X = (K − σM)⁻¹ B without the product with M (for moment matching's first block).
    pub fn solve(&mut self, comm: &Comm, b: &DistMultiVec) -> Result<DistMultiVec, EigenError> {
        let t = Instant::now();
        let x = match &mut self.solver {
            Solver::Factor(f) => f.solve(comm, b).map_err(|e| EigenError::factor(self.sigma, e))?,
            Solver::Other(s) => s.solve(comm, b)?,
        };
        self.stats.time_solve_s += t.elapsed().as_secs_f64();
        self.stats.n_solves += b.ncols();
        Ok(x)
    }
}

impl Operator for ShiftInvert<'_> {
    fn apply(&mut self, comm: &Comm, x: &DistMultiVec) -> Result<DistMultiVec, EigenError> {
        let t = Instant::now();
        let mut mx = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
        self.m.spmm_with(comm, x, &mut mx, &mut self.ws)?;
        self.stats.time_spmm_s += t.elapsed().as_secs_f64();
        self.solve(comm, &mx)
    }

    fn stats(&self) -> &OperatorStats {
        &self.stats
    }
}
