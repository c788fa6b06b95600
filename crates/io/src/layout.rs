//! What the reduced coordinates of a result are, and the DOF they refer to: the parts of a
//! result file that let a reader rebuild the body from the file alone.
//!
//! ```
//! use femor_io::layout::{Coordinate, CoordinateKind};
//! let c = [Coordinate::interface(12, 5, 1), Coordinate::mode(CoordinateKind::Mode, 315.2)];
//! assert_eq!(c[0].kind.name(), "interface-dof");
//! assert_eq!(c[1].frequency_hz, Some(315.2));
//! ```
//!
//! Layout in HDF5: group `coordinates` with one entry per reduced coordinate — `kind` (u8
//! codes; attribute `kinds` names them, comma separated), `dof` (i64, the model DOF a
//! constraint mode belongs to, −1 otherwise), `node` (u64, 0 otherwise), `direction` (u8,
//! 0 otherwise) and `frequency_hz` (NaN where the coordinate is not a mode). With V, the
//! groups `dofs` (`node`, `direction` for all N DOF) and `nodes` (`id`, `coords`) as in the
//! model file.

use std::collections::BTreeMap;

use femor_distmat::Comm;

use crate::FeModel;

/// The kinds of reduced coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoordinateKind {
    /// a constraint mode: unit displacement of one interface DOF (Craig–Bampton)
    InterfaceDof,
    /// a rigid-body mode of the full model
    RigidMode,
    /// an eigenmode (of the full model, or fixed-interface for Craig–Bampton)
    Mode,
    /// a static correction column
    StaticCorrection,
    /// a Krylov (moment-matching) column
    Krylov,
    /// a combination of the others (an orthonormalized basis; see the method's transformation)
    Mixed,
}

const KINDS: [CoordinateKind; 6] = [
    CoordinateKind::InterfaceDof,
    CoordinateKind::RigidMode,
    CoordinateKind::Mode,
    CoordinateKind::StaticCorrection,
    CoordinateKind::Krylov,
    CoordinateKind::Mixed,
];

impl CoordinateKind {
    pub fn name(self) -> &'static str {
        match self {
            CoordinateKind::InterfaceDof => "interface-dof",
            CoordinateKind::RigidMode => "rigid-mode",
            CoordinateKind::Mode => "mode",
            CoordinateKind::StaticCorrection => "static-correction",
            CoordinateKind::Krylov => "krylov",
            CoordinateKind::Mixed => "mixed",
        }
    }

    fn code(self) -> u8 {
        KINDS.iter().position(|&k| k == self).expect("listed") as u8
    }
}

/// One reduced coordinate.
#[derive(Clone, Debug, PartialEq)]
pub struct Coordinate {
    pub kind: CoordinateKind,
    /// the model DOF of a constraint mode
    pub dof: Option<u64>,
    pub node: Option<u64>,
    pub direction: Option<u8>,
    pub frequency_hz: Option<f64>,
}

impl Coordinate {
    pub fn interface(dof: u64, node: u64, direction: u8) -> Coordinate {
        Coordinate {
            kind: CoordinateKind::InterfaceDof,
            dof: Some(dof),
            node: Some(node),
            direction: Some(direction),
            frequency_hz: None,
        }
    }

    pub fn mode(kind: CoordinateKind, frequency_hz: f64) -> Coordinate {
        Coordinate { kind, dof: None, node: None, direction: None, frequency_hz: Some(frequency_hz) }
    }

    pub fn plain(kind: CoordinateKind) -> Coordinate {
        Coordinate { kind, dof: None, node: None, direction: None, frequency_hz: None }
    }
}

/// The coordinates as a JSON list of objects (`kind`, and `dof`, `node`, `direction`,
/// `frequency_hz` where they apply), for export files' attributes.
pub fn to_json(coords: &[Coordinate]) -> serde_json::Value {
    serde_json::Value::Array(
        coords
            .iter()
            .map(|c| {
                let mut o = serde_json::Map::new();
                o.insert("kind".into(), c.kind.name().into());
                if let (Some(d), Some(n), Some(r)) = (c.dof, c.node, c.direction) {
                    o.insert("dof".into(), d.into());
                    o.insert("node".into(), n.into());
                    o.insert("direction".into(), r.into());
                }
                if let Some(f) = c.frequency_hz {
                    o.insert("frequency_hz".into(), f.into());
                }
                serde_json::Value::Object(o)
            })
            .collect(),
    )
}

/// The interface coordinates of DOF set `name` of `model`: one per DOF, ascending (the
/// order of Craig–Bampton's constraint modes). Collective.
pub fn interface_coordinates(comm: &Comm, model: &FeModel, name: &str) -> Vec<Coordinate> {
    let Some(set) = model.sets.get(name) else { return vec![] };
    let r = model.k.row_map().range(comm.rank());
    let mine: Vec<u64> = set
        .iter()
        .filter(|g| r.contains(g))
        .flat_map(|&g| [g as u64, model.dofs.node[g - r.start], model.dofs.dir[g - r.start] as u64])
        .collect();
    let mut all: Vec<[u64; 3]> = comm
        .allgatherv(&mine)
        .into_iter()
        .flat_map(|p| p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>())
        .collect();
    all.sort_unstable();
    all.into_iter().map(|[g, n, d]| Coordinate::interface(g, n, d as u8)).collect()
}

pub(crate) fn write_h5(f: &hdf5::File, coords: &[Coordinate]) -> hdf5::Result<()> {
    let g = f.create_group("coordinates")?;
    let kind: Vec<u8> = coords.iter().map(|c| c.kind.code()).collect();
    let ds = g.new_dataset_builder().with_data(&kind).create("kind")?;
    let names: Vec<&str> = KINDS.iter().map(|k| k.name()).collect();
    let s: hdf5::types::VarLenUnicode =
        names.join(",").parse().map_err(|e: hdf5::types::StringError| hdf5::Error::from(e.to_string().as_str()))?;
    ds.new_attr::<hdf5::types::VarLenUnicode>().create("kinds")?.write_scalar(&s)?;
    let dof: Vec<i64> = coords.iter().map(|c| c.dof.map_or(-1, |d| d as i64)).collect();
    g.new_dataset_builder().with_data(&dof).create("dof")?;
    let node: Vec<u64> = coords.iter().map(|c| c.node.unwrap_or(0)).collect();
    g.new_dataset_builder().with_data(&node).create("node")?;
    let dir: Vec<u8> = coords.iter().map(|c| c.direction.unwrap_or(0)).collect();
    g.new_dataset_builder().with_data(&dir).create("direction")?;
    let f_hz: Vec<f64> = coords.iter().map(|c| c.frequency_hz.unwrap_or(f64::NAN)).collect();
    g.new_dataset_builder().with_data(&f_hz).create("frequency_hz")?;
    Ok(())
}

/// The group `coordinates`, empty when the file has none (written before femor recorded it).
pub(crate) fn read_h5(f: &hdf5::File) -> hdf5::Result<Vec<Coordinate>> {
    let Ok(g) = f.group("coordinates") else { return Ok(vec![]) };
    let kind: Vec<u8> = g.dataset("kind")?.read_raw()?;
    let dof: Vec<i64> = g.dataset("dof")?.read_raw()?;
    let node: Vec<u64> = g.dataset("node")?.read_raw()?;
    let dir: Vec<u8> = g.dataset("direction")?.read_raw()?;
    let f_hz: Vec<f64> = g.dataset("frequency_hz")?.read_raw()?;
    let n = kind.len();
    if [dof.len(), node.len(), dir.len(), f_hz.len()].iter().any(|&l| l != n) {
        return Err("coordinates: the datasets differ in length".into());
    }
    (0..n)
        .map(|i| {
            let k = *KINDS
                .get(kind[i] as usize)
                .ok_or_else(|| hdf5::Error::from(format!("coordinates/kind: unknown code {}", kind[i]).as_str()))?;
            Ok(Coordinate {
                kind: k,
                dof: (dof[i] >= 0).then_some(dof[i] as u64),
                node: (node[i] > 0).then_some(node[i]),
                direction: (dir[i] > 0).then_some(dir[i]),
                frequency_hz: (!f_hz[i].is_nan()).then_some(f_hz[i]),
            })
        })
        .collect()
}

/// The model's DOF table and node coordinates gathered on rank 0 (None elsewhere). Collective.
pub(crate) type Tables = (Vec<u64>, Vec<u8>, BTreeMap<u64, [f64; 3]>);

pub(crate) fn gather_tables(comm: &Comm, model: &FeModel) -> Option<Tables> {
    let node: Vec<u64> = comm.gatherv(&model.dofs.node, 0).map(|p| p.concat()).unwrap_or_default();
    let dir: Vec<u8> = comm.gatherv(&model.dofs.dir, 0).map(|p| p.concat()).unwrap_or_default();
    let coords = model.all_node_coords(comm);
    comm.is_root().then_some((node, dir, coords))
}

pub(crate) fn write_tables(f: &hdf5::File, (node, dir, coords): &Tables) -> hdf5::Result<()> {
    let dg = f.create_group("dofs")?;
    dg.new_dataset_builder().with_data(&node[..]).create("node")?;
    dg.new_dataset_builder().with_data(&dir[..]).create("direction")?;
    if !coords.is_empty() {
        let ng = f.create_group("nodes")?;
        let ids: Vec<u64> = coords.keys().copied().collect();
        let xyz: Vec<f64> = coords.values().flatten().copied().collect();
        ng.new_dataset_builder().with_data(&ids[..]).create("id")?;
        ng.new_dataset::<f64>().shape((ids.len(), 3)).create("coords")?.write_raw(&xyz[..])?;
    }
    Ok(())
}
