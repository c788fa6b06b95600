//! The in-memory FE model: K, M, the DOF table, node coordinates and named DOF sets.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::generate::{generate, GeneratorSpec, Shape, ElementKind};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! assert_eq!(model.n(), model.k.nrows());
//! assert!(model.sets.contains_key("interface"));
//! ```

use std::collections::BTreeMap;

use femor_distmat::{Comm, DistCsr, DistError, DistMultiVec, ReduceOp};

/// The DOF → (node, direction) map of this rank's rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DofTable {
    /// node id of each local DOF (FE code numbering, usually 1-based)
    pub node: Vec<u64>,
    /// direction of each local DOF: 1 = x, 2 = y, 3 = z (4..6 rotations)
    pub dir: Vec<u8>,
}

/// Coordinates of the nodes this rank's DOF belong to, sorted by id.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NodeTable {
    pub ids: Vec<u64>,
    pub coords: Vec<[f64; 3]>,
}

impl NodeTable {
    /// Coordinates of node `id`, if this rank holds it.
    pub fn coord(&self, id: u64) -> Option<[f64; 3]> {
        self.ids.binary_search(&id).ok().map(|k| self.coords[k])
    }
}

/// Units of the model's quantities (SI by default).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Units {
    pub length: String,
    pub mass: String,
    pub time: String,
}

impl Default for Units {
    fn default() -> Self {
        Units { length: "m".into(), mass: "kg".into(), time: "s".into() }
    }
}

/// One input file a model was made from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SourceFile {
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
}

/// Whether `name` can name a DOF set in a model file (an HDF5 dataset of the `sets`
/// group): 1–255 bytes of printable characters without `/`, not `.` or `..`.
pub fn check_set_name(name: &str) -> Result<(), String> {
    let bad = |why: &str| Err(format!("DOF set name {name:?}: {why} (use letters, digits, '_', '-' or '.')"));
    if name.is_empty() {
        return bad("empty");
    }
    if name.len() > 255 {
        return bad("longer than 255 bytes");
    }
    if name.contains('/') {
        return bad("contains '/', which HDF5 reads as a group path");
    }
    if name == "." || name == ".." {
        return bad("a path component");
    }
    if name.chars().any(|c| c.is_control()) {
        return bad("contains a control character");
    }
    Ok(())
}

/// Where a model came from.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// e.g. "femor generate --shape bar --dofs 1000" or "CalculiX job_mat"
    pub source: String,
    pub files: Vec<SourceFile>,
    pub femor_version: String,
    /// UTC, ISO 8601
    pub created: String,
    /// What the import changed or accepted (duplicate entries summed, a matrix made
    /// exactly symmetric, massless DOF): `femor info` lists these.
    #[serde(default)]
    pub notes: Vec<String>,
}

/// What a factorization of M said about it, computed once (at import) and kept in the
/// model file, so that every eigensolve need not factor M again.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MassFacts {
    /// dim null(M): (K, M) has as many infinite eigenvalues
    pub null_dimension: usize,
    /// negative eigenvalues of M (not a mass matrix when > 0)
    pub negative_eigenvalues: usize,
    /// DOF where the factorization found null pivots (the first 100)
    pub null_pivot_dofs: Vec<usize>,
}

/// A finite-element model distributed by DOF rows.
#[derive(Clone, Debug)]
pub struct FeModel {
    pub name: String,
    /// stiffness, both triangles stored, symmetric
    pub k: DistCsr,
    /// mass, distributed like `k`
    pub m: DistCsr,
    pub dofs: DofTable,
    pub nodes: Option<NodeTable>,
    /// named DOF sets (0-based global DOF, sorted), replicated on every rank
    pub sets: BTreeMap<String, Vec<usize>>,
    pub units: Units,
    pub provenance: Provenance,
    /// M's null space and definiteness, where known (stored in the model file)
    pub mass_facts: Option<MassFacts>,
    /// named inputs B and outputs C (stored in the model file)
    pub loads: crate::loads::Loads,
    /// element connectivity, where the source has it: held on rank 0 only, written to the
    /// model file's group `mesh`, and read back on demand ([`crate::mesh::read_h5`]), not by
    /// `read_model`
    pub mesh: Option<crate::mesh::Cells>,
}

/// One 64-bit word of a fingerprint from `words` (a splitmix64-style mixing chain).
fn mix(words: &[u64]) -> u64 {
    let mut h: u64 = 0x243F_6A88_85A3_08D3;
    for &w in words {
        h = (h ^ w).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        h ^= h >> 29;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 32;
    }
    h
}

impl FeModel {
    /// A content fingerprint of the model (K, M and the DOF table), the same on any number
    /// of ranks: the sum over all entries of a hash of (matrix, row, column, value bits),
    /// summed in two 32-bit lanes. Result files record it, so that a result is never
    /// compared with another model. Collective.
    pub fn fingerprint(&self, comm: &Comm) -> String {
        let (mut lo, mut hi) = (0u64, 0u64);
        let mut add = |h: u64| {
            lo += h & 0xFFFF_FFFF;
            hi += h >> 32;
        };
        let start = self.k.row_map().start(comm.rank()) as u64;
        for (tag, a) in [(1u64, &self.k), (2, &self.m)] {
            for i in 0..a.local_nrows() {
                for (j, v) in a.row(i) {
                    add(mix(&[tag, start + i as u64, j as u64, v.to_bits()]));
                }
            }
        }
        for (i, (&node, &dir)) in self.dofs.node.iter().zip(&self.dofs.dir).enumerate() {
            add(mix(&[3, start + i as u64, node, dir as u64]));
        }
        let lo = comm.allreduce(lo, ReduceOp::Sum);
        let hi = comm.allreduce(hi, ReduceOp::Sum);
        format!("{:016x}{:016x}", mix(&[lo, self.n() as u64]), mix(&[hi, lo]))
    }

    /// A model as an import builds it: default units, no mass facts yet, no inputs or
    /// outputs.
    pub fn imported(
        name: String,
        (k, m): (DistCsr, DistCsr),
        dofs: DofTable,
        nodes: Option<NodeTable>,
        sets: BTreeMap<String, Vec<usize>>,
        provenance: Provenance,
    ) -> FeModel {
        FeModel {
            name,
            k,
            m,
            dofs,
            nodes,
            sets,
            units: Units::default(),
            provenance,
            mass_facts: None,
            loads: Default::default(),
            mesh: None,
        }
    }

    /// Number of DOF.
    pub fn n(&self) -> usize {
        self.k.nrows()
    }

    /// Total mass seen by a rigid translation in x: 1ₓᵀ M 1ₓ with 1ₓ the indicator of
    /// the x DOF (the body's mass for solid models). Collective.
    pub fn total_mass(&self, comm: &Comm) -> Result<f64, DistError> {
        let ones = self.direction_indicator(comm, 1);
        let g = DistMultiVec::gram_a(comm, &ones, &self.m, &ones)?;
        Ok(g[(0, 0)])
    }

    /// The vector with 1 at every DOF of direction `dir` and 0 elsewhere.
    pub fn direction_indicator(&self, comm: &Comm, dir: u8) -> DistMultiVec {
        let mut v = DistMultiVec::zeros(comm, self.k.row_map().clone(), 1);
        for (x, &d) in v.col_mut(0).iter_mut().zip(&self.dofs.dir) {
            *x = if d == dir { 1.0 } else { 0.0 };
        }
        v
    }

    /// The node ids of the DOF in the named set, ascending (None: no such set). Collective.
    pub fn nodes_of_set(&self, comm: &Comm, name: &str) -> Option<Vec<u64>> {
        let set = self.sets.get(name)?;
        let r = self.k.row_map().range(comm.rank());
        let mine: Vec<u64> = set.iter().filter(|g| r.contains(g)).map(|&g| self.dofs.node[g - r.start]).collect();
        let mut all: Vec<u64> = comm.allgatherv(&mine).into_iter().flatten().collect();
        all.sort_unstable();
        all.dedup();
        Some(all)
    }

    /// Every node's coordinates, on every rank (empty without coordinates). Collective.
    pub fn all_node_coords(&self, comm: &Comm) -> BTreeMap<u64, [f64; 3]> {
        let mine: Vec<f64> = self
            .nodes
            .iter()
            .flat_map(|t| t.ids.iter().zip(&t.coords).flat_map(|(&id, c)| [id as f64, c[0], c[1], c[2]]))
            .collect();
        comm.allgatherv(&mine)
            .into_iter()
            .flat_map(|p| p.chunks_exact(4).map(|r| (r[0] as u64, [r[1], r[2], r[3]])).collect::<Vec<_>>())
            .collect()
    }

    /// Bounding box (min, max) of the node coordinates, if present. Collective.
    pub fn bounding_box(&self, comm: &Comm) -> Option<([f64; 3], [f64; 3])> {
        let nodes = self.nodes.as_ref()?;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for c in &nodes.coords {
            for d in 0..3 {
                lo[d] = lo[d].min(c[d]);
                hi[d] = hi[d].max(c[d]);
            }
        }
        comm.allreduce_slice(&mut lo, ReduceOp::Min);
        comm.allreduce_slice(&mut hi, ReduceOp::Max);
        Some((lo, hi))
    }
}
