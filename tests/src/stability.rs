//! The numerical stability stress suite: hard cases a real FE model brings (stiffness
//! contrast, slender elements, shifts on resonances, singular and saddle-point systems,
//! badly scaled DOF, repeated eigenvalues, floating substructures, singular masses), each
//! run through factorization, refined solve, inertia, the eigensolver and the reductions
//! and checked against an independent dense reference.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! use femor_tests::stability::{hard_cases, run_case, CaseSize, SuiteOptions};
//! let comm = Comm::single();
//! for case in hard_cases(&comm, CaseSize::Small).unwrap() {
//!     let r = run_case(&comm, &case, &SuiteOptions::default());
//!     assert!(r.passed(), "{}: {}", case.name, r.verdict);
//! }
//! ```
//!
//! The acceptance bar of a case: either it meets the tolerance — normwise backward error
//! ≤ 1e-14 after at most 3 refinement steps, the inertia equal to the count of reference
//! eigenvalues below σ, every returned eigenpair's true residual ≤ τ and its frequency
//! within 1e-6 of the dense reference — or it stops with an error whose text names the
//! cause the case was built to provoke (null pivots and their DOF, a shift at an
//! eigenvalue, a floating substructure). Anything else is a failure: a plausible wrong
//! number is the one outcome the suite exists to rule out.

use std::collections::BTreeMap;
use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Material, Shape};
use femor_io::model::{DofTable, FeModel, NodeTable};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, RefineOptions};

use femor_mor::problem::Problem;
use femor_mor::session::Session;

/// How big the generated cases are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaseSize {
    /// ≈ 600–1 000 DOF: every dense reference in well under a second (`make test`)
    Small,
    /// ≈ 1 500–3 000 DOF (`femor bench stability`)
    Full,
}

/// Where a case factors K − σM for the solve and inertia checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShiftChoice {
    /// midway between reference eigenvalues k and k + 1 (0-based)
    Between(usize),
    /// σ = λ_k (1 + rel) for reference eigenvalue k
    Near(usize, f64),
    /// σ exactly at reference eigenvalue k
    At(usize),
    /// σ exactly at eigenvalue k as femor's own eigensolver computed it (default settings)
    AtComputed(usize),
    /// this σ
    Value(f64),
}

/// What a case must do.
#[derive(Clone, Debug, PartialEq)]
pub enum Expect {
    /// meet the tolerances
    Meets,
    /// stop with an error containing every one of these words (lower case)
    Diagnostic(Vec<&'static str>),
    /// either of the two (a shift exactly at an eigenvalue may or may not leave a pivot at round-off)
    MeetsOrDiagnostic(Vec<&'static str>),
}

/// One hard case.
#[derive(Clone, Debug)]
pub struct HardCase {
    pub name: String,
    pub category: &'static str,
    /// one line saying what is hard about it
    pub what: String,
    pub model: FeModel,
    /// clamped DOF set, if any
    pub fixed: Option<String>,
    pub shift: ShiftChoice,
    pub expect: Expect,
    /// expectation of the eigensolver and the reductions (None: not run)
    pub eigen: Option<Expect>,
    /// interface set for Craig–Bampton and moment matching (None: modal only)
    pub interface: Option<String>,
    pub nev: usize,
    /// rows of a dense constraint matrix C (Lagrange multipliers are the last `multipliers` DOF):
    /// the reference eigenvalues are those of the constrained problem on null(C)
    pub multipliers: usize,
    /// where the reference values come from
    pub reference: CaseReference,
    /// M is singular: compare femor's null-space dimension with the reference's and measure
    /// the returned eigenvectors' components along null(M) (the infinite eigenvalues)
    pub singular_mass: bool,
}

/// Where a case's reference values come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CaseReference {
    /// dense shift-invert eigenvalues of the pencil, a dense LU solve, a dense eigen-
    /// decomposition of M for its null space (cases of a few thousand DOF)
    Dense,
    /// the lowest eigenvalues as an independent FE code computed them (ascending; the
    /// inertia check needs σ below the last), faer's sparse LU for the solve and block
    /// inverse iteration with faer's sparse Cholesky for null(M) (cases too large for dense)
    Given { eigenvalues: Vec<f64>, source: String },
}

/// Options of a suite run.
#[derive(Clone, Debug)]
pub struct SuiteOptions {
    /// static pivoting (tiny pivots replaced by ±√ε‖A‖) with refinement, instead of delayed pivots
    pub static_pivoting: bool,
    /// run the eigensolver and the reductions (not only factor and solve)
    pub eigen: bool,
    /// eigen tolerance τ
    pub tol: f64,
    /// symmetric equilibration in the factorization (the default; off to measure what it buys)
    pub scaling: bool,
}

impl Default for SuiteOptions {
    fn default() -> Self {
        SuiteOptions { static_pivoting: false, eigen: true, tol: 1e-8, scaling: true }
    }
}

/// The bar on max |ΦᵀMΦ − I| of returned eigenvectors: the Gram–Schmidt/SVQB basis is
/// M-orthonormal to a few hundred ε even where M is singular.
pub const M_ORTHONORMALITY_TOL: f64 = 1e-12;

/// What one case gave.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct CaseResult {
    pub name: String,
    pub category: String,
    pub n: usize,
    pub sigma: f64,
    pub backward_error_before: f64,
    pub backward_error_after: f64,
    pub refinement_steps: usize,
    pub forward_error: f64,
    pub inertia_negative: Option<usize>,
    pub inertia_expected: Option<usize>,
    pub delayed_pivots: usize,
    pub two_by_two_pivots: usize,
    pub static_pivots: usize,
    pub factor_solve_s: f64,
    pub eigen_pairs: usize,
    pub eigen_max_residual: f64,
    pub eigen_max_frequency_error: f64,
    /// max |ΦᵀMΦ − I| of the returned eigenvectors (the M-orthogonalization did not break down)
    pub m_orthonormality_error: f64,
    /// singular M: null(M)'s dimension by femor's mass check and by the reference
    pub mass_null_femor: Option<usize>,
    pub mass_null_reference: Option<usize>,
    /// singular M: max over the returned eigenvectors φ of ‖c‖/‖φ‖, φ = φ_finite + Z c the
    /// split along null(M) = span Z (the infinite-eigenvalue directions): 0 for a purified vector
    pub infinite_component: Option<f64>,
    /// (method, median TF error, max TF error)
    pub reductions: Vec<(String, f64, f64)>,
    /// what femor said (errors, in order)
    pub diagnostics: Vec<String>,
    /// what femor reported without stopping (a singular M, replaced pivots)
    pub notes: Vec<String>,
    /// where the references came from
    pub reference: String,
    /// failed, but not silently: femor stopped with an error or warned (static pivoting's
    /// replaced pivots)
    pub warned: bool,
    pub verdict: String,
    pub ok: bool,
}

impl CaseResult {
    pub fn passed(&self) -> bool {
        self.ok
    }
}

// ---------------------------------------------------------------------------------------
// case construction

fn bar_spec(dofs: usize) -> GeneratorSpec {
    GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, dofs)
}

fn base_dofs(size: CaseSize) -> usize {
    match size {
        CaseSize::Small => 700,
        CaseSize::Full => 1500,
    }
}

/// The model's DOF rows as triplets (single rank: every case is built on one rank and
/// the checks distribute nothing; the cases are about arithmetic, not communication).
fn triplets(a: &DistCsr) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for i in 0..a.local_nrows() {
        for (j, x) in a.row(i) {
            r.push(i);
            c.push(j);
            v.push(x);
        }
    }
    (r, c, v)
}

fn csr(comm: &Comm, n: usize, r: &[usize], c: &[usize], v: &[f64]) -> Result<DistCsr, String> {
    let map = RowMap::uniform(n, comm.size());
    DistCsr::from_triplets(comm, map.clone(), map, r, c, v).map(|a| a.with_symmetric(true)).map_err(|e| e.to_string())
}

/// Two bars side by side along x (the second shifted by the first's length), not connected;
/// returns the model and, per node of the first bar's end face x = L, the DOF of the
/// coincident node of the second bar's start face.
/// Pairs of coincident nodes (their x, y, z DOF) of two bars.
type NodePairs = Vec<([usize; 3], [usize; 3])>;

fn two_bars(comm: &Comm, dofs: usize) -> Result<(FeModel, NodePairs), String> {
    let a = generate(comm, &bar_spec(dofs / 2)).map_err(|e| e.to_string())?;
    let na = a.n();
    let len = a.bounding_box(comm).map(|(_, hi)| hi[0]).unwrap_or(1.0);
    let (mut r, mut c, mut v) = triplets(&a.k);
    let (mut rm, mut cm, mut vm) = triplets(&a.m);
    let (r2, c2, v2) = triplets(&a.k);
    r.extend(r2.iter().map(|x| x + na));
    c.extend(c2.iter().map(|x| x + na));
    v.extend(v2);
    let (r2, c2, v2) = triplets(&a.m);
    rm.extend(r2.iter().map(|x| x + na));
    cm.extend(c2.iter().map(|x| x + na));
    vm.extend(v2);
    let nodes = a.nodes.as_ref().unwrap();
    let max_id = nodes.ids.iter().copied().max().unwrap_or(0);
    let mut ids = nodes.ids.clone();
    let mut coords = nodes.coords.clone();
    ids.extend(nodes.ids.iter().map(|id| id + max_id));
    coords.extend(nodes.coords.iter().map(|x| [x[0] + len, x[1], x[2]]));
    let dofs_t = DofTable {
        node: a.dofs.node.iter().copied().chain(a.dofs.node.iter().map(|id| id + max_id)).collect(),
        dir: a.dofs.dir.iter().copied().chain(a.dofs.dir.iter().copied()).collect(),
    };
    // coincident node pairs: end face of bar 1 (x = L) and start face of bar 2 (x = 0 + L)
    let mut by_node: BTreeMap<u64, [usize; 3]> = BTreeMap::new();
    for i in 0..na {
        by_node.entry(a.dofs.node[i]).or_default()[a.dofs.dir[i] as usize - 1] = i;
    }
    let mut pairs = vec![];
    let mut end_nodes = vec![];
    let mut start_nodes = BTreeMap::new();
    for (id, x) in nodes.ids.iter().zip(&nodes.coords) {
        if (x[0] - len).abs() < 1e-12 {
            end_nodes.push((*id, *x));
        }
        if x[0].abs() < 1e-12 {
            start_nodes.insert(((x[1] * 1e9).round() as i64, (x[2] * 1e9).round() as i64), *id);
        }
    }
    for (id, x) in end_nodes {
        if let Some(&other) = start_nodes.get(&((x[1] * 1e9).round() as i64, (x[2] * 1e9).round() as i64)) {
            let b = by_node[&other].map(|d| d + na);
            pairs.push((by_node[&id], b));
        }
    }
    let n = 2 * na;
    let mut sets = BTreeMap::new();
    // bar 1's start face: the interface of the floating-inner case
    let start1: Vec<usize> =
        (0..na).filter(|&i| nodes.coord(a.dofs.node[i]).map(|x| x[0].abs() < 1e-12).unwrap_or(false)).collect();
    sets.insert("interface".to_string(), start1);
    let model = FeModel {
        name: "two bars".into(),
        k: csr(comm, n, &r, &c, &v)?,
        m: csr(comm, n, &rm, &cm, &vm)?,
        dofs: dofs_t,
        nodes: Some(NodeTable { ids, coords }),
        sets,
        units: a.units.clone(),
        provenance: a.provenance.clone(),
    };
    Ok((model, pairs))
}

/// Adds penalty springs k (u_a − u_b) between the pairs.
fn with_penalty(comm: &Comm, model: &FeModel, pairs: &[([usize; 3], [usize; 3])], k: f64) -> Result<FeModel, String> {
    let (mut r, mut c, mut v) = triplets(&model.k);
    for (a, b) in pairs {
        for d in 0..3 {
            for (x, y, s) in [(a[d], a[d], k), (b[d], b[d], k), (a[d], b[d], -k), (b[d], a[d], -k)] {
                r.push(x);
                c.push(y);
                v.push(s);
            }
        }
    }
    let mut m = model.clone();
    m.k = csr(comm, model.n(), &r, &c, &v)?;
    Ok(m)
}

/// Ties the pairs with Lagrange multipliers: [K Cᵀ; C 0], M padded with zeros.
fn with_multipliers(comm: &Comm, model: &FeModel, pairs: &[([usize; 3], [usize; 3])], scale: f64) -> Result<FeModel, String> {
    let n = model.n();
    let (mut r, mut c, mut v) = triplets(&model.k);
    let mut row = n;
    for (a, b) in pairs {
        for d in 0..3 {
            for (x, s) in [(a[d], scale), (b[d], -scale)] {
                r.extend([row, x]);
                c.extend([x, row]);
                v.extend([s, s]);
            }
            row += 1;
        }
    }
    let nm = row - n;
    let (rm, cm, vm) = triplets(&model.m);
    let mut out = model.clone();
    out.k = csr(comm, row, &r, &c, &v)?;
    out.m = csr(comm, row, &rm, &cm, &vm)?;
    // multipliers as DOF of a node far away (direction 1): they have no mass and no coordinates of meaning
    let lm_node = model.dofs.node.iter().copied().max().unwrap_or(0) + 1;
    out.dofs.node.extend(std::iter::repeat_n(lm_node, nm));
    out.dofs.dir.extend(std::iter::repeat_n(1, nm));
    if let Some(nt) = out.nodes.as_mut() {
        nt.ids.push(lm_node);
        nt.coords.push([0.0; 3]);
    }
    Ok(out)
}

/// The model with the DOF of nodes beyond x > half expressed in a unit `s` times smaller
/// (u' = s·u): K' = S⁻¹KS⁻¹, M' = S⁻¹MS⁻¹.
fn rescaled(comm: &Comm, model: &FeModel, s: f64) -> Result<FeModel, String> {
    let nodes = model.nodes.as_ref().unwrap();
    let half = model.bounding_box(comm).map(|(lo, hi)| 0.5 * (lo[0] + hi[0])).unwrap_or(0.5);
    let f: Vec<f64> =
        (0..model.n()).map(|i| if nodes.coord(model.dofs.node[i]).unwrap()[0] > half { 1.0 / s } else { 1.0 }).collect();
    let mut out = model.clone();
    for a in [&mut out.k, &mut out.m] {
        let (r, c, mut v) = triplets(a);
        for k in 0..v.len() {
            v[k] *= f[r[k]] * f[c[k]];
        }
        *a = csr(comm, model.n(), &r, &c, &v)?;
    }
    Ok(out)
}

/// M replaced by HRZ lumping (the diagonal scaled to keep the total mass; row sums of
/// 20-node elements are negative at the corners), the nodes of every other x-layer massless.
fn massless_nodes(comm: &Comm, model: &FeModel) -> Result<FeModel, String> {
    let nodes = model.nodes.as_ref().unwrap();
    let mut xs: Vec<i64> = nodes.coords.iter().map(|c| (c[0] * 1e9).round() as i64).collect();
    xs.sort_unstable();
    xs.dedup();
    let (r, c, v) = triplets(&model.m);
    let (mut total, mut diag_sum) = (0.0, 0.0);
    let mut d = vec![0.0; model.n()];
    for k in 0..r.len() {
        total += v[k];
        if r[k] == c[k] {
            d[r[k]] = v[k];
            diag_sum += v[k];
        }
    }
    d.iter_mut().for_each(|x| *x *= total / diag_sum);
    for (i, di) in d.iter_mut().enumerate() {
        let x = (nodes.coord(model.dofs.node[i]).unwrap()[0] * 1e9).round() as i64;
        if xs.binary_search(&x).unwrap() % 2 == 1 {
            *di = 0.0;
        }
    }
    let idx: Vec<usize> = (0..model.n()).collect();
    let mut out = model.clone();
    out.m = csr(comm, model.n(), &idx, &idx, &d)?;
    Ok(out)
}

/// The model with three DOF of an extra node that nothing is attached to.
fn with_orphan(comm: &Comm, model: &FeModel) -> Result<FeModel, String> {
    let n = model.n();
    let (r, c, v) = triplets(&model.k);
    let (rm, cm, vm) = triplets(&model.m);
    let mut out = model.clone();
    out.k = csr(comm, n + 3, &r, &c, &v)?;
    out.m = csr(comm, n + 3, &rm, &cm, &vm)?;
    let id = model.dofs.node.iter().copied().max().unwrap_or(0) + 1;
    out.dofs.node.extend([id; 3]);
    out.dofs.dir.extend([1, 2, 3]);
    if let Some(nt) = out.nodes.as_mut() {
        nt.ids.push(id);
        nt.coords.push([2.0, 0.0, 0.0]);
    }
    Ok(out)
}

/// Two bars joined only along the line of coincident end-face nodes at y = −b/2: a hinge.
fn hinge(comm: &Comm, dofs: usize) -> Result<FeModel, String> {
    let (model, pairs) = two_bars(comm, dofs)?;
    let nodes = model.nodes.as_ref().unwrap();
    let ymin = nodes.coords.iter().map(|c| c[1]).fold(f64::INFINITY, f64::min);
    let line: Vec<_> =
        pairs.iter().filter(|(a, _)| (nodes.coord(model.dofs.node[a[0]]).unwrap()[1] - ymin).abs() < 1e-12).copied().collect();
    // merge each pair: the second node's rows and columns move onto the first's
    let mut target: Vec<usize> = (0..model.n()).collect();
    for (a, b) in &line {
        for d in 0..3 {
            target[b[d]] = a[d];
        }
    }
    let gone: std::collections::BTreeSet<usize> = line.iter().flat_map(|(_, b)| b.iter().copied()).collect();
    let renum: Vec<usize> = {
        let mut k = 0;
        (0..model.n())
            .map(|i| {
                let r = k;
                if !gone.contains(&i) {
                    k += 1;
                }
                r
            })
            .collect()
    };
    let n = model.n() - gone.len();
    let map_idx = |i: usize| renum[target[i]];
    let mut out = model.clone();
    for a in [&mut out.k, &mut out.m] {
        let (r, c, v) = triplets(a);
        let r: Vec<usize> = r.into_iter().map(map_idx).collect();
        let c: Vec<usize> = c.into_iter().map(map_idx).collect();
        *a = csr(comm, n, &r, &c, &v)?;
    }
    let keep: Vec<usize> = (0..model.n()).filter(|i| !gone.contains(i)).collect();
    out.dofs = DofTable {
        node: keep.iter().map(|&i| model.dofs.node[i]).collect(),
        dir: keep.iter().map(|&i| model.dofs.dir[i]).collect(),
    };
    out.sets = BTreeMap::from([("interface".to_string(), model.sets["interface"].iter().map(|&i| renum[i]).collect())]);
    Ok(out)
}

/// The hard cases of the suite (built on one rank).
pub fn hard_cases(comm: &Comm, size: CaseSize) -> Result<Vec<HardCase>, String> {
    let dofs = base_dofs(size);
    let base = generate(comm, &bar_spec(dofs)).map_err(|e| e.to_string())?;
    let nev = 12;
    let case = |name: &str, category: &'static str, what: &str, model: FeModel| HardCase {
        name: name.into(),
        category,
        what: what.into(),
        model,
        fixed: None,
        shift: ShiftChoice::Between(8),
        expect: Expect::Meets,
        eigen: Some(Expect::Meets),
        interface: Some("interface".into()),
        nev,
        multipliers: 0,
        reference: CaseReference::Dense,
        singular_mass: false,
    };
    let mut cases = vec![];
    // 1. stiffness contrast
    for ratio in [1e3, 1e6, 1e9] {
        let mut spec = bar_spec(dofs);
        spec.second_material = Some(Material { e: 210e9 / ratio, nu: 0.3, rho: 7850.0 });
        let m = generate(comm, &spec).map_err(|e| e.to_string())?;
        let mut c =
            case(&format!("contrast-{ratio:.0e}"), "stiffness contrast", &format!("E ratio {ratio:.0e} between the halves"), m);
        if ratio >= 1e9 {
            // near a soft-half eigenfrequency the interface pivots sit below round-off of the
            // stiff rows: a transfer-function point there may only be reported, not computed
            c.eigen = Some(Expect::MeetsOrDiagnostic(vec!["eigenfrequency"]));
        }
        cases.push(c);
    }
    // 2. element aspect ratios (a bar flattened in z)
    for ratio in [1e1, 1e2, 1e3] {
        let mut spec = bar_spec(dofs);
        spec.scale = [1.0, 1.0, 1.0 / ratio];
        let m = generate(comm, &spec).map_err(|e| e.to_string())?;
        let mut c = case(&format!("aspect-{ratio:.0e}"), "element aspect", &format!("element aspect ratio {ratio:.0e}"), m);
        if ratio >= 1e3 {
            // cond(K) beyond 1/ε in the thin direction: the solver may only be able to say so
            c.expect = Expect::MeetsOrDiagnostic(vec!["singular", "null pivot"]);
            c.eigen = Some(Expect::MeetsOrDiagnostic(vec!["singular"]));
        }
        cases.push(c);
    }
    // 3. shifts
    let mut c = case("shift-between", "shift", "σ midway between λ₉ and λ₁₀", base.clone());
    c.shift = ShiftChoice::Between(8);
    c.eigen = None;
    cases.push(c);
    for rel in [1e-4, 1e-8, 1e-12] {
        let mut c = case(&format!("shift-near-{rel:.0e}"), "shift", &format!("σ = λ₁₀(1 + {rel:.0e})"), base.clone());
        c.shift = ShiftChoice::Near(9, rel);
        if rel <= 1e-12 {
            // within round-off of ‖A‖: a null pivot at the eigenvalue is the honest answer
            c.expect = Expect::MeetsOrDiagnostic(vec!["singular", "eigenvalue"]);
        }
        c.eigen = None;
        cases.push(c);
    }
    let mut c = case("shift-at", "shift", "σ exactly at the reference λ₁₀", base.clone());
    c.shift = ShiftChoice::At(9);
    c.expect = Expect::MeetsOrDiagnostic(vec!["singular", "eigenvalue"]);
    c.eigen = None;
    cases.push(c);
    // the shift a user copies from femor's own output: its λ₁₀ agrees with the true one to
    // about ε·κ, so K − σM is as singular as it gets in floating point
    let mut c = case("shift-at-computed", "shift", "σ exactly at femor's computed λ₁₀", base.clone());
    c.shift = ShiftChoice::AtComputed(9);
    c.expect = Expect::MeetsOrDiagnostic(vec!["singular", "eigenvalue"]);
    c.eigen = None;
    cases.push(c);
    let mut c = case("free-free-sigma-0", "singular", "σ = 0 on a free body: six null pivots", base.clone());
    c.shift = ShiftChoice::Value(0.0);
    c.expect = Expect::Diagnostic(vec!["singular", "null pivot"]);
    c.eigen = None;
    cases.push(c);
    // 4. singular systems
    let mut c = case("orphan-node", "singular", "three DOF with no element (zero rows in K and M)", with_orphan(comm, &base)?);
    c.shift = ShiftChoice::Value(-1.0);
    c.expect = Expect::Diagnostic(vec!["singular", "null pivot", "dof"]);
    c.eigen = Some(Expect::Diagnostic(vec!["singular"]));
    cases.push(c);
    let mut h =
        case("hinge", "singular", "two bars joined along one line of nodes: a mechanism (7 zero modes)", hinge(comm, dofs)?);
    h.shift = ShiftChoice::Value(0.0);
    // six null pivots and the mechanism's pivot, at round-off, reported beside them
    h.expect = Expect::Diagnostic(vec!["singular", "null pivot"]);
    h.eigen = Some(Expect::Meets);
    cases.push(h);
    // 5. saddle point and penalty ties
    let (two, pairs) = two_bars(comm, dofs)?;
    let kscale = two.k.diagonal().iter().fold(0.0f64, |s, &d| s.max(d.abs()));
    let mut c = case(
        "kkt-ties",
        "saddle point",
        "two bars tied by Lagrange multipliers (zero diagonal block)",
        with_multipliers(comm, &two, &pairs, kscale)?,
    );
    c.multipliers = 3 * pairs.len();
    c.interface = None;
    cases.push(c);
    for p in [1e6, 1e9, 1e12] {
        let mut c = case(
            &format!("penalty-{p:.0e}"),
            "saddle point",
            &format!("two bars tied by penalty springs {p:.0e} × max Kᵢᵢ"),
            with_penalty(comm, &two, &pairs, p * kscale)?,
        );
        c.interface = None;
        if p >= 1e9 {
            // the softer combination of a tied pair falls below the null-pivot test (relative
            // to the penalty's row scale): reported there, with the tied DOF named
            c.expect = Expect::MeetsOrDiagnostic(vec!["singular", "null pivot"]);
            c.eigen = Some(Expect::MeetsOrDiagnostic(vec!["singular"]));
        }
        cases.push(c);
    }
    // 6. badly scaled DOF
    for s in [1e3, 1e6] {
        cases.push(case(
            &format!("scaled-{s:.0e}"),
            "scaling",
            &format!("half the DOF in a unit {s:.0e} times smaller"),
            rescaled(comm, &base, s)?,
        ));
    }
    // 7. repeated and clustered eigenvalues
    cases.push(case("repeated", "multiple eigenvalues", "square cross-section: exact double bending pairs", base.clone()));
    let mut spec = bar_spec(dofs);
    spec.scale = [1.0, 1.0 + 1e-8, 1.0];
    cases.push(case(
        "cluster-1e-8",
        "multiple eigenvalues",
        "cross-section 1 : 1 + 1e-8: pairs split by ≈ 1e-8",
        generate(comm, &spec).map_err(|e| e.to_string())?,
    ));
    // 8. Craig–Bampton interfaces
    let mut c = case(
        "cb-floating-inner",
        "Craig–Bampton",
        "interface on the first of two disconnected bars: the second floats",
        two.clone(),
    );
    c.eigen = Some(Expect::Diagnostic(vec!["float"]));
    cases.push(c);
    // interface on both nodes of every penalty-tied pair: the constraint modes of a pair
    // differ only through the penalty spring, so the reduced stiffness holds k_p·(u_a − u_b)
    // next to the elastic stiffness (1e6: conditioned 1e6 worse; 1e12: the model itself
    // is numerically singular and is diagnosed before any reduction)
    let both: Vec<usize> = {
        let mut v: Vec<usize> = pairs.iter().flat_map(|(a, b)| a.iter().chain(b).copied()).collect();
        v.sort_unstable();
        v
    };
    for p in [1e6, 1e12] {
        let mut tied = with_penalty(comm, &two, &pairs, p * kscale)?;
        tied.sets.insert("interface".into(), both.clone());
        let mut c = case(
            &format!("cb-nearly-dependent-{p:.0e}"),
            "Craig–Bampton",
            &format!("interface: both nodes of {p:.0e}-penalty ties (nearly dependent constraint modes)"),
            tied,
        );
        if p >= 1e9 {
            c.expect = Expect::MeetsOrDiagnostic(vec!["singular", "null pivot"]);
            c.eigen = Some(Expect::MeetsOrDiagnostic(vec!["singular"]));
        }
        cases.push(c);
    }
    // 9. singular mass matrices
    let mut c =
        case("massless-nodes", "singular mass", "lumped M, every other node layer massless", massless_nodes(comm, &base)?);
    c.interface = None;
    c.singular_mass = true;
    cases.push(c);
    Ok(cases)
}

// ---------------------------------------------------------------------------------------
// dense references

/// Lowest reference eigenvalues refined by Rayleigh quotients.
const REFINED: usize = 80;

fn dense(a: &DistCsr) -> Mat<f64> {
    let n = a.nrows();
    let mut d = Mat::zeros(n, n);
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            d[(i, j)] += v;
        }
    }
    d
}

fn sym_eigen(a: &Mat<f64>) -> Result<(Vec<f64>, Mat<f64>), String> {
    let s = Mat::from_fn(a.nrows(), a.ncols(), |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let e = s.self_adjoint_eigen(Side::Lower).map_err(|e| format!("{e:?}"))?;
    Ok(((0..a.nrows()).map(|i| e.S().column_vector()[i]).collect(), e.U().to_owned()))
}

/// The finite eigenvalues of (K, M), ascending, from dense matrices by dense shift-invert:
/// θ = eigenvalues of L⁻¹ M L⁻ᵀ with L Lᵀ = K − σ₀M, σ₀ = −1e-6·‖K‖₁/‖M‖₁ (positive definite
/// for K, M semi-definite without a common null vector), λ = σ₀ + 1/θ for θ > 0 (θ = 0:
/// the infinite eigenvalues of a singular M). This keeps the low end of the spectrum
/// accurate to round-off relative to itself, where M⁻¹-based reductions lose digits to M's
/// conditioning. With `multipliers` > 0 the last rows are a constraint C u = 0 and the
/// problem is solved on null(C). The lowest [`REFINED`] are Rayleigh quotients of their
/// dense eigenvectors.
pub fn reference_eigenvalues(k: &Mat<f64>, m: &Mat<f64>, multipliers: usize) -> Result<Vec<f64>, String> {
    let n = k.nrows() - multipliers;
    let (k, m) = if multipliers > 0 {
        // Y: orthonormal basis of null(C), C = rows n.. of K (columns ..n)
        let c = Mat::from_fn(multipliers, n, |i, j| k[(n + i, j)]);
        let (s, v) = sym_eigen(&(c.transpose() * &c))?;
        let smax = s.iter().fold(0.0f64, |a, &b| a.max(b));
        let y: Vec<usize> = (0..n).filter(|&j| s[j] <= 1e-12 * smax).collect();
        let yb = Mat::from_fn(n, y.len(), |i, j| v[(i, y[j])]);
        let kk = Mat::from_fn(n, n, |i, j| k[(i, j)]);
        let mm = Mat::from_fn(n, n, |i, j| m[(i, j)]);
        (yb.transpose() * &kk * &yb, yb.transpose() * &mm * &yb)
    } else {
        (k.clone(), m.clone())
    };
    let norm1 = |a: &Mat<f64>| (0..a.ncols()).map(|j| (0..a.nrows()).map(|i| a[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max);
    let scale = norm1(&k) / norm1(&m).max(f64::MIN_POSITIVE);
    // the smallest shift whose Cholesky succeeds (a larger |σ₀| costs digits only far below it)
    let (sigma0, l) = [1e-6, 1e-3, 1e-1]
        .iter()
        .find_map(|&f| {
            let s0 = -f * scale;
            Mat::from_fn(k.nrows(), k.ncols(), |i, j| k[(i, j)] - s0 * m[(i, j)]).llt(Side::Lower).ok().map(|l| (s0, l))
        })
        .ok_or_else(|| "K − σ₀M is not positive definite (a DOF without stiffness and mass?)".to_string())?;
    let lf = l.L();
    let mut x = m.clone();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, x.as_mut(), faer::Par::Seq);
    let mut xt = x.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lf, xt.as_mut(), faer::Par::Seq);
    let (theta, w) = sym_eigen(&xt)?;
    let tmax = theta.iter().fold(0.0f64, |a, &b| a.max(b));
    // λ = σ₀ + 1/θ cancels digits near 0 (rigid-body modes) and where K − σ₀M is badly
    // conditioned (penalty ties): the lowest REFINED pairs take the Rayleigh quotient
    // xᵀKx / xᵀMx of their eigenvector x = L⁻ᵀw instead, whose error is the square of the
    // vector's (an absolute ε‖K‖/‖M‖ at λ ≈ 0)
    let mut order: Vec<usize> = (0..theta.len()).filter(|&j| theta[j] > 1e-13 * tmax).collect();
    order.sort_by(|&a, &b| theta[b].total_cmp(&theta[a]));
    let refined = order.len().min(REFINED);
    let mut x = Mat::from_fn(w.nrows(), refined, |i, j| w[(i, order[j])]);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(lf.transpose(), x.as_mut(), faer::Par::Seq);
    let (kx, mx) = (&k * &x, &m * &x);
    let mut lam: Vec<f64> = (0..refined)
        .map(|j| {
            let (xkx, xmx) = (x.col(j).transpose() * kx.col(j), x.col(j).transpose() * mx.col(j));
            xkx / xmx
        })
        .collect();
    lam.extend(order[refined..].iter().map(|&j| sigma0 + 1.0 / theta[j]));
    lam.sort_by(f64::total_cmp);
    Ok(lam)
}

/// The lower triangle of A (plus `shift` on the diagonal) as faer triplets.
fn lower_triplets(a: &DistCsr, shift: f64) -> Vec<faer::sparse::Triplet<usize, usize, f64>> {
    let mut t = Vec::with_capacity(a.local_nnz() / 2 + a.nrows());
    for i in 0..a.local_nrows() {
        t.push(faer::sparse::Triplet::new(i, i, shift));
        for (j, v) in a.row(i) {
            if j <= i {
                t.push(faer::sparse::Triplet::new(i, j, v));
            }
        }
    }
    t
}

/// X = A⁻¹B with faer's sparse LU (partial pivoting, its own COLAMD ordering): a solve that
/// shares nothing with femor's multifrontal code, for cases too large for a dense LU.
fn sparse_lu_solve(a: &DistCsr, b: &Mat<f64>) -> Result<Mat<f64>, String> {
    let n = a.nrows();
    let mut t = Vec::with_capacity(a.local_nnz());
    for i in 0..a.local_nrows() {
        for (j, v) in a.row(i) {
            t.push(faer::sparse::Triplet::new(i, j, v));
        }
    }
    let s = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).map_err(|e| format!("faer: {e:?}"))?;
    let lu = s.sp_lu().map_err(|e| format!("faer sparse LU: {e:?}"))?;
    Ok(lu.solve(b))
}

/// An orthonormal basis Z of null(M), computed without femor: from a dense symmetric
/// eigendecomposition (`dense`), else by block inverse iteration on M + δI (δ = 1e-10·max Mᵢᵢ,
/// faer's sparse Cholesky, 8 vectors, 3 steps) and a Rayleigh–Ritz step. A vector belongs to
/// the null space when its Rayleigh quotient is ≤ 1e-12·‖M‖₁; the largest residual ‖Mz‖₂/‖M‖₁
/// is returned with Z.
pub fn mass_null_basis(comm: &Comm, m: &DistCsr, dense_eigen: bool) -> Result<(Mat<f64>, f64), String> {
    let n = m.nrows();
    let norm1 = (0..m.local_nrows()).map(|i| m.row(i).map(|(_, v)| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    let (values, vectors) = if dense_eigen {
        sym_eigen(&dense(m))?
    } else {
        let dmax = (0..m.local_nrows()).flat_map(|i| m.row(i).filter(move |&(j, _)| j == i).map(|(_, v)| v)).fold(0.0, f64::max);
        let t = lower_triplets(m, 1e-10 * dmax);
        let s = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).map_err(|e| format!("faer: {e:?}"))?;
        let llt = s.sp_cholesky(Side::Lower).map_err(|e| format!("faer sparse Cholesky of M + δI: {e:?}"))?;
        let mut x = Mat::from_fn(n, 8, |i, c| ((((i + 1) * 2654435761 + c * 40503) % 1000003) as f64) / 1000003.0 - 0.5);
        for _ in 0..3 {
            x = llt.solve(&x);
            x = x.qr().compute_thin_Q();
        }
        let mx = spmm_local(comm, m, &x)?;
        let g = x.transpose() * &mx;
        let (mu, u) = sym_eigen(&g)?;
        (mu, &x * &u)
    };
    let keep: Vec<usize> = (0..values.len()).filter(|&j| values[j] <= 1e-12 * norm1).collect();
    let z = Mat::from_fn(n, keep.len(), |i, j| vectors[(i, keep[j])]);
    let mz = spmm_local(comm, m, &z)?;
    let res = (0..z.ncols()).map(|j| mz.col(j).norm_l2() / norm1.max(f64::MIN_POSITIVE)).fold(0.0, f64::max);
    Ok((z, res))
}

/// Per column φ of `phi`, ‖c‖/‖φ‖ for the split φ = φ_finite + Z c along null(M) = span Z
/// (Z orthonormal): finite eigenvectors are K-orthogonal to null(M) (Zᵀ K φ = λ Zᵀ M φ = 0),
/// so c = (ZᵀKZ)⁻¹ ZᵀKφ — the weight of the infinite-eigenvalue directions in φ, 0 for a
/// purified eigenvector. Single rank.
pub fn null_mass_components(comm: &Comm, k: &DistCsr, z: &Mat<f64>, phi: &DistMultiVec) -> Result<Vec<f64>, String> {
    let zd = DistMultiVec::from_fn(comm, phi.map().clone(), z.ncols(), |i, c| z[(i, c)]);
    let kzz = DistMultiVec::gram_a(comm, &zd, k, &zd).map_err(|e| e.to_string())?;
    let kzp = DistMultiVec::gram_a(comm, &zd, k, phi).map_err(|e| e.to_string())?;
    let c = kzz.partial_piv_lu().solve(&kzp);
    let norms = phi.column_norms(comm);
    Ok((0..c.ncols()).map(|j| c.col(j).norm_l2() / norms[j].max(f64::MIN_POSITIVE)).collect())
}

/// A X for a matrix held whole on this rank, through the distributed SpMM.
fn spmm_local(comm: &Comm, a: &DistCsr, x: &Mat<f64>) -> Result<Mat<f64>, String> {
    let xd = DistMultiVec::from_fn(comm, a.row_map().clone(), x.ncols(), |i, c| x[(i, c)]);
    let mut y = DistMultiVec::zeros(comm, a.row_map().clone(), x.ncols());
    a.spmm(comm, &xd, &mut y).map_err(|e| e.to_string())?;
    Ok(y.local().to_owned())
}

/// The suite's case on a model from an independent FE code: the shared CalculiX crankshaft
/// (`dir`: `models/crankshaft-s` of the shared folder; 32 817 DOF, 10-node tetrahedra),
/// free-free, whose consistent M has a 3-dimensional null space. The references are
/// CalculiX's own 50 lowest eigenvalues, faer's sparse LU and a sparse null(M) basis.
pub fn calculix_case(comm: &Comm, dir: &std::path::Path) -> Result<HardCase, String> {
    use femor_io::import::{import_mtx, ImportOptions, MtxImport};
    let spec = MtxImport {
        k: dir.join("K.mtx.gz"),
        m: dir.join("M.mtx.gz"),
        nodes: Some(dir.join("nodes.csv")),
        dofs: Some(dir.join("dofs.csv")),
        sets: vec![("interface".into(), dir.join("interface.txt"))],
    };
    let model = import_mtx(comm, &spec, &ImportOptions::default()).map_err(|e| e.to_string())?.0;
    let file = dir.join("reference_freqs_free.txt");
    let text = std::fs::read_to_string(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let mut eigenvalues = vec![];
    for (k, line) in text.lines().enumerate() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let v = line.split_whitespace().nth(1).and_then(|w| w.parse::<f64>().ok());
        eigenvalues.push(v.ok_or_else(|| format!("{}:{}: expected `mode eigenvalue frequency`", file.display(), k + 1))?);
    }
    Ok(HardCase {
        name: "calculix-singular-mass".into(),
        category: "singular mass",
        what: "shared CalculiX crankshaft, free-free: M with a 3-dimensional null space".into(),
        model,
        fixed: None,
        shift: ShiftChoice::Between(14),
        expect: Expect::Meets,
        eigen: Some(Expect::Meets),
        interface: Some("interface".into()),
        nev: 20,
        multipliers: 0,
        reference: CaseReference::Given { eigenvalues, source: "CalculiX".into() },
        singular_mass: true,
    })
}

// ---------------------------------------------------------------------------------------
// running a case

/// An expansion point for moment matching in a clear gap of the reference spectrum at or
/// above index k (geometric mean of two neighbours at least 2 % apart), in Hz.
fn mm_point_hz(lam: &[f64], k: usize) -> f64 {
    let j = (k..lam.len().saturating_sub(1)).find(|&j| lam[j] > 0.0 && lam[j + 1] > 1.02 * lam[j]);
    j.map(|j| femor_mor::dense::hz((lam[j] * lam[j + 1]).sqrt())).unwrap_or(100.0)
}

fn lower(s: &str) -> String {
    s.to_lowercase()
}

fn diagnosed(msg: &str, words: &[&str]) -> bool {
    let m = lower(msg);
    words.iter().all(|w| m.contains(&lower(w)))
}

/// Runs one case through every check (single rank). Never panics on a case's failure.
pub fn run_case(comm: &Comm, case: &HardCase, opts: &SuiteOptions) -> CaseResult {
    let mut r = CaseResult { name: case.name.clone(), category: case.category.into(), ..Default::default() };
    let mut fails: Vec<String> = vec![];
    let problem = match Problem::new(comm, &case.model, case.fixed.as_deref()) {
        Ok(p) => p,
        Err(e) => {
            r.verdict = format!("FAIL: problem: {e}");
            return r;
        }
    };
    r.n = problem.k.nrows();
    let reference = match &case.reference {
        CaseReference::Dense => {
            r.reference = "dense shift-invert eigenvalues, dense LU".into();
            reference_eigenvalues(&dense(&problem.k), &dense(&problem.m), case.multipliers)
        }
        CaseReference::Given { eigenvalues, source } => {
            r.reference = format!("{source} eigenvalues, faer sparse LU");
            Ok(eigenvalues.clone())
        }
    };
    let lam = match (&reference, &case.expect) {
        (Ok(l), _) => l.clone(),
        (Err(_), Expect::Diagnostic(_)) if matches!(case.shift, ShiftChoice::Value(_)) => vec![],
        (Err(e), _) => {
            r.verdict = format!("FAIL: dense reference: {e}");
            return r;
        }
    };
    // only the lowest eigenvalues are known for a given reference: beyond the last, no count
    let counts_known = |sigma: f64| match &case.reference {
        CaseReference::Dense => true,
        CaseReference::Given { .. } => lam.last().is_some_and(|&l| sigma < l),
    };
    let sigma = match case.shift {
        ShiftChoice::Between(k) => {
            // the first real gap at or above k among the elastic eigenvalues (midpoints of
            // a double eigenvalue, or of rigid-body modes at round-off, are eigenvalues)
            let top = lam[(k + 6).min(lam.len() - 1)].abs();
            let j = (k..lam.len() - 1).find(|&j| lam[j] > 1e-6 * top && lam[j + 1] > lam[j] * (1.0 + 1e-4)).unwrap_or(k);
            0.5 * (lam[j] + lam[j + 1])
        }
        ShiftChoice::Near(k, rel) => lam[k] * (1.0 + rel),
        ShiftChoice::At(k) => lam[k],
        ShiftChoice::AtComputed(k) => {
            let mut session = Session::new(comm, &problem);
            match session.lowest_modes(k + 1) {
                Ok(res) if res.solution.eigenvalues.len() > k => res.solution.eigenvalues[k],
                Ok(res) => {
                    r.verdict = format!(
                        "FAIL: the eigensolver returned {} eigenvalues, wanted {}",
                        res.solution.eigenvalues.len(),
                        k + 1
                    );
                    return r;
                }
                Err(e) => {
                    r.verdict = format!("FAIL: eigensolver for the shift: {e}");
                    return r;
                }
            }
        }
        ShiftChoice::Value(s) => s,
    };
    r.sigma = sigma;
    // --- factor, refined solve, inertia
    let t = Instant::now();
    let step = (|| -> Result<(), String> {
        let (a, _) = DistCsr::linear_combination(comm, 1.0, &problem.k, -sigma, &problem.m).map_err(|e| e.to_string())?;
        let a = a.with_symmetric(true);
        let analysis = Analysis::new(comm, &a, &AnalysisOptions::default()).map_err(|e| e.to_string())?;
        let fopts = FactorOptions { static_pivoting: opts.static_pivoting, scaling: opts.scaling, ..Default::default() };
        let f = Factor::new(comm, &analysis, &a, &fopts).map_err(|e| e.to_string())?;
        let st = f.stats();
        r.delayed_pivots = st.delayed_pivots;
        r.two_by_two_pivots = st.two_by_two_pivots;
        r.static_pivots = st.static_pivots;
        r.notes.extend(st.warnings());
        r.inertia_negative = Some(st.inertia.negative);
        let b = DistMultiVec::from_fn(comm, a.row_map().clone(), 4, |i, c| (((i * 31 + c * 17) % 97) as f64) / 97.0 - 0.5);
        let (x, rep) = f.solve_refined(comm, &a, &b, &RefineOptions { tol: 1e-15, max_steps: 3 }).map_err(|e| e.to_string())?;
        r.backward_error_before = rep.initial_backward_error.iter().copied().fold(0.0, f64::max);
        r.backward_error_after = rep.backward_error.iter().copied().fold(0.0, f64::max);
        r.refinement_steps = rep.steps.iter().copied().max().unwrap_or(0);
        let bd = Mat::from_fn(a.nrows(), 4, |i, c| b.col(c)[i]);
        let xd = match &case.reference {
            CaseReference::Dense => dense(&a).partial_piv_lu().solve(&bd),
            CaseReference::Given { .. } => sparse_lu_solve(&a, &bd)?,
        };
        let xm = Mat::from_fn(a.nrows(), 4, |i, c| x.col(c)[i]);
        r.forward_error = (&xm - &xd).norm_l2() / xd.norm_l2().max(f64::MIN_POSITIVE);
        Ok(())
    })();
    r.factor_solve_s = t.elapsed().as_secs_f64();
    let expected_negative = lam.iter().filter(|&&l| l < sigma).count() + case.multipliers;
    if counts_known(sigma) {
        r.inertia_expected = Some(expected_negative);
    } else {
        fails.push(format!("σ = {sigma:.6e} lies above the last reference eigenvalue: no inertia reference"));
    }
    match (&step, &case.expect) {
        (Ok(()), Expect::Meets | Expect::MeetsOrDiagnostic(_)) => {
            if r.backward_error_after.is_nan() || r.backward_error_after > 1e-14 {
                fails.push(format!("backward error {:.1e} after {} steps", r.backward_error_after, r.refinement_steps));
            }
            if r.inertia_expected.is_some() && r.inertia_negative != r.inertia_expected {
                fails.push(format!("inertia: {} negative, reference {expected_negative}", r.inertia_negative.unwrap_or(0)));
            }
        }
        (Ok(()), Expect::Diagnostic(w)) => {
            fails.push(format!("expected a diagnostic ({}) but the factorization succeeded", w.join(", ")))
        }
        (Err(e), Expect::Diagnostic(w) | Expect::MeetsOrDiagnostic(w)) => {
            r.diagnostics.push(e.clone());
            if !diagnosed(e, w) {
                fails.push(format!("unclear diagnostic (wanted {}): {e}", w.join(", ")));
            }
        }
        (Err(e), Expect::Meets) => {
            r.diagnostics.push(e.clone());
            fails.push(format!("factor/solve failed: {e}"));
        }
    }
    // --- eigen and reductions
    if let (true, Some(expect)) = (opts.eigen, &case.eigen) {
        let out = (|| -> Result<(), String> {
            let mut session = Session::new(comm, &problem);
            session.ks.tol = opts.tol;
            session.factor_opts.static_pivoting = opts.static_pivoting;
            session.factor_opts.scaling = opts.scaling;
            // singular M: femor's mass check against the independent null-space basis Z
            let null_basis = if case.singular_mass {
                let (z, zres) = mass_null_basis(comm, &problem.m, case.reference == CaseReference::Dense)?;
                r.mass_null_reference = Some(z.ncols());
                let mc = session.mass_check().map_err(|e| e.to_string())?;
                r.mass_null_femor = Some(mc.null_dimension);
                r.notes.push(format!(
                    "mass check: M is singular, {}-dimensional null space ({} infinite eigenvalues); reference basis residual ‖Mz‖/‖M‖₁ ≤ {zres:.1e}",
                    mc.null_dimension, mc.null_dimension
                ));
                Some(z)
            } else {
                None
            };
            let res = session.lowest_modes(case.nev).map_err(|e| e.to_string())?;
            let sol = &res.solution;
            r.eigen_pairs = sol.eigenvalues.len();
            r.eigen_max_residual = sol.residuals.iter().copied().fold(0.0, f64::max);
            let phi = &sol.vectors;
            let g = DistMultiVec::gram_a(comm, phi, &problem.m, phi).map_err(|e| e.to_string())?;
            r.m_orthonormality_error = (0..g.nrows())
                .flat_map(|i| (0..g.ncols()).map(move |j| (i, j)))
                .map(|(i, j)| (g[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs())
                .fold(0.0, f64::max);
            if let Some(z) = null_basis.as_ref().filter(|z| z.ncols() > 0) {
                let c = null_mass_components(comm, &problem.k, z, phi)?;
                r.infinite_component = Some(c.into_iter().fold(0.0, f64::max));
            }
            let scale = lam.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
            let mut worst = 0.0f64;
            for (j, &l) in sol.eigenvalues.iter().enumerate() {
                let Some(&refl) = lam.get(j) else {
                    worst = f64::INFINITY;
                    continue;
                };
                // rigid-body and mechanism modes: λ ≈ 0 is round-off; compare against the spectrum's scale
                let err = if refl.abs() < 1e-8 * scale {
                    (l - refl).abs() / scale
                } else {
                    // a negative λ where the reference has a positive one is a frequency error of 1
                    (l.max(0.0).sqrt() - refl.sqrt()).abs() / refl.sqrt()
                };
                worst = if err.is_nan() { f64::INFINITY } else { worst.max(err) };
            }
            r.eigen_max_frequency_error = worst;
            drop(session);
            // reductions through the configured pipeline (modal + static, CB, moment matching)
            let mut methods = format!("[[methods]]\nkind = \"modal\"\nn = {}\nstatic_correction = true\n", case.nev);
            if let Some(i) = &case.interface {
                methods.push_str(&format!(
                    "[[methods]]\nkind = \"craig-bampton\"\ninterface = \"{i}\"\nn = 8\n[[methods]]\nkind = \"moment-matching\"\ninterface = \"{i}\"\nfrequencies_hz = [{:e}]\nmoments = [2]\n",
                    mm_point_hz(&lam, case.nev / 2)
                ));
            }
            let iface = case.interface.clone().unwrap_or_else(|| "interface".into());
            let cfg = format!(
                "model = \"case.h5\"\n{methods}[tfc]\npoints = 20\nreference_modes = {}\ninterface = \"{iface}\"\n",
                case.nev
            );
            let mut config = femor_io::config::RunConfig::from_toml_str(&cfg, "stability case").map_err(|e| e.to_string())?;
            config.solver.static_pivoting = opts.static_pivoting;
            let report = femor_mor::pipeline::run(comm, &case.model, &config, |_| {}).map_err(|e| e.to_string())?;
            for m in &report.methods {
                let (med, max) = m.curve.as_ref().map(|c| (c.median, c.max)).unwrap_or((f64::NAN, f64::NAN));
                r.reductions.push((m.label.clone(), med, max));
            }
            Ok(())
        })();
        match (out, expect) {
            (Ok(()), Expect::Meets | Expect::MeetsOrDiagnostic(_)) => {
                if r.eigen_max_residual > opts.tol {
                    fails.push(format!("eigen residual {:.1e} > τ", r.eigen_max_residual));
                }
                if r.eigen_max_frequency_error > 1e-6 {
                    fails.push(format!("frequency error {:.1e} against the reference", r.eigen_max_frequency_error));
                }
                if r.m_orthonormality_error > M_ORTHONORMALITY_TOL {
                    fails.push(format!("eigenvectors not M-orthonormal: |ΦᵀMΦ − I| = {:.1e}", r.m_orthonormality_error));
                }
                if r.mass_null_femor != r.mass_null_reference {
                    fails.push(format!(
                        "null(M): femor's mass check says {:?} dimensions, the reference {:?}",
                        r.mass_null_femor, r.mass_null_reference
                    ));
                }
                if let Some(c) = r.infinite_component.filter(|&c| c.is_nan() || c > opts.tol) {
                    fails.push(format!("eigenvectors not purified: a component {c:.1e} along null(M)"));
                }
                for (m, med, max) in &r.reductions {
                    if !med.is_finite() || !max.is_finite() {
                        fails.push(format!("{m}: TF error not finite"));
                    }
                }
            }
            (Ok(()), Expect::Diagnostic(w)) => {
                fails.push(format!("eigen/reduce: expected a diagnostic ({}) but all succeeded", w.join(", ")))
            }
            (Err(e), Expect::Diagnostic(w) | Expect::MeetsOrDiagnostic(w)) => {
                if !diagnosed(&e, w) {
                    fails.push(format!("eigen/reduce: unclear diagnostic (wanted {}): {e}", w.join(", ")));
                }
                r.diagnostics.push(e);
            }
            (Err(e), Expect::Meets) => {
                fails.push(format!("eigen/reduce failed: {e}"));
                r.diagnostics.push(e);
            }
        }
    }
    r.ok = fails.is_empty();
    r.warned = !r.ok && (!r.diagnostics.is_empty() || r.notes.iter().any(|n| n.starts_with("static pivoting replaced")));
    r.verdict = if r.ok {
        if r.diagnostics.is_empty() {
            "meets the tolerance".into()
        } else {
            "stopped with a clear diagnostic".into()
        }
    } else {
        format!("FAIL: {}", fails.join("; "))
    };
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The null(M) measure sees a polluted eigenvector: on the massless-node case, a dense
    /// eigenvector of (K, M) has no component along null(M), the same vector plus 1e-3·z has 1e-3.
    #[test]
    fn null_mass_component_measures_pollution() {
        let comm = Comm::single();
        let base = generate(&comm, &bar_spec(300)).unwrap();
        let model = massless_nodes(&comm, &base).unwrap();
        let (z, res) = mass_null_basis(&comm, &model.m, true).unwrap();
        assert!(z.ncols() > 0 && res < 1e-14, "{} null vectors, residual {res:.1e}", z.ncols());
        // a finite eigenvector: Kφ = λMφ restricted by solving for the massless part
        // (φ_Z = −(ZᵀKZ)⁻¹ ZᵀK φ_rest makes ZᵀKφ = 0)
        let n = model.n();
        let kd = dense(&model.k);
        let zt_k = z.transpose() * &kd;
        let kzz = &zt_k * &z;
        let mut v = Mat::from_fn(n, 1, |i, _| ((i * 7 + 3) % 11) as f64 - 5.0);
        let c = kzz.partial_piv_lu().solve(&(&zt_k * &v));
        v -= &z * &c;
        let phi = DistMultiVec::from_fn(&comm, model.k.row_map().clone(), 2, |i, col| {
            v[(i, 0)] + if col == 1 { 1e-3 * v.norm_l2() * z[(i, 0)] } else { 0.0 }
        });
        let c = null_mass_components(&comm, &model.k, &z, &phi).unwrap();
        assert!(c[0] < 1e-13, "clean vector: {:.1e}", c[0]);
        assert!((c[1] / 1e-3 - 1.0).abs() < 1e-2, "polluted vector: {:.3e}", c[1]);
    }

    #[test]
    fn every_small_case_meets_the_tolerance_or_says_why() {
        let comm = Comm::single();
        let cases = hard_cases(&comm, CaseSize::Small).unwrap();
        let mut failed = vec![];
        let only = std::env::var("CASE").ok();
        for case in &cases {
            if only.as_deref().is_some_and(|o| o != case.name) {
                continue;
            }
            let r = run_case(&comm, case, &SuiteOptions::default());
            eprintln!(
                "{:<22} n={:<5} be {:.1e}→{:.1e} ({} st) fe {:.1e} inertia {:?}/{:?} d{} 2x2 {} | eig {} res {:.1e} ferr {:.1e} | {:?} | {}",
                r.name,
                r.n,
                r.backward_error_before,
                r.backward_error_after,
                r.refinement_steps,
                r.forward_error,
                r.inertia_negative,
                r.inertia_expected,
                r.delayed_pivots,
                r.two_by_two_pivots,
                r.eigen_pairs,
                r.eigen_max_residual,
                r.eigen_max_frequency_error,
                r.reductions.iter().map(|(m, a, b)| format!("{m} {a:.1e}/{b:.1e}")).collect::<Vec<_>>(),
                r.verdict
            );
            for d in &r.diagnostics {
                eprintln!("    said: {d}");
            }
            if !r.passed() {
                failed.push(format!("{}: {}", r.name, r.verdict));
            }
        }
        assert!(failed.is_empty(), "{}", failed.join("\n"));
    }
}
