//! The numeric phase behind [`Factor`]: one rank's factor of the whole tree or this rank's
//! part of the distributed one, with the solves.

use std::sync::Arc;

use femor_distmat::{Comm, DistCsr, DistMultiVec};

use crate::analysis::{check_square, layout_fingerprint, Analysis, Tree};
use crate::dist::{self, DistFactor};
use crate::error::{agree, FactorError};
use crate::numeric::{factor_rows, inertia_rows, FactorOptions, NumericFactor};
use crate::scaling::distributed_equilibration;
use crate::stats::{FactorStats, Inertia};
use crate::store::{check_disk_space, DiscardStore, FactorStore, InCoreStore, OutOfCoreStore};
use crate::symbolic::Symbolic;

/// The numeric factorization of one matrix with the pattern of an [`Analysis`].
pub struct Factor {
    kind: Kind,
    stats: FactorStats,
    n: usize,
}

/// Where the factor lives.
enum Kind {
    /// one rank: the factor of S A S over the whole tree, S = diag(`scale`) (empty: none)
    Local { sym: Arc<Symbolic>, num: NumericFactor, scale: Vec<f64> },
    /// several ranks: this rank's part of the factor
    Distributed(DistFactor),
}

impl Factor {
    /// Factors `a` (same pattern as analysed). Collective; a singular matrix is an error
    /// on every rank (unless `opts.allow_singular`).
    pub fn new(comm: &Comm, analysis: &Analysis, a: &DistCsr, opts: &FactorOptions) -> Result<Factor, FactorError> {
        Factor::build(comm, analysis, a, opts, true)
    }

    /// The figures of the factorization of `a` without the factor: inertia, null, static
    /// and 2×2 pivots, as [`Factor::new`] would give them, with each panel dropped as soon
    /// as it is made. It reuses the analysis, writes nothing out of core and holds only
    /// the active fronts (the factor's bytes are not needed): this is an inertia count.
    /// Collective; a singular matrix is an error unless `opts.allow_singular`.
    pub fn inertia_only(comm: &Comm, analysis: &Analysis, a: &DistCsr, opts: &FactorOptions) -> Result<FactorStats, FactorError> {
        let opts = FactorOptions { ooc: None, ..opts.clone() };
        Factor::build(comm, analysis, a, &opts, false).map(|f| f.stats)
    }

    fn build(comm: &Comm, analysis: &Analysis, a: &DistCsr, opts: &FactorOptions, keep: bool) -> Result<Factor, FactorError> {
        check_square(a)?;
        let same = layout_fingerprint(a) == analysis.layout;
        if a.nrows() != analysis.n() || !comm.all_ok(same) {
            return Err(FactorError::PatternMismatch("the matrix does not have the analysed pattern".into()));
        }
        let n = a.nrows();
        match &analysis.tree {
            Tree::Local(sym) => {
                // the values are read from A's rows where they are, scaled on the way in; the
                // equilibration's last pass finds the largest scaled magnitude on the way
                let (scale, amax) = if opts.scaling {
                    let e = distributed_equilibration(comm, a, opts.par);
                    (e.scale, Some(e.local_max))
                } else {
                    (Vec::new(), None)
                };
                let num = if keep { factor_rows(sym, a, &scale, amax, opts)? } else { inertia_rows(sym, a, &scale, amax, opts)? };
                let stats = num.stats.clone();
                Ok(Factor { kind: Kind::Local { sym: Arc::clone(sym), num, scale }, stats, n })
            }
            Tree::Distributed(plan) => {
                let fronts = plan.sym.fronts.len();
                let store: Result<Box<dyn FactorStore>, FactorError> = match &opts.ooc {
                    _ if !keep => Ok(Box::new(DiscardStore)),
                    None => Ok(Box::new(InCoreStore::new(fronts))),
                    Some(o) => check_disk_space(o, plan.sym.prediction.factor_bytes / comm.size() as u64)
                        .and_then(|_| OutOfCoreStore::create(o, fronts))
                        .map(|s| Box::new(s) as Box<dyn FactorStore>),
                };
                // every rank stops when one cannot open its store
                let store = agree(comm, store)?;
                let (df, stats) = dist::factor(comm, Arc::clone(plan), a, opts, store)?;
                Ok(Factor { kind: Kind::Distributed(df), stats, n })
            }
        }
    }

    /// Figures of the factorization (on every rank).
    pub fn stats(&self) -> &FactorStats {
        &self.stats
    }

    /// Sylvester inertia of the factored matrix.
    pub fn inertia(&self) -> Inertia {
        self.stats.inertia
    }

    /// X = A⁻¹ B for a block of right-hand sides in their row distribution. Collective.
    pub fn solve(&self, comm: &Comm, b: &DistMultiVec) -> Result<DistMultiVec, FactorError> {
        let mut x = b.clone();
        self.solve_into(comm, &mut x)?;
        Ok(x)
    }

    /// Overwrites the block of right-hand sides `x` with A⁻¹ x, in its row distribution.
    /// One rank solves in x's own storage (each column permuted in place, through one
    /// column of scratch): a block of right-hand sides is as large as a tenth of some
    /// factors.
    /// Collective.
    pub fn solve_into(&self, comm: &Comm, x: &mut DistMultiVec) -> Result<(), FactorError> {
        if x.nrows() != self.n {
            return Err(FactorError::DimMismatch(format!("right-hand side has {} rows, the matrix {}", x.nrows(), self.n)));
        }
        match &self.kind {
            Kind::Distributed(d) => {
                *x = d.solve(comm, x)?;
                Ok(())
            }
            Kind::Local { sym, num, scale } => {
                let k = x.ncols();
                let data = x.local_data_mut();
                // A⁻¹ = S (S A S)⁻¹ S
                let apply_scale = |x: &mut [f64]| {
                    if !scale.is_empty() {
                        for col in x.chunks_mut(self.n) {
                            for (xi, si) in col.iter_mut().zip(scale) {
                                *xi *= si;
                            }
                        }
                    }
                };
                apply_scale(data);
                num.solve_in_place(sym, data, k)?;
                apply_scale(data);
                Ok(())
            }
        }
    }
}
