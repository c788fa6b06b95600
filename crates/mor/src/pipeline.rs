//! One run of several reductions and their transfer-function errors, sharing one
//! analysis, the base factorization and the computed modes, and skipping every step whose
//! output nobody asked for.

use std::time::Instant;

use faer::Mat;
use femor_distmat::{Comm, DistMultiVec};
use femor_io::config::{MethodConfig, MethodKind, OrderingChoice, RunConfig, TfcConfig};
use femor_io::layout::{interface_coordinates, Coordinate, CoordinateKind};
use femor_io::loads::Role;
use femor_io::model::FeModel;
use femor_multifrontal::{AnalysisOptions, FactorOptions, Ordering};

use crate::adaptive::{adaptive_basis, AdaptiveOptions, DEFAULT_CANDIDATES, DEFAULT_CHECK_POINTS};
use crate::cms::{constraint_solver_from_config, craig_bampton_basis, ConstraintSolver, CraigBamptonOptions};
use crate::damped::{damped_full_transfer, damped_reduced_transfer, Rayleigh};
use crate::krylov::{moment_matching_basis, MomentMatchingOptions};
use crate::modal::{modal_basis, ModalOptions, RIGID_FRACTION};
use crate::problem::{named_set, Problem};
use crate::project::{project, Projected};
use crate::reduced::{hz, reduced_eigenvalues};
use crate::session::{Session, Timings};
use crate::tfc::{
    band_points, error_curve, full_transfer, reduced_transfer_function, ErrorCurve, RanksPerPoint, TransferFunction,
};
use crate::MorError;

/// The outcome of one method.
pub struct MethodReport {
    /// e.g. "modal-20", "craig-bampton-24+10"
    pub label: String,
    pub kind: MethodKind,
    pub parameters: serde_json::Value,
    pub reduced: Projected,
    /// eigenfrequencies of the reduced model (Hz), ascending
    pub frequencies_hz: Vec<f64>,
    /// relative errors of the flexible eigenfrequencies vs the full model's reference modes
    pub frequency_errors: Vec<f64>,
    /// the highest frequency the method retains (for the default band)
    pub retained_hz: f64,
    /// seconds: building the basis (including shared work it triggered), projecting
    pub time_basis_s: f64,
    pub time_project_s: f64,
    pub curve: Option<ErrorCurve>,
    pub reduced_tf: Option<TransferFunction>,
    pub v: Option<DistMultiVec>,
    /// an adaptive reduction's certificate
    pub certificate: Option<femor_io::certificate::Certificate>,
    /// what each column of V is
    pub coordinates: Vec<Coordinate>,
}

/// Everything a run produced.
pub struct RunReport {
    pub methods: Vec<MethodReport>,
    /// eigenfrequencies (Hz) of the full model (the reference modes)
    pub reference_hz: Vec<f64>,
    /// whether the inertia count proved the reference modes complete
    pub reference_complete: Option<bool>,
    pub full_tf: Option<TransferFunction>,
    /// what B and C are ([`io_names`])
    pub inputs: String,
    pub outputs: String,
    pub timings: Timings,
    pub time_total_s: f64,
}

/// The label of a configured method (`modal-20`, `cb-10`, …): its result file's suffix.
pub fn label(m: &MethodConfig) -> String {
    match m.kind {
        MethodKind::Modal => {
            let base = match (m.n, m.f_max_hz) {
                (Some(n), _) => format!("modal-{n}"),
                (None, None) if m.n_elastic.is_some() => format!("modal-{}e", m.n_elastic.unwrap_or(0)),
                (None, Some(f)) => format!("modal-{f}Hz"),
                _ => "modal".into(),
            };
            if m.static_correction {
                format!("{base}+static")
            } else {
                base
            }
        }
        MethodKind::CraigBampton => format!("craig-bampton-{}", m.n.unwrap_or(0)),
        MethodKind::MomentMatching => format!(
            "moment-matching-{}x{}",
            m.frequencies_hz.len(),
            m.moments.iter().map(|q| q.to_string()).collect::<Vec<_>>().join("-")
        ),
        MethodKind::Adaptive => format!("adaptive-{:e}", m.target_error.unwrap_or(0.0)),
    }
}

/// Solver settings from the configuration.
pub fn configure(session: &mut Session<'_>, config: &RunConfig) {
    session.analysis_opts = AnalysisOptions {
        ordering: match config.solver.ordering {
            OrderingChoice::Metis => Ordering::Metis,
            OrderingChoice::Amd => Ordering::Amd,
        },
        ..Default::default()
    };
    session.factor_opts = FactorOptions {
        threshold: config.solver.threshold,
        static_pivoting: config.solver.static_pivoting,
        null_pivot_tol: config.solver.null_pivot_tol,
        ..Default::default()
    };
    // a given number of blocks is counted in blocks of the given (or unit) size
    let block = config.eigen.block_size.unwrap_or(1).max(1);
    session.auto_block_size = config.eigen.block_size.is_none() && config.eigen.num_blocks == 0;
    session.ks.block_size = block;
    session.ks.basis_size = (config.eigen.num_blocks > 0).then(|| config.eigen.num_blocks * block);
    session.ks.tol = config.eigen.tol;
    session.ks.max_restarts = config.eigen.max_restarts;
}

/// Validates what needs no computation (names, counts), so a bad configuration fails
/// before any factorization.
fn validate(model: &FeModel, config: &RunConfig) -> Result<(), MorError> {
    if config.methods.is_empty() {
        return Err(MorError::Invalid("the configuration lists no methods".into()));
    }
    for (i, m) in config.methods.iter().enumerate() {
        if let Some(n) = m.n.filter(|_| m.kind == MethodKind::Modal) {
            if n >= model.n() {
                return Err(MorError::Invalid(format!(
                    "methods[{i}] (modal): n = {n} is not smaller than the number of DOF ({})",
                    model.n()
                )));
            }
        }
        if let Some(name) = &m.interface {
            let set = named_set(model, name)?;
            if set.is_empty() {
                return Err(MorError::EmptySet { name: name.clone() });
            }
            if set.len() >= model.n() {
                return Err(MorError::SetCoversAll { name: name.clone(), n: model.n() });
            }
        }
    }
    let loads = &model.loads;
    match &config.tfc.inputs {
        Some(name) => {
            loads.get(Role::Input, name)?;
        }
        None => {
            named_set(model, &config.tfc.interface)?;
        }
    }
    if let Some(name) = &config.tfc.outputs {
        loads.get(Role::Output, name)?;
    }
    for (i, m) in config.methods.iter().enumerate() {
        if let Some(name) = &m.inputs {
            loads.get(Role::Input, name).map_err(|e| MorError::Invalid(format!("methods[{i}]: {e}")))?;
        }
        if m.kind == MethodKind::Adaptive {
            let source = InputSource::of(m, &config.tfc);
            let p = match source {
                InputSource::Named(name) => loads.get(Role::Input, name)?.ncols(),
                InputSource::Set(set) => named_set(model, set)?.len(),
            };
            let what = source.describe();
            if p == 0 {
                return Err(MorError::Invalid(format!("methods[{i}] (adaptive): the inputs ({what}) are empty")));
            }
            if let Some(cap) = m.max_size.filter(|&c| c < p) {
                return Err(MorError::Invalid(format!(
                    "methods[{i}] (adaptive): max_size = {cap} is below the {p} inputs ({what}): one moment alone needs {p} columns"
                )));
            }
        }
    }
    Ok(())
}

/// An error unless every adaptive method's band lies below the highest frequency the
/// mesh carries, estimated as √(max_i K_ii / M_ii) / 2π over the DOF with mass (a
/// lower bound of the largest eigenfrequency; the spectrum above is mesh, not body).
/// Collective.
fn check_bands(comm: &Comm, problem: &Problem, config: &RunConfig) -> Result<(), MorError> {
    let Some(f2) = config.methods.iter().filter(|m| m.kind == MethodKind::Adaptive).map(|m| m.band_hz[1]).reduce(f64::max) else {
        return Ok(());
    };
    let (kd, md) = (problem.k.diagonal(), problem.m.diagonal());
    let top = kd.iter().zip(&md).filter(|(_, &m)| m > 0.0).map(|(k, m)| k / m).fold(0.0, f64::max);
    let top = comm.allreduce(top, femor_distmat::ReduceOp::Max);
    if top > 0.0 && f2 > hz(top) {
        return Err(MorError::Invalid(format!(
            "adaptive: the band ends at {f2} Hz, above the highest frequency the mesh carries (≈ {:.6e} Hz = √(max K_ii/M_ii)/2π): lower band_hz",
            hz(top)
        )));
    }
    Ok(())
}

/// B and C (as Cᵀ; `None`: C = Bᵀ) of the transfer function, and the inputs of each
/// method: a named input matrix, or unit loads at a DOF set.
struct Io<'a> {
    comm: &'a Comm,
    model: &'a FeModel,
    problem: &'a Problem,
}

impl Io<'_> {
    /// Unit loads at a named DOF set.
    fn unit(&self, set: &str) -> Result<DistMultiVec, MorError> {
        let rows = self.problem.rows_of(named_set(self.model, set)?, set)?;
        Ok(self.problem.unit_loads(self.comm, &rows))
    }

    /// A named input or output matrix on the problem's rows.
    fn named(&self, role: Role, name: &str) -> Result<DistMultiVec, MorError> {
        self.problem.load_vectors(self.comm, self.model.loads.get(role, name)?)
    }

    /// The transfer function's B: `tfc.inputs`, or unit loads at `tfc.interface`.
    fn tfc_b(&self, t: &TfcConfig) -> Result<DistMultiVec, MorError> {
        match &t.inputs {
            Some(name) => self.named(Role::Input, name),
            None => self.unit(&t.interface),
        }
    }

    /// The transfer function's Cᵀ (`None`: collocated, C = Bᵀ).
    fn tfc_ct(&self, t: &TfcConfig) -> Result<Option<DistMultiVec>, MorError> {
        t.outputs.as_deref().map(|name| self.named(Role::Output, name)).transpose()
    }

    /// A method's B: its `inputs`, else unit loads at its `interface`, else tfc's B.
    fn method_b(&self, m: &MethodConfig, t: &TfcConfig) -> Result<DistMultiVec, MorError> {
        match InputSource::of(m, t) {
            InputSource::Named(name) => self.named(Role::Input, name),
            InputSource::Set(set) => self.unit(set),
        }
    }

    /// What a method's B is, for its parameters.
    fn method_b_name(m: &MethodConfig, t: &TfcConfig) -> String {
        InputSource::of(m, t).describe()
    }
}

/// Where a method's B comes from: its `inputs`, else unit loads at its `interface`, else
/// the transfer function's B (`tfc.inputs`, else unit loads at `tfc.interface`).
#[derive(Clone, Copy)]
enum InputSource<'c> {
    Named(&'c str),
    Set(&'c str),
}

impl<'c> InputSource<'c> {
    fn of(m: &'c MethodConfig, t: &'c TfcConfig) -> InputSource<'c> {
        match (&m.inputs, &m.interface, &t.inputs) {
            (Some(name), _, _) | (None, None, Some(name)) => InputSource::Named(name),
            (None, Some(set), _) => InputSource::Set(set),
            (None, None, None) => InputSource::Set(&t.interface),
        }
    }

    fn describe(self) -> String {
        match self {
            InputSource::Named(name) => format!("input {name}"),
            InputSource::Set(set) => format!("unit loads at {set}"),
        }
    }
}

/// What the transfer function's inputs and outputs are, by name (for result files).
pub fn io_names(t: &TfcConfig) -> (String, String) {
    let b = t.inputs.as_ref().map_or_else(|| format!("set:{}", t.interface), |n| format!("input:{n}"));
    let c = t.outputs.as_ref().map_or_else(|| "collocated".to_string(), |n| format!("output:{n}"));
    (b, c)
}

/// Runs every method of `config` on `model`. Collective.
pub fn run(comm: &Comm, model: &FeModel, config: &RunConfig, mut progress: impl FnMut(&str)) -> Result<RunReport, MorError> {
    let t_total = Instant::now();
    validate(model, config)?;
    let problem = Problem::new(comm, model, None)?;
    check_bands(comm, &problem, config)?;
    let mut session = Session::new(comm, &problem);
    configure(&mut session, config);
    let io = Io { comm, model, problem: &problem };
    let tfc_b = io.tfc_b(&config.tfc)?;
    let tfc_ct = io.tfc_ct(&config.tfc)?;
    // the modes are computed once, for the largest count anyone needs
    let n_modal = config
        .methods
        .iter()
        .filter(|m| m.kind == MethodKind::Modal)
        .filter_map(|m| m.n.or(m.n_elastic.map(|k| k + femor_eigen::target::MAX_RIGID)))
        .max()
        .unwrap_or(0);
    let n_ref = config.tfc.reference_modes;
    let n_modes = n_modal.max(n_ref);
    let mut reference_hz = vec![];
    let mut reference_complete = None;
    if n_modes > 0 {
        progress("eigenmodes of the full model");
        let r = session.lowest_modes(n_modes.min(problem.n() - 1))?;
        reference_hz = r.solution.eigenvalues.iter().take(n_ref).map(|&l| hz(l)).collect();
        reference_complete = r.completeness.as_ref().map(|c| c.complete);
    }
    let scale = problem.k.norm_one(comm) / problem.m.norm_one(comm).max(f64::MIN_POSITIVE);
    let rigid_hz = hz(RIGID_FRACTION * scale);
    let mut methods = Vec::new();
    for m in &config.methods {
        let lab = label(m);
        progress(&format!("basis: {lab}"));
        let t = Instant::now();
        let mut certificate = None;
        let iface_name = m.interface.clone().unwrap_or_else(|| config.tfc.interface.clone());
        let (v, retained_hz, params, coordinates) = match m.kind {
            MethodKind::Modal => {
                let b = if m.static_correction { Some(io.method_b(m, &config.tfc)?) } else { None };
                let o =
                    ModalOptions { n: m.n, n_elastic: m.n_elastic, f_max_hz: m.f_max_hz, static_correction: m.static_correction };
                let mb = modal_basis(&mut session, Some(model), &o, b.as_ref())?;
                let last = hz(*mb.eigenvalues.last().unwrap());
                let p = serde_json::json!({"n_modes": mb.eigenvalues.len(), "rigid_body_modes": mb.rigid, "n_elastic": mb.eigenvalues.len() - mb.rigid, "exact_rigid_body_modes": mb.exact_rigid,
                    "static_correction_columns": mb.static_columns, "static_correction_steps": mb.static_steps,
                    "inputs": m.static_correction.then(|| Io::method_b_name(m, &config.tfc))});
                let mut c: Vec<Coordinate> = mb
                    .eigenvalues
                    .iter()
                    .enumerate()
                    .map(|(j, &l)| {
                        Coordinate::mode(if j < mb.rigid { CoordinateKind::RigidMode } else { CoordinateKind::Mode }, hz(l))
                    })
                    .collect();
                c.resize(mb.v.ncols(), Coordinate::plain(CoordinateKind::StaticCorrection));
                (mb.v, last, p, c)
            }
            MethodKind::CraigBampton => {
                let rows = problem.rows_of(named_set(model, &iface_name)?, &iface_name)?;
                let o = CraigBamptonOptions {
                    interface: iface_name.clone(),
                    n_modes: m.n.unwrap_or(0),
                    orthonormalize: m.orthonormalize,
                    constraint_solver: constraint_solver_from_config(&config.cms, m.constraint_solver),
                };
                let cb = craig_bampton_basis(&mut session, &rows, &o)?;
                let last = cb.fixed_interface_eigenvalues.last().map(|&l| hz(l)).unwrap_or(0.0);
                let p = serde_json::json!({"interface": iface_name, "n_boundary": cb.n_boundary, "n_modes": o.n_modes,
                    "fixed_interface_hz": cb.fixed_interface_eigenvalues.iter().map(|&l| hz(l)).collect::<Vec<_>>(),
                    "orthonormalized": m.orthonormalize,
                    "times_s": {"factor": cb.time_factor_s, "constraint_modes": cb.time_constraint_modes_s, "eigen": cb.time_eigen_s},
                    "constraint_solver": match &o.constraint_solver { ConstraintSolver::Direct => "direct", ConstraintSolver::PcgAmg(_) => "pcg-amg" },
                    "iterative": cb.iterative.as_ref().map(|r| serde_json::json!({
                        "levels": r.amg.levels, "operator_complexity": r.amg.operator_complexity, "hierarchy_bytes": r.hierarchy_bytes,
                        "iterations": r.iterations, "true_residual": r.true_residual, "block_iterations": r.block_iterations, "history": r.history,
                        "setup_s": r.time_setup_s, "solve_s": r.time_solve_s, "eigen_solve_columns": r.eigen_solve_columns,
                        "eigen_block_iterations": r.eigen_block_iterations})),
                    "transformation": cb.transformation.as_ref().map(|t| (0..t.nrows()).map(|i| (0..t.ncols()).map(|j| t[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>())});
                let c = if m.orthonormalize {
                    vec![Coordinate::plain(CoordinateKind::Mixed); cb.v.ncols()]
                } else {
                    let mut c = interface_coordinates(comm, model, &iface_name);
                    c.extend(cb.fixed_interface_eigenvalues.iter().map(|&l| Coordinate::mode(CoordinateKind::Mode, hz(l))));
                    c
                };
                (cb.v, last, p, c)
            }
            MethodKind::MomentMatching => {
                let b = io.method_b(m, &config.tfc)?;
                let o = MomentMatchingOptions { frequencies_hz: m.frequencies_hz.clone(), moments: m.moments.clone() };
                let kb = moment_matching_basis(&mut session, &b, &o)?;
                let last = m.frequencies_hz.iter().cloned().fold(0.0, f64::max);
                let p = serde_json::json!({"inputs": Io::method_b_name(m, &config.tfc), "frequencies_hz": m.frequencies_hz, "moments": m.moments,
                    "columns_per_point": kb.stats.columns, "deflated_per_point": kb.stats.deflated, "n_solves": kb.stats.n_solves});
                let c = vec![Coordinate::plain(CoordinateKind::Krylov); kb.v.ncols()];
                (kb.v, last, p, c)
            }
            MethodKind::Adaptive => {
                let b = io.method_b(m, &config.tfc)?;
                let ct = tfc_ct.as_ref();
                let [f1, f2] = [m.band_hz[0], m.band_hz[1]];
                let o = AdaptiveOptions {
                    target_error: m.target_error.unwrap_or(0.0),
                    band_hz: [f1, f2],
                    max_size: m.max_size.unwrap_or_else(|| AdaptiveOptions::default_max_size(b.ncols(), problem.n())),
                    check_points: m.check_points.unwrap_or(DEFAULT_CHECK_POINTS),
                    candidates: m.candidates.unwrap_or(DEFAULT_CANDIDATES),
                };
                let ab = adaptive_basis(&mut session, Some(model), &b, ct, &o)?;
                let c = &ab.certificate;
                let p = serde_json::json!({"inputs": Io::method_b_name(m, &config.tfc), "target_error": o.target_error, "band_hz": o.band_hz,
                    "max_size": o.max_size, "status": c.status, "message": c.message, "basis_parts": c.basis_parts,
                    "expansion_hz": c.expansion_hz, "moments": c.moments, "columns_per_point": c.columns,
                    "factorizations": c.factorizations, "n_solves": ab.n_solves, "time_s": c.time_s,
                    "check_hz": c.check_hz, "check_error": c.check_error, "check_near_resonance": c.check_near_resonance,
                    "worst_check": c.worst().map(|(f, e)| serde_json::json!({"f_hz": f, "error": e})),
                    "max_estimate": c.history_estimate.last()});
                certificate = Some(ab.certificate);
                let c = vec![Coordinate::plain(CoordinateKind::Krylov); ab.v.ncols()];
                (ab.v, f2, p, c)
            }
        };
        let time_basis_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let reduced = project(comm, &problem.k, &problem.m, &tfc_b, tfc_ct.as_ref(), &v)?;
        let time_project_s = t.elapsed().as_secs_f64();
        let freqs: Vec<f64> = reduced_eigenvalues(reduced.kr.as_ref(), reduced.mr.as_ref())?.into_iter().map(hz).collect();
        let frequency_errors =
            reference_hz.iter().zip(&freqs).filter(|(&f, _)| f > rigid_hz).map(|(&f, &fr)| (fr - f).abs() / f).collect();
        methods.push(MethodReport {
            label: lab,
            kind: m.kind,
            parameters: params,
            reduced,
            frequencies_hz: freqs,
            frequency_errors,
            retained_hz,
            time_basis_s,
            time_project_s,
            curve: None,
            reduced_tf: None,
            v: config.output.write_v.then_some(v),
            certificate,
            coordinates,
        });
    }
    let mut full_tf = None;
    if config.tfc.enabled {
        let t = &config.tfc;
        let f_max = t.f_max_hz.unwrap_or_else(|| 1.2 * methods.iter().map(|m| m.retained_hz).fold(0.0, f64::max));
        let f_max = if t.frequencies_hz.is_empty() { f_max } else { t.frequencies_hz.iter().cloned().fold(0.0, f64::max) };
        if f_max.is_nan() || f_max <= 0.0 {
            return Err(MorError::Invalid("the transfer-function band is empty: set tfc.f_max_hz".into()));
        }
        let grid = band_points(t.f_min_hz, f_max, t.points, t.spacing, &t.frequencies_hz)?;
        progress(&format!("transfer function of the full model at {} frequencies", grid.len()));
        let damping =
            t.damping.as_ref().map(|d| Rayleigh::new(d.rayleigh[0], d.rayleigh[1])).transpose().map_err(MorError::Invalid)?;
        let full = match &damping {
            None => {
                full_transfer(&mut session, &tfc_b, tfc_ct.as_ref(), &grid, RanksPerPoint::from_config(t.ranks_per_frequency))?
            }
            Some(d) => damped_full_transfer(&mut session, &tfc_b, tfc_ct.as_ref(), &grid, d)?,
        };
        for mr in methods.iter_mut() {
            let r = &mr.reduced;
            let red = match &damping {
                None => reduced_transfer_function(&r.kr, &r.mr, &r.br, &r.cr, &full.frequencies_hz),
                Some(d) => damped_reduced_transfer(&r.kr, &r.mr, &r.br, &r.cr, &full.frequencies_hz, d),
            };
            mr.curve = Some(error_curve(&full, &red, &reference_hz));
            mr.reduced_tf = Some(red);
        }
        full_tf = Some(full);
    }
    let (inputs, outputs) = io_names(&config.tfc);
    Ok(RunReport {
        inputs,
        outputs,
        methods,
        reference_hz,
        reference_complete,
        full_tf,
        timings: session.timings.clone(),
        time_total_s: t_total.elapsed().as_secs_f64(),
    })
}

/// Rows of a method's error table: f, ‖G‖_F, ‖G̃‖_F, relative error.
pub fn error_table(full: &TransferFunction, m: &MethodReport) -> (Vec<String>, Mat<f64>) {
    let cols = vec!["frequency_hz".into(), "full_norm".into(), "reduced_norm".into(), "relative_error".into()];
    let (Some(red), Some(c)) = (&m.reduced_tf, &m.curve) else {
        return (cols, Mat::zeros(0, 4));
    };
    let gn = full.norms();
    let rn = red.norms();
    let t = Mat::from_fn(full.frequencies_hz.len(), 4, |i, j| match j {
        0 => full.frequencies_hz[i],
        1 => gn[i],
        2 => rn[i],
        _ => c.relative_error[i],
    });
    (cols, t)
}
