//! The HDF5 model store: one file per model, written and read in parallel by rows.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! use femor_io::{h5store, generate::{generate, GeneratorSpec, Shape, ElementKind}};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 1000)).unwrap();
//! h5store::write_model(&comm, &model, "bar.h5".as_ref()).unwrap();
//! let back = h5store::read_model(&comm, "bar.h5".as_ref()).unwrap();
//! assert_eq!(back.n(), model.n());
//! ```
//!
//! The layout is documented in `docs/hdf5-layout.md`. K and M are kept as their lower
//! triangles in CSR (`indptr`, `indices`, `data`); reading expands them to both
//! triangles, each rank reading only its block of rows (hyperslabs) and sending the
//! mirrored entries to their owners. HDF5 is used serially: ranks write their rows in
//! turn into datasets that rank 0 created, into a temporary file that rank 0 renames when
//! everything is written, so an interrupted write leaves no file that looks valid.

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;

use femor_distmat::{Comm, DistCsr, RowMap};
use hdf5::types::VarLenUnicode;

use crate::model::{DofTable, FeModel, MassFacts, NodeTable, Provenance, Units};
use crate::IoError;

/// `format` attribute of a femor model file.
pub const MODEL_FORMAT: &str = "femor-model";
/// Current layout version.
pub const MODEL_FORMAT_VERSION: u64 = 1;

fn h5err(path: &Path, e: hdf5::Error) -> IoError {
    IoError::Format { path: path.display().to_string(), msg: e.to_string() }
}

impl IoError {
    /// The error with the dataset or group it concerns named in front of its message.
    pub(crate) fn in_dataset(self, name: &str) -> IoError {
        match self {
            IoError::Format { path, msg } => IoError::Format { path, msg: format!("{}: {msg}", name.trim_end_matches('/')) },
            e => e,
        }
    }
}

pub use crate::paths::{shared_temp_path, temp_path};

fn write_str_attr(loc: &hdf5::Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v = VarLenUnicode::from_str(value).map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&v)
}

fn read_str_attr(loc: &hdf5::Location, name: &str) -> hdf5::Result<String> {
    Ok(loc.attr(name)?.read_scalar::<VarLenUnicode>()?.as_str().to_string())
}

/// This rank's rows of a matrix's lower triangle: (row pointers from 0, columns, values).
fn local_lower(a: &DistCsr, rank: usize) -> (Vec<u64>, Vec<u64>, Vec<f64>) {
    let start = a.row_map().start(rank);
    let mut indptr = vec![0u64];
    let mut cols = Vec::new();
    let mut vals = Vec::new();
    let mut row: Vec<(usize, f64)> = Vec::new();
    for i in 0..a.local_nrows() {
        row.clear();
        row.extend(a.row(i).filter(|&(j, _)| j <= start + i));
        row.sort_unstable_by_key(|e| e.0);
        for &(j, v) in &row {
            cols.push(j as u64);
            vals.push(v);
        }
        indptr.push(cols.len() as u64);
    }
    (indptr, cols, vals)
}

/// This rank's rows of a matrix as written: (row pointers from 0, columns, values).
type Rows64 = (Vec<u64>, Vec<u64>, Vec<f64>);
/// This rank's rows of a matrix as read: (row pointers from 0, columns, values).
type Rows = (Vec<usize>, Vec<usize>, Vec<f64>);

/// This rank's rows of a (rectangular) matrix, columns ascending.
fn local_rows(a: &DistCsr) -> Rows64 {
    let mut indptr = vec![0u64];
    let (mut cols, mut vals) = (Vec::new(), Vec::new());
    let mut row: Vec<(usize, f64)> = Vec::new();
    for i in 0..a.local_nrows() {
        row.clear();
        row.extend(a.row(i));
        row.sort_unstable_by_key(|e| e.0);
        cols.extend(row.iter().map(|e| e.0 as u64));
        vals.extend(row.iter().map(|e| e.1));
        indptr.push(cols.len() as u64);
    }
    (indptr, cols, vals)
}

/// Runs `f` on each rank in turn (rank 0 first), passing a token with barriers.
fn in_turn(comm: &Comm, mut f: impl FnMut() -> Result<(), IoError>) -> Result<(), IoError> {
    let mut result = Ok(());
    for r in 0..comm.size() {
        if r == comm.rank() {
            result = f();
        }
        comm.barrier();
    }
    if !comm.all_ok(result.is_ok()) {
        result?;
        return Err(IoError::Invalid("another rank failed while writing".into()));
    }
    Ok(())
}

/// Writes `model` to `path` (collective): temporary file, then rename.
pub fn write_model(comm: &Comm, model: &FeModel, path: &Path) -> Result<(), IoError> {
    for name in model.sets.keys().chain(model.loads.inputs.keys()).chain(model.loads.outputs.keys()) {
        crate::model::check_set_name(name).map_err(|e| IoError::Invalid(format!("{}: {e}", path.display())))?;
    }
    // removed on failure or on a signal; renamed onto `path` on success
    let tmp = crate::paths::shared_temp(comm, path);
    write_model_to(comm, model, path, tmp.path())
}

fn write_model_to(comm: &Comm, model: &FeModel, path: &Path, tmp: &Path) -> Result<(), IoError> {
    let rank = comm.rank();
    let n = model.n();
    let (kp, kc, kv) = local_lower(&model.k, rank);
    let (mp, mc, mv) = local_lower(&model.m, rank);
    let (k_before, k_total) = comm.exscan_sum(kc.len() as u64);
    let (m_before, m_total) = comm.exscan_sum(mc.len() as u64);
    // inputs and outputs: (group, columns, local rows, entries before this rank, total)
    let loads: Vec<(String, usize, Rows64, u64, u64)> = [("inputs", &model.loads.inputs), ("outputs", &model.loads.outputs)]
        .into_iter()
        .flat_map(|(g, map)| map.iter().map(move |(name, a)| (format!("{g}/{name}"), a)))
        .map(|(g, a)| {
            let rows = local_rows(a);
            let (before, total) = comm.exscan_sum(rows.1.len() as u64);
            (g, a.ncols(), rows, before, total)
        })
        .collect();
    let row0 = model.k.row_map().start(rank);
    // node table: gathered on rank 0 (O(nodes) there), duplicates across ranks removed
    let nodes = model.nodes.as_ref().map(|t| {
        let ids = comm.gatherv(&t.ids, 0);
        let xyz: Vec<f64> = t.coords.iter().flat_map(|c| *c).collect();
        let coords = comm.gatherv(&xyz, 0);
        (ids, coords)
    });
    let has_nodes = comm.allreduce(u64::from(model.nodes.is_some()), femor_distmat::ReduceOp::Min) == 1;
    let pe = |e| h5err(path, e);
    let mut create = Ok(());
    if comm.is_root() {
        create = (|| -> Result<(), IoError> {
            if let Some(dir) = path.parent() {
                if !dir.as_os_str().is_empty() && !dir.is_dir() {
                    return Err(IoError::Format { path: path.display().to_string(), msg: "its directory does not exist".into() });
                }
            }
            let f = hdf5::File::create(tmp).map_err(pe)?;
            write_str_attr(&f, "format", MODEL_FORMAT).map_err(pe)?;
            f.new_attr::<u64>().create("format_version").and_then(|a| a.write_scalar(&MODEL_FORMAT_VERSION)).map_err(pe)?;
            f.new_attr::<u64>().create("n").and_then(|a| a.write_scalar(&(n as u64))).map_err(pe)?;
            write_str_attr(&f, "name", &model.name).map_err(pe)?;
            write_str_attr(&f, "units_length", &model.units.length).map_err(pe)?;
            write_str_attr(&f, "units_mass", &model.units.mass).map_err(pe)?;
            write_str_attr(&f, "units_time", &model.units.time).map_err(pe)?;
            write_str_attr(&f, "provenance", &serde_json::to_string(&model.provenance).unwrap()).map_err(pe)?;
            if let Some(facts) = &model.mass_facts {
                write_str_attr(&f, "mass_check", &serde_json::to_string(facts).unwrap()).map_err(pe)?;
            }
            for (g, total) in [("K", k_total), ("M", m_total)] {
                let grp = f.create_group(g).map_err(pe)?;
                write_str_attr(&grp, "storage", "lower").map_err(pe)?;
                grp.new_dataset::<u64>().shape(n + 1).create("indptr").map_err(pe)?;
                grp.new_dataset::<u64>().shape(total as usize).create("indices").map_err(pe)?;
                grp.new_dataset::<f64>().shape(total as usize).create("data").map_err(pe)?;
            }
            for g in ["inputs", "outputs"] {
                f.create_group(g).map_err(pe)?;
            }
            for (g, cols, _, _, total) in &loads {
                let grp = f.create_group(g).map_err(pe)?;
                write_str_attr(&grp, "storage", if g.starts_with("inputs") { "B" } else { "transposed" }).map_err(pe)?;
                grp.new_attr::<u64>().create("columns").and_then(|a| a.write_scalar(&(*cols as u64))).map_err(pe)?;
                grp.new_dataset::<u64>().shape(n + 1).create("indptr").map_err(pe)?;
                grp.new_dataset::<u64>().shape(*total as usize).create("indices").map_err(pe)?;
                grp.new_dataset::<f64>().shape(*total as usize).create("data").map_err(pe)?;
            }
            let dg = f.create_group("dofs").map_err(pe)?;
            dg.new_dataset::<u64>().shape(n).create("node").map_err(pe)?;
            dg.new_dataset::<u8>().shape(n).create("direction").map_err(pe)?;
            let sg = f.create_group("sets").map_err(pe)?;
            for (name, dofs) in &model.sets {
                let d: Vec<u64> = dofs.iter().map(|&x| x as u64).collect();
                sg.new_dataset_builder().with_data(&d[..]).create(name.as_str()).map_err(pe)?;
            }
            if let Some((Some(ids), Some(coords))) = &nodes {
                let mut all: Vec<(u64, [f64; 3])> = ids
                    .iter()
                    .zip(coords)
                    .flat_map(|(i, c)| i.iter().zip(c.chunks_exact(3)).map(|(&id, x)| (id, [x[0], x[1], x[2]])))
                    .collect();
                all.sort_by_key(|e| e.0);
                all.dedup_by_key(|e| e.0);
                let ng = f.create_group("nodes").map_err(pe)?;
                let idv: Vec<u64> = all.iter().map(|e| e.0).collect();
                let xyz: Vec<f64> = all.iter().flat_map(|e| e.1).collect();
                ng.new_dataset_builder().with_data(&idv[..]).create("id").map_err(pe)?;
                let ds = ng.new_dataset::<f64>().shape((all.len(), 3)).create("coords").map_err(pe)?;
                ds.write_raw(&xyz[..]).map_err(pe)?;
            }
            if let Some(cells) = &model.mesh {
                crate::mesh::write_h5(&f, cells).map_err(pe)?;
            }
            Ok(())
        })();
    }
    if !comm.all_ok(create.is_ok()) {
        create?;
        return Err(IoError::Invalid("rank 0 could not create the file".into()));
    }
    let _ = has_nodes;
    in_turn(comm, || {
        let f = hdf5::File::open_rw(tmp).map_err(pe)?;
        let fixed = [("K", &kp, &kc, &kv, k_before), ("M", &mp, &mc, &mv, m_before)];
        let named = loads.iter().map(|(g, _, (p, c, v), before, _)| (g.as_str(), p, c, v, *before));
        for (g, p, c, v, before) in fixed.into_iter().chain(named) {
            let grp = f.group(g).map_err(pe)?;
            let ptr: Vec<u64> = p.iter().map(|x| x + before).collect();
            let nl = ptr.len() - 1;
            grp.dataset("indptr").and_then(|d| d.write_slice(&ptr[..], row0..row0 + nl + 1)).map_err(pe)?;
            let s = before as usize;
            if !c.is_empty() {
                grp.dataset("indices").and_then(|d| d.write_slice(&c[..], s..s + c.len())).map_err(pe)?;
                grp.dataset("data").and_then(|d| d.write_slice(&v[..], s..s + v.len())).map_err(pe)?;
            }
        }
        let nl = model.dofs.node.len();
        if nl > 0 {
            let dg = f.group("dofs").map_err(|e| pe(e).in_dataset("dofs"))?;
            dg.dataset("node").and_then(|d| d.write_slice(&model.dofs.node[..], row0..row0 + nl)).map_err(pe)?;
            dg.dataset("direction").and_then(|d| d.write_slice(&model.dofs.dir[..], row0..row0 + nl)).map_err(pe)?;
        }
        Ok(())
    })?;
    let mut fin = Ok(());
    if comm.is_root() {
        fin = (|| -> Result<(), IoError> {
            {
                let f = hdf5::File::open_rw(tmp).map_err(pe)?;
                f.new_attr::<u8>().create("complete").and_then(|a| a.write_scalar(&1u8)).map_err(pe)?;
            }
            std::fs::rename(tmp, path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })
        })();
    }
    if !comm.all_ok(fin.is_ok()) {
        fin?;
        return Err(IoError::Invalid("rank 0 could not finish the file".into()));
    }
    Ok(())
}

/// Summary of a model file read from its metadata (no matrix data), for `femor info`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelHeader {
    pub name: String,
    pub n: u64,
    pub nnz_k: u64,
    pub nnz_m: u64,
    pub sets: BTreeMap<String, u64>,
    pub has_nodes: bool,
    pub units: Units,
    pub provenance: Provenance,
    /// M's null space and definiteness from the import (`mass_check` attribute; absent in
    /// files written before it was stored)
    pub mass_facts: Option<MassFacts>,
    /// named inputs B and their column counts p
    pub inputs: BTreeMap<String, u64>,
    /// named outputs C and their row counts q
    pub outputs: BTreeMap<String, u64>,
}

fn open_model(path: &Path) -> Result<hdf5::File, IoError> {
    let ps = path.display().to_string();
    if path.is_dir() {
        return Err(IoError::Format { path: ps, msg: "is a directory, not a model file".into() });
    }
    if !path.exists() {
        return Err(IoError::Io { path: ps, cause: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file") });
    }
    let f = hdf5::File::open(path).map_err(|e| IoError::Format { path: ps.clone(), msg: format!("not an HDF5 file ({e})") })?;
    let format = read_str_attr(&f, "format").unwrap_or_default();
    if format != MODEL_FORMAT {
        return Err(IoError::Format { path: ps, msg: format!("not a femor model file (format attribute {format:?})") });
    }
    if f.attr("complete").and_then(|a| a.read_scalar::<u8>()).unwrap_or(0) != 1 {
        return Err(IoError::Format { path: ps, msg: "incomplete model file (the write was interrupted)".into() });
    }
    let v = f.attr("format_version").and_then(|a| a.read_scalar::<u64>()).map_err(|e| h5err(path, e))?;
    if v > MODEL_FORMAT_VERSION {
        return Err(IoError::Format {
            path: ps,
            msg: format!("layout version {v} is newer than this femor reads ({MODEL_FORMAT_VERSION})"),
        });
    }
    Ok(f)
}

/// Reads a model file's metadata (any rank; no collective).
pub fn read_header(path: &Path) -> Result<ModelHeader, IoError> {
    let f = open_model(path)?;
    let pe = |e| h5err(path, e);
    let n = f.attr("n").and_then(|a| a.read_scalar::<u64>()).map_err(|e| pe(e).in_dataset("attribute n"))?;
    let nnz =
        |g: &str| f.dataset(&format!("{g}/data")).map(|d| d.size() as u64).map_err(|e| pe(e).in_dataset(&format!("{g}/data")));
    let mut sets = BTreeMap::new();
    let sg = f.group("sets").map_err(|e| pe(e).in_dataset("sets"))?;
    for name in sg.member_names().map_err(pe)? {
        sets.insert(name.clone(), sg.dataset(&name).map_err(|e| pe(e).in_dataset(&format!("sets/{name}")))?.size() as u64);
    }
    let provenance = serde_json::from_str(&read_str_attr(&f, "provenance").map_err(pe)?).unwrap_or_default();
    let mass_facts = match f.attr("mass_check") {
        Err(_) => None,
        Ok(_) => Some(
            read_str_attr(&f, "mass_check")
                .map_err(pe)
                .and_then(|t| {
                    serde_json::from_str::<MassFacts>(&t)
                        .map_err(|e| IoError::Format { path: path.display().to_string(), msg: e.to_string() })
                })
                .map_err(|e| e.in_dataset("attribute mass_check"))?,
        ),
    };
    let mut roles = [BTreeMap::new(), BTreeMap::new()];
    for (g, map) in ["inputs", "outputs"].into_iter().zip(roles.iter_mut()) {
        let Ok(grp) = f.group(g) else { continue };
        for name in grp.member_names().map_err(|e| pe(e).in_dataset(g))? {
            let at = format!("{g}/{name}");
            let cols = grp
                .group(&name)
                .and_then(|m| m.attr("columns"))
                .and_then(|a| a.read_scalar::<u64>())
                .map_err(|e| pe(e).in_dataset(&format!("{at}: attribute columns")))?;
            map.insert(name, cols);
        }
    }
    let [inputs, outputs] = roles;
    Ok(ModelHeader {
        inputs,
        outputs,
        name: read_str_attr(&f, "name").unwrap_or_default(),
        n,
        nnz_k: nnz("K")?,
        nnz_m: nnz("M")?,
        sets,
        has_nodes: f.group("nodes").is_ok(),
        units: Units {
            length: read_str_attr(&f, "units_length").map_err(pe)?,
            mass: read_str_attr(&f, "units_mass").map_err(pe)?,
            time: read_str_attr(&f, "units_time").map_err(pe)?,
        },
        provenance,
        mass_facts,
    })
}

/// Checks this rank's slice `ptr` of a CSR row-pointer array (rows from `first` on)
/// against the `nnz` stored entries: it starts at 0 on the first row, never decreases, and
/// stays within the entries, ending on them at the last row (`last`). The error names the
/// entry, as a suffix of the array's name.
fn check_row_pointers(ptr: &[u64], first: usize, nnz: u64, last: bool) -> Result<(), String> {
    if first == 0 && ptr[0] != 0 {
        return Err(format!("[0] = {}: the first row must start at 0", ptr[0]));
    }
    if let Some(k) = ptr.windows(2).position(|w| w[1] < w[0]) {
        return Err(format!(
            "[{}] = {} is below [{}] = {}: row pointers never decrease",
            first + k + 1,
            ptr[k + 1],
            first + k,
            ptr[k]
        ));
    }
    let end = *ptr.last().expect("one pointer at least");
    let at = first + ptr.len() - 1;
    if end > nnz || (last && end != nnz) {
        return Err(format!("[{at}] = {end}, but the matrix stores {nnz} entries"));
    }
    Ok(())
}

/// This rank's rows of the CSR matrix in group `g` (rows of `map`), checked: the three
/// arrays agree in length with n and each other, and the row pointers are consistent.
fn read_csr_rows(f: &hdf5::File, path: &Path, g: &str, map: &RowMap, rank: usize) -> Result<Rows, IoError> {
    let named = |what: &'static str| move |e: hdf5::Error| h5err(path, e).in_dataset(&format!("{g}/{what}"));
    let rows = map.range(rank);
    let grp = f.group(g).map_err(named(""))?;
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg };
    let size = |what: &'static str| grp.dataset(what).map(|d| d.size()).map_err(named(what));
    let (nptr, nidx, ndata) = (size("indptr")?, size("indices")?, size("data")?);
    if nptr != map.n() + 1 {
        return Err(bad(format!("{g}/indptr has {nptr} entries; a model of n = {} DOF needs {}", map.n(), map.n() + 1)));
    }
    if nidx != ndata {
        return Err(bad(format!("{g}/indices has {nidx} entries but {g}/data has {ndata}")));
    }
    let ptr: Vec<u64> = grp
        .dataset("indptr")
        .and_then(|d| d.read_slice_1d::<u64, _>(rows.start..rows.end + 1))
        .map_err(named("indptr"))?
        .to_vec();
    check_row_pointers(&ptr, rows.start, nidx as u64, rows.end == map.n()).map_err(|m| bad(format!("{g}/indptr{m}")))?;
    let (s, e) = (ptr[0] as usize, *ptr.last().unwrap() as usize);
    // the arrays as read (no copies: on one rank they are the whole matrix)
    let (cols, vals): (Vec<u64>, Vec<f64>) = if e > s {
        (
            grp.dataset("indices")
                .and_then(|d| d.read_slice_1d::<u64, _>(s..e))
                .map_err(named("indices"))?
                .into_raw_vec_and_offset()
                .0,
            grp.dataset("data").and_then(|d| d.read_slice_1d::<f64, _>(s..e)).map_err(named("data"))?.into_raw_vec_and_offset().0,
        )
    } else {
        (vec![], vec![])
    };
    let indptr = ptr.iter().map(|&p| (p - ptr[0]) as usize).collect();
    Ok((indptr, cols.into_iter().map(|c| c as usize).collect(), vals))
}

/// Reads one lower-triangle matrix's rows `rows` and expands it to both triangles.
fn read_sym_matrix(comm: &Comm, f: &hdf5::File, path: &Path, g: &str, map: &RowMap) -> Result<DistCsr, IoError> {
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg };
    let (indptr, cols, vals) = read_csr_rows(f, path, g, map, comm.rank())?;
    for (li, i) in map.range(comm.rank()).enumerate() {
        if let Some(&j) = cols[indptr[li]..indptr[li + 1]].iter().find(|&&j| j > i || j >= map.n()) {
            return Err(bad(format!("{g}: entry ({i}, {j}) is not in the lower triangle")));
        }
    }
    DistCsr::from_lower_rows(comm, map.clone(), &indptr, &cols, &vals).map_err(|e| bad(format!("{g}: {e}")))
}

/// Refuses a model whose DOF count is 0 or disagrees with its DOF tables (every rank
/// reads the same attributes, so every rank refuses alike).
fn check_dof_tables(f: &hdf5::File, path: &Path, n: usize) -> Result<(), IoError> {
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg };
    if n == 0 {
        return Err(bad("attribute n = 0: a model has at least one DOF".into()));
    }
    for name in ["dofs/node", "dofs/direction"] {
        let len = f.dataset(name).map(|d| d.size()).map_err(|e| h5err(path, e).in_dataset(name))?;
        if len != n {
            return Err(bad(format!("{name} has {len} entries; attribute n = {n}")));
        }
    }
    Ok(())
}

type Tables = (DofTable, Option<NodeTable>, BTreeMap<String, Vec<usize>>);

/// This rank's rows of the DOF table, the nodes they name and every DOF set, each checked:
/// directions 1–6, node ids ascending and unique with finite coordinates, set DOF in
/// range, ascending and unique.
fn read_tables(f: &hdf5::File, path: &Path, map: &RowMap, rank: usize, has_nodes: bool) -> Result<Tables, IoError> {
    let pe = |e| h5err(path, e);
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg };
    let rows = map.range(rank);
    let read_u64 = |name: &str| f.dataset(name).and_then(|d| d.read_raw::<u64>()).map_err(|e| pe(e).in_dataset(name));
    let node: Vec<u64> = f
        .dataset("dofs/node")
        .and_then(|d| d.read_slice_1d::<u64, _>(rows.clone()))
        .map_err(|e| pe(e).in_dataset("dofs/node"))?
        .to_vec();
    let dir: Vec<u8> = f
        .dataset("dofs/direction")
        .and_then(|d| d.read_slice_1d::<u8, _>(rows.clone()))
        .map_err(|e| pe(e).in_dataset("dofs/direction"))?
        .to_vec();
    if let Some(i) = dir.iter().position(|d| !(1..=6).contains(d)) {
        return Err(bad(format!("dofs/direction[{}] = {} (directions are 1–6)", rows.start + i, dir[i])));
    }
    let nodes = if has_nodes {
        // the whole node table is read, then reduced to this rank's nodes
        let ids = read_u64("nodes/id")?;
        let xyz: Vec<f64> =
            f.dataset("nodes/coords").and_then(|d| d.read_raw::<f64>()).map_err(|e| pe(e).in_dataset("nodes/coords"))?;
        if xyz.len() != 3 * ids.len() {
            return Err(bad(format!("nodes/coords has {} values for {} node ids (3 each)", xyz.len(), ids.len())));
        }
        if let Some(w) = ids.windows(2).position(|w| w[0] >= w[1]) {
            return Err(bad(format!(
                "nodes/id[{}] = {} is not above nodes/id[{w}] = {}: ids must ascend",
                w + 1,
                ids[w + 1],
                ids[w]
            )));
        }
        if let Some(i) = xyz.iter().position(|x| !x.is_finite()) {
            return Err(bad(format!("nodes/coords: coordinate {} of node {} is {}", i % 3, ids[i / 3], xyz[i])));
        }
        let mut mine: Vec<u64> = node.clone();
        mine.sort_unstable();
        mine.dedup();
        let mut t = NodeTable::default();
        for id in mine {
            if let Ok(k) = ids.binary_search(&id) {
                t.ids.push(id);
                t.coords.push([xyz[3 * k], xyz[3 * k + 1], xyz[3 * k + 2]]);
            }
        }
        Some(t)
    } else {
        None
    };
    let mut sets = BTreeMap::new();
    let sg = f.group("sets").map_err(|e| pe(e).in_dataset("sets"))?;
    for name in sg.member_names().map_err(|e| pe(e).in_dataset("sets"))? {
        let d = read_u64(&format!("sets/{name}"))?;
        if let Some(&x) = d.iter().find(|&&x| x >= map.n() as u64) {
            return Err(bad(format!("sets/{name}: DOF {x} is out of range (the model has {} DOF)", map.n())));
        }
        if let Some(w) = d.windows(2).find(|w| w[0] >= w[1]) {
            return Err(bad(format!("sets/{name}: DOF {} follows DOF {}: a set's DOF ascend, each once", w[1], w[0])));
        }
        sets.insert(name, d.into_iter().map(|x| x as usize).collect());
    }
    Ok((DofTable { node, dir }, nodes, sets))
}

/// This rank's rows of one input or output matrix (`g` = `inputs/NAME`), checked as
/// [`read_csr_rows`] does, with columns below `p` and finite values.
fn read_load_rows(f: &hdf5::File, path: &Path, g: &str, p: usize, map: &RowMap, rank: usize) -> Result<Rows, IoError> {
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg: format!("{g}{msg}") };
    let (indptr, cols, vals) = read_csr_rows(f, path, g, map, rank)?;
    if let Some(&c) = cols.iter().find(|&&c| c >= p) {
        return Err(bad(format!("/indices: column {c} is out of range (attribute columns = {p})")));
    }
    if let Some(v) = vals.iter().find(|v| !v.is_finite()) {
        return Err(bad(format!("/data: value {v} is not finite")));
    }
    Ok((indptr, cols, vals))
}

/// The model file's inputs and outputs, every rank its rows. Collective.
fn read_loads(
    comm: &Comm,
    f: &hdf5::File,
    path: &Path,
    map: &RowMap,
    header: &ModelHeader,
) -> Result<crate::loads::Loads, IoError> {
    let list: Vec<(&str, &String, usize)> = [("inputs", &header.inputs), ("outputs", &header.outputs)]
        .into_iter()
        .flat_map(|(g, m)| m.iter().map(move |(name, &p)| (g, name, p as usize)))
        .collect();
    let parts = list
        .iter()
        .map(|(g, name, p)| read_load_rows(f, path, &format!("{g}/{name}"), *p, map, comm.rank()))
        .collect::<Result<Vec<_>, _>>();
    let parts = crate::agree(comm, parts)?;
    let mut loads = crate::loads::Loads::default();
    for ((g, name, p), (indptr, cols, vals)) in list.into_iter().zip(parts) {
        let a = DistCsr::from_local_rows(comm, map.clone(), RowMap::uniform(p, comm.size()), indptr, cols, vals)?;
        let target = if g == "inputs" { &mut loads.inputs } else { &mut loads.outputs };
        target.insert(name.clone(), a);
    }
    Ok(loads)
}

/// Reads a model (collective): each rank reads its block of rows of a uniform row map.
pub fn read_model(comm: &Comm, path: &Path) -> Result<FeModel, IoError> {
    let opened = open_model(path);
    if !comm.all_ok(opened.is_ok()) {
        opened?;
        return Err(IoError::Invalid(format!("{}: another rank could not open the file", path.display())));
    }
    let f = opened?;
    let header = read_header(path)?;
    let n = header.n as usize;
    check_dof_tables(&f, path, n)?;
    let map = RowMap::uniform(n, comm.size());
    let km = read_sym_matrix(comm, &f, path, "K", &map).and_then(|k| Ok((k, read_sym_matrix(comm, &f, path, "M", &map)?)));
    let (k, m) = crate::agree(comm, km)?;
    let tables = read_tables(&f, path, &map, comm.rank(), header.has_nodes);
    let (dofs, nodes, sets) = crate::agree(comm, tables)?;
    let loads = read_loads(comm, &f, path, &map, &header)?;
    Ok(FeModel {
        loads,
        name: header.name,
        k,
        m,
        dofs,
        nodes,
        sets,
        units: header.units,
        provenance: header.provenance,
        mass_facts: header.mass_facts,
        mesh: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{generate, ElementKind, GeneratorSpec, Shape};

    #[test]
    fn round_trip_and_incomplete_files_rejected() {
        let comm = Comm::single();
        let dir = std::env::temp_dir().join(format!("femor-h5-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.h5");
        let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Tet10, 1500)).unwrap();
        write_model(&comm, &model, &path).unwrap();
        assert!(!temp_path(&path).exists());
        let back = read_model(&comm, &path).unwrap();
        assert_eq!(back.n(), model.n());
        assert_eq!(back.k.global_nnz(&comm), model.k.global_nnz(&comm));
        assert_eq!(back.dofs, model.dofs);
        assert_eq!(back.nodes, model.nodes);
        assert_eq!(back.sets, model.sets);
        for i in 0..model.k.local_nrows() {
            let mut a: Vec<_> = model.k.row(i).collect();
            let mut b: Vec<_> = back.k.row(i).collect();
            a.sort_by_key(|e| e.0);
            b.sort_by_key(|e| e.0);
            assert_eq!(a, b);
        }
        let h = read_header(&path).unwrap();
        assert_eq!(h.nnz_k as usize, (model.k.local_nnz() + model.n()) / 2);
        // no mass facts: none read back; facts: the same read back
        assert_eq!((back.mass_facts, h.mass_facts), (None, None));
        let facts = MassFacts { null_dimension: 2, negative_eigenvalues: 0, null_pivot_dofs: vec![3, 17] };
        let with = FeModel { mass_facts: Some(facts.clone()), ..model.clone() };
        let path2 = dir.join("m2.h5");
        write_model(&comm, &with, &path2).unwrap();
        assert_eq!(read_model(&comm, &path2).unwrap().mass_facts, Some(facts));
        // a damaged attribute is refused by name
        hdf5::File::open_rw(&path2)
            .unwrap()
            .attr("mass_check")
            .unwrap()
            .write_scalar(&VarLenUnicode::from_str("{\"null").unwrap())
            .unwrap();
        let e = read_model(&comm, &path2).unwrap_err().to_string();
        assert!(e.contains("mass_check"), "{e}");
        // a file without the completion mark is refused
        let f = hdf5::File::create(dir.join("bad.h5")).unwrap();
        write_str_attr(&f, "format", MODEL_FORMAT).unwrap();
        drop(f);
        assert!(read_header(&dir.join("bad.h5")).unwrap_err().to_string().contains("incomplete"));
        assert!(read_header(&dir).unwrap_err().to_string().contains("directory"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A model file whose arrays disagree is refused with the dataset named, never read:
    /// row pointers that decrease, point past the entries or do not start at 0, index and
    /// value arrays of different lengths, n = 0 and DOF tables of another length.
    #[test]
    fn inconsistent_model_arrays_are_refused_naming_the_dataset() {
        let comm = Comm::single();
        let dir = std::env::temp_dir().join(format!("femor-h5-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.h5");
        let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Tet10, 600)).unwrap();
        write_model(&comm, &model, &good).unwrap();
        let n = model.n();
        let nnz = read_header(&good).unwrap().nnz_k;
        // each corruption on a fresh copy; the message must name what is wrong
        let corrupt = |tag: &str, change: &dyn Fn(&hdf5::File), want: &[&str]| {
            let p = dir.join(format!("{tag}.h5"));
            std::fs::copy(&good, &p).unwrap();
            change(&hdf5::File::open_rw(&p).unwrap());
            let e = read_model(&comm, &p).unwrap_err().to_string();
            for w in want {
                assert!(e.contains(w), "{tag}: {e:?} lacks {w:?}");
            }
        };
        let set_ptr = |f: &hdf5::File, at: usize, v: u64| {
            f.dataset("K/indptr").unwrap().write_slice(&[v], at..at + 1).unwrap();
        };
        corrupt("decreasing", &|f| set_ptr(f, n / 2, 1), &["K/indptr", "never decrease"]);
        corrupt("past-the-end", &|f| set_ptr(f, n, nnz + 5), &["K/indptr", "stores"]);
        corrupt("not-from-0", &|f| set_ptr(f, 0, 1), &["K/indptr[0]"]);
        corrupt(
            "short-data",
            &|f| {
                f.unlink("M/data").unwrap();
                f.group("M").unwrap().new_dataset::<f64>().shape(3).create("data").unwrap();
            },
            &["M/indices", "M/data"],
        );
        corrupt("n-zero", &|f| f.attr("n").unwrap().write_scalar(&0u64).unwrap(), &["n = 0"]);
        corrupt("n-larger", &|f| f.attr("n").unwrap().write_scalar(&(n as u64 + 3)).unwrap(), &["dofs/node"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
