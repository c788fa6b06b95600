//! One analysis, shared factorizations and cached modes for every step of a run
//! ("one symbolic analysis serves every shift, one factorization serves every method at
//! that shift, and no step runs whose result nobody asked for").

use std::time::Instant;

use femor_distmat::Comm;
use femor_eigen::{nearest_eigenpairs, DriverOptions, DriverResult, KrylovSchurOptions, ShiftedMatrix};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorError, FactorOptions};

use crate::problem::Problem;
use crate::MorError;

/// Seconds spent per kind of work, accumulated over a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Timings {
    pub analysis_s: f64,
    pub factor_s: f64,
    pub eigen_s: f64,
    pub factorizations: usize,
}

/// The lazily built, shared pieces of the full problem.
pub struct Session<'a> {
    pub comm: &'a Comm,
    pub problem: &'a Problem,
    pub analysis_opts: AnalysisOptions,
    pub factor_opts: FactorOptions,
    /// Krylov–Schur settings (n_EV is set per request)
    pub ks: KrylovSchurOptions,
    /// the modes' block size from the factor's size ([`femor_eigen::auto_block_size`])
    /// instead of `ks.block_size`
    pub auto_block_size: bool,
    pub check_completeness: bool,
    analysis: Option<Analysis>,
    shifted: Option<ShiftedMatrix>,
    base: Option<(f64, Factor)>,
    modes: Option<DriverResult>,
    pub timings: Timings,
}

impl<'a> Session<'a> {
    pub fn new(comm: &'a Comm, problem: &'a Problem) -> Session<'a> {
        Session {
            comm,
            problem,
            analysis_opts: AnalysisOptions::default(),
            factor_opts: FactorOptions::default(),
            ks: KrylovSchurOptions::default(),
            auto_block_size: true,
            check_completeness: true,
            analysis: None,
            shifted: None,
            base: None,
            modes: None,
            timings: Timings::default(),
        }
    }

    /// The shift of the base factorization: below the spectrum.
    pub fn base_shift(&self) -> f64 {
        femor_eigen::default_shift(self.comm, &self.problem.k, &self.problem.m)
    }

    fn ensure_analysis(&mut self) -> Result<(), MorError> {
        if self.analysis.is_none() {
            let t = Instant::now();
            let sigma = self.base_shift();
            let shifted = ShiftedMatrix::new(self.comm, &self.problem.k, &self.problem.m, sigma)?;
            let analysis = Analysis::new(self.comm, &shifted.a, &self.analysis_opts)?;
            self.shifted = Some(shifted);
            self.analysis = Some(analysis);
            self.timings.analysis_s += t.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// The analysis of the pattern of K − σM (built once).
    pub fn analysis(&mut self) -> Result<&Analysis, MorError> {
        self.ensure_analysis()?;
        Ok(self.analysis.as_ref().unwrap())
    }

    /// What the factorization of M says about it (the dimension of its null space), on the
    /// shared analysis. Collective.
    pub fn mass_check(&mut self) -> Result<femor_eigen::MassCheck, MorError> {
        self.ensure_analysis()?;
        let (p, sh) = (self.problem, self.shifted.as_mut().unwrap());
        let r = femor_eigen::mass_check(self.comm, sh, &p.k, &p.m, self.analysis.as_ref().unwrap(), &self.factor_opts)?;
        self.timings.factorizations += 1;
        Ok(r)
    }

    /// A new factorization of K − σM with the shared analysis. Collective.
    pub fn factor_at(&mut self, sigma: f64) -> Result<Factor, FactorError> {
        self.ensure_analysis().map_err(|e| FactorError::Store(e.to_string()))?;
        let t = Instant::now();
        let sh = self.shifted.as_mut().unwrap();
        sh.set_shift(&self.problem.k, &self.problem.m, sigma).map_err(|e| FactorError::Store(e.to_string()))?;
        let f = Factor::new(self.comm, self.analysis.as_ref().unwrap(), &sh.a, &self.factor_opts);
        self.timings.factor_s += t.elapsed().as_secs_f64();
        self.timings.factorizations += 1;
        if let Ok(f) = &f {
            for w in f.stats().warnings() {
                tracing::warn!("K − {sigma:e}·M: {w}");
            }
        }
        f
    }

    /// The factorization at the base shift (built once, shared by modes and static correction).
    pub fn base_factor(&mut self) -> Result<(f64, &Factor), MorError> {
        if self.base.is_none() {
            let sigma = self.base_shift();
            let f = self.factor_at(sigma).map_err(|e| femor_eigen::EigenError::factor(sigma, e))?;
            self.base = Some((sigma, f));
        }
        let (s, f) = self.base.as_ref().unwrap();
        Ok((*s, f))
    }

    /// The number of eigenvalues below λ (one factorization). Collective.
    pub fn count_below(&mut self, lambda: f64) -> Result<usize, MorError> {
        // a count needs the exact inertia: static pivoting (a solve strategy) perturbs it
        self.ensure_analysis()?;
        let t = Instant::now();
        let opts = FactorOptions { static_pivoting: false, ..self.factor_opts.clone() };
        let (p, sh) = (self.problem, self.shifted.as_mut().unwrap());
        sh.set_shift(&p.k, &p.m, lambda)?;
        let r = sh.inertia(self.comm, self.analysis.as_ref().unwrap(), &opts);
        self.timings.factor_s += t.elapsed().as_secs_f64();
        self.timings.factorizations += 1;
        Ok(r?.inertia.negative)
    }

    /// At least the `nev` lowest eigenpairs of the problem (computed once; a later
    /// request for fewer is served from the cache, for more recomputes). Collective.
    pub fn lowest_modes(&mut self, nev: usize) -> Result<&DriverResult, MorError> {
        let enough = self.modes.as_ref().map(|m| m.solution.eigenvalues.len() >= nev).unwrap_or(false);
        if !enough {
            self.base_factor()?;
            let t = Instant::now();
            let (sigma, factor) = self.base.as_ref().unwrap();
            let mut ks = KrylovSchurOptions { nev, ..self.ks.clone() };
            if self.auto_block_size {
                let per_rank = self.analysis.as_ref().unwrap().prediction().factor_bytes / self.comm.size() as u64;
                ks.block_size = femor_eigen::auto_block_size(per_rank, nev);
            }
            let dopts =
                DriverOptions { ks, check: self.check_completeness, factor: self.factor_opts.clone(), ..Default::default() };
            let p = self.problem;
            let before = self.shifted.as_ref().unwrap().factorizations.get();
            let r = nearest_eigenpairs(
                self.comm,
                &p.k,
                &p.m,
                self.analysis.as_ref().unwrap(),
                self.shifted.as_mut().unwrap(),
                factor,
                *sigma,
                None,
                &dopts,
            )?;
            self.timings.eigen_s += t.elapsed().as_secs_f64();
            // the driver's own factorizations (inertia checks, slices, windows)
            self.timings.factorizations += self.shifted.as_ref().unwrap().factorizations.get() - before;
            self.modes = Some(r);
        }
        Ok(self.modes.as_ref().unwrap())
    }

    /// The cached modes, if any were computed.
    pub fn cached_modes(&self) -> Option<&DriverResult> {
        self.modes.as_ref()
    }
}
