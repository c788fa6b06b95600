//! A reduced body prepared for a multibody code: its elastic coordinates, mass invariants,
//! modal damping and the mode shapes at the nodes the multibody model attaches to; written
//! as SID ([`femor_io::sid`]) or as a plain bundle ([`femor_io::bundle`]).
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::config::RunConfig;
//! use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
//! use femor_io::result::ReducedModel;
//! use femor_mor::export::{prepare_body, ExportOptions};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! let config = RunConfig::from_toml_str("model = \"bar.h5\"\n[[methods]]\nkind = \"modal\"\nn = 10\n[tfc]\npoints = 5\n[output]\nwrite_v = true\n", "run.toml").unwrap();
//! let report = femor_mor::pipeline::run(&comm, &model, &config, |_| {}).unwrap();
//! let m = &report.methods[0];
//! let reduced = ReducedModel { method: "modal".into(), mr: m.reduced.mr.clone(), kr: m.reduced.kr.clone(), ..Default::default() };
//! let node = model.dofs.node[0];
//! let body = prepare_body(&comm, &model, &reduced, m.v.as_ref().unwrap(), &[node], &ExportOptions::default()).unwrap();
//! // the generated bar is free: its six rigid-body modes are not elastic coordinates
//! assert_eq!((body.dropped_rigid, body.frequencies_hz.len()), (6, 4));
//! let sid = body.to_sid("bar");
//! assert_eq!(sid.nodes[0].id, node);
//! ```

use std::collections::BTreeMap;

use faer::Mat;
use femor_distmat::{Comm, DistMultiVec};
use femor_io::bundle::{Array, Bundle};
use femor_io::model::{FeModel, Units};
use femor_io::result::ReducedModel;
use femor_io::sid::{Sid, SidNode, Taylor};

use crate::invariants::{mass_invariants, MassInvariants, OMEGA_PAIRS};
use crate::modal::RIGID_FRACTION;
use crate::reduced::{hz, reduced_eigenpairs};
use crate::MorError;

/// Which coordinates the exported body has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExportBasis {
    /// the eigenvectors of the reduced model (Me = I, Ke diagonal), rigid-body modes dropped
    /// unless kept: what multibody codes expect of a "modal" body
    #[default]
    Modal,
    /// the reduction's own coordinates (e.g. Craig–Bampton's fixed-interface and constraint modes)
    AsReduced,
}

/// Choices of an export.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// origin of the body reference frame, in model coordinates
    pub reference: [f64; 3],
    /// modal damping ratio ζ of every elastic mode (De = Me X diag(2ζω) Xᵀ Me)
    pub damping_ratio: f64,
    /// keep rigid-body modes among the coordinates (a floating-frame body normally does not)
    pub keep_rigid: bool,
    pub basis: ExportBasis,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions { reference: [0.0; 3], damping_ratio: 0.0, keep_rigid: false, basis: ExportBasis::Modal }
    }
}

/// Mode shapes at one node.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeShape {
    pub id: u64,
    /// undeformed position relative to the reference point
    pub position: [f64; 3],
    /// translations (3 × n_q)
    pub phi: Mat<f64>,
    /// rotations (3 × n_q; zero where the node has no rotational DOF)
    pub psi: Mat<f64>,
    pub has_rotations: bool,
}

/// Everything an export writes.
#[derive(Clone, Debug)]
pub struct BodyExport {
    pub method: String,
    pub mode_names: Vec<String>,
    /// frequency of each coordinate (its Rayleigh quotient for [`ExportBasis::AsReduced`])
    pub frequencies_hz: Vec<f64>,
    pub invariants: MassInvariants,
    pub de: Mat<f64>,
    pub damping_ratio: f64,
    pub nodes: Vec<NodeShape>,
    /// rigid-body modes left out of the coordinates
    pub dropped_rigid: usize,
    /// T (n × n_q): the exported coordinates' shapes are Φ = V T
    pub transform: Mat<f64>,
    pub units: Units,
}

/// The rows of `phi` at the given nodes, replicated on every rank. Collective; a node
/// that is not in the model is an error naming it.
pub fn node_shapes(
    comm: &Comm,
    model: &FeModel,
    phi: &DistMultiVec,
    ids: &[u64],
    reference: [f64; 3],
) -> Result<Vec<NodeShape>, MorError> {
    let nq = phi.ncols();
    let wanted: BTreeMap<u64, usize> = ids.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let nodes = model.nodes.as_ref();
    let rec = 5 + nq;
    let mut mine = Vec::new();
    for (i, (&node, &dir)) in model.dofs.node.iter().zip(&model.dofs.dir).enumerate() {
        if wanted.contains_key(&node) {
            let c =
                nodes.and_then(|t| t.coord(node)).ok_or_else(|| MorError::Invalid(format!("node {node} has no coordinates")))?;
            mine.extend_from_slice(&[node as f64, dir as f64, c[0], c[1], c[2]]);
            mine.extend((0..nq).map(|k| phi.col(k)[i]));
        }
    }
    let mut out: Vec<Option<NodeShape>> = vec![None; ids.len()];
    for part in comm.allgatherv(&mine) {
        for r in part.chunks_exact(rec) {
            let id = r[0] as u64;
            let k = wanted[&id];
            let s = out[k].get_or_insert_with(|| NodeShape {
                id,
                position: [r[2] - reference[0], r[3] - reference[1], r[4] - reference[2]],
                phi: Mat::zeros(3, nq),
                psi: Mat::zeros(3, nq),
                has_rotations: false,
            });
            let d = r[1] as usize - 1;
            let target = if d < 3 { &mut s.phi } else { &mut s.psi };
            s.has_rotations |= d >= 3;
            for q in 0..nq {
                target[(d % 3, q)] = r[5 + q];
            }
        }
    }
    let missing: Vec<String> = ids.iter().zip(&out).filter(|(_, s)| s.is_none()).map(|(id, _)| id.to_string()).collect();
    if !missing.is_empty() {
        let more = if missing.len() > 10 { format!(" and {} more", missing.len() - 10) } else { String::new() };
        return Err(MorError::Invalid(format!(
            "output node(s) {}{more} are not in the model (no DOF belongs to them)",
            missing[..missing.len().min(10)].join(", ")
        )));
    }
    Ok(out.into_iter().map(|s| s.expect("checked")).collect())
}

/// Modal damping De = Me X diag(2ζω) Xᵀ Me with X the Me-orthonormal eigenvectors of (Ke, Me).
pub fn modal_damping(me: &Mat<f64>, ke: &Mat<f64>, zeta: f64) -> Result<Mat<f64>, MorError> {
    let n = me.nrows();
    if zeta == 0.0 || n == 0 {
        return Ok(Mat::zeros(n, n));
    }
    let (lambda, x) = reduced_eigenpairs(ke.as_ref(), me.as_ref())?;
    let mx = me * &x;
    let d = Mat::from_fn(n, n, |i, j| if i == j { 2.0 * zeta * lambda[i].max(0.0).sqrt() } else { 0.0 });
    let de = &mx * &d * mx.transpose();
    Ok(Mat::from_fn(n, n, |i, j| 0.5 * (de[(i, j)] + de[(j, i)])))
}

/// Prepares the export of a reduced model with projection `v` (N × n). Collective.
pub fn prepare_body(
    comm: &Comm,
    model: &FeModel,
    reduced: &ReducedModel,
    v: &DistMultiVec,
    node_ids: &[u64],
    opts: &ExportOptions,
) -> Result<BodyExport, MorError> {
    let n = v.ncols();
    if reduced.kr.nrows() != n || reduced.mr.nrows() != n {
        return Err(MorError::Invalid(format!(
            "the result's Kr is {} × {}, V has {n} columns",
            reduced.kr.nrows(),
            reduced.kr.ncols()
        )));
    }
    if !(opts.damping_ratio >= 0.0 && opts.damping_ratio < 1.0) {
        return Err(MorError::Invalid(format!("damping ratio {} outside [0, 1)", opts.damping_ratio)));
    }
    let (phi, frequencies_hz, mode_names, dropped_rigid, transform) = match opts.basis {
        ExportBasis::Modal => {
            let (lambda, x) = reduced_eigenpairs(reduced.kr.as_ref(), reduced.mr.as_ref())?;
            let scale = model.k.norm_one(comm) / model.m.norm_one(comm).max(f64::MIN_POSITIVE);
            let keep: Vec<usize> = (0..n).filter(|&j| opts.keep_rigid || lambda[j].abs() >= RIGID_FRACTION * scale).collect();
            let xk = Mat::from_fn(n, keep.len(), |i, j| x[(i, keep[j])]);
            let f: Vec<f64> = keep.iter().map(|&j| hz(lambda[j])).collect();
            let names = keep.iter().zip(&f).map(|(&j, f)| format!("Eigen Mode {:4} : {:12.3} Hz", j + 1, f)).collect();
            (v.mul_small(xk.as_ref())?, f, names, n - keep.len(), xk)
        }
        ExportBasis::AsReduced => {
            let f: Vec<f64> = (0..n).map(|j| hz(reduced.kr[(j, j)] / reduced.mr[(j, j)])).collect();
            let names =
                f.iter().enumerate().map(|(j, f)| format!("{} shape {:4} : {:12.3} Hz", reduced.method, j + 1, f)).collect();
            (v.clone(), f, names, 0, Mat::identity(n, n))
        }
    };
    let invariants = mass_invariants(comm, model, &phi, opts.reference)?;
    let de = modal_damping(&invariants.me, &invariants.ke, opts.damping_ratio)?;
    let nodes = node_shapes(comm, model, &phi, node_ids, opts.reference)?;
    Ok(BodyExport {
        method: reduced.method.clone(),
        mode_names,
        frequencies_hz,
        invariants,
        de,
        damping_ratio: opts.damping_ratio,
        nodes,
        dropped_rigid,
        transform,
        units: model.units.clone(),
    })
}

fn skew(v: [f64; 3]) -> Mat<f64> {
    let m = [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]];
    Mat::from_fn(3, 3, |i, j| m[i][j])
}

impl BodyExport {
    pub fn nq(&self) -> usize {
        self.mode_names.len()
    }

    /// The SID object tree (Schwertassek & Wallrapp, Table 6.9): first-order terms of
    /// md, I, Cr and Oe from the invariants; geometric stiffening (first-order terms of Ct,
    /// phi, Ke) and reference stresses are not computed and stay zero.
    pub fn to_sid(&self, comment: &str) -> Sid {
        let nq = self.nq();
        let inv = &self.invariants;
        let mut s = Sid::new(nq, comment);
        s.mass = inv.mass;
        s.mode_names = self.mode_names.clone();
        s.md.m0 = Mat::from_fn(3, 1, |a, _| inv.first_moment[a]);
        s.inertia.m0 = Mat::from_fn(3, 3, |a, b| inv.inertia[a][b]);
        s.ct.m0 = inv.ct.clone();
        s.cr.m0 = inv.cr.clone();
        s.oe.m0 = inv.kom0.clone();
        for k in 0..nq {
            s.md.m1[k] = Mat::from_fn(3, 1, |a, _| inv.ct[(k, a)]);
            let dj = inv.inertia_derivative(k);
            s.inertia.m1[k] = Mat::from_fn(3, 3, |a, b| dj[a][b]);
            s.cr.m1[k] = Mat::from_fn(nq, 3, |i, a| inv.kr[a][(i, k)]);
            s.oe.m1[k] = Mat::from_fn(nq, 6, |i, c| inv.kom[c][(i, k)]);
            for a in 0..3 {
                for b in 0..3 {
                    s.gr.m0[(a, 3 * k + b)] = -2.0 * inv.c4[k][a][b];
                }
                for i in 0..nq {
                    s.ge.m0[(i, 3 * k + a)] = 2.0 * inv.kr[a][(i, k)];
                }
            }
        }
        s.me.m0 = inv.me.clone();
        s.ke.m0 = inv.ke.clone();
        s.de.m0 = self.de.clone();
        for n in &self.nodes {
            let mut node = SidNode {
                id: n.id,
                rframe: "body ref".into(),
                origin: Taylor::zeros("origin", 1, 3, 1, nq, false),
                phi: Taylor::zeros("phi", 0, 3, nq, nq, false),
                psi: Taylor::zeros("psi", 0, 3, nq, nq, false),
                ap: Taylor::zeros("AP", 1, 3, 3, nq, false),
            };
            node.origin.m0 = Mat::from_fn(3, 1, |a, _| n.position[a]);
            node.phi.m0 = n.phi.clone();
            node.psi.m0 = n.psi.clone();
            node.ap.m0 = Mat::identity(3, 3);
            for k in 0..nq {
                node.origin.m1[k] = Mat::from_fn(3, 1, |a, _| n.phi[(a, k)]);
                node.ap.m1[k] = skew([n.psi[(0, k)], n.psi[(1, k)], n.psi[(2, k)]]);
            }
            s.nodes.push(node);
        }
        s
    }

    /// The plain export (HDF5 or Matrix Market + JSON; layout in the README).
    pub fn to_bundle(&self) -> Bundle {
        let nq = self.nq();
        let inv = &self.invariants;
        let k = self.nodes.len();
        let mut b = Bundle::new("femor-body");
        let mut arrays = vec![
            Array::from_mat("Me", &inv.me, "modal mass Φᵀ M Φ"),
            Array::from_mat("Ke", &inv.ke, "modal stiffness Φᵀ K Φ"),
            Array::from_mat("De", &self.de, "modal damping Me X diag(2ζω) Xᵀ Me"),
            Array::new("frequencies_hz", vec![nq], self.frequencies_hz.clone(), "frequency of each coordinate"),
            Array::new("first_moment", vec![3], inv.first_moment.to_vec(), "m·c about the reference point"),
            Array::new("centre_of_mass", vec![3], inv.centre_of_mass().to_vec(), "c relative to the reference point"),
            Array::new(
                "inertia",
                vec![3, 3],
                inv.inertia.iter().flatten().copied().collect(),
                "inertia tensor about the reference point",
            ),
            Array::from_mat("Ct", &inv.ct, "Φᵀ M S_t (n_q × 3)"),
            Array::from_mat("Cr", &inv.cr, "Φᵀ M S_r (n_q × 3)"),
            Array::new(
                "Krot",
                vec![3, nq, nq],
                (0..3)
                    .flat_map(|a| (0..nq).flat_map(move |i| (0..nq).map(move |j| (a, i, j))))
                    .map(|(a, i, j)| inv.kr[a][(i, j)])
                    .collect(),
                "K_r,a(i, j) = ∫ φ_i · (e_a × φ_j) dm",
            ),
            Array::new(
                "C4",
                vec![nq, 3, 3],
                inv.c4.iter().flat_map(|c| c.iter().flatten().copied()).collect(),
                "C4_j(a, b) = −∫ (e_a × p) · (e_b × φ_j) dm",
            ),
            Array::new(
                "Komega",
                vec![6, nq, nq],
                (0..6)
                    .flat_map(|c| (0..nq).flat_map(move |i| (0..nq).map(move |j| (c, i, j))))
                    .map(|(c, i, j)| inv.kom[c][(i, j)])
                    .collect(),
                "Φᵀ M ẽ_aẽ_b Φ symmetrized, pairs xx yy zz xy yz zx",
            ),
            Array::from_mat("Komega0", &inv.kom0, "Φᵀ M ẽ_aẽ_b p symmetrized (n_q × 6), pairs xx yy zz xy yz zx"),
            Array::from_mat("T", &self.transform, "Φ = V T: the exported coordinates from V's (n × n_q)"),
            Array::new("node_ids", vec![k], self.nodes.iter().map(|n| n.id as f64).collect(), "output node ids"),
            Array::new(
                "node_positions",
                vec![k, 3],
                self.nodes.iter().flat_map(|n| n.position).collect(),
                "relative to the reference point",
            ),
            Array::new(
                "phi",
                vec![k, 3, nq],
                self.nodes.iter().flat_map(|n| (0..3).flat_map(move |a| (0..nq).map(move |q| n.phi[(a, q)]))).collect(),
                "translational mode shapes at the output nodes",
            ),
            Array::new(
                "psi",
                vec![k, 3, nq],
                self.nodes.iter().flat_map(|n| (0..3).flat_map(move |a| (0..nq).map(move |q| n.psi[(a, q)]))).collect(),
                "rotational mode shapes at the output nodes (0 without rotational DOF)",
            ),
        ];
        let order: Vec<String> = arrays.iter().map(|a| a.name.clone()).collect();
        b.arrays.append(&mut arrays);
        let a = &mut b.attrs;
        a.insert("method".into(), self.method.clone().into());
        a.insert("mass".into(), inv.mass.into());
        a.insert("mass_spread".into(), inv.mass_spread.into());
        a.insert("reference".into(), serde_json::json!(inv.reference));
        a.insert("second_order".into(), serde_json::to_value(inv.second_order).expect("json"));
        a.insert("exact".into(), serde_json::json!(["mass", "first_moment", "inertia", "Ct", "Cr", "Me", "Ke"]));
        a.insert("omega_pairs".into(), serde_json::json!(["xx", "yy", "zz", "xy", "yz", "zx"]));
        a.insert("mode_names".into(), serde_json::json!(self.mode_names));
        a.insert("dropped_rigid_modes".into(), self.dropped_rigid.into());
        a.insert("damping_ratio".into(), self.damping_ratio.into());
        a.insert("units".into(), serde_json::to_value(&self.units).expect("json"));
        a.insert("pairs_of".into(), serde_json::json!(OMEGA_PAIRS.map(|(x, y)| [x, y])));
        a.insert("array_order".into(), serde_json::json!(order));
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use femor_io::config::RunConfig;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    use femor_io::sid::{read_sid, write_sid, M1Order};

    /// A free block reduced to 6 rigid + 10 elastic modes.
    fn free_block_modal() -> (FeModel, ReducedModel, DistMultiVec, Vec<f64>) {
        let comm = Comm::single();
        let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1500)).unwrap();
        let config = RunConfig::from_toml_str(
            "model = \"b.h5\"\n[[methods]]\nkind = \"modal\"\nn = 16\n[tfc]\npoints = 5\n[output]\nwrite_v = true\n",
            "run.toml",
        )
        .unwrap();
        let report = crate::pipeline::run(&comm, &model, &config, |_| {}).unwrap();
        let m = &report.methods[0];
        let red =
            ReducedModel { method: "modal".into(), mr: m.reduced.mr.clone(), kr: m.reduced.kr.clone(), ..Default::default() };
        (model.clone(), red, m.v.clone().unwrap(), m.frequencies_hz.clone())
    }

    #[test]
    fn free_free_modal_body_round_trips_through_sid() {
        let comm = Comm::single();
        let (model, red, v, freqs) = free_block_modal();
        let ids: Vec<u64> = {
            let mut x: Vec<u64> = model.sets["interface"].iter().map(|&g| model.dofs.node[g]).collect();
            x.dedup();
            x
        };
        let opts = ExportOptions { damping_ratio: 0.02, ..Default::default() };
        let body = prepare_body(&comm, &model, &red, &v, &ids, &opts).unwrap();
        assert_eq!(body.dropped_rigid, 6);
        // n = 16 cuts the square bar's pair of equal bending modes: kept whole, 17 modes
        let nq = v.ncols() - 6;
        assert_eq!(body.nq(), nq);
        assert!(nq >= 10);
        // elastic modes are M-orthogonal to rigid motion: no coupling with the rigid coordinates
        let inv = &body.invariants;
        let sm = inv.mass.sqrt();
        let jm = inv.inertia[1][1].sqrt();
        for k in 0..nq {
            for a in 0..3 {
                assert!(inv.ct[(k, a)].abs() <= 1e-8 * sm, "Ct[{k}][{a}] = {}", inv.ct[(k, a)]);
                assert!(inv.cr[(k, a)].abs() <= 1e-8 * jm, "Cr[{k}][{a}] = {}", inv.cr[(k, a)]);
            }
        }
        let dir = std::env::temp_dir().join(format!("femor-export-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("block.SID_FEM");
        write_sid(&body.to_sid("block"), &p, M1Order::RowModeCol).unwrap();
        let back = read_sid(&p, M1Order::RowModeCol).unwrap();
        assert_eq!(back.nodes.len(), ids.len());
        // the frequencies of the file (names, and the eigenvalues of its Ke, Me) are the reduction's elastic ones
        let named: Vec<f64> = back.mode_frequencies_hz().into_iter().map(|f| f.unwrap()).collect();
        let from_matrices: Vec<f64> =
            crate::reduced::reduced_eigenvalues(back.ke.m0.as_ref(), back.me.m0.as_ref()).unwrap().into_iter().map(hz).collect();
        for k in 0..nq {
            let f = freqs[6 + k];
            assert!((named[k] - f).abs() <= 1e-3, "named {} vs {f}", named[k]);
            assert!((from_matrices[k] - f).abs() <= 1e-9 * f, "Ke/Me {} vs {f}", from_matrices[k]);
            // modal damping: De = 2ζω on the diagonal of a modal basis
            let w = 2.0 * std::f64::consts::PI * f;
            assert!((back.de.m0[(k, k)] - 2.0 * 0.02 * w).abs() <= 1e-8 * w);
        }
        assert!((back.mass - inv.mass).abs() <= 1e-11 * inv.mass);
        // node data: origin's first-order terms are phi
        let n0 = &back.nodes[0];
        for k in 0..nq {
            for a in 0..3 {
                assert_eq!(n0.origin.m1[k][(a, 0)], n0.phi.m0[(a, k)]);
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unknown_output_nodes_are_named() {
        let comm = Comm::single();
        let (model, red, v, _) = free_block_modal();
        let e = prepare_body(&comm, &model, &red, &v, &[model.dofs.node[0], 987_654_321], &ExportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("987654321") && e.contains("not in the model"), "{e}");
        let mut bare = model.clone();
        bare.nodes = None;
        let e = prepare_body(&comm, &bare, &red, &v, &[], &ExportOptions::default()).unwrap_err().to_string();
        assert!(e.contains("no node coordinates"), "{e}");
    }
}
