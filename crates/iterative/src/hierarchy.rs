//! The smoothed-aggregation multigrid hierarchy and its V-cycle.
//!
//! Set-up, level by level: smoother for A_l; strong node graph; aggregates; tentative
//! prolongator from the near-null space; smoothed prolongator; A_{l+1} = Pᵀ A_l P —
//! until a level has at most `max_coarse` rows, or coarsening stalls. The coarsest level
//! is factored once by femor's multifrontal LDLᵀ. One application of the preconditioner
//! is one V-cycle (pre-smoothing, coarse correction, post-smoothing) from a zero guess,
//! with the same smoother before and after: a symmetric positive definite operator.

use std::time::Instant;

use femor_distmat::{Comm, DistCsr, DistMultiVec, ReduceOp};

use crate::block::{spmm, spmm_transpose, ProductSpace, RowBlock};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions};

use crate::aggregate::{aggregate, strong_node_graph};
use crate::nullspace::NodeBlocks;
use crate::prolongator::{estimate_lambda_max, galerkin, inverse_diagonal, smooth_prolongator, tentative_prolongator};
use crate::smoother::{Smoother, SmootherKind};
use crate::{IterError, Preconditioner};

/// Parameters of the multigrid set-up.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AmgOptions {
    pub smoother: SmootherKind,
    /// drop tolerance θ of the strength of connection (0: keep every connection)
    pub strength_threshold: f64,
    /// a level with at most this many rows is the coarsest (factored)
    pub max_coarse: usize,
    pub max_levels: usize,
    /// prolongator damping ω = `prolongator_damping` / λ_max(D⁻¹A) (0: plain aggregation)
    pub prolongator_damping: f64,
    /// power iterations for λ_max(D⁻¹A)
    pub power_iterations: usize,
}

impl Default for AmgOptions {
    fn default() -> Self {
        AmgOptions {
            smoother: SmootherKind::default(),
            strength_threshold: 0.0,
            max_coarse: 3000,
            max_levels: 10,
            prolongator_damping: 4.0 / 3.0,
            power_iterations: 15,
        }
    }
}

/// Size of one level.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LevelStats {
    pub rows: usize,
    pub nnz: u64,
    /// estimate of λ_max(D⁻¹A)
    pub lambda_max: f64,
}

/// What the set-up built.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AmgStats {
    pub levels: Vec<LevelStats>,
    /// Σ nnz(A_l) / nnz(A_0)
    pub operator_complexity: f64,
    pub setup_s: f64,
    /// of the set-up: the coarsest level's analysis and factorization
    pub coarse_factor_s: f64,
    /// bytes of the hierarchy on this rank (matrices P, R, A_l for l ≥ 1, the coarse factor)
    pub bytes_local: u64,
    /// V-cycles applied and the seconds they took
    pub cycles: usize,
    pub columns: usize,
    pub apply_s: f64,
}

/// One level of the hierarchy below the finest (whose matrix the caller owns).
struct Level {
    /// A_l (None for the finest: it is borrowed at every application)
    a: Option<DistCsr>,
    smoother: Smoother,
    /// the prolongator; the restriction is Pᵀ, applied without storing it
    p: DistCsr,
    ws: ProductSpace,
    /// buffers kept between cycles: a fine-level block, the coarse right-hand side and solution
    fine_scratch: Option<RowBlock>,
    coarse_rhs: Option<RowBlock>,
    coarse_sol: Option<RowBlock>,
}

/// A smoothed-aggregation multigrid preconditioner for one SPD matrix.
pub struct AmgHierarchy<'a> {
    a0: &'a DistCsr,
    levels: Vec<Level>,
    /// the coarsest level's factorization
    coarse: Factor,
    stats: AmgStats,
}

fn csr_bytes(a: &DistCsr) -> u64 {
    (a.local_nnz() * 12 + a.local_nrows() * 16 + a.ghosts().len() * 8) as u64
}

impl<'a> AmgHierarchy<'a> {
    /// Builds the hierarchy for the SPD matrix `a` with the near-null space `null`
    /// (e.g. rigid-body modes) and node blocks of its local rows. Collective.
    pub fn new(
        comm: &Comm,
        a: &'a DistCsr,
        blocks: NodeBlocks,
        null: DistMultiVec,
        opts: &AmgOptions,
    ) -> Result<AmgHierarchy<'a>, IterError> {
        let t0 = Instant::now();
        if blocks.nrows() != a.local_nrows() {
            return Err(IterError::Invalid(format!(
                "node blocks cover {} rows, the matrix has {} local rows",
                blocks.nrows(),
                a.local_nrows()
            )));
        }
        if null.map() != a.row_map() || null.ncols() == 0 {
            return Err(IterError::Invalid("the near-null space must have at least one column distributed like A".into()));
        }
        if opts.max_levels == 0 {
            return Err(IterError::Invalid("the multigrid needs at least one level".into()));
        }
        let mut levels: Vec<Level> = Vec::new();
        let mut level_stats = Vec::new();
        let mut bytes = 0u64;
        let mut blocks = blocks;
        let mut null = null;
        let mut current: Option<DistCsr> = None;
        loop {
            let am: &DistCsr = current.as_ref().unwrap_or(a);
            let n = am.nrows();
            let nnz = am.global_nnz(comm);
            let last = n <= opts.max_coarse || levels.len() + 1 >= opts.max_levels;
            if last {
                level_stats.push(LevelStats { rows: n, nnz, lambda_max: 0.0 });
                break;
            }
            let inv_diag = inverse_diagonal(comm, am)?;
            let lambda = estimate_lambda_max(comm, am, &inv_diag, opts.power_iterations)?;
            let graph = strong_node_graph(am, &blocks, opts.strength_threshold);
            let aggs = aggregate(&graph);
            drop(graph);
            let tent = tentative_prolongator(comm, am.row_map(), &blocks, &aggs, &null)?;
            let nc = tent.p.ncols();
            // coarsening stalled (e.g. every node isolated): stop here
            if nc as f64 > 0.8 * n as f64 || nc == 0 {
                level_stats.push(LevelStats { rows: n, nnz, lambda_max: lambda });
                break;
            }
            let p = if opts.prolongator_damping > 0.0 && lambda > 0.0 {
                smooth_prolongator(comm, am, &inv_diag, opts.prolongator_damping / lambda, &tent.p)?
            } else {
                tent.p
            };
            let (ac, r) = galerkin(comm, am, &p)?;
            drop(r);
            let smoother = Smoother::new(opts.smoother, am, inv_diag, lambda)?;
            level_stats.push(LevelStats { rows: n, nnz, lambda_max: lambda });
            bytes += csr_bytes(&p) + current.as_ref().map(csr_bytes).unwrap_or(0) + 8 * am.local_nrows() as u64;
            levels.push(Level {
                a: current.take(),
                smoother,
                p,
                ws: ProductSpace::default(),
                fine_scratch: None,
                coarse_rhs: None,
                coarse_sol: None,
            });
            current = Some(ac);
            blocks = tent.coarse_blocks;
            null = tent.coarse_null;
        }
        // the coarsest level: one analysis and factorization
        let tc = Instant::now();
        let ac: &DistCsr = current.as_ref().unwrap_or(a);
        let analysis = Analysis::new(comm, ac, &AnalysisOptions::default())?;
        let factor = Factor::new(comm, &analysis, ac, &FactorOptions::default())?;
        let coarse_factor_s = tc.elapsed().as_secs_f64();
        bytes += current.as_ref().map(csr_bytes).unwrap_or(0) + factor.stats().factor_bytes / comm.size() as u64;
        let nnz0 = level_stats[0].nnz as f64;
        let operator_complexity = level_stats.iter().map(|l| l.nnz as f64).sum::<f64>() / nnz0.max(1.0);
        // the coarsest matrix itself is no longer needed: its factor solves
        drop(current);
        let stats = AmgStats {
            levels: level_stats,
            operator_complexity,
            setup_s: t0.elapsed().as_secs_f64(),
            coarse_factor_s,
            bytes_local: bytes,
            cycles: 0,
            columns: 0,
            apply_s: 0.0,
        };
        tracing::info!(
            levels = stats.levels.len(),
            rows = ?stats.levels.iter().map(|l| l.rows).collect::<Vec<_>>(),
            complexity = stats.operator_complexity,
            setup_s = stats.setup_s,
            "smoothed-aggregation multigrid set up"
        );
        Ok(AmgHierarchy { a0: a, levels, coarse: factor, stats })
    }

    pub fn stats(&self) -> &AmgStats {
        &self.stats
    }

    /// The largest hierarchy size over the ranks, in bytes. Collective.
    pub fn max_bytes(&self, comm: &Comm) -> u64 {
        comm.allreduce(self.stats.bytes_local, ReduceOp::Max)
    }

    /// One V-cycle from level `l` for right-hand sides b, from a zero guess, into x.
    fn vcycle(&mut self, comm: &Comm, l: usize, b: &RowBlock, x: &mut RowBlock) -> Result<(), IterError> {
        if l == self.levels.len() {
            let sol = self.coarse.solve(comm, &b.to_multivec(comm)?)?;
            *x = RowBlock::from_multivec(&sol);
            return Ok(());
        }
        let a0 = self.a0;
        let k = b.ncols();
        x.set_ncols(k);
        x.data_mut().fill(0.0);
        let lev = &mut self.levels[l];
        let a = lev.a.as_ref().unwrap_or(a0);
        lev.smoother.smooth(comm, a, b, x, true)?;
        // coarse correction: x += P A_c⁻¹ Pᵀ (b − A x)
        let mut r = RowBlock::reuse(&mut lev.fine_scratch, b, k);
        spmm(comm, a, x, &mut r, &mut lev.ws)?;
        r.rsub_from(b);
        let mut bc = match lev.coarse_rhs.take() {
            Some(mut c) => {
                c.set_ncols(k);
                c
            }
            None => RowBlock::zeros(comm, lev.p.col_map().clone(), k),
        };
        spmm_transpose(comm, &lev.p, &r, &mut bc)?;
        let mut xc = lev.coarse_sol.take().unwrap_or_else(|| RowBlock::zeros(comm, lev.p.col_map().clone(), k));
        self.vcycle(comm, l + 1, &bc, &mut xc)?;
        let lev = &mut self.levels[l];
        // r now holds P x_c
        spmm(comm, &lev.p, &xc, &mut r, &mut lev.ws)?;
        x.axpy(1.0, &r);
        let a = lev.a.as_ref().unwrap_or(a0);
        lev.smoother.smooth(comm, a, b, x, false)?;
        lev.fine_scratch = Some(r);
        lev.coarse_rhs = Some(bc);
        lev.coarse_sol = Some(xc);
        Ok(())
    }
}

impl Preconditioner for AmgHierarchy<'_> {
    fn apply(&mut self, comm: &Comm, r: &RowBlock, z: &mut RowBlock) -> Result<(), IterError> {
        let t = Instant::now();
        self.vcycle(comm, 0, r, z)?;
        self.stats.cycles += 1;
        self.stats.columns += r.ncols();
        self.stats.apply_s += t.elapsed().as_secs_f64();
        Ok(())
    }
}
