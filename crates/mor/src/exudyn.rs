//! A reduced body in the terms of Exudyn's `ObjectFFRFreducedOrder` (the nodal-based
//! floating frame of reference of Zwölfer & Gerstmayr), so that the shipped helper
//! `python/femor_exudyn.py` loads it into a multibody system in one call.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::config::RunConfig;
//! use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
//! use femor_io::result::ReducedModel;
//! use femor_mor::export::{prepare_body, ExportOptions};
//! use femor_mor::exudyn::exudyn_bundle;
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! let config = RunConfig::from_toml_str("model = \"bar.h5\"\n[[methods]]\nkind = \"modal\"\nn = 10\n[tfc]\npoints = 5\n[output]\nwrite_v = true\n", "run.toml").unwrap();
//! let report = femor_mor::pipeline::run(&comm, &model, &config, |_| {}).unwrap();
//! let m = &report.methods[0];
//! let reduced = ReducedModel { method: "modal".into(), mr: m.reduced.mr.clone(), kr: m.reduced.kr.clone(), ..Default::default() };
//! let nodes = [model.dofs.node[0], model.dofs.node[3]];
//! let body = prepare_body(&comm, &model, &reduced, m.v.as_ref().unwrap(), &nodes, &ExportOptions::default()).unwrap();
//! let b = exudyn_bundle(&body, &[], &[("end".into(), vec![nodes[1]])]).unwrap();
//! assert_eq!(b.array("modeBasis").unwrap().shape, vec![6, body.nq()]);
//! assert_eq!(b.array("marker_end").unwrap().data, vec![1.0]);
//! ```
//!
//! With Ψ the translational mode shapes at the exported nodes (3 rows a node), x̄ their
//! reference positions and ã the skew matrix (ã b = a × b), Exudyn's terms are integrals
//! over the *whole* body, formed here from femor's invariants ([`crate::invariants`]),
//! which are (G = M for solid models):
//!
//! | Exudyn | from femor's invariants |
//! |---|---|
//! | `inertiaLocal` = x̃ᵀ M x̃ | J₀ |
//! | `mPhitTPsi` (3 × n) | C_tᵀ |
//! | `mPhitTPsiTilde` (3 × 3n), column 3k+b | −ε_abc C_t(k, c) |
//! | `mXRefTildePsi` (3 × n) | −C_rᵀ |
//! | `mXRefTildePsiTilde` (3 × 3n), column 3k+b | −C4_k(a, b) |
//! | `mPsiTildePsi` (3n × n), row 3j+a | K_r,a(j, k) |
//! | `mPsiTildePsiTilde` (3n × 3n) | −½ (K_ω,ab(j, k) + ε_abc K_r,c(j, k)) |
//!
//! (ψ̃ column a of node k is ψ × e_a = −e_a × ψ.) The coordinates must be free of
//! rigid-body motion: the floating frame carries it.

use femor_io::bundle::{Array, Bundle};
use femor_io::mesh::Triangle;

use crate::export::BodyExport;
use crate::invariants::{Exactness, OMEGA_PAIRS};
use crate::MorError;

/// `format` of the file.
pub const EXUDYN_FORMAT: &str = "femor-exudyn-body";

/// ε_abc, the Levi-Civita symbol.
fn eps(a: usize, b: usize, c: usize) -> f64 {
    match (a, b, c) {
        (0, 1, 2) | (1, 2, 0) | (2, 0, 1) => 1.0,
        (0, 2, 1) | (2, 1, 0) | (1, 0, 2) => -1.0,
        _ => 0.0,
    }
}

/// The index in [`OMEGA_PAIRS`] of the unordered pair {a, b}.
fn pair(a: usize, b: usize) -> usize {
    OMEGA_PAIRS.iter().position(|&(x, y)| (x, y) == (a, b) || (x, y) == (b, a)).expect("every pair is listed")
}

/// Exudyn's mesh nodes: the exported nodes in order, each node with rotational DOF (a
/// coupling reference node, a shell or beam node) followed by six marker nodes at ±`arm`
/// along x, y and z that move with its rotation (φ ± ψ × arm e_k), so that a
/// `MarkerSuperElementRigid` on the seven, weighted equally, sits at the node and follows
/// its translation and rotation.
struct MeshNodes {
    ids: Vec<u64>,
    virtual_of: Vec<u64>,
    pos: Vec<[f64; 3]>,
    /// 3 × n_q per node, row-major
    shape: Vec<Vec<f64>>,
    /// the mesh index of each exported node
    first: Vec<usize>,
    arm: f64,
}

impl MeshNodes {
    fn of(body: &BodyExport) -> MeshNodes {
        let nq = body.nq();
        let extent = body.nodes.iter().flat_map(|n| n.position).map(f64::abs).fold(0.0, f64::max);
        let arm = if extent > 0.0 { 0.1 * extent } else { 0.1 };
        let mut m = MeshNodes { ids: vec![], virtual_of: vec![], pos: vec![], shape: vec![], first: vec![], arm };
        for n in &body.nodes {
            m.first.push(m.ids.len());
            m.ids.push(n.id);
            m.virtual_of.push(0);
            m.pos.push(n.position);
            m.shape.push((0..3).flat_map(|a| (0..nq).map(move |q| n.phi[(a, q)])).collect());
            if n.has_rotations {
                for (e, sign) in [(0, 1.0), (1, 1.0), (2, 1.0), (0, -1.0), (1, -1.0), (2, -1.0)] {
                    let arm = sign * arm;
                    let mut p = n.position;
                    p[e] += arm;
                    m.ids.push(0);
                    m.virtual_of.push(n.id);
                    m.pos.push(p);
                    // ψ × (arm e_e), component a: arm · ε_{a b e} ψ_b
                    m.shape.push(
                        (0..3)
                            .flat_map(|a| {
                                (0..nq)
                                    .map(move |q| n.phi[(a, q)] + arm * (0..3).map(|b| eps(a, b, e) * n.psi[(b, q)]).sum::<f64>())
                            })
                            .collect(),
                    );
                }
            }
        }
        m
    }
}

/// The body in Exudyn's terms: `triangles` (node ids, each node among the body's) for
/// drawing, `markers` (name, node ids) as index lists into the body's nodes.
pub fn exudyn_bundle(body: &BodyExport, triangles: &[Triangle], markers: &[(String, Vec<u64>)]) -> Result<Bundle, MorError> {
    let inv = &body.invariants;
    let nq = body.nq();
    if body.nodes.windows(2).any(|w| w[0].id >= w[1].id) {
        return Err(MorError::Invalid("the exported nodes must be sorted by id".into()));
    }
    let mesh = MeshNodes::of(body);
    let index_of = |id: u64| body.nodes.binary_search_by_key(&id, |n| n.id).ok().map(|i| mesh.first[i]);
    let k = mesh.ids.len();
    let mut b = Bundle::new(EXUDYN_FORMAT);
    let mut arrays = vec![
        Array::from_mat("massMatrixReduced", &inv.me, "Ψᵀ M Ψ of the elastic coordinates"),
        Array::from_mat("stiffnessMatrixReduced", &inv.ke, "Ψᵀ K Ψ"),
        Array::from_mat("dampingMatrixReduced", &body.de, "modal damping"),
        Array::new(
            "modeBasis",
            vec![3 * k, nq],
            mesh.shape.concat(),
            "translations of the exported nodes (x, y, z a node) per elastic coordinate",
        ),
        Array::new("xRef", vec![3 * k], mesh.pos.iter().flatten().copied().collect(), "reference positions"),
        Array::new(
            "nodeIds",
            vec![k],
            mesh.ids.iter().map(|&id| id as f64).collect(),
            "FE node id of each exported node (0: a marker node)",
        ),
        Array::new(
            "markerNodeOf",
            vec![k],
            mesh.virtual_of.iter().map(|&id| id as f64).collect(),
            "the 6-DOF FE node a marker node belongs to (0 for FE nodes)",
        ),
        Array::new("totalMass", vec![], vec![inv.mass], "m"),
        Array::new("chiU", vec![3], inv.centre_of_mass().to_vec(), "centre of mass"),
        Array::new("inertiaLocal", vec![3, 3], inv.inertia.iter().flatten().copied().collect(), "x̃ᵀ M x̃"),
        Array::new("Mtt", vec![3, 3], (0..9).map(|i| if i % 4 == 0 { inv.mass } else { 0.0 }).collect(), "m I"),
        Array::new("mPhitTPsi", vec![3, nq], (0..3).flat_map(|a| (0..nq).map(move |q| inv.ct[(q, a)])).collect(), "Φ_tᵀ M Ψ"),
        Array::new(
            "mPhitTPsiTilde",
            vec![3, 3 * nq],
            (0..3)
                .flat_map(|a| (0..nq).flat_map(move |q| (0..3).map(move |b| (a, q, b))))
                .map(|(a, q, b)| -(0..3).map(|c| eps(a, b, c) * inv.ct[(q, c)]).sum::<f64>())
                .collect(),
            "Φ_tᵀ M Ψ̃",
        ),
        Array::new("mXRefTildePsi", vec![3, nq], (0..3).flat_map(|a| (0..nq).map(move |q| -inv.cr[(q, a)])).collect(), "x̃ᵀ M Ψ"),
        Array::new(
            "mXRefTildePsiTilde",
            vec![3, 3 * nq],
            (0..3).flat_map(|a| (0..nq).flat_map(move |q| (0..3).map(move |b| -inv.c4[q][a][b]))).collect(),
            "x̃ᵀ M Ψ̃",
        ),
        Array::new(
            "mPsiTildePsi",
            vec![3 * nq, nq],
            (0..nq).flat_map(|j| (0..3).flat_map(move |a| (0..nq).map(move |q| inv.kr[a][(j, q)]))).collect(),
            "Ψ̃ᵀ M Ψ",
        ),
        Array::new(
            "mPsiTildePsiTilde",
            vec![3 * nq, 3 * nq],
            (0..nq)
                .flat_map(|j| (0..3).flat_map(move |a| (0..nq).flat_map(move |q| (0..3).map(move |b| (j, a, q, b)))))
                .map(|(j, a, q, b)| {
                    let rot: f64 = (0..3).map(|c| eps(a, b, c) * inv.kr[c][(j, q)]).sum();
                    -0.5 * (inv.kom[pair(a, b)][(j, q)] * if a == b { 2.0 } else { 1.0 } + rot)
                })
                .collect(),
            "Ψ̃ᵀ M Ψ̃",
        ),
        Array::from_mat("T", &body.transform, "Ψ = V T: the elastic coordinates from V's (n × n_q)"),
        Array::new("frequencies_hz", vec![nq], body.frequencies_hz.clone(), "frequency of each elastic coordinate"),
    ];
    let mut tri = Vec::with_capacity(3 * triangles.len());
    for t in triangles {
        for &id in t {
            tri.push(index_of(id).ok_or_else(|| MorError::Invalid(format!("surface node {id} is not an exported node")))? as f64);
        }
    }
    arrays.push(Array::new("trigList", vec![triangles.len(), 3], tri, "surface triangles, indices into nodeIds, outward"));
    // each 6-DOF node is a marker of its own: the node and its six marker nodes
    let own: Vec<(String, Vec<u64>)> =
        body.nodes.iter().filter(|n| n.has_rotations).map(|n| (format!("node{}", n.id), vec![n.id])).collect();
    for (name, ids) in markers.iter().chain(&own) {
        let mut idx = Vec::new();
        for &id in ids {
            let i =
                index_of(id).ok_or_else(|| MorError::Invalid(format!("marker {name:?}: node {id} is not an exported node")))?;
            let rotations = body.nodes[body.nodes.binary_search_by_key(&id, |n| n.id).expect("found")].has_rotations;
            idx.extend((i..if rotations { i + 7 } else { i + 1 }).map(|j| j as f64));
        }
        arrays.push(Array::new(&format!("marker_{name}"), vec![idx.len()], idx, "indices into nodeIds of a marker's nodes"));
    }
    let order: Vec<String> = arrays.iter().map(|a| a.name.clone()).collect();
    b.arrays = arrays;
    let a = &mut b.attrs;
    a.insert("method".into(), body.method.clone().into());
    a.insert("nModes".into(), nq.into());
    a.insert("nNodes".into(), k.into());
    a.insert("reference".into(), serde_json::json!(inv.reference));
    a.insert("second_order".into(), serde_json::to_value(inv.second_order).expect("json"));
    a.insert("exact".into(), (inv.second_order == Exactness::Exact).into());
    a.insert("dropped_rigid_modes".into(), body.dropped_rigid.into());
    a.insert("damping_ratio".into(), body.damping_ratio.into());
    a.insert("mode_names".into(), serde_json::json!(body.mode_names));
    a.insert("markers".into(), serde_json::json!(markers.iter().chain(&own).map(|m| m.0.clone()).collect::<Vec<_>>()));
    a.insert("marker_arm".into(), mesh.arm.into());
    a.insert("units".into(), serde_json::to_value(&body.units).expect("json"));
    a.insert("array_order".into(), serde_json::json!(order));
    Ok(b)
}
