//! Mass invariants of a reduced elastic body: the body integrals a multibody code needs
//! besides Me and Ke (Schwertassek & Wallrapp, *Dynamik flexibler Mehrkörpersysteme*, §6.6).
//!
//! ```
//! use femor_distmat::{Comm, DistMultiVec};
//! use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
//! use femor_mor::invariants::{mass_invariants, Exactness};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! // any basis works; here the first x-translation indicator as a single "mode"
//! let phi = model.direction_indicator(&comm, 1);
//! let inv = mass_invariants(&comm, &model, &phi, [0.0; 3]).unwrap();
//! assert!((inv.mass - model.total_mass(&comm).unwrap()).abs() <= 1e-12 * inv.mass);
//! assert_eq!(inv.second_order, Exactness::Exact); // consistent solid-element mass
//! ```
//!
//! With the node positions p_k (relative to the reference point), the rigid translation
//! fields S_t (N × 3) and rotation fields S_r (column a: e_a × p at every node), the
//! projection Φ (N × n_q), the consistent mass M and stiffness K:
//!
//! | invariant | formula |
//! |---|---|
//! | m | tr(S_tᵀ M S_t)/3 |
//! | m·c | from the skew matrix S_tᵀ M S_r |
//! | J₀ (about the reference point) | S_rᵀ M S_r |
//! | C_t, C_r (n_q × 3) | Φᵀ M S_t, Φᵀ M S_r |
//! | M_e, K_e | Φᵀ M Φ, Φᵀ K Φ |
//! | K_r,a (n_q × n_q) | Φᵀ G (e_a × Φ) |
//! | C4_j (3 × 3) | C4_j(a, b) = −S_r,aᵀ G (e_b × φ_j) |
//! | K_ω,ab | Φᵀ G ẽ_a ẽ_b Φ, and K_ω0 = Φᵀ G ẽ_a ẽ_b p |
//!
//! The second-order ones (K_r, C4, K_ω) use G: the consistent M itself when that is
//! *exact* — every integral ∫ρ f·g dV of two interpolated vector fields is fᵀMg when M
//! acts on the three directions alike (M = m ⊗ I₃, which holds for isoparametric solid
//! elements and is tested: M must commute with e_a × · for a = 1, 2, 3), and the node
//! rotation e_a × u of an interpolated field is again interpolated. Models with rotational
//! DOF (shells, beams) or direction-coupled masses fall back to *lumped* point masses
//! (row sums of M averaged over each node's three directions), and say so.

use std::collections::HashMap;

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
use femor_io::model::FeModel;

use crate::MorError;

/// How the second-order invariants were formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Exactness {
    /// from the consistent mass matrix (exact for the FE discretization)
    Exact,
    /// from lumped nodal point masses (an approximation)
    Lumped,
}

/// Pairs (a, b) of the six centrifugal columns, in the order xx, yy, zz, xy, yz, zx
/// (Schwertassek & Wallrapp eq. 5.271; `b = a + 1` cyclically for the mixed ones).
pub const OMEGA_PAIRS: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0)];

/// The body integrals of one reduced body (replicated on every rank).
#[derive(Clone, Debug)]
pub struct MassInvariants {
    /// reference point the positions are measured from (body reference frame origin)
    pub reference: [f64; 3],
    /// total mass m
    pub mass: f64,
    /// largest relative difference of the three translational masses (0 for a solid
    /// without removed DOF; a clamped model loses mass in the constrained directions)
    pub mass_spread: f64,
    /// first moment m·c
    pub first_moment: [f64; 3],
    /// inertia tensor about the reference point
    pub inertia: [[f64; 3]; 3],
    /// C_t = Φᵀ M S_t (n_q × 3)
    pub ct: Mat<f64>,
    /// C_r = Φᵀ M S_r (n_q × 3)
    pub cr: Mat<f64>,
    /// M_e = Φᵀ M Φ
    pub me: Mat<f64>,
    /// K_e = Φᵀ K Φ
    pub ke: Mat<f64>,
    /// K_r,a(i, j) = ∫ φ_i · (e_a × φ_j) dm, a = x, y, z (skew-symmetric)
    pub kr: [Mat<f64>; 3],
    /// C4_j(a, b) = −∫ (e_a × p) · (e_b × φ_j) dm, one 3 × 3 per mode
    pub c4: Vec<[[f64; 3]; 3]>,
    /// K_ω,i = Φᵀ G (ẽ_aẽ_b + ẽ_bẽ_a) Φ (halved for a = b), i over [`OMEGA_PAIRS`]
    pub kom: [Mat<f64>; 6],
    /// K_ω0(:, i) = Φᵀ G (ẽ_aẽ_b + ẽ_bẽ_a) p (halved for a = b) (n_q × 6)
    pub kom0: Mat<f64>,
    /// how K_r, C4, K_ω were formed
    pub second_order: Exactness,
}

/// The local rows' node geometry and, per row, the global indices of its node's x, y, z DOF.
struct NodeFrame {
    /// position of the row's node relative to the reference point
    pos: Vec<[f64; 3]>,
    /// 0, 1, 2 for translations, 3.. for rotations
    dir: Vec<u8>,
    /// global DOF of the same node's translations (None where the model has none)
    partner: Vec<[Option<usize>; 3]>,
}

fn node_frame(comm: &Comm, model: &FeModel, reference: [f64; 3]) -> Result<NodeFrame, MorError> {
    let nodes = model
        .nodes
        .as_ref()
        .ok_or_else(|| MorError::Invalid("the model has no node coordinates; mass invariants and SID export need them".into()))?;
    let map = model.k.row_map();
    let start = map.start(comm.rank());
    let t = &model.dofs;
    let nloc = t.node.len();
    if nloc != map.local_len(comm.rank()) {
        return Err(MorError::Invalid(format!("the DOF table has {nloc} rows, the matrix {}", map.local_len(comm.rank()))));
    }
    let mut pos = Vec::with_capacity(nloc);
    let mut dir = Vec::with_capacity(nloc);
    for i in 0..nloc {
        let c = nodes.coord(t.node[i]).ok_or_else(|| {
            MorError::Invalid(format!("DOF {} belongs to node {}, which has no coordinates", start + i, t.node[i]))
        })?;
        pos.push([c[0] - reference[0], c[1] - reference[1], c[2] - reference[2]]);
        if t.dir[i] == 0 || t.dir[i] > 6 {
            return Err(MorError::Invalid(format!("DOF {} has direction {} (1–6 expected)", start + i, t.dir[i])));
        }
        dir.push(t.dir[i] - 1);
    }
    // translations of each node held here; nodes with fewer than three may have the
    // others on another rank (the row distribution cut through them) or nowhere
    let mut local: HashMap<u64, [Option<usize>; 3]> = HashMap::new();
    for i in 0..nloc {
        if dir[i] < 3 {
            local.entry(t.node[i]).or_default()[dir[i] as usize] = Some(start + i);
        }
    }
    let mut split: Vec<u64> = Vec::new();
    for (&node, slots) in &local {
        if slots.iter().any(|s| s.is_none()) {
            for (d, s) in slots.iter().enumerate() {
                if let Some(g) = s {
                    split.extend_from_slice(&[node, d as u64, *g as u64]);
                }
            }
        }
    }
    for part in comm.allgatherv(&split) {
        for rec in part.chunks_exact(3) {
            if let Some(slots) = local.get_mut(&rec[0]) {
                slots[rec[1] as usize] = Some(rec[2] as usize);
            }
        }
    }
    let partner = (0..nloc).map(|i| local.get(&t.node[i]).copied().unwrap_or([None; 3])).collect();
    Ok(NodeFrame { pos, dir, partner })
}

/// R_a: the matrix that maps a displacement field u to e_a × u at every node
/// (translations only; rotational rows are zero).
fn cross_operator(comm: &Comm, map: &RowMap, f: &NodeFrame, a: usize) -> Result<DistCsr, MorError> {
    let start = map.start(comm.rank());
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for i in 0..f.dir.len() {
        let d = f.dir[i] as usize;
        if d >= 3 {
            continue;
        }
        // (e_a × u)_d = ε_{d a m} u_m
        for m in 0..3 {
            let eps = levi_civita(d, a, m);
            if eps != 0.0 {
                if let Some(g) = f.partner[i][m] {
                    r.push(start + i);
                    c.push(g);
                    v.push(eps);
                }
            }
        }
    }
    Ok(DistCsr::from_triplets(comm, map.clone(), map.clone(), &r, &c, &v)?)
}

/// The matrix that replaces each translational entry by the mean over its node's translations.
fn node_mean_operator(comm: &Comm, map: &RowMap, f: &NodeFrame) -> Result<DistCsr, MorError> {
    let start = map.start(comm.rank());
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for i in 0..f.dir.len() {
        if f.dir[i] >= 3 {
            continue;
        }
        let present: Vec<usize> = f.partner[i].iter().flatten().copied().collect();
        for &g in &present {
            r.push(start + i);
            c.push(g);
            v.push(1.0 / present.len() as f64);
        }
    }
    Ok(DistCsr::from_triplets(comm, map.clone(), map.clone(), &r, &c, &v)?)
}

fn levi_civita(i: usize, j: usize, k: usize) -> f64 {
    match (i, j, k) {
        (0, 1, 2) | (1, 2, 0) | (2, 0, 1) => 1.0,
        (0, 2, 1) | (2, 1, 0) | (1, 0, 2) => -1.0,
        _ => 0.0,
    }
}

/// The inner product of the second-order integrals: the consistent M, or lumped masses.
enum Metric<'a> {
    Consistent(&'a DistCsr),
    Lumped(Vec<f64>),
}

impl Metric<'_> {
    fn apply(&self, comm: &Comm, x: &DistMultiVec) -> Result<DistMultiVec, MorError> {
        match self {
            Metric::Consistent(m) => apply(comm, m, x),
            Metric::Lumped(d) => {
                let mut y = x.clone();
                let n = d.len();
                for c in 0..y.ncols() {
                    for (yi, di) in y.col_mut(c).iter_mut().zip(d) {
                        *yi *= di;
                    }
                }
                debug_assert_eq!(n, y.local_len());
                Ok(y)
            }
        }
    }
}

fn apply(comm: &Comm, a: &DistCsr, x: &DistMultiVec) -> Result<DistMultiVec, MorError> {
    let mut y = DistMultiVec::zeros(comm, x.map().clone(), x.ncols());
    a.spmm(comm, x, &mut y)?;
    Ok(y)
}

/// Whether M acts on the three directions alike (M = m ⊗ I₃): M commutes with every
/// R_a, tested on two pseudo-random fields to round-off.
fn acts_alike(comm: &Comm, m: &DistCsr, r: &[DistCsr; 3]) -> Result<bool, MorError> {
    let x = DistMultiVec::from_fn(comm, m.row_map().clone(), 2, |i, c| {
        let h = (i as u64 ^ 0x9e37_79b9_7f4a_7c15).wrapping_mul(0xbf58_476d_1ce4_e5b9 + c as u64);
        (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    });
    let mx = apply(comm, m, &x)?;
    for ra in r {
        let a = apply(comm, m, &apply(comm, ra, &x)?)?;
        let mut b = apply(comm, ra, &mx)?;
        let scale: f64 = a.column_norms(comm).iter().chain(&b.column_norms(comm)).fold(0.0, |s, &v| s.max(v));
        b.axpy(-1.0, &a)?;
        let diff = b.column_norms(comm).iter().fold(0.0f64, |s, &v| s.max(v));
        if diff.is_nan() || diff > 1e-11 * scale {
            return Ok(false);
        }
    }
    Ok(true)
}

/// The mass invariants of the basis `phi` (N × n_q, rows distributed like the model's K)
/// about `reference`. Collective; needs node coordinates.
pub fn mass_invariants(
    comm: &Comm,
    model: &FeModel,
    phi: &DistMultiVec,
    reference: [f64; 3],
) -> Result<MassInvariants, MorError> {
    mass_invariants_with(comm, model, phi, reference, false)
}

/// [`mass_invariants`], with the second-order invariants from lumped point masses even where the
/// consistent mass would be exact (`force_lumped`), e.g. to measure what lumping costs.
pub fn mass_invariants_with(
    comm: &Comm,
    model: &FeModel,
    phi: &DistMultiVec,
    reference: [f64; 3],
    force_lumped: bool,
) -> Result<MassInvariants, MorError> {
    let map = model.k.row_map().clone();
    if phi.nrows() != model.n() || phi.local_len() != map.local_len(comm.rank()) {
        return Err(MorError::Invalid(format!(
            "the basis has {} rows ({} here), the model {} DOF ({} here)",
            phi.nrows(),
            phi.local_len(),
            model.n(),
            map.local_len(comm.rank())
        )));
    }
    let nq = phi.ncols();
    let frame = node_frame(comm, model, reference)?;
    let nloc = frame.dir.len();
    // rigid fields: S_t, S_r and the positions p (translational rows)
    let mut st = DistMultiVec::zeros(comm, map.clone(), 3);
    let mut sr = DistMultiVec::zeros(comm, map.clone(), 3);
    for i in 0..nloc {
        let d = frame.dir[i] as usize;
        let p = frame.pos[i];
        for a in 0..3 {
            if d < 3 {
                st.col_mut(a)[i] = (a == d) as u8 as f64;
                let e = [(a == 0) as u8 as f64, (a == 1) as u8 as f64, (a == 2) as u8 as f64];
                let cross = [e[1] * p[2] - e[2] * p[1], e[2] * p[0] - e[0] * p[2], e[0] * p[1] - e[1] * p[0]];
                sr.col_mut(a)[i] = cross[d];
            } else {
                sr.col_mut(a)[i] = (d - 3 == a) as u8 as f64;
            }
        }
    }
    let m = &model.m;
    let m_st = apply(comm, m, &st)?;
    let m_sr = apply(comm, m, &sr)?;
    let m_phi = apply(comm, m, &phi.clone())?;
    let tt = DistMultiVec::gram(comm, &st, &m_st)?;
    let tr = DistMultiVec::gram(comm, &st, &m_sr)?;
    let rr = DistMultiVec::gram(comm, &sr, &m_sr)?;
    let masses = [tt[(0, 0)], tt[(1, 1)], tt[(2, 2)]];
    let mass = (masses[0] + masses[1] + masses[2]) / 3.0;
    let mass_spread = masses.iter().map(|&x| (x - mass).abs()).fold(0.0, f64::max) / mass.abs().max(f64::MIN_POSITIVE);
    // S_tᵀ M S_r = (m c)~ᵀ: (d, a) entry ε_{d a k} (m c)_k
    let first_moment = [0.5 * (tr[(1, 2)] - tr[(2, 1)]), 0.5 * (tr[(2, 0)] - tr[(0, 2)]), 0.5 * (tr[(0, 1)] - tr[(1, 0)])];
    let inertia = std::array::from_fn(|a| std::array::from_fn(|b| 0.5 * (rr[(a, b)] + rr[(b, a)])));
    let ct = DistMultiVec::gram(comm, &m_phi, &st)?;
    let cr = DistMultiVec::gram(comm, &m_phi, &sr)?;
    let me = DistMultiVec::gram(comm, &m_phi, phi)?;
    let k_phi = apply(comm, &model.k, phi)?;
    let ke = DistMultiVec::gram(comm, phi, &k_phi)?;

    // second order
    let r: [DistCsr; 3] =
        [cross_operator(comm, &map, &frame, 0)?, cross_operator(comm, &map, &frame, 1)?, cross_operator(comm, &map, &frame, 2)?];
    let rotational = comm.allreduce(frame.dir.iter().filter(|&&d| d >= 3).count() as u64, femor_distmat::ReduceOp::Sum);
    let exact = !force_lumped && rotational == 0 && acts_alike(comm, m, &r)?;
    let metric = if exact {
        Metric::Consistent(m)
    } else {
        // lumped point masses: the same-direction row sums of M, averaged per node
        let mut rowsum = vec![0.0; nloc];
        for (i, s) in rowsum.iter_mut().enumerate() {
            let d = frame.dir[i] as usize;
            if d < 3 {
                *s = m_st.col(d)[i];
            }
        }
        let rs = DistMultiVec::from_local(comm, map.clone(), 1, rowsum)?;
        let mean = apply(comm, &node_mean_operator(comm, &map, &frame)?, &rs)?;
        Metric::Lumped(mean.col(0).to_vec())
    };
    let g_phi = if exact { m_phi.clone() } else { metric.apply(comm, phi)? };
    let g_sr = if exact { m_sr.clone() } else { metric.apply(comm, &sr)? };
    let w: Vec<DistMultiVec> = r.iter().map(|ra| apply(comm, ra, phi)).collect::<Result<_, _>>()?;
    let g_w: Vec<DistMultiVec> = w.iter().map(|wa| metric.apply(comm, wa)).collect::<Result<_, _>>()?;
    let kr: [Mat<f64>; 3] = [
        DistMultiVec::gram(comm, &g_phi, &w[0])?,
        DistMultiVec::gram(comm, &g_phi, &w[1])?,
        DistMultiVec::gram(comm, &g_phi, &w[2])?,
    ];
    // S_rᵀ G W_b (3 × n_q) for b = x, y, z
    let sr_gw: Vec<Mat<f64>> = g_w.iter().map(|gwb| DistMultiVec::gram(comm, &sr, gwb)).collect::<Result<_, _>>()?;
    let c4 = (0..nq).map(|j| std::array::from_fn(|a| std::array::from_fn(|b| -sr_gw[b][(a, j)]))).collect();
    // K_ω,ab = Φᵀ G R_a R_b Φ = −(R_aΦ)ᵀ G (R_bΦ), since R_aᵀ G = −G R_a when G acts on the
    // three directions alike; likewise with p in place of the second Φ (R_b p = S_r,b)
    let mut kom: [Mat<f64>; 6] = std::array::from_fn(|_| Mat::zeros(nq, nq));
    let mut kom0 = Mat::zeros(nq, 6);
    let wt_gw = |a: usize, b: usize| DistMultiVec::gram(comm, &w[a], &g_w[b]);
    let mut w_all = w[0].clone();
    w_all.append(&w[1])?;
    w_all.append(&w[2])?;
    let wt_gsr = DistMultiVec::gram(comm, &w_all, &g_sr)?;
    for (i, &(a, b)) in OMEGA_PAIRS.iter().enumerate() {
        let ab = wt_gw(a, b)?;
        kom[i] = if a == b {
            Mat::from_fn(nq, nq, |p, q| -ab[(p, q)])
        } else {
            Mat::from_fn(nq, nq, |p, q| -(ab[(p, q)] + ab[(q, p)]))
        };
        for p in 0..nq {
            kom0[(p, i)] = if a == b { -wt_gsr[(a * nq + p, a)] } else { -(wt_gsr[(a * nq + p, b)] + wt_gsr[(b * nq + p, a)]) };
        }
    }
    Ok(MassInvariants {
        reference,
        mass,
        mass_spread,
        first_moment,
        inertia,
        ct,
        cr,
        me,
        ke,
        kr,
        c4,
        kom,
        kom0,
        second_order: if exact { Exactness::Exact } else { Exactness::Lumped },
    })
}

impl MassInvariants {
    /// Number of elastic coordinates n_q.
    pub fn nq(&self) -> usize {
        self.me.nrows()
    }

    /// Centre of mass c = (m·c)/m relative to the reference point.
    pub fn centre_of_mass(&self) -> [f64; 3] {
        self.first_moment.map(|x| x / self.mass)
    }

    /// ∂J/∂q_j = −(C4_j + C4_jᵀ).
    pub fn inertia_derivative(&self, j: usize) -> [[f64; 3]; 3] {
        let c = &self.c4[j];
        std::array::from_fn(|a| std::array::from_fn(|b| -(c[a][b] + c[b][a])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};

    fn block() -> FeModel {
        generate(&Comm::single(), &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1500)).unwrap()
    }

    /// A few smooth displacement fields standing in for modes.
    fn fields(comm: &Comm, model: &FeModel) -> DistMultiVec {
        let nodes = model.nodes.as_ref().unwrap();
        let t = &model.dofs;
        DistMultiVec::from_fn(comm, model.k.row_map().clone(), 3, |i, c| {
            let p = nodes.coord(t.node[i]).unwrap();
            let d = t.dir[i] as usize - 1;
            let u = match c {
                0 => [(3.0 * p[0]).sin(), p[1] * p[2] * 40.0, p[0] * p[1]],
                1 => [p[1], -p[0] + 0.2, (2.0 * p[0]).cos() * p[2]],
                _ => [p[2] * p[2], p[0] * p[0] - p[1], 0.3],
            };
            u[d]
        })
    }

    fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    }

    /// The field x ↦ f(p, u(x)) from the nodal displacement columns `u` (one column),
    /// evaluated node by node (single rank).
    fn nodal(model: &FeModel, u: &[f64], reference: [f64; 3], f: impl Fn([f64; 3], [f64; 3]) -> [f64; 3]) -> Vec<f64> {
        let t = &model.dofs;
        let nodes = model.nodes.as_ref().unwrap();
        let mut by_node: HashMap<u64, [f64; 3]> = HashMap::new();
        for i in 0..t.node.len() {
            by_node.entry(t.node[i]).or_default()[t.dir[i] as usize - 1] = u[i];
        }
        (0..t.node.len())
            .map(|i| {
                let c = nodes.coord(t.node[i]).unwrap();
                let p = [c[0] - reference[0], c[1] - reference[1], c[2] - reference[2]];
                f(p, by_node[&t.node[i]])[t.dir[i] as usize - 1]
            })
            .collect()
    }

    fn col(comm: &Comm, model: &FeModel, v: Vec<f64>) -> DistMultiVec {
        DistMultiVec::from_local(comm, model.k.row_map().clone(), 1, v).unwrap()
    }

    fn close(a: f64, b: f64, scale: f64) -> bool {
        (a - b).abs() <= 1e-10 * scale
    }

    #[test]
    fn rigid_body_invariants_of_a_block_are_analytic() {
        let comm = Comm::single();
        let model = block();
        let (lo, hi) = model.bounding_box(&comm).unwrap();
        let d: [f64; 3] = std::array::from_fn(|k| hi[k] - lo[k]);
        let c: [f64; 3] = std::array::from_fn(|k| 0.5 * (hi[k] + lo[k]));
        let m = 7850.0 * d[0] * d[1] * d[2];
        // about the centroid
        let jc = [
            m * (d[1] * d[1] + d[2] * d[2]) / 12.0,
            m * (d[0] * d[0] + d[2] * d[2]) / 12.0,
            m * (d[0] * d[0] + d[1] * d[1]) / 12.0,
        ];
        let phi = fields(&comm, &model);
        for reference in [[0.0; 3], [0.3, -0.2, 0.1]] {
            let inv = mass_invariants(&comm, &model, &phi, reference).unwrap();
            assert_eq!(inv.second_order, Exactness::Exact);
            assert!(close(inv.mass, m, m), "mass {} vs {m}", inv.mass);
            assert!(inv.mass_spread < 1e-13);
            let r: [f64; 3] = std::array::from_fn(|k| c[k] - reference[k]);
            let com = inv.centre_of_mass();
            for k in 0..3 {
                assert!(close(com[k], r[k], 1.0), "centre {com:?} vs {r:?}");
            }
            // parallel axes: J = J_c + m(|r|² I − r rᵀ)
            let r2 = r.iter().map(|x| x * x).sum::<f64>();
            let jmax = jc[1] + m * r2;
            for a in 0..3 {
                for b in 0..3 {
                    let want = if a == b { jc[a] } else { 0.0 } + m * (if a == b { r2 } else { 0.0 } - r[a] * r[b]);
                    assert!(close(inv.inertia[a][b], want, jmax), "J[{a}][{b}] = {} vs {want}", inv.inertia[a][b]);
                }
            }
        }
    }

    #[test]
    fn second_order_invariants_match_the_fields_they_stand_for() {
        let comm = Comm::single();
        let model = block();
        let phi = fields(&comm, &model);
        let reference = [0.1, 0.02, -0.03];
        let inv = mass_invariants(&comm, &model, &phi, reference).unwrap();
        let nq = 3;
        let q = [0.7, -0.4, 1.3];
        let omega = [0.3, -0.7, 0.5];
        let w2 = [
            omega[0] * omega[0],
            omega[1] * omega[1],
            omega[2] * omega[2],
            omega[0] * omega[1],
            omega[1] * omega[2],
            omega[2] * omega[0],
        ];
        let u: Vec<f64> = (0..phi.local_len()).map(|i| (0..nq).map(|k| phi.col(k)[i] * q[k]).sum()).collect();
        let mul = |v: Vec<f64>| apply(&comm, &model.m, &col(&comm, &model, v)).unwrap();
        let e = |a: usize| std::array::from_fn::<f64, 3, _>(|k| (k == a) as u8 as f64);
        // inertia tensor of the deformed body J(q) = S_r(q)ᵀ M S_r(q) is quadratic in q
        let sr_of = |sign: f64| -> Vec<DistMultiVec> {
            (0..3)
                .map(|a| {
                    let f = nodal(&model, &u, reference, |p, d| cross(e(a), std::array::from_fn(|k| p[k] + sign * d[k])));
                    col(&comm, &model, f)
                })
                .collect()
        };
        let (sp, sm) = (sr_of(1.0), sr_of(-1.0));
        let mut scale = 0.0f64;
        for a in 0..3 {
            for b in 0..3 {
                let jp = DistMultiVec::gram(&comm, &sp[a], &mul(sp[b].col(0).to_vec())).unwrap()[(0, 0)];
                let jm = DistMultiVec::gram(&comm, &sm[a], &mul(sm[b].col(0).to_vec())).unwrap()[(0, 0)];
                let lin: f64 = (0..nq).map(|k| inv.inertia_derivative(k)[a][b] * q[k]).sum();
                scale = scale.max(jp.abs());
                assert!((0.5 * (jp - jm) - lin).abs() <= 1e-10 * jp.abs().max(1.0), "J1[{a}][{b}]: {} vs {lin}", 0.5 * (jp - jm));
                // C_r(q) = Φᵀ M S_r(q) is linear: C_r0 + Σ_k q_k K_r,a(:, k)
                let crq = DistMultiVec::gram(&comm, &phi, &mul(sp[a].col(0).to_vec())).unwrap();
                for i in 0..nq {
                    let want = inv.cr[(i, a)] + (0..nq).map(|k| inv.kr[a][(i, k)] * q[k]).sum::<f64>();
                    assert!((crq[(i, 0)] - want).abs() <= 1e-10 * crq[(i, 0)].abs().max(1.0));
                }
            }
        }
        assert!(scale > 0.0);
        // centrifugal forces Φᵀ M (ω × (ω × (p + Φq))) = K_ω0 ω² + Σ_i K_ω,i q ω²_i
        let cf = nodal(&model, &u, reference, |p, d| cross(omega, cross(omega, std::array::from_fn(|k| p[k] + d[k]))));
        let f = DistMultiVec::gram(&comm, &phi, &mul(cf)).unwrap();
        for i in 0..nq {
            let want: f64 =
                (0..6).map(|c| w2[c] * (inv.kom0[(i, c)] + (0..nq).map(|k| inv.kom[c][(i, k)] * q[k]).sum::<f64>())).sum();
            assert!((f[(i, 0)] - want).abs() <= 1e-10 * f[(i, 0)].abs().max(1.0), "centrifugal {i}: {} vs {want}", f[(i, 0)]);
        }
        // Σ_k C4_k q_k = −S_r,aᵀ M (e_b × Φq): the rotational gyroscopic coupling
        let sr0 = sr_of(0.0);
        for a in 0..3 {
            for b in 0..3 {
                let ebu = nodal(&model, &u, reference, |_, d| cross(e(b), d));
                let want = -DistMultiVec::gram(&comm, &sr0[a], &mul(ebu)).unwrap()[(0, 0)];
                let got: f64 = (0..nq).map(|k| inv.c4[k][a][b] * q[k]).sum();
                assert!((got - want).abs() <= 1e-10 * want.abs().max(1.0), "C4[{a}][{b}]: {got} vs {want}");
            }
        }
    }

    #[test]
    fn lumped_path_equals_the_exact_one_for_a_diagonal_mass() {
        let comm = Comm::single();
        let mut model = block();
        // replace M by its row sums: diagonal, acting on the three directions alike
        let ones = DistMultiVec::from_fn(&comm, model.m.row_map().clone(), 1, |_, _| 1.0);
        let d = apply(&comm, &model.m, &ones).unwrap();
        let n = model.n();
        let rows: Vec<usize> = (0..n).collect();
        model.m =
            DistCsr::from_triplets(&comm, model.m.row_map().clone(), model.m.row_map().clone(), &rows, &rows, d.col(0)).unwrap();
        let phi = fields(&comm, &model);
        let exact = mass_invariants_with(&comm, &model, &phi, [0.2, 0.0, 0.0], false).unwrap();
        let lumped = mass_invariants_with(&comm, &model, &phi, [0.2, 0.0, 0.0], true).unwrap();
        assert_eq!((exact.second_order, lumped.second_order), (Exactness::Exact, Exactness::Lumped));
        let same = |a: &Mat<f64>, b: &Mat<f64>| {
            let s =
                (0..a.nrows()).flat_map(|i| (0..a.ncols()).map(move |j| (i, j))).fold(0.0f64, |s, (i, j)| s.max(a[(i, j)].abs()));
            (0..a.nrows()).all(|i| (0..a.ncols()).all(|j| (a[(i, j)] - b[(i, j)]).abs() <= 1e-12 * s.max(1e-300)))
        };
        for a in 0..3 {
            assert!(same(&exact.kr[a], &lumped.kr[a]));
        }
        for c in 0..6 {
            assert!(same(&exact.kom[c], &lumped.kom[c]));
        }
        assert!(same(&exact.kom0, &lumped.kom0));
        for k in 0..3 {
            for a in 0..3 {
                for b in 0..3 {
                    assert!((exact.c4[k][a][b] - lumped.c4[k][a][b]).abs() <= 1e-12 * exact.inertia[1][1]);
                }
            }
        }
    }

    #[test]
    fn a_model_without_coordinates_is_refused() {
        let comm = Comm::single();
        let mut model = block();
        let phi = fields(&comm, &model);
        model.nodes = None;
        let e = mass_invariants(&comm, &model, &phi, [0.0; 3]).unwrap_err().to_string();
        assert!(e.contains("no node coordinates"), "{e}");
    }
}
