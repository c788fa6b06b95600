//! Generated 3D elasticity models on structured meshes of parametric solids.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::generate::{generate, GeneratorSpec, Shape, ElementKind};
//! let comm = Comm::single();
//! let spec = GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, 3000);
//! let model = generate(&comm, &spec).unwrap();
//! assert!(model.n() > 1500 && model.n() < 6000);
//! ```
//!
//! A solid is a set of occupied cells of a background grid of bricks: a bar, a plate, or
//! a crankshaft-like assembly of journals, crank pins and webs (cells whose centre lies in
//! one of the parts). Each cell is one 20-node brick or six 10-node tetrahedra (Kuhn
//! subdivision along the main diagonal, conforming between neighbours). Nodes live on the
//! half-step grid (corners and edge midpoints). All cells of a grid have the same size,
//! so element matrices are computed once per element type and material and assembly is
//! index arithmetic; each rank assembles only its own rows (the node numbering, O(nodes)
//! integers, is built on every rank).

pub mod elements;

use std::collections::BTreeMap;

use femor_distmat::{Comm, DistCsr, RowMap};
use rayon::prelude::*;

pub use elements::Material;
use elements::{hex20_matrices, tet10_matrices, HEX20_NODES, TET10_EDGES};

use crate::model::{DofTable, FeModel, NodeTable, Provenance, Units};
use crate::IoError;

/// The parametric solids.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// 1 m × 0.1 m × 0.1 m bar along x (slenderness set by [`GeneratorSpec::aspect`]).
    Bar,
    /// 1 m × 0.5 m × 0.01 m plate.
    Plate,
    /// A 4-throw crankshaft of journals, pins and webs along x (≈ 0.39 m long).
    Crankshaft,
}

/// Element types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ElementKind {
    Hex20,
    Tet10,
}

impl std::str::FromStr for Shape {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bar" => Ok(Shape::Bar),
            "plate" => Ok(Shape::Plate),
            "crankshaft" => Ok(Shape::Crankshaft),
            _ => Err(format!("unknown shape {s:?} (bar, plate, crankshaft)")),
        }
    }
}

impl std::str::FromStr for ElementKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "hex20" => Ok(ElementKind::Hex20),
            "tet10" => Ok(ElementKind::Tet10),
            _ => Err(format!("unknown element {s:?} (hex20, tet10)")),
        }
    }
}

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratorSpec {
    pub shape: Shape,
    pub element: ElementKind,
    /// wanted number of DOF; the mesh resolution closest to it is used
    pub target_dofs: usize,
    pub material: Material,
    /// bar only: length / width (default 10)
    pub aspect: f64,
    /// optional second material for cells with x > half the length (stiffness contrast)
    pub second_material: Option<Material>,
    /// stretch of the geometry per direction (elements become aspect-ratio boxes; default 1, 1, 1)
    pub scale: [f64; 3],
}

impl GeneratorSpec {
    /// Steel (E = 210 GPa, ν = 0.3, ρ = 7850 kg/m³).
    pub fn new(shape: Shape, element: ElementKind, target_dofs: usize) -> GeneratorSpec {
        GeneratorSpec {
            shape,
            element,
            target_dofs,
            material: Material { e: 210e9, nu: 0.3, rho: 7850.0 },
            aspect: 10.0,
            second_material: None,
            scale: [1.0; 3],
        }
    }
}

/// A background grid and which of its cells are solid.
struct Grid {
    n: [usize; 3],
    h: [f64; 3],
    origin: [f64; 3],
    occupied: Vec<bool>,
}

impl Grid {
    fn cell(&self, i: usize, j: usize, k: usize) -> usize {
        (i * self.n[1] + j) * self.n[2] + k
    }
    fn half_dims(&self) -> [usize; 3] {
        [2 * self.n[0] + 1, 2 * self.n[1] + 1, 2 * self.n[2] + 1]
    }
    fn half_index(&self, p: [usize; 3]) -> usize {
        let d = self.half_dims();
        (p[0] * d[1] + p[1]) * d[2] + p[2]
    }
    fn half_coord(&self, p: [usize; 3]) -> [f64; 3] {
        std::array::from_fn(|d| self.origin[d] + 0.5 * self.h[d] * p[d] as f64)
    }
}

/// Geometry of the crankshaft, in metres.
mod crank {
    pub const RJ: f64 = 0.03; // main journal radius
    pub const RP: f64 = 0.025; // pin radius
    pub const THROW: f64 = 0.045;
    pub const WEB_HALF: f64 = 0.04; // web half-width (distance to its centre segment)
    pub const LJ: f64 = 0.03;
    pub const LP: f64 = 0.03;
    pub const LW: f64 = 0.015;
    pub const LENGTH: f64 = 5.0 * LJ + 4.0 * LP + 8.0 * LW;
    pub const ANGLES: [f64; 4] = [0.0, std::f64::consts::PI, std::f64::consts::PI, 0.0];

    /// Journal centres along x.
    pub fn journal_centres() -> Vec<f64> {
        (0..5).map(|j| j as f64 * (LJ + 2.0 * LW + LP) + LJ / 2.0).collect()
    }

    /// Is (x, y, z) inside the crankshaft?
    pub fn inside(x: f64, y: f64, z: f64) -> bool {
        let period = LJ + 2.0 * LW + LP;
        let t = (x / period).floor();
        let throw = t as usize;
        let s = x - t * period;
        let r2 = y * y + z * z;
        if s < LJ || throw >= 4 {
            return (throw < 4 || s < LJ) && x <= LENGTH && r2 <= RJ * RJ;
        }
        let a = ANGLES[throw];
        let (py, pz) = (THROW * a.cos(), THROW * a.sin());
        let s = s - LJ;
        if !(LW..LW + LP).contains(&s) {
            // web: within WEB_HALF of the segment journal centre → pin centre
            let len2 = py * py + pz * pz;
            let u = ((y * py + z * pz) / len2).clamp(0.0, 1.0);
            let (dy, dz) = (y - u * py, z - u * pz);
            return dy * dy + dz * dz <= WEB_HALF * WEB_HALF;
        }
        (y - py).powi(2) + (z - pz).powi(2) <= RP * RP
    }
}

fn build_grid(shape: Shape, aspect: f64, m: usize) -> Grid {
    match shape {
        Shape::Bar => {
            let (b, l) = (0.1, 0.1 * aspect);
            let nx = ((aspect * m as f64).round() as usize).max(1);
            Grid {
                n: [nx, m, m],
                h: [l / nx as f64, b / m as f64, b / m as f64],
                origin: [0.0, -b / 2.0, -b / 2.0],
                occupied: vec![true; nx * m * m],
            }
        }
        Shape::Plate => {
            let nz = (m / 16).max(1);
            let n = [4 * m, 2 * m, nz];
            Grid {
                n,
                h: [1.0 / n[0] as f64, 0.5 / n[1] as f64, 0.01 / nz as f64],
                origin: [0.0, 0.0, -0.005],
                occupied: vec![true; n[0] * n[1] * n[2]],
            }
        }
        Shape::Crankshaft => {
            let h = 8.0 * crank::LW / m as f64;
            let ylo = -(crank::THROW + crank::WEB_HALF);
            let zlo = -crank::WEB_HALF;
            let n =
                [(crank::LENGTH / h).round() as usize, ((-2.0 * ylo) / h).ceil() as usize, ((-2.0 * zlo) / h).ceil() as usize];
            let mut g = Grid {
                n,
                h: [crank::LENGTH / n[0] as f64, h, h],
                origin: [0.0, ylo, zlo],
                occupied: vec![false; n[0] * n[1] * n[2]],
            };
            let (hh, o) = (g.h, g.origin);
            let ny = n[1];
            let nz = n[2];
            g.occupied.par_chunks_mut(ny * nz).enumerate().for_each(|(i, slab)| {
                for j in 0..ny {
                    for k in 0..nz {
                        let c =
                            [o[0] + (i as f64 + 0.5) * hh[0], o[1] + (j as f64 + 0.5) * hh[1], o[2] + (k as f64 + 0.5) * hh[2]];
                        slab[j * nz + k] = crank::inside(c[0], c[1], c[2]);
                    }
                }
            });
            g
        }
    }
}

/// Half-grid offsets of the nodes of each element type within a cell.
fn element_node_offsets(kind: ElementKind) -> Vec<Vec<[usize; 3]>> {
    match kind {
        ElementKind::Hex20 => {
            vec![HEX20_NODES.iter().map(|c| [(c[0] + 1) as usize, (c[1] + 1) as usize, (c[2] + 1) as usize]).collect()]
        }
        ElementKind::Tet10 => {
            let perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
            perms
                .iter()
                .map(|p| {
                    // corners at doubled coordinates: v0 = 0, v_{k+1} = v_k + 2 e_{p[k]}
                    let mut v = [[0usize; 3]; 4];
                    for kk in 0..3 {
                        v[kk + 1] = v[kk];
                        v[kk + 1][p[kk]] += 2;
                    }
                    let mut nodes: Vec<[usize; 3]> = v.to_vec();
                    for [a, b] in TET10_EDGES {
                        nodes.push(std::array::from_fn(|d| (v[a][d] + v[b][d]) / 2));
                    }
                    nodes
                })
                .collect()
        }
    }
}

/// Element matrices (K, M) for each element subtype of a cell of size `h`.
fn element_matrices(kind: ElementKind, h: [f64; 3], mat: &Material) -> Vec<(Vec<f64>, Vec<f64>)> {
    match kind {
        ElementKind::Hex20 => vec![hex20_matrices(h, mat)],
        ElementKind::Tet10 => element_node_offsets(kind)
            .iter()
            .map(|nodes| {
                let x: [[f64; 3]; 4] = std::array::from_fn(|a| std::array::from_fn(|d| 0.5 * h[d] * nodes[a][d] as f64));
                tet10_matrices(x, mat)
            })
            .collect(),
    }
}

/// Node numbering of a meshed grid: half-grid index → node (u32::MAX when unused).
struct Mesh {
    grid: Grid,
    offsets: Vec<Vec<[usize; 3]>>,
    node_of_half: Vec<u32>,
    half_of_node: Vec<u32>,
    cells: Vec<u32>,
}

fn mesh(grid: Grid, kind: ElementKind) -> Mesh {
    let offsets = element_node_offsets(kind);
    let hd = grid.half_dims();
    let mut used = vec![false; hd[0] * hd[1] * hd[2]];
    let mut cells = Vec::new();
    for i in 0..grid.n[0] {
        for j in 0..grid.n[1] {
            for k in 0..grid.n[2] {
                if grid.occupied[grid.cell(i, j, k)] {
                    cells.push(grid.cell(i, j, k) as u32);
                    for sub in &offsets {
                        for o in sub {
                            used[grid.half_index([2 * i + o[0], 2 * j + o[1], 2 * k + o[2]])] = true;
                        }
                    }
                }
            }
        }
    }
    let mut node_of_half = vec![u32::MAX; used.len()];
    let mut half_of_node = Vec::new();
    for (h, &u) in used.iter().enumerate() {
        if u {
            node_of_half[h] = half_of_node.len() as u32;
            half_of_node.push(h as u32);
        }
    }
    Mesh { grid, offsets, node_of_half, half_of_node, cells }
}

impl Mesh {
    fn n_nodes(&self) -> usize {
        self.half_of_node.len()
    }
    fn cell_ijk(&self, c: usize) -> [usize; 3] {
        let n = self.grid.n;
        [c / (n[1] * n[2]), (c / n[2]) % n[1], c % n[2]]
    }
    fn element_nodes(&self, cell: usize, sub: usize) -> impl Iterator<Item = usize> + '_ {
        let [i, j, k] = self.cell_ijk(cell);
        self.offsets[sub]
            .iter()
            .map(move |o| self.node_of_half[self.grid.half_index([2 * i + o[0], 2 * j + o[1], 2 * k + o[2]])] as usize)
    }
    fn coord(&self, node: usize) -> [f64; 3] {
        let h = self.half_of_node[node] as usize;
        let hd = self.grid.half_dims();
        self.grid.half_coord([h / (hd[1] * hd[2]), (h / hd[2]) % hd[1], h % hd[2]])
    }
    /// The used node nearest to `p`.
    fn nearest(&self, p: [f64; 3]) -> usize {
        (0..self.n_nodes())
            .into_par_iter()
            .map(|a| {
                let c = self.coord(a);
                ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2) + (c[2] - p[2]).powi(2), a)
            })
            .min_by(|x, y| x.partial_cmp(y).unwrap())
            .map(|e| e.1)
            .unwrap_or(0)
    }
}

/// Number of nodes a resolution `m` gives (for size targeting).
fn node_count(shape: Shape, kind: ElementKind, aspect: f64, m: usize) -> usize {
    mesh(build_grid(shape, aspect, m), kind).n_nodes()
}

/// True when the occupied cells form one face-connected body (a coarse grid can cut a
/// thin web, which would leave extra rigid-body modes).
fn connected(g: &Grid) -> bool {
    let total = g.occupied.iter().filter(|&&o| o).count();
    let Some(first) = g.occupied.iter().position(|&o| o) else { return false };
    let mut seen = vec![false; g.occupied.len()];
    let mut stack = vec![first];
    seen[first] = true;
    let mut count = 0;
    let n = g.n;
    while let Some(c) = stack.pop() {
        count += 1;
        let (i, j, k) = (c / (n[1] * n[2]), (c / n[2]) % n[1], c % n[2]);
        let mut visit = |ii: usize, jj: usize, kk: usize| {
            let d = g.cell(ii, jj, kk);
            if g.occupied[d] && !seen[d] {
                seen[d] = true;
                stack.push(d);
            }
        };
        if i > 0 {
            visit(i - 1, j, k);
        }
        if i + 1 < n[0] {
            visit(i + 1, j, k);
        }
        if j > 0 {
            visit(i, j - 1, k);
        }
        if j + 1 < n[1] {
            visit(i, j + 1, k);
        }
        if k > 0 {
            visit(i, j, k - 1);
        }
        if k + 1 < n[2] {
            visit(i, j, k + 1);
        }
    }
    count == total
}

/// The resolution whose DOF count is closest to the target (among those that mesh the
/// solid as one connected body).
fn choose_resolution(spec: &GeneratorSpec) -> usize {
    let dofs = |m: usize| 3 * node_count(spec.shape, spec.element, spec.aspect, m);
    let mut m = 1;
    while !connected(&build_grid(spec.shape, spec.aspect, m)) {
        m += 1;
    }
    let m_min = m;
    while dofs(m) < spec.target_dofs {
        m = if m < 4 { m + 1 } else { (m as f64 * 1.25).ceil() as usize };
    }
    // step back while the previous resolution is closer
    let mut best = m;
    let mut best_err = (dofs(m) as f64 - spec.target_dofs as f64).abs();
    for cand in (m.saturating_sub(m / 4 + 1)).max(m_min)..m {
        let e = (dofs(cand) as f64 - spec.target_dofs as f64).abs();
        if e < best_err {
            best = cand;
            best_err = e;
        }
    }
    best
}

/// One assembled node row: neighbour nodes with their 3×3 blocks of K and M.
type NodeRow = (Vec<usize>, Vec<[f64; 9]>, Vec<[f64; 9]>);

/// Generates the model of `spec`, each rank assembling its own rows. Collective.
pub fn generate(comm: &Comm, spec: &GeneratorSpec) -> Result<FeModel, IoError> {
    if spec.target_dofs == 0 || spec.target_dofs > 200_000_000 {
        return Err(IoError::Invalid(format!("--dofs {} is outside 1..=200000000", spec.target_dofs)));
    }
    if !(spec.material.e > 0.0 && spec.material.rho > 0.0 && spec.material.nu > -1.0 && spec.material.nu < 0.5) {
        return Err(IoError::Invalid(format!("invalid material {:?}", spec.material)));
    }
    if !spec.scale.iter().all(|&s| s > 0.0 && s.is_finite()) {
        return Err(IoError::Invalid(format!("invalid geometry scale {:?}", spec.scale)));
    }
    let m = choose_resolution(spec);
    let mut grid = build_grid(spec.shape, spec.aspect, m);
    for d in 0..3 {
        grid.h[d] *= spec.scale[d];
        grid.origin[d] *= spec.scale[d];
    }
    let ms = mesh(grid, spec.element);
    let nn = ms.n_nodes();
    let node_map = RowMap::uniform(nn, comm.size());
    let dof_map =
        RowMap::from_offsets(node_map.offsets().iter().map(|o| 3 * o).collect()).map_err(|e| IoError::Invalid(e.to_string()))?;
    let rank = comm.rank();
    let my_nodes = node_map.range(rank);
    let mats = {
        let mut v = vec![element_matrices(spec.element, ms.grid.h, &spec.material)];
        if let Some(m2) = &spec.second_material {
            v.push(element_matrices(spec.element, ms.grid.h, m2));
        }
        v
    };
    let half_x = ms.grid.origin[0] + 0.5 * ms.grid.h[0] * ms.grid.n[0] as f64;
    let material_of = |cell: usize| -> usize {
        if spec.second_material.is_some() {
            let [i, _, _] = ms.cell_ijk(cell);
            usize::from(ms.grid.origin[0] + (i as f64 + 0.5) * ms.grid.h[0] > half_x)
        } else {
            0
        }
    };
    // elements touching each local node: (cell, subtype, local node position)
    let nsub = ms.offsets.len();
    let mut touching: Vec<Vec<(u32, u8, u8)>> = vec![Vec::new(); my_nodes.len()];
    for &c in &ms.cells {
        for sub in 0..nsub {
            for (la, a) in ms.element_nodes(c as usize, sub).enumerate() {
                if my_nodes.contains(&a) {
                    touching[a - my_nodes.start].push((c, sub as u8, la as u8));
                }
            }
        }
    }
    let nloc = my_nodes.len();
    // assemble node rows in parallel: for node a, Σ over its elements of 3×3 blocks
    let rows: Vec<NodeRow> = (0..nloc)
        .into_par_iter()
        .map(|la_node| {
            let mut entries: Vec<(usize, [f64; 9], [f64; 9])> = Vec::new();
            for &(c, sub, la) in &touching[la_node] {
                let (ke, me) = &mats[material_of(c as usize)][sub as usize];
                let nd = ke.len().isqrt();
                for (lb, b) in ms.element_nodes(c as usize, sub as usize).enumerate() {
                    let mut kb = [0.0; 9];
                    let mut mb = [0.0; 9];
                    for i in 0..3 {
                        for j in 0..3 {
                            kb[3 * i + j] = ke[(3 * la as usize + i) * nd + 3 * lb + j];
                            mb[3 * i + j] = me[(3 * la as usize + i) * nd + 3 * lb + j];
                        }
                    }
                    entries.push((b, kb, mb));
                }
            }
            // stable: duplicates are summed in element order, the same for (a, b) and (b, a)
            entries.sort_by_key(|e| e.0);
            let mut cols = Vec::new();
            let mut kbs: Vec<[f64; 9]> = Vec::new();
            let mut mbs: Vec<[f64; 9]> = Vec::new();
            for (b, kb, mb) in entries {
                if cols.last() == Some(&b) {
                    let (kl, ml) = (kbs.last_mut().unwrap(), mbs.last_mut().unwrap());
                    for t in 0..9 {
                        kl[t] += kb[t];
                        ml[t] += mb[t];
                    }
                } else {
                    cols.push(b);
                    kbs.push(kb);
                    mbs.push(mb);
                }
            }
            (cols, kbs, mbs)
        })
        .collect();
    let mut indptr = vec![0usize];
    let total: usize = rows.iter().map(|r| 9 * r.0.len()).sum();
    let (mut gcols, mut kv, mut mv) = (Vec::with_capacity(total), Vec::with_capacity(total), Vec::with_capacity(total));
    for (cols, kbs, mbs) in &rows {
        for i in 0..3 {
            for (q, &b) in cols.iter().enumerate() {
                for j in 0..3 {
                    gcols.push(3 * b + j);
                    kv.push(kbs[q][3 * i + j]);
                    mv.push(mbs[q][3 * i + j]);
                }
            }
            indptr.push(gcols.len());
        }
    }
    drop(rows);
    let k =
        DistCsr::from_local_rows(comm, dof_map.clone(), dof_map.clone(), indptr.clone(), gcols.clone(), kv)?.with_symmetric(true);
    let mm = DistCsr::from_local_rows(comm, dof_map.clone(), dof_map, indptr, gcols, mv)?.with_symmetric(true);
    let dofs = DofTable {
        node: my_nodes.clone().flat_map(|a| [a as u64 + 1; 3]).collect(),
        dir: my_nodes.clone().flat_map(|_| [1u8, 2, 3]).collect(),
    };
    let nodes = NodeTable {
        ids: my_nodes.clone().map(|a| a as u64 + 1).collect(),
        coords: my_nodes.clone().map(|a| ms.coord(a)).collect(),
    };
    let sets = named_sets(spec.shape, &ms);
    let name = format!("{:?}-{:?}-{}", spec.shape, spec.element, 3 * nn).to_lowercase();
    Ok(FeModel {
        name,
        k,
        m: mm,
        dofs,
        nodes: Some(nodes),
        sets,
        units: Units::default(),
        provenance: Provenance {
            source: format!(
                "femor generate --shape {:?} --element {:?} --dofs {} (resolution {m}, E = {}, nu = {}, rho = {})",
                spec.shape, spec.element, spec.target_dofs, spec.material.e, spec.material.nu, spec.material.rho
            )
            .to_lowercase(),
            files: vec![],
            femor_version: env!("CARGO_PKG_VERSION").into(),
            created: crate::utc_now(),
            notes: vec![],
        },
        mass_facts: None,
        loads: Default::default(),
        mesh: comm.is_root().then(|| cells_of(&ms, spec.element)),
    })
}

/// The mesh's elements with node ids (node index + 1), in CalculiX's node order.
fn cells_of(ms: &Mesh, element: ElementKind) -> crate::mesh::Cells {
    let kind = match element {
        ElementKind::Hex20 => crate::mesh::CellKind::Hex20,
        ElementKind::Tet10 => crate::mesh::CellKind::Tet10,
    };
    let mut cells = crate::mesh::Cells::default();
    for &c in &ms.cells {
        for sub in 0..ms.offsets.len() {
            let ids: Vec<u64> = ms.element_nodes(c as usize, sub).map(|a| a as u64 + 1).collect();
            cells.push(kind, &ids).expect("generator cells have their kind's node count");
        }
    }
    cells
}

/// The `interface` (8 nodes × 3 DOF) and `clamped` (both end faces) DOF sets.
fn named_sets(shape: Shape, ms: &Mesh) -> BTreeMap<String, Vec<usize>> {
    let g = &ms.grid;
    let xmax = g.origin[0] + g.h[0] * g.n[0] as f64;
    let mut points: Vec<[f64; 3]> = Vec::new();
    match shape {
        Shape::Bar | Shape::Plate => {
            let ymid = g.origin[1] + 0.5 * g.h[1] * g.n[1] as f64;
            let zmid = g.origin[2] + 0.5 * g.h[2] * g.n[2] as f64;
            let (dy, dz) = (0.25 * g.h[1] * g.n[1] as f64, 0.25 * g.h[2] * g.n[2] as f64);
            for x in [0.0, xmax] {
                for (sy, sz) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    points.push([x, ymid + sy * dy, zmid + sz * dz]);
                }
            }
        }
        Shape::Crankshaft => {
            let xs = crank::journal_centres();
            for x in [xs[0], xs[4]] {
                for a in 0..4 {
                    let t = a as f64 * std::f64::consts::FRAC_PI_2;
                    points.push([x, crank::RJ * t.cos(), crank::RJ * t.sin()]);
                }
            }
        }
    }
    let mut iface: Vec<usize> = points.iter().map(|&p| ms.nearest(p)).collect();
    iface.sort_unstable();
    iface.dedup();
    let iface_dofs = iface.iter().flat_map(|&a| [3 * a, 3 * a + 1, 3 * a + 2]).collect();
    let tol = 1e-9 * xmax;
    let clamped: Vec<usize> = (0..ms.n_nodes())
        .filter(|&a| {
            let x = ms.coord(a)[0];
            x.abs() <= tol || (x - xmax).abs() <= tol
        })
        .flat_map(|a| [3 * a, 3 * a + 1, 3 * a + 2])
        .collect();
    BTreeMap::from([("interface".to_string(), iface_dofs), ("clamped".to_string(), clamped)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use femor_distmat::DistMultiVec;

    #[test]
    fn sizes_hit_the_target() {
        let comm = Comm::single();
        for shape in [Shape::Bar, Shape::Plate, Shape::Crankshaft] {
            for kind in [ElementKind::Hex20, ElementKind::Tet10] {
                let model = generate(&comm, &GeneratorSpec::new(shape, kind, 4000)).unwrap();
                let n = model.n() as f64;
                assert!(n > 2000.0 && n < 8000.0 || shape == Shape::Crankshaft && n < 20000.0, "{shape:?} {kind:?}: {n} DOF");
                assert_eq!(model.sets["interface"].len(), 24);
                assert!(!model.sets["clamped"].is_empty());
                assert_eq!(model.k.symmetry_error(&comm).unwrap(), 0.0);
            }
        }
    }

    #[test]
    fn mass_sums_to_rho_volume_and_rigid_modes_have_no_energy() {
        let comm = Comm::single();
        for kind in [ElementKind::Hex20, ElementKind::Tet10] {
            let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, kind, 3000)).unwrap();
            let mass = model.total_mass(&comm).unwrap();
            let exact = 7850.0 * 1.0 * 0.1 * 0.1;
            assert!((mass - exact).abs() < 1e-10 * exact, "{kind:?}: mass {mass} vs {exact}");
            let nodes = model.nodes.as_ref().unwrap();
            let x = |g: usize| nodes.coords[g / 3];
            // six rigid-body fields: translations and rotations about the axes
            let fields: Vec<Box<dyn Fn(usize, usize) -> f64>> = vec![
                Box::new(|g, _| if g % 3 == 0 { 1.0 } else { 0.0 }),
                Box::new(|g, _| if g % 3 == 1 { 1.0 } else { 0.0 }),
                Box::new(|g, _| if g % 3 == 2 { 1.0 } else { 0.0 }),
                Box::new(move |g, _| match g % 3 {
                    1 => -x(g)[2],
                    2 => x(g)[1],
                    _ => 0.0,
                }),
                Box::new(move |g, _| match g % 3 {
                    0 => x(g)[2],
                    2 => -x(g)[0],
                    _ => 0.0,
                }),
                Box::new(move |g, _| match g % 3 {
                    0 => -x(g)[1],
                    1 => x(g)[0],
                    _ => 0.0,
                }),
            ];
            let kmax = model.k.max_abs(&comm);
            for f in &fields {
                let v = DistMultiVec::from_fn(&comm, model.k.row_map().clone(), 1, f);
                let mut y = DistMultiVec::zeros(&comm, model.k.row_map().clone(), 1);
                model.k.spmm(&comm, &v, &mut y).unwrap();
                let r = y.column_norms(&comm)[0];
                assert!(r <= 1e-9 * kmax * v.column_norms(&comm)[0], "{kind:?}: rigid-body energy {r}");
            }
        }
    }

    #[test]
    fn patch_test_linear_field_has_no_interior_forces() {
        let comm = Comm::single();
        for (shape, size) in [(Shape::Crankshaft, 20000), (Shape::Bar, 5000)] {
            for kind in [ElementKind::Hex20, ElementKind::Tet10] {
                let model = generate(&comm, &GeneratorSpec::new(shape, kind, size)).unwrap();
                let nodes = model.nodes.as_ref().unwrap();
                // u = A x with a general strain field; interior nodes carry no force
                let a = [[1e-3, 2e-4, -3e-4], [5e-4, -1e-3, 7e-4], [-2e-4, 4e-4, 6e-4]];
                let v = DistMultiVec::from_fn(&comm, model.k.row_map().clone(), 1, |g, _| {
                    let x = nodes.coords[g / 3];
                    (0..3).map(|j| a[g % 3][j] * x[j]).sum()
                });
                let mut f = DistMultiVec::zeros(&comm, model.k.row_map().clone(), 1);
                model.k.spmm(&comm, &v, &mut f).unwrap();
                // a node is interior when every neighbour of its DOF row is in every direction:
                // use the boundary-free test: the force resultant of the whole body is zero
                // and forces at nodes whose row pattern is that of a full interior star vanish
                let fmax = f.col(0).iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let full = (0..model.k.local_nrows()).map(|i| model.k.indptr()[i + 1] - model.k.indptr()[i]).max().unwrap();
                for i in 0..model.k.local_nrows() {
                    if model.k.indptr()[i + 1] - model.k.indptr()[i] == full {
                        assert!(
                            f.col(0)[i].abs() <= 1e-9 * fmax,
                            "{shape:?} {kind:?}: interior force {} at DOF {i}",
                            f.col(0)[i]
                        );
                    }
                }
                let sum: f64 = f.col(0).iter().step_by(3).sum();
                assert!(sum.abs() <= 1e-9 * fmax * model.n() as f64);
            }
        }
    }
}
