//! Craig–Bampton component mode synthesis: V = [Ψ Φ] with constraint modes
//! Ψ = [−K_ii⁻¹K_ib; I] and fixed-interface normal modes Φ of (K_ii, M_ii), both from one
//! factorization of K_ii (symmetric positive definite when the interface holds the body:
//! no shift is needed, and shift-invert at σ = 0 uses the same factor).
//!
//! With [`ConstraintSolver::PcgAmg`] nothing is factored but the multigrid's coarsest level:
//! Ψ comes from block CG preconditioned by smoothed-aggregation multigrid (rigid-body modes
//! of the inner nodes as near-null space), and Φ from Krylov–Schur whose shift-invert
//! solves run through the same CG at a tighter tolerance. Memory stays near that of K_ii
//! itself; the inertia completeness proof needs a factorization and is not made.

use std::time::Instant;

use faer::linalg::solvers::DenseSolveCore;
use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec, IndexSet};
use femor_eigen::{
    krylov_schur, nearest_eigenpairs, DriverOptions, EigenError, InnerProduct, KrylovSchurOptions, LinearSolve, Orthogonalizer,
    ShiftInvert, ShiftedMatrix,
};
use femor_iterative::{block_pcg, rigid_body_near_null_space, AmgHierarchy, AmgOptions, AmgStats, NodeBlocks, PcgOptions};
use femor_multifrontal::{Analysis, FactorError};

use crate::problem::Problem;
use crate::session::Session;
use crate::MorError;

/// Parameters of a Craig–Bampton reduction.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CraigBamptonOptions {
    /// the interface set's name (for messages)
    pub interface: String,
    /// number of fixed-interface modes n_i
    pub n_modes: usize,
    /// replace V by an M-orthonormal basis of its span (the transformation is kept)
    pub orthonormalize: bool,
    pub constraint_solver: ConstraintSolver,
}

/// How the constraint modes (and then the fixed-interface modes) are solved for.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub enum ConstraintSolver {
    /// one multifrontal factorization of K_ii
    #[default]
    Direct,
    /// block PCG with smoothed-aggregation multigrid
    PcgAmg(PcgAmgOptions),
}

/// Settings of the iterative constraint solver.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PcgAmgOptions {
    pub pcg: PcgOptions,
    pub amg: AmgOptions,
    /// relative residual of the CG solves inside shift-invert for Φ
    pub eigen_solve_tol: f64,
}

impl Default for PcgAmgOptions {
    fn default() -> Self {
        PcgAmgOptions { pcg: PcgOptions::default(), amg: AmgOptions::default(), eigen_solve_tol: 1e-10 }
    }
}

/// What the iterative constraint solver did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct IterativeReport {
    pub amg: AmgStats,
    /// largest multigrid hierarchy over the ranks (bytes)
    pub hierarchy_bytes: u64,
    /// constraint modes: iterations per column, true relative residual per column
    pub iterations: Vec<usize>,
    pub true_residual: Vec<f64>,
    pub block_iterations: usize,
    pub dropped_directions: usize,
    /// per column: relative residual after every iteration
    pub history: Vec<Vec<f64>>,
    pub time_setup_s: f64,
    pub time_solve_s: f64,
    /// fixed-interface modes: solves (columns) and block iterations inside shift-invert
    pub eigen_solve_columns: usize,
    pub eigen_block_iterations: usize,
    pub eigen_max_iterations: usize,
}

/// Shift-invert at σ = 0 through block PCG with the multigrid preconditioner.
struct PcgSolve<'h, 'a> {
    a: &'a DistCsr,
    amg: &'h mut AmgHierarchy<'a>,
    opts: PcgOptions,
    columns: usize,
    block_iterations: usize,
    max_iterations: usize,
}

impl LinearSolve for PcgSolve<'_, '_> {
    fn solve(&mut self, comm: &Comm, b: &DistMultiVec) -> Result<DistMultiVec, EigenError> {
        let r = block_pcg(comm, self.a, b, self.amg, &self.opts).map_err(|e| EigenError::Invalid(e.to_string()))?;
        self.columns += b.ncols();
        self.block_iterations += r.block_iterations;
        self.max_iterations = self.max_iterations.max(r.max_iterations());
        if !r.all_converged() {
            let worst = r.true_residual.iter().copied().fold(0.0, f64::max);
            return Err(EigenError::Invalid(format!(
                "a CG solve inside shift-invert did not reach {:e} in {} iterations (relative residual {worst:.2e}); raise cms.max_iterations",
                self.opts.tol, self.opts.max_iterations
            )));
        }
        Ok(r.x)
    }
}

/// The basis with its parts and timings.
pub struct CraigBamptonBasis {
    pub v: DistMultiVec,
    /// eigenvalues of the fixed-interface modes
    pub fixed_interface_eigenvalues: Vec<f64>,
    /// V_orthonormal = V_cb · T (when orthonormalized)
    pub transformation: Option<Mat<f64>>,
    pub n_boundary: usize,
    pub time_factor_s: f64,
    pub time_constraint_modes_s: f64,
    pub time_eigen_s: f64,
    /// the iterative solver's figures (pcg-amg only)
    pub iterative: Option<IterativeReport>,
}

/// Builds the Craig–Bampton basis for the interface at problem rows `interface`. Collective.
pub fn craig_bampton_basis(
    session: &mut Session<'_>,
    interface: &[usize],
    opts: &CraigBamptonOptions,
) -> Result<CraigBamptonBasis, MorError> {
    let comm: &Comm = session.comm;
    let p = session.problem;
    let n = p.n();
    if interface.is_empty() {
        return Err(MorError::EmptySet { name: opts.interface.clone() });
    }
    if interface.len() >= n {
        return Err(MorError::SetCoversAll { name: opts.interface.clone(), n });
    }
    let nb = interface.len();
    let ni = n - nb;
    if opts.n_modes >= ni {
        return Err(MorError::Invalid(format!(
            "Craig–Bampton: n_i = {} fixed-interface modes asked for, the inner part has {ni} DOF",
            opts.n_modes
        )));
    }
    let ConstraintSystem { bset, iset, kii, kib_cols } = constraint_system(comm, p, interface)?;
    let mii = p.m.extract(comm, &iset, &iset, None)?.with_symmetric(true);
    let parts = match &opts.constraint_solver {
        ConstraintSolver::Direct => direct_modes(session, &kii, &mii, &kib_cols, opts)?,
        ConstraintSolver::PcgAmg(it) => iterative_modes(session, &iset, &kii, &mii, &kib_cols, opts, it)?,
    };
    drop(kib_cols);
    let ModeParts { psi, phi, lam, time_factor_s, time_constraint_modes_s, time_eigen_s, iterative } = parts;
    // V on the problem rows: boundary rows [I 0], inner rows [Ψ Φ]
    let nm = phi.ncols();
    let ncols = nb + nm;
    let map = p.k.row_map().clone();
    let start = map.start(comm.rank());
    let nloc = map.local_len(comm.rank());
    let mut data = vec![0.0; nloc * ncols];
    for (q, &g) in bset.local().iter().enumerate() {
        let col = bset.offset() + q;
        data[(g - start) + col * nloc] = 1.0;
    }
    for (q, &g) in iset.local().iter().enumerate() {
        let r = g - start;
        for c in 0..nb {
            data[r + c * nloc] = psi.col(c)[q];
        }
        for c in 0..nm {
            data[r + (nb + c) * nloc] = phi.col(c)[q];
        }
    }
    let mut v = DistMultiVec::from_local(comm, map, ncols, data)?;
    let mut transformation = None;
    if opts.orthonormalize {
        let mut orth = Orthogonalizer::new(InnerProduct::Matrix(&p.m));
        let o = orth.orthonormalize(comm, &v, None)?;
        if o.q.ncols() < ncols {
            return Err(MorError::Invalid(format!(
                "Craig–Bampton: the basis is numerically rank deficient ({} of {ncols} columns independent): nearly dependent interface DOF",
                o.q.ncols()
            )));
        }
        // V = Q R  ⇒  Q = V R⁻¹
        let rinv = o.r.partial_piv_lu().inverse();
        transformation = Some(rinv);
        v = o.q;
    }
    Ok(CraigBamptonBasis {
        v,
        fixed_interface_eigenvalues: lam,
        transformation,
        n_boundary: nb,
        time_factor_s,
        time_constraint_modes_s,
        time_eigen_s,
        iterative,
    })
}

/// The constraint-mode system K_ii Ψ = −K_ib: the interface and inner row sets, K_ii, and
/// K_ib as one dense column per interface DOF.
pub struct ConstraintSystem {
    pub bset: IndexSet,
    pub iset: IndexSet,
    pub kii: DistCsr,
    pub kib_cols: DistMultiVec,
}

/// K_ii and the columns of K_ib for the interface at problem rows `interface`. Collective.
pub fn constraint_system(comm: &Comm, p: &Problem, interface: &[usize]) -> Result<ConstraintSystem, MorError> {
    let bset = IndexSet::from_global_list(comm, p.k.row_map().clone(), interface)?;
    let iset = bset.complement(comm);
    let kii = p.k.extract(comm, &iset, &iset, None)?.with_symmetric(true);
    let kib = p.k.extract(comm, &iset, &bset, None)?;
    let nb = interface.len();
    let ident = DistMultiVec::from_fn(comm, bset.natural_map(comm), nb, |i, c| if i == c { 1.0 } else { 0.0 });
    let mut kib_cols = DistMultiVec::zeros(comm, kii.row_map().clone(), nb);
    kib.spmm(comm, &ident, &mut kib_cols)?;
    Ok(ConstraintSystem { bset, iset, kii, kib_cols })
}

/// What the multigrid of K_ii needs of this rank's inner rows: their nodes, directions and
/// coordinates (the rigid-body near-null space).
pub struct InnerNodes {
    pub node_ids: Vec<u64>,
    pub dirs: Vec<u8>,
    pub coords: Vec<[f64; 3]>,
}

impl InnerNodes {
    /// The inner rows' node data; a model without coordinates is an error. Local.
    pub fn new(comm: &Comm, p: &Problem, iset: &IndexSet) -> Result<InnerNodes, MorError> {
        let coords = p.coords.as_ref().ok_or_else(|| {
            MorError::Invalid(
                "cms.constraint_solver = \"pcg-amg\" needs node coordinates (the rigid-body modes of the multigrid); the model has none"
                    .into(),
            )
        })?;
        let start = p.k.row_map().start(comm.rank());
        let rows: Vec<usize> = iset.local().iter().map(|&g| g - start).collect();
        Ok(InnerNodes {
            node_ids: rows.iter().map(|&r| p.node[r]).collect(),
            dirs: rows.iter().map(|&r| p.dir[r]).collect(),
            coords: rows.iter().map(|&r| coords[r]).collect(),
        })
    }

    /// The smoothed-aggregation multigrid of K_ii. Collective.
    pub fn multigrid<'a>(&self, comm: &Comm, kii: &'a DistCsr, opts: &AmgOptions) -> Result<AmgHierarchy<'a>, MorError> {
        let null = rigid_body_near_null_space(comm, kii.row_map(), &self.coords, &self.dirs).map_err(iter_err)?;
        AmgHierarchy::new(comm, kii, NodeBlocks::from_node_ids(&self.node_ids), null, opts).map_err(iter_err)
    }
}

/// Ψ (constraint modes), Φ and its eigenvalues (fixed-interface modes), with timings.
struct ModeParts {
    psi: DistMultiVec,
    phi: DistMultiVec,
    lam: Vec<f64>,
    time_factor_s: f64,
    time_constraint_modes_s: f64,
    time_eigen_s: f64,
    iterative: Option<IterativeReport>,
}

/// Both mode sets from one factorization of K_ii.
fn direct_modes(
    session: &mut Session<'_>,
    kii: &DistCsr,
    mii: &DistCsr,
    kib_cols: &DistMultiVec,
    opts: &CraigBamptonOptions,
) -> Result<ModeParts, MorError> {
    let comm: &Comm = session.comm;
    // one analysis and one factorization of K_ii for Ψ and Φ
    let t = Instant::now();
    let mut shifted = ShiftedMatrix::new(comm, kii, mii, 0.0)?;
    let analysis = Analysis::new(comm, &shifted.a, &session.analysis_opts)?;
    let factor = match femor_multifrontal::Factor::new(comm, &analysis, &shifted.a, &session.factor_opts) {
        Ok(f) => f,
        Err(FactorError::Singular { count, .. }) => {
            return Err(MorError::FloatingInner { name: opts.interface.clone(), null_pivots: count });
        }
        Err(e) => return Err(e.into()),
    };
    // static pivoting replaces null pivots instead of stopping: a replaced one whose column
    // was at round-off is a floating part all the same
    if factor.stats().static_null_pivots > 0 {
        return Err(MorError::FloatingInner { name: opts.interface.clone(), null_pivots: factor.stats().static_null_pivots });
    }
    let time_factor_s = t.elapsed().as_secs_f64();
    session.timings.factor_s += time_factor_s;
    session.timings.factorizations += 1;
    // Ψ_i = −K_ii⁻¹ K_ib
    let t = Instant::now();
    let mut psi = factor.solve(comm, kib_cols)?;
    psi.scale(-1.0);
    let time_constraint_modes_s = t.elapsed().as_secs_f64();
    // Φ: fixed-interface modes, shift-invert at σ = 0 with the same factor
    let t = Instant::now();
    let (phi, lam) = if opts.n_modes > 0 {
        let ks = KrylovSchurOptions { nev: opts.n_modes, ..session.ks.clone() };
        let dopts =
            DriverOptions { ks, check: session.check_completeness, factor: session.factor_opts.clone(), ..Default::default() };
        let before = shifted.factorizations.get();
        let r = nearest_eigenpairs(comm, kii, mii, &analysis, &mut shifted, &factor, 0.0, None, &dopts)?;
        session.timings.factorizations += shifted.factorizations.get() - before;
        let s = r.solution;
        (s.vectors.columns(0, opts.n_modes), s.eigenvalues[..opts.n_modes].to_vec())
    } else {
        (DistMultiVec::zeros(comm, kii.row_map().clone(), 0), vec![])
    };
    let time_eigen_s = t.elapsed().as_secs_f64();
    session.timings.eigen_s += time_eigen_s;
    Ok(ModeParts { psi, phi, lam, time_factor_s, time_constraint_modes_s, time_eigen_s, iterative: None })
}

/// Both mode sets by block PCG with smoothed-aggregation multigrid (no factorization of K_ii).
fn iterative_modes(
    session: &mut Session<'_>,
    iset: &IndexSet,
    kii: &DistCsr,
    mii: &DistCsr,
    kib_cols: &DistMultiVec,
    opts: &CraigBamptonOptions,
    it: &PcgAmgOptions,
) -> Result<ModeParts, MorError> {
    let comm: &Comm = session.comm;
    let t = Instant::now();
    let mut amg = InnerNodes::new(comm, session.problem, iset)?.multigrid(comm, kii, &it.amg)?;
    let time_setup_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let sol = block_pcg(comm, kii, kib_cols, &mut amg, &it.pcg).map_err(iter_err)?;
    let time_solve_s = t.elapsed().as_secs_f64();
    if !sol.all_converged() {
        let bad: Vec<usize> = (0..sol.converged.len()).filter(|&j| !sol.converged[j]).collect();
        let worst = sol.true_residual.iter().copied().fold(0.0, f64::max);
        return Err(MorError::Invalid(format!(
            "Craig–Bampton ({}): block PCG did not reach {:e} for constraint modes {bad:?} in {} iterations (worst relative residual {worst:.2e}); raise cms.max_iterations or use cms.constraint_solver = \"direct\"",
            opts.interface, it.pcg.tol, it.pcg.max_iterations
        )));
    }
    let max_iterations = sol.max_iterations();
    let mut psi = sol.x;
    psi.scale(-1.0);
    tracing::info!(
        iterations = max_iterations,
        setup_s = time_setup_s,
        solve_s = time_solve_s,
        "constraint modes by block PCG-AMG"
    );
    let t = Instant::now();
    let mut eig = (0usize, 0usize, 0usize);
    let (phi, lam) = if opts.n_modes > 0 {
        tracing::info!(
            "fixed-interface modes: shift-invert through PCG-AMG (no inertia completeness check without a factorization)"
        );
        let mut solver = PcgSolve {
            a: kii,
            amg: &mut amg,
            opts: PcgOptions { tol: it.eigen_solve_tol, max_iterations: it.pcg.max_iterations },
            columns: 0,
            block_iterations: 0,
            max_iterations: 0,
        };
        let ks = KrylovSchurOptions { nev: opts.n_modes, ..session.ks.clone() };
        let s = {
            let mut op = ShiftInvert::with_solver(mii, &mut solver, 0.0);
            krylov_schur(comm, &mut op, kii, mii, &ks, None)?
        };
        eig = (solver.columns, solver.block_iterations, solver.max_iterations);
        if s.eigenvalues.len() < opts.n_modes {
            return Err(MorError::Invalid(format!(
                "Craig–Bampton ({}): {} of {} fixed-interface modes converged with the iterative solves",
                opts.interface,
                s.eigenvalues.len(),
                opts.n_modes
            )));
        }
        (s.vectors.columns(0, opts.n_modes), s.eigenvalues[..opts.n_modes].to_vec())
    } else {
        (DistMultiVec::zeros(comm, kii.row_map().clone(), 0), vec![])
    };
    let time_eigen_s = t.elapsed().as_secs_f64();
    session.timings.eigen_s += time_eigen_s;
    let report = IterativeReport {
        amg: amg.stats().clone(),
        hierarchy_bytes: amg.max_bytes(comm),
        iterations: sol.iterations,
        true_residual: sol.true_residual,
        block_iterations: sol.block_iterations,
        dropped_directions: sol.dropped_directions,
        history: sol.history,
        time_setup_s,
        time_solve_s,
        eigen_solve_columns: eig.0,
        eigen_block_iterations: eig.1,
        eigen_max_iterations: eig.2,
    };
    Ok(ModeParts {
        psi,
        phi,
        lam,
        time_factor_s: time_setup_s,
        time_constraint_modes_s: time_solve_s,
        time_eigen_s,
        iterative: Some(report),
    })
}

/// The constraint solver a configuration asks for (`choice`: a method's own setting).
pub fn constraint_solver_from_config(
    cms: &femor_io::config::CmsConfig,
    choice: Option<femor_io::config::ConstraintSolverKind>,
) -> ConstraintSolver {
    use femor_io::config::{ConstraintSolverKind, SmootherChoice};
    match choice.unwrap_or(cms.constraint_solver) {
        ConstraintSolverKind::Direct => ConstraintSolver::Direct,
        ConstraintSolverKind::PcgAmg => {
            let smoother = match cms.smoother {
                SmootherChoice::Chebyshev => {
                    femor_iterative::SmootherKind::Chebyshev { degree: cms.chebyshev_degree, ratio: cms.chebyshev_ratio }
                }
                SmootherChoice::SymmetricGaussSeidel => {
                    femor_iterative::SmootherKind::SymmetricGaussSeidel { sweeps: cms.sweeps, damping: cms.damping }
                }
            };
            ConstraintSolver::PcgAmg(PcgAmgOptions {
                pcg: PcgOptions { tol: cms.tol, max_iterations: cms.max_iterations },
                amg: AmgOptions {
                    smoother,
                    strength_threshold: cms.strength_threshold,
                    max_coarse: cms.max_coarse,
                    ..Default::default()
                },
                eigen_solve_tol: cms.eigen_solve_tol,
            })
        }
    }
}

fn iter_err(e: femor_iterative::IterError) -> MorError {
    MorError::Invalid(format!("Craig–Bampton, iterative constraint solver: {e}"))
}
