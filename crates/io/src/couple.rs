//! Interface reference nodes for solid models: a new node with six DOF (three translations,
//! three rotations) coupled to a surface patch, as multibody models expect joints to attach.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::couple::{couple, CouplingKind, ReferenceNode};
//! use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! let end: Vec<u64> = model.nodes.as_ref().unwrap().ids.iter().zip(&model.nodes.as_ref().unwrap().coords)
//!     .filter(|(_, c)| c[0] == 0.0).map(|(&id, _)| id).collect();
//! let r = ReferenceNode { id: 1_000_000, position: [0.0; 3], patch_nodes: end, kind: CouplingKind::Averaging };
//! let (coupled, report) = couple(&comm, &model, &[r], "interface").unwrap();
//! assert_eq!(coupled.sets["interface"].len(), 6);
//! assert_eq!(coupled.n(), model.n()); // RBE3: 6 patch DOF eliminated, 6 reference DOF added
//! assert_eq!(report[0].eliminated, 6);
//! ```
//!
//! Both kinds eliminate DOF, so the result is again an ordinary FE model (every DOF a node
//! direction, K and M symmetric) that every method, the transfer function and the export
//! use unchanged. With T the patch's rigid map (row of patch DOF (p, d): u_p,d = w_t,d +
//! (θ × (x_p − x_r))_d for the reference motion w = (w_t, θ)):
//! - **rigid** (RBE2-like): all patch DOF follow the reference node, u_P = T w; the patch is
//!   rigid (its DOF disappear).
//! - **averaging** (RBE3-like): the reference motion is the least-squares rigid fit of the
//!   patch motion, w = W u_P with W = (TᵀT)⁻¹Tᵀ (unit weights); the patch is not stiffened
//!   and no energy changes. Six patch DOF (chosen by pivoting on W for the best-conditioned
//!   6 × 6 block W_m) become dependent: u_m = W_m⁻¹ (w − W_s u_s).
//!
//! The new model is K' = GᵀKG, M' = GᵀMG (symmetrized to the last bit) with G the map from
//! the new DOF to the old ones; the reference nodes' DOF come last, in the order of the list,
//! and form the DOF set `set_name` (replacing one of that name). Other sets lose the
//! eliminated DOF.

use std::collections::{BTreeMap, HashMap, HashSet};

use faer::linalg::solvers::Solve;
use faer::Mat;
use femor_distmat::{Comm, DistCsr, RowMap};

use crate::model::{DofTable, FeModel, NodeTable};
use crate::IoError;

/// How a reference node is tied to its patch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CouplingKind {
    /// RBE2-like: the patch moves rigidly with the reference node
    Rigid,
    /// RBE3-like: the reference node moves with the least-squares rigid fit of the patch
    Averaging,
}

impl std::str::FromStr for CouplingKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rigid" | "rbe2" => Ok(CouplingKind::Rigid),
            "averaging" | "rbe3" => Ok(CouplingKind::Averaging),
            _ => Err(format!("unknown coupling {s:?} (rigid/rbe2 or averaging/rbe3)")),
        }
    }
}

/// One reference node and its patch.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceNode {
    /// id of the new node (must not exist in the model)
    pub id: u64,
    pub position: [f64; 3],
    /// ids of the patch's nodes (their translational DOF are coupled)
    pub patch_nodes: Vec<u64>,
    pub kind: CouplingKind,
}

/// What one coupling did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CouplingReport {
    pub id: u64,
    pub patch_nodes: usize,
    pub patch_dofs: usize,
    /// DOF removed from the model
    pub eliminated: usize,
    /// 2-norm condition estimate of the rigid fit (TᵀT), large for a nearly collinear patch
    pub fit_condition: f64,
}

/// One patch DOF: global index, node, direction 0–2, position.
#[derive(Clone, Copy, Debug)]
struct PatchDof {
    g: usize,
    dir: usize,
    x: [f64; 3],
}

/// A coordinate of the new model in terms of the old numbering: a kept old DOF or
/// reference DOF k (0-based over all reference nodes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum NewDof {
    Kept(usize),
    Reference(usize),
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The rigid map T (|P| × 6) of a patch about `xr`.
fn rigid_map(patch: &[PatchDof], xr: [f64; 3]) -> Mat<f64> {
    Mat::from_fn(patch.len(), 6, |i, k| {
        let p = &patch[i];
        if k < 3 {
            (p.dir == k) as u8 as f64
        } else {
            let mut e = [0.0; 3];
            e[k - 3] = 1.0;
            cross(e, [p.x[0] - xr[0], p.x[1] - xr[1], p.x[2] - xr[2]])[p.dir]
        }
    })
}

/// Six columns of `w` (6 × n) picked by pivoted Gram–Schmidt: the best-conditioned 6 × 6 block.
fn pick_columns(w: &Mat<f64>) -> Vec<usize> {
    let n = w.ncols();
    let mut basis: Vec<[f64; 6]> = vec![];
    let mut picked = vec![];
    for _ in 0..6 {
        let mut best = (0.0, usize::MAX, [0.0; 6]);
        for j in 0..n {
            if picked.contains(&j) {
                continue;
            }
            let mut v: [f64; 6] = std::array::from_fn(|i| w[(i, j)]);
            for b in &basis {
                let d: f64 = (0..6).map(|i| v[i] * b[i]).sum();
                for i in 0..6 {
                    v[i] -= d * b[i];
                }
            }
            let nrm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if nrm > best.0 {
                best = (nrm, j, v);
            }
        }
        picked.push(best.1);
        basis.push(best.2.map(|x| x / best.0));
    }
    picked
}

/// Couples the reference nodes to their patches (see the module docs). Collective.
pub fn couple(
    comm: &Comm,
    model: &FeModel,
    refs: &[ReferenceNode],
    set_name: &str,
) -> Result<(FeModel, Vec<CouplingReport>), IoError> {
    let bad = |m: String| IoError::Invalid(format!("reference nodes: {m}"));
    let nodes = model.nodes.as_ref().ok_or_else(|| bad("the model has no node coordinates".into()))?;
    if let Some(name) = model.loads.inputs.keys().chain(model.loads.outputs.keys()).next() {
        return Err(bad(format!(
            "the model holds input or output matrices ({name:?}), which coupling would have to transform; couple the model without them and give the loads at the reference nodes"
        )));
    }
    let n = model.n();
    let map = model.k.row_map();
    let start = map.start(comm.rank());
    let t = &model.dofs;
    // every patch's translational DOF, gathered on every rank
    let mut owner_of: HashMap<u64, usize> = HashMap::new();
    for (r, rn) in refs.iter().enumerate() {
        if rn.patch_nodes.is_empty() {
            return Err(bad(format!("reference node {} has an empty patch", rn.id)));
        }
        for &p in &rn.patch_nodes {
            if let Some(other) = owner_of.insert(p, r) {
                if other != r {
                    return Err(bad(format!("node {p} is in the patches of reference nodes {} and {}", refs[other].id, rn.id)));
                }
            }
        }
    }
    let ref_ids: HashSet<u64> = refs.iter().map(|r| r.id).collect();
    if ref_ids.len() != refs.len() {
        return Err(bad("two reference nodes share an id".into()));
    }
    let clash = t.node.iter().find(|id| ref_ids.contains(id)).copied();
    let clash = comm.allreduce(clash.map(|c| c + 1).unwrap_or(0), femor_distmat::ReduceOp::Max);
    if clash > 0 {
        return Err(bad(format!("node {} already exists in the model; give the reference node a new id", clash - 1)));
    }
    let mut mine: Vec<f64> = vec![];
    let mut rot_in_patch = 0u64;
    for i in 0..t.node.len() {
        if let Some(&r) = owner_of.get(&t.node[i]) {
            if t.dir[i] > 3 {
                rot_in_patch += 1;
                continue;
            }
            let x = nodes.coord(t.node[i]).ok_or_else(|| bad(format!("patch node {} has no coordinates", t.node[i])))?;
            mine.extend_from_slice(&[r as f64, (start + i) as f64, t.node[i] as f64, (t.dir[i] - 1) as f64, x[0], x[1], x[2]]);
        }
    }
    if comm.allreduce(rot_in_patch, femor_distmat::ReduceOp::Sum) > 0 {
        return Err(bad("patch nodes with rotational DOF are not supported (solid models only)".into()));
    }
    let mut patches: Vec<Vec<PatchDof>> = vec![vec![]; refs.len()];
    let mut seen: Vec<HashSet<u64>> = vec![HashSet::new(); refs.len()];
    for part in comm.allgatherv(&mine) {
        for rec in part.chunks_exact(7) {
            let r = rec[0] as usize;
            seen[r].insert(rec[2] as u64);
            patches[r].push(PatchDof { g: rec[1] as usize, dir: rec[3] as usize, x: [rec[4], rec[5], rec[6]] });
        }
    }
    for (r, rn) in refs.iter().enumerate() {
        let missing: Vec<String> =
            rn.patch_nodes.iter().filter(|p| !seen[r].contains(p)).take(10).map(|p| p.to_string()).collect();
        if !missing.is_empty() {
            return Err(bad(format!(
                "patch node(s) {} of reference node {} have no DOF in the model",
                missing.join(", "),
                rn.id
            )));
        }
        patches[r].sort_by_key(|p| p.g);
    }
    // the rows of G for the eliminated DOF
    let mut elim: BTreeMap<usize, Vec<(NewDof, f64)>> = BTreeMap::new();
    let mut reports = vec![];
    for (r, rn) in refs.iter().enumerate() {
        let patch = &patches[r];
        let tm = rigid_map(patch, rn.position);
        let ttt = tm.transpose() * &tm;
        let ev = ttt.self_adjoint_eigenvalues(faer::Side::Lower).map_err(|e| bad(format!("rigid fit: {e:?}")))?;
        let cond = ev[5] / ev[0].max(0.0);
        if cond.is_nan() || cond >= 1e12 {
            return Err(bad(format!(
                "the patch of reference node {} ({} nodes) cannot carry rotations (nearly collinear or too small: condition {cond:.1e})",
                rn.id,
                seen[r].len()
            )));
        }
        let refdof = |k: usize| NewDof::Reference(6 * r + k);
        match rn.kind {
            CouplingKind::Rigid => {
                for (i, p) in patch.iter().enumerate() {
                    elim.insert(p.g, (0..6).filter(|&k| tm[(i, k)] != 0.0).map(|k| (refdof(k), tm[(i, k)])).collect());
                }
            }
            CouplingKind::Averaging => {
                // W = (TᵀT)⁻¹Tᵀ; u_m = W_m⁻¹ (w − W_s u_s)
                let w = ttt.partial_piv_lu().solve(tm.transpose());
                let m = pick_columns(&w);
                let wm = Mat::from_fn(6, 6, |i, j| w[(i, m[j])]);
                let wm_inv = wm.partial_piv_lu().solve(Mat::<f64>::identity(6, 6));
                let c = &wm_inv * &w; // columns m are the identity
                for (row, &mi) in m.iter().enumerate() {
                    let mut g: Vec<(NewDof, f64)> = (0..6).map(|k| (refdof(k), wm_inv[(row, k)])).collect();
                    for (s, p) in patch.iter().enumerate() {
                        if !m.contains(&s) && c[(row, s)] != 0.0 {
                            g.push((NewDof::Kept(p.g), -c[(row, s)]));
                        }
                    }
                    elim.insert(patch[mi].g, g);
                }
            }
        }
        reports.push(CouplingReport {
            id: rn.id,
            patch_nodes: seen[r].len(),
            patch_dofs: patch.len(),
            eliminated: if rn.kind == CouplingKind::Rigid { patch.len() } else { 6 },
            fit_condition: cond,
        });
    }
    let eliminated: Vec<usize> = elim.keys().copied().collect();
    let n_new = n - eliminated.len() + 6 * refs.len();
    let kept_index = |g: usize| g - eliminated.partition_point(|&e| e < g);
    let new_index = |d: NewDof| match d {
        NewDof::Kept(g) => kept_index(g),
        NewDof::Reference(k) => n - eliminated.len() + k,
    };
    let new_map = RowMap::uniform(n_new, comm.size());
    let transform = |a: &DistCsr| -> Result<DistCsr, IoError> {
        let (mut rr, mut cc, mut vv) = (vec![], vec![], vec![]);
        let expand = |g: usize| -> Vec<(usize, f64)> {
            match elim.get(&g) {
                Some(row) => row.iter().map(|&(d, c)| (new_index(d), c)).collect(),
                None => vec![(kept_index(g), 1.0)],
            }
        };
        // entries between two eliminated DOF are summed densely over the columns their G rows
        // reach (an RBE3 row reaches the whole patch: |P|² triplets per entry otherwise)
        let support: Vec<usize> = {
            let mut v: Vec<usize> = elim.values().flatten().map(|&(d, _)| new_index(d)).collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        let slot = |c: usize| support.binary_search(&c).expect("in the support");
        let ns = support.len();
        let mut block: Vec<f64> = vec![];
        for i in 0..a.local_nrows() {
            let rows = expand(start + i);
            let mut h: Option<Vec<f64>> = None;
            for (j, v) in a.row(i) {
                let cols = expand(j);
                if elim.contains_key(&(start + i)) && elim.contains_key(&j) {
                    let h = h.get_or_insert_with(|| vec![0.0; ns]);
                    for &(cj, gj) in &cols {
                        h[slot(cj)] += v * gj;
                    }
                    continue;
                }
                for &(cj, gj) in &cols {
                    for &(ri, gi) in &rows {
                        rr.push(ri);
                        cc.push(cj);
                        vv.push(gi * v * gj);
                    }
                }
            }
            if let Some(h) = h {
                if block.is_empty() {
                    block = vec![0.0; ns * ns];
                }
                for &(ri, gi) in &rows {
                    let r = slot(ri);
                    for (b, hb) in block[r * ns..(r + 1) * ns].iter_mut().zip(&h) {
                        *b += gi * hb;
                    }
                }
            }
        }
        for (e, &v) in block.iter().enumerate() {
            if v != 0.0 {
                rr.push(support[e / ns]);
                cc.push(support[e % ns]);
                vv.push(v);
            }
        }
        let g = DistCsr::from_triplets(comm, new_map.clone(), new_map.clone(), &rr, &cc, &vv)?;
        // (A + Aᵀ)/2: symmetric to the last bit whatever order the sums took
        let gt = g.transpose(comm)?;
        Ok(DistCsr::linear_combination(comm, 0.5, &g, 0.5, &gt)?.0.with_symmetric(a.is_symmetric()))
    };
    let k = transform(&model.k)?;
    let m = transform(&model.m)?;
    // the DOF table and coordinates follow the rows to their new owners
    let p = comm.size();
    let mut out: Vec<Vec<f64>> = vec![vec![]; p];
    for i in 0..t.node.len() {
        let g = start + i;
        if elim.contains_key(&g) {
            continue;
        }
        let ni = kept_index(g);
        let x = nodes.coord(t.node[i]).unwrap_or([f64::NAN; 3]);
        out[new_map.owner(ni)].extend_from_slice(&[ni as f64, t.node[i] as f64, t.dir[i] as f64, x[0], x[1], x[2]]);
    }
    if comm.is_root() {
        for (r, rn) in refs.iter().enumerate() {
            for k in 0..6 {
                let ni = n - eliminated.len() + 6 * r + k;
                let x = rn.position;
                out[new_map.owner(ni)].extend_from_slice(&[ni as f64, rn.id as f64, (k + 1) as f64, x[0], x[1], x[2]]);
            }
        }
    }
    let mut recs: Vec<[f64; 6]> = comm
        .alltoallv(&out)
        .into_iter()
        .flat_map(|v| v.chunks_exact(6).map(|c| std::array::from_fn(|j| c[j])).collect::<Vec<_>>())
        .collect();
    recs.sort_by_key(|r| r[0] as usize);
    let nloc = new_map.local_len(comm.rank());
    if recs.len() != nloc {
        return Err(bad(format!("internal: {} DOF records for {nloc} rows", recs.len())));
    }
    let dofs = DofTable { node: recs.iter().map(|r| r[1] as u64).collect(), dir: recs.iter().map(|r| r[2] as u8).collect() };
    let mut coords: BTreeMap<u64, [f64; 3]> = BTreeMap::new();
    for r in &recs {
        if r[3].is_finite() {
            coords.insert(r[1] as u64, [r[3], r[4], r[5]]);
        }
    }
    let node_table = NodeTable { ids: coords.keys().copied().collect(), coords: coords.values().copied().collect() };
    let mut sets: BTreeMap<String, Vec<usize>> = model
        .sets
        .iter()
        .map(|(name, s)| (name.clone(), s.iter().filter(|g| !elim.contains_key(g)).map(|&g| kept_index(g)).collect()))
        .collect();
    sets.insert(set_name.to_string(), (n - eliminated.len()..n_new).collect());
    let mut provenance = model.provenance.clone();
    let desc: Vec<String> = refs.iter().map(|r| format!("{} {:?} to {} nodes", r.id, r.kind, r.patch_nodes.len())).collect();
    provenance.source = format!("{}; reference nodes: {}", provenance.source, desc.join(", "));
    Ok((
        FeModel {
            name: model.name.clone(),
            k,
            m,
            dofs,
            nodes: Some(node_table),
            sets,
            units: model.units.clone(),
            provenance,
            mass_facts: None,
            loads: Default::default(),
            mesh: model.mesh.clone(),
        },
        reports,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{generate, ElementKind, GeneratorSpec, Shape};
    use femor_distmat::DistMultiVec;

    fn bar() -> FeModel {
        generate(&Comm::single(), &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 900)).unwrap()
    }

    fn end_face(model: &FeModel, x: f64) -> Vec<u64> {
        let nt = model.nodes.as_ref().unwrap();
        nt.ids.iter().zip(&nt.coords).filter(|(_, c)| (c[0] - x).abs() < 1e-12).map(|(&id, _)| id).collect()
    }

    fn dense(comm: &Comm, a: &DistCsr) -> Mat<f64> {
        let n = a.nrows();
        let mut d = Mat::zeros(n, n);
        for i in 0..a.local_nrows() {
            for (j, v) in a.row(i) {
                d[(i, j)] += v;
            }
        }
        let _ = comm;
        d
    }

    /// G (old × new) written out from the definitions, independently of `couple`'s bookkeeping.
    fn dense_g(model: &FeModel, coupled: &FeModel, xr: [f64; 3], kind: CouplingKind) -> Mat<f64> {
        let (n, n2) = (model.n(), coupled.n());
        let nt = model.nodes.as_ref().unwrap();
        // new index of each surviving old DOF, by (node, dir)
        let mut new_of: HashMap<(u64, u8), usize> = HashMap::new();
        for j in 0..n2 {
            new_of.insert((coupled.dofs.node[j], coupled.dofs.dir[j]), j);
        }
        let refs: Vec<usize> = (n2 - 6..n2).collect();
        let mut g = Mat::zeros(n, n2);
        let patch: Vec<usize> = (0..n).filter(|&i| nt.coord(model.dofs.node[i]).unwrap()[0] == 0.0).collect();
        let tm = Mat::from_fn(patch.len(), 6, |i, k| {
            let d = model.dofs.dir[patch[i]] as usize - 1;
            let x = nt.coord(model.dofs.node[patch[i]]).unwrap();
            if k < 3 {
                (d == k) as u8 as f64
            } else {
                let mut e = [0.0; 3];
                e[k - 3] = 1.0;
                cross(e, [x[0] - xr[0], x[1] - xr[1], x[2] - xr[2]])[d]
            }
        });
        for i in 0..n {
            if let Some(&j) = new_of.get(&(model.dofs.node[i], model.dofs.dir[i])) {
                g[(i, j)] = 1.0;
            }
        }
        match kind {
            CouplingKind::Rigid => {
                for (pi, &i) in patch.iter().enumerate() {
                    for k in 0..6 {
                        g[(i, refs[k])] = tm[(pi, k)];
                    }
                }
            }
            CouplingKind::Averaging => {
                // the dependent rows solve W u_P = w for the DOF that disappeared
                let w = (tm.transpose() * &tm).partial_piv_lu().solve(tm.transpose());
                let gone: Vec<usize> = (0..patch.len())
                    .filter(|&pi| !new_of.contains_key(&(model.dofs.node[patch[pi]], model.dofs.dir[patch[pi]])))
                    .collect();
                assert_eq!(gone.len(), 6);
                let wm = Mat::from_fn(6, 6, |a, b| w[(a, gone[b])]);
                let wm_inv = wm.partial_piv_lu().solve(Mat::<f64>::identity(6, 6));
                for (row, &pi) in gone.iter().enumerate() {
                    for k in 0..6 {
                        g[(patch[pi], refs[k])] = wm_inv[(row, k)];
                    }
                    for s in 0..patch.len() {
                        if gone.contains(&s) {
                            continue;
                        }
                        let c: f64 = (0..6).map(|a| wm_inv[(row, a)] * w[(a, s)]).sum();
                        let j = new_of[&(model.dofs.node[patch[s]], model.dofs.dir[patch[s]])];
                        g[(patch[pi], j)] -= c;
                    }
                }
            }
        }
        g
    }

    #[test]
    fn both_couplings_are_g_transpose_k_g() {
        let comm = Comm::single();
        let model = bar();
        let end = end_face(&model, 0.0);
        let xr = [-0.05, 0.01, 0.0];
        for kind in [CouplingKind::Rigid, CouplingKind::Averaging] {
            let r = ReferenceNode { id: 999_999, position: xr, patch_nodes: end.clone(), kind };
            let (c, rep) = couple(&comm, &model, &[r], "interface").unwrap();
            assert_eq!(c.sets["interface"], (c.n() - 6..c.n()).collect::<Vec<_>>());
            assert_eq!(rep[0].patch_nodes, end.len());
            assert_eq!(c.n(), model.n() - rep[0].eliminated + 6);
            assert_eq!(c.k.symmetry_error(&comm).unwrap(), 0.0);
            assert_eq!(c.dofs.node[c.n() - 1], 999_999);
            assert_eq!(c.dofs.dir[c.n() - 1], 6);
            let g = dense_g(&model, &c, xr, kind);
            for (a, a2) in [(&model.k, &c.k), (&model.m, &c.m)] {
                let want = g.transpose() * dense(&comm, a) * &g;
                let got = dense(&comm, a2);
                let scale = want.norm_max();
                assert!((&got - &want).norm_max() <= 1e-12 * scale, "{kind:?}: {:e}", (&got - &want).norm_max() / scale);
            }
            // a rigid motion of the new model: no strain, the old model's mass
            let nt = c.nodes.as_ref().unwrap();
            let rigid = DistMultiVec::from_fn(&comm, c.k.row_map().clone(), 1, |i, _| {
                let d = c.dofs.dir[i] as usize - 1;
                let x = nt.coord(c.dofs.node[i]).unwrap();
                // rotation about z through the origin
                if d < 3 {
                    cross([0.0, 0.0, 1.0], x)[d]
                } else {
                    (d == 5) as u8 as f64
                }
            });
            let mut kr = DistMultiVec::zeros(&comm, c.k.row_map().clone(), 1);
            c.k.spmm(&comm, &rigid, &mut kr).unwrap();
            assert!(kr.column_norms(&comm)[0] <= 1e-7 * c.k.norm_inf(&comm), "{kind:?}: K' r = {:e}", kr.column_norms(&comm)[0]);
            let m0 = model.total_mass(&comm).unwrap();
            assert!((c.total_mass(&comm).unwrap() - m0).abs() <= 1e-12 * m0);
        }
    }

    #[test]
    fn averaging_keeps_the_energy_and_reports_the_fit() {
        let comm = Comm::single();
        let model = bar();
        let end = end_face(&model, 0.0);
        let r = ReferenceNode { id: 5_000_000, position: [0.0; 3], patch_nodes: end, kind: CouplingKind::Averaging };
        let (c, _) = couple(&comm, &model, &[r], "ref").unwrap();
        // any displacement of the old model is one of the new (nothing stiffened): with
        // w = W u_P and the kept DOF as they are, G q reproduces u, the eliminated DOF included
        let g = dense_g(&model, &c, [0.0; 3], CouplingKind::Averaging);
        let u = Mat::from_fn(model.n(), 1, |i, _| ((i * 37 % 101) as f64 - 50.0) * 1e-3);
        let nt = model.nodes.as_ref().unwrap();
        let patch: Vec<usize> = (0..model.n()).filter(|&i| nt.coord(model.dofs.node[i]).unwrap()[0] == 0.0).collect();
        let tm = Mat::from_fn(patch.len(), 6, |i, k| {
            let d = model.dofs.dir[patch[i]] as usize - 1;
            let x = nt.coord(model.dofs.node[patch[i]]).unwrap();
            if k < 3 {
                (d == k) as u8 as f64
            } else {
                let mut e = [0.0; 3];
                e[k - 3] = 1.0;
                cross(e, x)[d]
            }
        });
        let up = Mat::from_fn(patch.len(), 1, |i, _| u[(patch[i], 0)]);
        let w = (tm.transpose() * &tm).partial_piv_lu().solve(tm.transpose() * &up);
        let mut new_of: HashMap<(u64, u8), usize> = HashMap::new();
        for j in 0..c.n() {
            new_of.insert((c.dofs.node[j], c.dofs.dir[j]), j);
        }
        let mut q = Mat::zeros(c.n(), 1);
        for i in 0..model.n() {
            if let Some(&j) = new_of.get(&(model.dofs.node[i], model.dofs.dir[i])) {
                q[(j, 0)] = u[(i, 0)];
            }
        }
        for k in 0..6 {
            q[(c.n() - 6 + k, 0)] = w[(k, 0)];
        }
        let back = &g * &q;
        assert!((&back - &u).norm_max() <= 1e-12 * u.norm_max(), "{:e}", (&back - &u).norm_max());
        let e_old = (u.transpose() * dense(&comm, &model.k) * &u)[(0, 0)];
        let e_new = (q.transpose() * dense(&comm, &c.k) * &q)[(0, 0)];
        assert!((e_old - e_new).abs() <= 1e-10 * e_old.abs());
        assert!(c.sets.contains_key("interface") && c.sets.contains_key("ref"));
    }

    #[test]
    fn bad_patches_are_named() {
        let comm = Comm::single();
        let model = bar();
        let end = end_face(&model, 0.0);
        let e = |refs: &[ReferenceNode]| couple(&comm, &model, refs, "i").unwrap_err().to_string();
        let r = |id, patch: Vec<u64>| ReferenceNode { id, position: [0.0; 3], patch_nodes: patch, kind: CouplingKind::Rigid };
        assert!(e(&[r(end[0], end.clone())]).contains("already exists"));
        assert!(e(&[r(9_999_999, vec![end[0], 123_456_789])]).contains("123456789"));
        assert!(e(&[r(9_999_999, vec![end[0]])]).contains("cannot carry rotations"));
        assert!(e(&[r(9_999_998, end.clone()), r(9_999_999, end.clone())]).contains("patches of reference nodes"));
    }
}
