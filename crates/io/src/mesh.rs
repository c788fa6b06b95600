//! Element connectivity and the outer surface of a mesh, for drawing a body and placing
//! markers on it. femor's numerics never need it: it is kept where the source has it
//! (CalculiX and Abaqus decks, the generator) and stored in the model file's group `mesh`.
//!
//! ```
//! use femor_io::mesh::{CellKind, Cells};
//! // one 4-node tetrahedron: its surface is its four faces
//! let cells = Cells { kind: vec![CellKind::Tet4], offsets: vec![0, 4], nodes: vec![1, 2, 3, 4] };
//! let xyz = |id: u64| Some([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]][id as usize - 1]);
//! let tris = cells.outer_surface(xyz).unwrap();
//! assert_eq!(tris.len(), 4);
//! ```
//!
//! Node order within a cell is CalculiX's (= Abaqus'): corners first, then the mid-edge
//! nodes. Layout in HDF5: group `mesh` with datasets `kind` (u8, one per cell, the codes of
//! [`CellKind`]), `offsets` (u64, cells + 1) and `nodes` (u64 node ids).

use std::collections::HashMap;

use crate::IoError;

/// The element shapes femor keeps (solids and shells; beams and springs have no surface).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CellKind {
    Tet4,
    Tet10,
    Wedge6,
    Wedge15,
    Hex8,
    Hex20,
    Tri3,
    Tri6,
    Quad4,
    Quad8,
}

const ALL: [CellKind; 10] = [
    CellKind::Tet4,
    CellKind::Tet10,
    CellKind::Wedge6,
    CellKind::Wedge15,
    CellKind::Hex8,
    CellKind::Hex20,
    CellKind::Tri3,
    CellKind::Tri6,
    CellKind::Quad4,
    CellKind::Quad8,
];

const TET_FACES: &[&[usize]] = &[&[0, 2, 1], &[0, 1, 3], &[1, 2, 3], &[2, 0, 3]];
const TET_EDGES: &[[usize; 2]] = &[[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]];
const WEDGE_FACES: &[&[usize]] = &[&[0, 2, 1], &[3, 4, 5], &[0, 1, 4, 3], &[1, 2, 5, 4], &[2, 0, 3, 5]];
const WEDGE_EDGES: &[[usize; 2]] = &[[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3], [0, 3], [1, 4], [2, 5]];
const HEX_FACES: &[&[usize]] = &[&[0, 3, 2, 1], &[4, 5, 6, 7], &[0, 1, 5, 4], &[1, 2, 6, 5], &[2, 3, 7, 6], &[3, 0, 4, 7]];
const HEX_EDGES: &[[usize; 2]] =
    &[[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]];
const TRI_FACES: &[&[usize]] = &[&[0, 1, 2]];
const TRI_EDGES: &[[usize; 2]] = &[[0, 1], [1, 2], [2, 0]];
const QUAD_FACES: &[&[usize]] = &[&[0, 1, 2, 3]];
const QUAD_EDGES: &[[usize; 2]] = &[[0, 1], [1, 2], [2, 3], [3, 0]];

impl CellKind {
    /// The code stored in the model file.
    pub fn code(self) -> u8 {
        ALL.iter().position(|&k| k == self).expect("listed") as u8 + 1
    }

    pub fn from_code(c: u8) -> Option<CellKind> {
        ALL.get((c as usize).checked_sub(1)?).copied()
    }

    /// The kind of a CalculiX/Abaqus element type (`C3D10`, `S8R`, …); None for types
    /// without a surface (beams, springs, masses) or unknown ones.
    pub fn from_deck(name: &str) -> Option<CellKind> {
        let n = name.trim().to_ascii_uppercase();
        let base: String = n.chars().take_while(|c| c.is_ascii_alphanumeric()).collect();
        Some(match base.trim_end_matches(['R', 'H', 'I', 'T', 'M']) {
            "C3D4" => CellKind::Tet4,
            "C3D10" => CellKind::Tet10,
            "C3D6" => CellKind::Wedge6,
            "C3D15" => CellKind::Wedge15,
            "C3D8" => CellKind::Hex8,
            "C3D20" => CellKind::Hex20,
            "S3" | "M3D3" | "CPS3" | "CPE3" => CellKind::Tri3,
            "S6" | "STRI65" | "M3D6" | "CPS6" | "CPE6" => CellKind::Tri6,
            "S4" | "M3D4" | "CPS4" | "CPE4" => CellKind::Quad4,
            "S8" | "M3D8" | "CPS8" | "CPE8" => CellKind::Quad8,
            _ => return None,
        })
    }

    /// Number of nodes of one cell.
    pub fn node_count(self) -> usize {
        let (c, e) = (self.corners(), self.edges().len());
        if self.quadratic() {
            c + e
        } else {
            c
        }
    }

    fn corners(self) -> usize {
        match self {
            CellKind::Tet4 | CellKind::Tet10 | CellKind::Quad4 | CellKind::Quad8 => 4,
            CellKind::Wedge6 | CellKind::Wedge15 => 6,
            CellKind::Hex8 | CellKind::Hex20 => 8,
            CellKind::Tri3 | CellKind::Tri6 => 3,
        }
    }

    fn quadratic(self) -> bool {
        matches!(self, CellKind::Tet10 | CellKind::Wedge15 | CellKind::Hex20 | CellKind::Tri6 | CellKind::Quad8)
    }

    /// Faces as corner lists, and edges (corner pairs) whose mid nodes follow the corners
    /// in this order.
    fn faces(self) -> &'static [&'static [usize]] {
        match self {
            CellKind::Tet4 | CellKind::Tet10 => TET_FACES,
            CellKind::Wedge6 | CellKind::Wedge15 => WEDGE_FACES,
            CellKind::Hex8 | CellKind::Hex20 => HEX_FACES,
            CellKind::Tri3 | CellKind::Tri6 => TRI_FACES,
            CellKind::Quad4 | CellKind::Quad8 => QUAD_FACES,
        }
    }

    fn edges(self) -> &'static [[usize; 2]] {
        match self {
            CellKind::Tet4 | CellKind::Tet10 => TET_EDGES,
            CellKind::Wedge6 | CellKind::Wedge15 => WEDGE_EDGES,
            CellKind::Hex8 | CellKind::Hex20 => HEX_EDGES,
            CellKind::Tri3 | CellKind::Tri6 => TRI_EDGES,
            CellKind::Quad4 | CellKind::Quad8 => QUAD_EDGES,
        }
    }

    fn is_shell(self) -> bool {
        matches!(self, CellKind::Tri3 | CellKind::Tri6 | CellKind::Quad4 | CellKind::Quad8)
    }
}

/// Cells of a mesh: cell c has kind `kind[c]` and nodes `nodes[offsets[c]..offsets[c+1]]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cells {
    pub kind: Vec<CellKind>,
    pub offsets: Vec<usize>,
    pub nodes: Vec<u64>,
}

/// A drawing triangle: three node ids, counter-clockwise seen from outside.
pub type Triangle = [u64; 3];

impl Cells {
    pub fn len(&self) -> usize {
        self.kind.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kind.is_empty()
    }

    /// Appends one cell; its node count must be the kind's.
    pub fn push(&mut self, kind: CellKind, nodes: &[u64]) -> Result<(), String> {
        if nodes.len() != kind.node_count() {
            return Err(format!("a {kind:?} cell has {} nodes, {} given", kind.node_count(), nodes.len()));
        }
        if self.offsets.is_empty() {
            self.offsets.push(0);
        }
        self.kind.push(kind);
        self.nodes.extend_from_slice(nodes);
        self.offsets.push(self.nodes.len());
        Ok(())
    }

    /// The cells whose nodes all pass `keep`.
    pub fn keep(&self, keep: impl Fn(u64) -> bool) -> Cells {
        let mut out = Cells::default();
        for c in 0..self.len() {
            if self.cell(c).iter().all(|&id| keep(id)) {
                out.push(self.kind[c], self.cell(c)).expect("checked cells");
            }
        }
        out
    }

    fn cell(&self, c: usize) -> &[u64] {
        &self.nodes[self.offsets[c]..self.offsets[c + 1]]
    }

    /// The outer surface as triangles: the faces of solid cells that belong to one cell
    /// only, and every shell cell; quadratic faces are split at their mid nodes. A node
    /// without coordinates is an error naming it.
    pub fn outer_surface(&self, xyz: impl Fn(u64) -> Option<[f64; 3]>) -> Result<Vec<Triangle>, String> {
        // each face keyed by its sorted corners: (cell, face index, times seen)
        let mut seen: HashMap<Vec<u64>, (usize, usize, u32)> = HashMap::new();
        let mut shells = Vec::new();
        for c in 0..self.len() {
            let kind = self.kind[c];
            if kind.is_shell() {
                shells.push(c);
                continue;
            }
            let nodes = self.cell(c);
            for (f, face) in kind.faces().iter().enumerate() {
                let mut key: Vec<u64> = face.iter().map(|&i| nodes[i]).collect();
                key.sort_unstable();
                seen.entry(key).and_modify(|e| e.2 += 1).or_insert((c, f, 1));
            }
        }
        let mut outer: Vec<(usize, usize)> = seen.into_values().filter(|e| e.2 == 1).map(|e| (e.0, e.1)).collect();
        outer.sort_unstable();
        let pos = |id: u64| xyz(id).ok_or_else(|| format!("node {id} of the mesh has no coordinates"));
        let mut tris = Vec::new();
        for (c, f) in outer {
            let nodes = self.cell(c);
            let face = self.kind[c].faces()[f];
            let start = tris.len();
            split_face(self.kind[c], nodes, face, &mut tris);
            // orient outward: against the vector from the cell's centre to the face's
            let centre = centroid(nodes.iter().map(|&i| pos(i)))?;
            let fc = centroid(face.iter().map(|&i| pos(nodes[i])))?;
            let [a, b, d] = [pos(nodes[face[0]])?, pos(nodes[face[1]])?, pos(nodes[face[face.len() - 1]])?];
            let normal = cross(sub(b, a), sub(d, a));
            if dot(normal, sub(fc, centre)) < 0.0 {
                for t in &mut tris[start..] {
                    t.swap(1, 2);
                }
            }
        }
        for c in shells {
            let nodes = self.cell(c);
            split_face(self.kind[c], nodes, self.kind[c].faces()[0], &mut tris);
        }
        Ok(tris)
    }

    /// Checks the arrays against each other: offsets ascending from 0 to the node count,
    /// each cell's node count its kind's.
    pub fn check(&self) -> Result<(), String> {
        if self.offsets.len() != self.kind.len() + 1 || self.offsets.first() != Some(&0) {
            return Err(format!("{} offsets for {} cells (cells + 1 expected, from 0)", self.offsets.len(), self.kind.len()));
        }
        if *self.offsets.last().expect("nonempty") != self.nodes.len() {
            return Err(format!("the last offset is {}, the node list has {}", self.offsets.last().unwrap(), self.nodes.len()));
        }
        for c in 0..self.len() {
            let (a, b) = (self.offsets[c], self.offsets[c + 1]);
            if b < a || b - a != self.kind[c].node_count() {
                return Err(format!("cell {c} ({:?}) has {} nodes", self.kind[c], b.wrapping_sub(a)));
            }
        }
        Ok(())
    }
}

/// The mid node of corner pair (a, b) of a quadratic cell.
fn mid(kind: CellKind, nodes: &[u64], a: usize, b: usize) -> u64 {
    let e = kind.edges().iter().position(|e| (e[0] == a && e[1] == b) || (e[0] == b && e[1] == a)).expect("face edge is an edge");
    nodes[kind.corners() + e]
}

/// Triangles of one face, in the face's corner order.
fn split_face(kind: CellKind, nodes: &[u64], face: &[usize], out: &mut Vec<Triangle>) {
    let c: Vec<u64> = face.iter().map(|&i| nodes[i]).collect();
    if !kind.quadratic() {
        out.push([c[0], c[1], c[2]]);
        if c.len() == 4 {
            out.push([c[0], c[2], c[3]]);
        }
        return;
    }
    let k = face.len();
    let m: Vec<u64> = (0..k).map(|i| mid(kind, nodes, face[i], face[(i + 1) % k])).collect();
    for i in 0..k {
        out.push([c[i], m[i], m[(i + k - 1) % k]]);
    }
    out.push([m[0], m[1], m[2]]);
    if k == 4 {
        out.push([m[0], m[2], m[3]]);
    }
}

fn centroid(points: impl Iterator<Item = Result<[f64; 3], String>>) -> Result<[f64; 3], String> {
    let (mut s, mut n) = ([0.0; 3], 0.0);
    for p in points {
        let p = p?;
        for d in 0..3 {
            s[d] += p[d];
        }
        n += 1.0;
    }
    Ok(s.map(|v| v / n))
}

/// a − b
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// a × b
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// a · b
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Writes `cells` as group `mesh` of an open model file.
pub fn write_h5(f: &hdf5::File, cells: &Cells) -> hdf5::Result<()> {
    let g = f.create_group("mesh")?;
    let kind: Vec<u8> = cells.kind.iter().map(|k| k.code()).collect();
    g.new_dataset_builder().with_data(&kind).create("kind")?;
    let off: Vec<u64> = cells.offsets.iter().map(|&o| o as u64).collect();
    g.new_dataset_builder().with_data(&off).create("offsets")?;
    g.new_dataset_builder().with_data(&cells.nodes).create("nodes")?;
    Ok(())
}

/// Reads group `mesh` of a model file; None when the file has none. A bad group is an
/// error naming the dataset.
pub fn read_h5(path: &std::path::Path) -> Result<Option<Cells>, IoError> {
    let p = path.display().to_string();
    let bad = |msg: String| IoError::Format { path: p.clone(), msg };
    let f = hdf5::File::open(path).map_err(|e| bad(e.to_string()))?;
    let Ok(g) = f.group("mesh") else { return Ok(None) };
    let read_u64 = |name: &str| -> Result<Vec<u64>, IoError> {
        g.dataset(name).and_then(|d| d.read_raw::<u64>()).map_err(|e| bad(format!("dataset mesh/{name}: {e}")))
    };
    let codes: Vec<u8> =
        g.dataset("kind").and_then(|d| d.read_raw::<u8>()).map_err(|e| bad(format!("dataset mesh/kind: {e}")))?;
    let kind = codes
        .iter()
        .enumerate()
        .map(|(c, &k)| {
            CellKind::from_code(k).ok_or_else(|| bad(format!("dataset mesh/kind: cell {c} has unknown kind code {k}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let offsets = read_u64("offsets")?.into_iter().map(|o| o as usize).collect();
    let cells = Cells { kind, offsets, nodes: read_u64("nodes")? };
    cells.check().map_err(|m| bad(format!("group mesh: {m}")))?;
    Ok(Some(cells))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_hex20() -> (Cells, HashMap<u64, [f64; 3]>) {
        let corners = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]];
        let mut xyz: HashMap<u64, [f64; 3]> = HashMap::new();
        let mut nodes = Vec::new();
        for (i, c) in corners.iter().enumerate() {
            xyz.insert(i as u64 + 1, c.map(|v| v as f64));
            nodes.push(i as u64 + 1);
        }
        for (e, [a, b]) in HEX_EDGES.iter().enumerate() {
            let (pa, pb) = (xyz[&(*a as u64 + 1)], xyz[&(*b as u64 + 1)]);
            xyz.insert(9 + e as u64, [0, 1, 2].map(|d| 0.5 * (pa[d] + pb[d])));
            nodes.push(9 + e as u64);
        }
        let mut cells = Cells::default();
        cells.push(CellKind::Hex20, &nodes).unwrap();
        (cells, xyz)
    }

    #[test]
    fn surface_of_a_brick_points_outward_and_inner_faces_vanish() {
        let (one, xyz) = unit_hex20();
        let tris = one.outer_surface(|id| xyz.get(&id).copied()).unwrap();
        assert_eq!(tris.len(), 6 * 6);
        for t in &tris {
            let [a, b, c] = t.map(|id| xyz[&id]);
            let n = cross(sub(b, a), sub(c, a));
            let centre = [0.5; 3];
            let fc = [0, 1, 2].map(|d| (a[d] + b[d] + c[d]) / 3.0);
            assert!(dot(n, sub(fc, centre)) > 0.0, "triangle {t:?} points inward");
        }
        // two tets sharing a face: 6 outer faces
        let mut two = Cells::default();
        two.push(CellKind::Tet4, &[1, 2, 3, 4]).unwrap();
        two.push(CellKind::Tet4, &[2, 3, 4, 5]).unwrap();
        let p = |id: u64| Some([[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.], [1., 1., 1.]][id as usize - 1]);
        assert_eq!(two.outer_surface(p).unwrap().len(), 6);
        assert!(two.push(CellKind::Tet10, &[1, 2, 3]).unwrap_err().contains("10 nodes"));
        let e = two.outer_surface(|id| (id < 5).then_some([0.0; 3])).unwrap_err();
        assert!(e.contains("node 5"), "{e}");
    }

    #[test]
    fn generated_mesh_round_trips_through_the_model_file() {
        use crate::generate::{generate, ElementKind, GeneratorSpec, Shape};
        let comm = femor_distmat::Comm::single();
        let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Tet10, 1500)).unwrap();
        let cells = model.mesh.clone().unwrap();
        assert!(cells.kind.iter().all(|&k| k == CellKind::Tet10));
        let p = std::env::temp_dir().join(format!("femor-mesh-{}.h5", std::process::id()));
        crate::h5store::write_model(&comm, &model, &p).unwrap();
        assert_eq!(read_h5(&p).unwrap().as_ref(), Some(&cells));
        // a closed surface: every edge of the triangles is shared by exactly two of them
        let xyz = model.all_node_coords(&comm);
        let tris = cells.outer_surface(|id| xyz.get(&id).copied()).unwrap();
        let mut edges: HashMap<(u64, u64), i32> = HashMap::new();
        for t in &tris {
            for i in 0..3 {
                let (a, b) = (t[i], t[(i + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += if a < b { 1 } else { -1 };
            }
        }
        // consistently oriented: each edge is run once each way
        assert!(edges.values().all(|&v| v == 0), "open or inconsistently oriented surface");
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn deck_names_and_codes() {
        assert_eq!(CellKind::from_deck("C3D20R"), Some(CellKind::Hex20));
        assert_eq!(CellKind::from_deck("c3d10"), Some(CellKind::Tet10));
        assert_eq!(CellKind::from_deck("S8R"), Some(CellKind::Quad8));
        assert_eq!(CellKind::from_deck("B32"), None);
        for k in ALL {
            assert_eq!(CellKind::from_code(k.code()), Some(k));
        }
        assert_eq!(CellKind::from_code(0), None);
        let (cells, _) = unit_hex20();
        assert!(cells.check().is_ok());
        let bad = Cells { offsets: vec![0, 19], ..cells };
        assert!(bad.check().unwrap_err().contains("last offset"));
    }
}
