//! The result store: a reduced model in HDF5, with the conventions of the model store.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! use femor_io::result::{read_result, write_result, ReducedModel};
//! let comm = Comm::single();
//! let r = ReducedModel { method: "modal".into(), ..Default::default() };
//! write_result(&comm, &r, None, None, "reduced.h5".as_ref()).unwrap();
//! assert_eq!(read_result("reduced.h5".as_ref()).unwrap().method, "modal");
//! ```
//!
//! Layout (`format` = `femor-result`, version 1): root attributes `method`, `parameters`
//! (JSON), `timings` (JSON), `provenance` (JSON), `n_full`, `complete`; datasets `Mr`, `Kr`
//! (n × n), `Br` (n × p), `frequencies_hz`, `error_table` (rows × columns, with the column
//! names in its `columns` attribute), and optionally `V` (N × n, column-major as stored:
//! dataset shape (n, N), one row per column of V; its attribute `layout` says so and
//! `shape_of_V` = [N, n]), written by the ranks in turn; the group `coordinates` says
//! what each reduced coordinate is, and with V the groups `dofs` and `nodes` give the DOF
//! table and node coordinates V refers to ([`crate::layout`]). Written to
//! a temporary name and renamed when complete. An adaptive reduction adds the group
//! `certificate` ([`crate::certificate`]).

use std::path::Path;
use std::str::FromStr;

use faer::Mat;
use femor_distmat::{Comm, DistMultiVec};
use hdf5::types::VarLenUnicode;

use crate::IoError;

/// `format` attribute of a femor result file.
pub const RESULT_FORMAT: &str = "femor-result";

/// What a reduction produced (everything small, replicated on every rank).
#[derive(Clone, Debug, PartialEq)]
pub struct ReducedModel {
    pub method: String,
    /// the method's parameters (JSON object)
    pub parameters: serde_json::Value,
    /// seconds per phase (JSON object)
    pub timings: serde_json::Value,
    pub provenance: serde_json::Value,
    pub n_full: u64,
    pub mr: Mat<f64>,
    pub kr: Mat<f64>,
    pub br: Mat<f64>,
    /// C V (q × n); Brᵀ for collocated outputs
    pub cr: Mat<f64>,
    /// what B is: `set:NAME` (unit loads at a DOF set) or `input:NAME` ("": not recorded)
    pub inputs: String,
    /// what C is: `collocated` (C = Bᵀ) or `output:NAME`
    pub outputs: String,
    pub frequencies_hz: Vec<f64>,
    pub error_columns: Vec<String>,
    /// rows of the error table (e.g. frequency, |G|, relative error)
    pub error_table: Mat<f64>,
    /// an adaptive reduction's certificate (group `certificate`)
    pub certificate: Option<crate::certificate::Certificate>,
    /// what each reduced coordinate is (group `coordinates`; empty: not recorded)
    pub coordinates: Vec<crate::layout::Coordinate>,
}

impl Default for ReducedModel {
    fn default() -> Self {
        let empty = || Mat::<f64>::zeros(0, 0);
        ReducedModel {
            method: String::new(),
            parameters: serde_json::Value::Null,
            timings: serde_json::Value::Null,
            provenance: serde_json::Value::Null,
            n_full: 0,
            mr: empty(),
            kr: empty(),
            br: empty(),
            cr: empty(),
            inputs: String::new(),
            outputs: "collocated".into(),
            frequencies_hz: vec![],
            error_columns: vec![],
            error_table: empty(),
            certificate: None,
            coordinates: vec![],
        }
    }
}

fn h5e(path: &Path, e: hdf5::Error) -> IoError {
    IoError::Format { path: path.display().to_string(), msg: e.to_string() }
}

fn mat_rows(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| (i, j))).map(|(i, j)| m[(i, j)]).collect()
}

fn str_attr(loc: &hdf5::Location, name: &str, v: &str) -> hdf5::Result<()> {
    let s = VarLenUnicode::from_str(v).map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&s)
}

fn write_mat(f: &hdf5::File, name: &str, m: &Mat<f64>) -> hdf5::Result<()> {
    let ds = f.new_dataset::<f64>().shape((m.nrows(), m.ncols())).create(name)?;
    ds.write_raw(&mat_rows(m)[..])
}

fn read_mat(f: &hdf5::File, name: &str) -> hdf5::Result<Mat<f64>> {
    let ds = f.dataset(name)?;
    let shape = ds.shape();
    let v: Vec<f64> = ds.read_raw()?;
    let (r, c) = (shape[0], shape.get(1).copied().unwrap_or(1));
    Ok(Mat::from_fn(r, c, |i, j| v[i * c + j]))
}

/// Writes `r` (and `v` when given, with the DOF table and node coordinates of `model`
/// when given) to `path`. Collective: rank 0 writes the small data, every rank writes its
/// rows of V in turn.
pub fn write_result(
    comm: &Comm,
    r: &ReducedModel,
    v: Option<&DistMultiVec>,
    model: Option<&crate::FeModel>,
    path: &Path,
) -> Result<(), IoError> {
    let tables = match (v, model) {
        (Some(_), Some(m)) => crate::layout::gather_tables(comm, m),
        _ => None,
    };
    // removed on failure or on a signal; renamed onto `path` on success
    let tmp = crate::paths::shared_temp(comm, path);
    let tmp = tmp.path();
    let pe = |e| h5e(path, e);
    let mut res: Result<(), IoError> = Ok(());
    if comm.is_root() {
        res = (|| {
            let f = hdf5::File::create(tmp).map_err(pe)?;
            str_attr(&f, "format", RESULT_FORMAT).map_err(pe)?;
            f.new_attr::<u64>().create("format_version").and_then(|a| a.write_scalar(&1u64)).map_err(pe)?;
            f.new_attr::<u64>().create("n_full").and_then(|a| a.write_scalar(&r.n_full)).map_err(pe)?;
            str_attr(&f, "method", &r.method).map_err(pe)?;
            str_attr(&f, "parameters", &r.parameters.to_string()).map_err(pe)?;
            str_attr(&f, "timings", &r.timings.to_string()).map_err(pe)?;
            str_attr(&f, "provenance", &r.provenance.to_string()).map_err(pe)?;
            write_mat(&f, "Mr", &r.mr).map_err(pe)?;
            write_mat(&f, "Kr", &r.kr).map_err(pe)?;
            write_mat(&f, "Br", &r.br).map_err(pe)?;
            write_mat(&f, "Cr", &r.cr).map_err(pe)?;
            str_attr(&f, "inputs", &r.inputs).map_err(pe)?;
            str_attr(&f, "outputs", &r.outputs).map_err(pe)?;
            f.new_dataset_builder().with_data(&r.frequencies_hz[..]).create("frequencies_hz").map_err(pe)?;
            write_mat(&f, "error_table", &r.error_table).map_err(pe)?;
            let ds = f.dataset("error_table").map_err(|e| pe(e).in_dataset("error_table"))?;
            str_attr(&ds, "columns", &r.error_columns.join(",")).map_err(pe)?;
            if let Some(c) = &r.certificate {
                c.write(&f).map_err(|e| pe(e).in_dataset("certificate"))?;
            }
            crate::layout::write_h5(&f, &r.coordinates).map_err(|e| pe(e).in_dataset("coordinates"))?;
            if let Some(t) = &tables {
                crate::layout::write_tables(&f, t).map_err(pe)?;
            }
            if let Some(v) = v {
                let ds = f.new_dataset::<f64>().shape((v.ncols(), v.nrows())).create("V").map_err(pe)?;
                str_attr(&ds, "layout", "row j is column j of V: dataset shape (n, N) holds V (N × n) transposed").map_err(pe)?;
                ds.new_attr::<u64>()
                    .shape(2)
                    .create("shape_of_V")
                    .and_then(|a| a.write(&[v.nrows() as u64, v.ncols() as u64]))
                    .map_err(pe)?;
            }
            Ok(())
        })();
    }
    if !comm.all_ok(res.is_ok()) {
        res?;
        return Err(IoError::Invalid("rank 0 could not create the result file".into()));
    }
    if let Some(v) = v {
        for rank in 0..comm.size() {
            if rank == comm.rank() && v.local_len() > 0 {
                res = (|| {
                    let f = hdf5::File::open_rw(tmp).map_err(pe)?;
                    let ds = f.dataset("V").map_err(|e| pe(e).in_dataset("V"))?;
                    let s = v.local_start();
                    for c in 0..v.ncols() {
                        ds.write_slice(v.col(c), (c, s..s + v.local_len())).map_err(pe)?;
                    }
                    Ok(())
                })();
            }
            comm.barrier();
        }
        if !comm.all_ok(res.is_ok()) {
            res?;
            return Err(IoError::Invalid("another rank failed to write V".into()));
        }
    }
    if comm.is_root() {
        res = (|| {
            let f = hdf5::File::open_rw(tmp).map_err(pe)?;
            f.new_attr::<u8>().create("complete").and_then(|a| a.write_scalar(&1u8)).map_err(pe)?;
            drop(f);
            std::fs::rename(tmp, path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })
        })();
    }
    if !comm.all_ok(res.is_ok()) {
        res?;
        return Err(IoError::Invalid("rank 0 could not finish the result file".into()));
    }
    Ok(())
}

/// An error unless `red` (read from `result`) was reduced from `model` (read from
/// `model_path`): the DOF count and, where the result records one, the model's content
/// fingerprint ([`crate::FeModel::fingerprint`]) must agree. Collective.
pub fn check_reduced_from(
    comm: &Comm,
    red: &ReducedModel,
    result: &Path,
    model: &crate::FeModel,
    model_path: &Path,
) -> Result<(), IoError> {
    if red.n_full as usize != model.n() {
        return Err(IoError::Invalid(format!(
            "{} was reduced from a model of {} DOF; {} has {}",
            result.display(),
            red.n_full,
            model_path.display(),
            model.n()
        )));
    }
    let Some(recorded) = red.provenance.get("model_fingerprint").and_then(|v| v.as_str()) else {
        tracing::warn!(
            "{} records no model fingerprint (written before femor recorded one); only its DOF count was checked",
            result.display()
        );
        return Ok(());
    };
    let actual = model.fingerprint(comm);
    if recorded != actual {
        return Err(IoError::Invalid(format!(
            "{} was reduced from another model than {} (model fingerprint {recorded} in the result, {actual} of the model): K, M or the DOF table differ",
            result.display(),
            model_path.display()
        )));
    }
    Ok(())
}

/// Reads a result file's small data (V is left in the file).
pub fn read_result(path: &Path) -> Result<ReducedModel, IoError> {
    let pe = |e| h5e(path, e);
    let f = hdf5::File::open(path).map_err(pe)?;
    let s = |n: &str| -> Result<String, IoError> {
        Ok(f.attr(n)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map_err(|e| pe(e).in_dataset(&format!("attribute {n}")))?
            .as_str()
            .to_string())
    };
    if s("format")? != RESULT_FORMAT || f.attr("complete").and_then(|a| a.read_scalar::<u8>()).unwrap_or(0) != 1 {
        return Err(IoError::Format { path: path.display().to_string(), msg: "not a complete femor result file".into() });
    }
    let json = |n: &str| -> Result<serde_json::Value, IoError> {
        serde_json::from_str(&s(n)?).map_err(|e| IoError::Format { path: path.display().to_string(), msg: e.to_string() })
    };
    let table = f.dataset("error_table").map_err(|e| pe(e).in_dataset("error_table"))?;
    let cols = table
        .attr("columns")
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map_err(|e| pe(e).in_dataset("attribute columns"))?
        .as_str()
        .to_string();
    let br = read_mat(&f, "Br").map_err(pe)?;
    // files written before outputs were stored: collocated
    let cr =
        if f.dataset("Cr").is_ok() { read_mat(&f, "Cr").map_err(|e| pe(e).in_dataset("Cr"))? } else { br.transpose().to_owned() };
    let opt = |n: &str, default: &str| if f.attr(n).is_ok() { s(n) } else { Ok(default.to_string()) };
    Ok(ReducedModel {
        inputs: opt("inputs", "")?,
        outputs: opt("outputs", "collocated")?,
        cr,
        method: s("method")?,
        parameters: json("parameters")?,
        timings: json("timings")?,
        provenance: json("provenance")?,
        n_full: f.attr("n_full").and_then(|a| a.read_scalar::<u64>()).map_err(|e| pe(e).in_dataset("attribute n_full"))?,
        mr: read_mat(&f, "Mr").map_err(pe)?,
        kr: read_mat(&f, "Kr").map_err(pe)?,
        br,
        frequencies_hz: f
            .dataset("frequencies_hz")
            .and_then(|d| d.read_raw::<f64>())
            .map_err(|e| pe(e).in_dataset("frequencies_hz"))?,
        error_columns: if cols.is_empty() { vec![] } else { cols.split(',').map(String::from).collect() },
        error_table: read_mat(&f, "error_table").map_err(pe)?,
        certificate: crate::certificate::Certificate::read(&f).map_err(|e| pe(e).in_dataset("certificate"))?,
        coordinates: crate::layout::read_h5(&f).map_err(|e| pe(e).in_dataset("coordinates"))?,
    })
}

/// Reads column range `c0..c1` of V on every rank's rows (collective).
pub fn read_v_columns(
    comm: &Comm,
    path: &Path,
    map: femor_distmat::RowMap,
    c0: usize,
    c1: usize,
) -> Result<DistMultiVec, IoError> {
    let pe = |e| h5e(path, e);
    let f = hdf5::File::open(path).map_err(pe)?;
    let ds = f.dataset("V").map_err(|e| pe(e).in_dataset("V"))?;
    let r = map.range(comm.rank());
    let mut data = Vec::with_capacity((c1 - c0) * r.len());
    for c in c0..c1 {
        if !r.is_empty() {
            let col = ds.read_slice_1d::<f64, _>((c, r.clone())).map_err(pe)?;
            data.extend(col.iter());
        }
    }
    Ok(DistMultiVec::from_local(comm, map, c1 - c0, data)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_v() {
        let comm = Comm::single();
        let dir = std::env::temp_dir().join(format!("femor-res-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.h5");
        let r = ReducedModel {
            method: "craig-bampton".into(),
            parameters: serde_json::json!({"n": 3, "interface": "interface"}),
            timings: serde_json::json!({"factor": 0.5}),
            provenance: serde_json::json!({"model": "m.h5"}),
            n_full: 10,
            mr: Mat::from_fn(3, 3, |i, j| if i == j { 1.0 } else { 0.0 }),
            kr: Mat::from_fn(3, 3, |i, j| (i + j) as f64),
            br: Mat::from_fn(3, 2, |i, j| (i * 2 + j) as f64),
            cr: Mat::from_fn(4, 3, |i, j| (i * 3 + j) as f64 - 0.5),
            inputs: "input:bearings".into(),
            outputs: "output:sensors".into(),
            frequencies_hz: vec![1.0, 2.0, 3.0],
            error_columns: vec!["f_hz".into(), "rel_error".into()],
            error_table: Mat::from_fn(4, 2, |i, j| (i + 10 * j) as f64),
            certificate: Some(crate::certificate::Certificate {
                target_error: 1e-4,
                band_hz: [0.0, 500.0],
                status: "certified".into(),
                message: "met".into(),
                basis_parts: "K⁻¹B at 0 Hz".into(),
                factorizations: 5,
                time_s: 1.5,
                check_hz: vec![100.0, 300.0],
                check_error: vec![1e-6, 2e-5],
                check_near_resonance: vec![false, true],
                candidate_hz: vec![0.0, 250.0, 500.0],
                estimate: vec![0.0, 3e-6, 4e-5],
                expansion_hz: vec![0.0, 480.0],
                moments: vec![2, 1],
                columns: vec![4, 2],
                history_size: vec![2, 4, 6],
                history_estimate: vec![1.0, 1e-2, 4e-5],
                history_check_error: vec![0.5, 1e-3, 2e-5],
            }),
            coordinates: vec![
                crate::layout::Coordinate::interface(4, 2, 1),
                crate::layout::Coordinate::mode(crate::layout::CoordinateKind::Mode, 12.5),
                crate::layout::Coordinate::plain(crate::layout::CoordinateKind::Krylov),
            ],
        };
        let map = femor_distmat::RowMap::uniform(10, 1);
        let v = DistMultiVec::from_fn(&comm, map.clone(), 3, |i, c| (i * 3 + c) as f64);
        write_result(&comm, &r, Some(&v), None, &p).unwrap();
        let back = read_result(&p).unwrap();
        assert_eq!(back, r);
        let v2 = read_v_columns(&comm, &p, map, 0, 3).unwrap();
        assert_eq!(v2, v);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
