//! The hard cases: generated bars, tied and hinged pairs, rescaled, massless and orphan
//! DOF, and the shared CalculiX model.

use std::collections::BTreeMap;

use femor_distmat::{Comm, DistCsr, RowMap};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Material, Shape};
use femor_io::model::{DofTable, FeModel, NodeTable};

use super::types::*;

pub(super) fn bar_spec(dofs: usize) -> GeneratorSpec {
    GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, dofs)
}

pub(super) fn base_dofs(size: CaseSize) -> usize {
    match size {
        CaseSize::Small => 700,
        CaseSize::Full => 1500,
    }
}

/// The model's DOF rows as triplets (single rank: every case is built on one rank and
/// the checks distribute nothing; the cases are about arithmetic, not communication).
pub(super) fn triplets(a: &DistCsr) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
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

pub(super) fn csr(comm: &Comm, n: usize, r: &[usize], c: &[usize], v: &[f64]) -> Result<DistCsr, String> {
    let map = RowMap::uniform(n, comm.size());
    DistCsr::from_triplets(comm, map.clone(), map, r, c, v).map(|a| a.with_symmetric(true)).map_err(|e| e.to_string())
}

/// Two bars side by side along x (the second shifted by the first's length), not connected;
/// returns the model and, per node of the first bar's end face x = L, the DOF of the
/// coincident node of the second bar's start face.
/// Pairs of coincident nodes (their x, y, z DOF) of two bars.
pub(super) type NodePairs = Vec<([usize; 3], [usize; 3])>;

pub(super) fn two_bars(comm: &Comm, dofs: usize) -> Result<(FeModel, NodePairs), String> {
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
        mass_facts: None,
        loads: Default::default(),
        mesh: None,
    };
    Ok((model, pairs))
}

/// Adds penalty springs k (u_a − u_b) between the pairs.
pub(super) fn with_penalty(comm: &Comm, model: &FeModel, pairs: &[([usize; 3], [usize; 3])], k: f64) -> Result<FeModel, String> {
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
pub(super) fn with_multipliers(
    comm: &Comm,
    model: &FeModel,
    pairs: &[([usize; 3], [usize; 3])],
    scale: f64,
) -> Result<FeModel, String> {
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
pub(super) fn rescaled(comm: &Comm, model: &FeModel, s: f64) -> Result<FeModel, String> {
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
pub(super) fn massless_nodes(comm: &Comm, model: &FeModel) -> Result<FeModel, String> {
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
pub(super) fn with_orphan(comm: &Comm, model: &FeModel) -> Result<FeModel, String> {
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
pub(super) fn hinge(comm: &Comm, dofs: usize) -> Result<FeModel, String> {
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
