//! The transfer-function file (the paper's TFC file): G of the full model and G̃ of every
//! reduced model at the same frequencies, each reduced model's relative error per point,
//! the inputs and outputs by name, and the provenance. One HDF5 file, readable with h5py
//! in one line (`G = h5py.File("tf.h5")["full/G"][()]`, shape (points, q, p), complex
//! where damped). The layout is documented in `docs/hdf5-layout.md`.
//!
//! ```no_run
//! use faer::Mat;
//! use femor_distmat::Comm;
//! use femor_io::tfstore::{write_tf_file, TfFile, TfSeries};
//! let g = TfSeries { re: vec![Mat::zeros(2, 3)], im: vec![] };
//! let file = TfFile { frequencies_hz: vec![10.0], full: g, ..Default::default() };
//! write_tf_file(&Comm::single(), &file, "tf.h5".as_ref()).unwrap();
//! ```

use std::path::Path;
use std::str::FromStr;

use faer::Mat;
use femor_distmat::Comm;
use hdf5::types::VarLenUnicode;

use crate::IoError;

/// `format` attribute of a transfer-function file.
pub const TF_FORMAT: &str = "femor-tf";

/// A complex number as h5py reads it (compound of `r` and `i`).
#[derive(hdf5::H5Type, Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct C64 {
    pub r: f64,
    pub i: f64,
}

/// G (q × p) per frequency: real parts and, where damped, imaginary parts.
#[derive(Clone, Debug, Default)]
pub struct TfSeries {
    pub re: Vec<Mat<f64>>,
    /// empty: G is real
    pub im: Vec<Mat<f64>>,
}

/// One reduced model in the file.
#[derive(Clone, Debug, Default)]
pub struct TfReduced {
    /// the group name under `reduced/` (e.g. `craig-bampton-10`)
    pub label: String,
    pub method: String,
    /// reduced size
    pub n: usize,
    pub parameters: serde_json::Value,
    pub g: TfSeries,
    pub relative_error: Vec<f64>,
}

/// Everything a transfer-function file holds.
#[derive(Clone, Debug, Default)]
pub struct TfFile {
    pub frequencies_hz: Vec<f64>,
    pub full: TfSeries,
    pub reduced: Vec<TfReduced>,
    /// what B and C are (`set:NAME`, `input:NAME`; `collocated`, `output:NAME`)
    pub inputs: String,
    pub outputs: String,
    /// a label per column of B and per row of C
    pub input_labels: Vec<String>,
    pub output_labels: Vec<String>,
    /// damping of G (JSON, `null`: undamped)
    pub damping: serde_json::Value,
    /// model path, fingerprint, femor version, creation time, times
    pub provenance: serde_json::Value,
}

fn h5e(path: &Path, e: hdf5::Error) -> IoError {
    IoError::Format { path: path.display().to_string(), msg: e.to_string() }
}

fn str_attr(loc: &hdf5::Location, name: &str, v: &str) -> hdf5::Result<()> {
    let s = VarLenUnicode::from_str(v).map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&s)
}

fn strings(v: &[String]) -> hdf5::Result<Vec<VarLenUnicode>> {
    v.iter().map(|s| VarLenUnicode::from_str(s).map_err(|e| hdf5::Error::from(e.to_string().as_str()))).collect()
}

/// Checks that every point's G has the shape of the first and the parts agree in count.
fn check_series(s: &TfSeries, points: usize, what: &str) -> Result<(usize, usize), IoError> {
    let bad = |m: String| IoError::Invalid(format!("transfer-function file: {what}: {m}"));
    if s.re.len() != points || (!s.im.is_empty() && s.im.len() != points) {
        return Err(bad(format!("{} real and {} imaginary parts for {points} frequencies", s.re.len(), s.im.len())));
    }
    let (q, p) = s.re.first().map_or((0, 0), |g| (g.nrows(), g.ncols()));
    if s.re.iter().chain(&s.im).any(|g| (g.nrows(), g.ncols()) != (q, p)) {
        return Err(bad("G changes shape between frequencies".into()));
    }
    Ok((q, p))
}

/// Writes G of one series as dataset `name`, shape (points, q, p): f64, or complex.
fn write_series(g: &hdf5::Group, name: &str, s: &TfSeries, q: usize, p: usize) -> hdf5::Result<()> {
    let n = s.re.len();
    let at = |m: &Mat<f64>, r: usize, c: usize| m[(r, c)];
    if s.im.is_empty() {
        let v: Vec<f64> = s.re.iter().flat_map(|m| (0..q).flat_map(move |r| (0..p).map(move |c| at(m, r, c)))).collect();
        g.new_dataset::<f64>().shape((n, q, p)).create(name)?.write_raw(&v[..])
    } else {
        let v: Vec<C64> =
            s.re.iter()
                .zip(&s.im)
                .flat_map(|(a, b)| (0..q).flat_map(move |r| (0..p).map(move |c| C64 { r: at(a, r, c), i: at(b, r, c) })))
                .collect();
        g.new_dataset::<C64>().shape((n, q, p)).create(name)?.write_raw(&v[..])
    }
}

/// Writes the file (rank 0 writes; temporary name, then rename). Collective.
pub fn write_tf_file(comm: &Comm, tf: &TfFile, path: &Path) -> Result<(), IoError> {
    let points = tf.frequencies_hz.len();
    let (q, p) = check_series(&tf.full, points, "full")?;
    for r in &tf.reduced {
        if check_series(&r.g, points, &r.label)? != (q, p) || r.relative_error.len() != points {
            return Err(IoError::Invalid(format!("transfer-function file: {}: G̃ or its errors do not match G", r.label)));
        }
    }
    let tmp = crate::paths::shared_temp(comm, path);
    let mut res = Ok(());
    if comm.is_root() {
        let pe = |e| h5e(path, e);
        res = (|| -> Result<(), IoError> {
            let f = hdf5::File::create(tmp.path()).map_err(pe)?;
            str_attr(&f, "format", TF_FORMAT).map_err(pe)?;
            f.new_attr::<u64>().create("format_version").and_then(|a| a.write_scalar(&1u64)).map_err(pe)?;
            str_attr(&f, "inputs", &tf.inputs).map_err(pe)?;
            str_attr(&f, "outputs", &tf.outputs).map_err(pe)?;
            str_attr(&f, "damping", &tf.damping.to_string()).map_err(pe)?;
            str_attr(&f, "provenance", &tf.provenance.to_string()).map_err(pe)?;
            f.new_dataset_builder().with_data(&tf.frequencies_hz[..]).create("frequencies_hz").map_err(pe)?;
            f.new_dataset_builder().with_data(&strings(&tf.input_labels).map_err(pe)?[..]).create("input_labels").map_err(pe)?;
            f.new_dataset_builder()
                .with_data(&strings(&tf.output_labels).map_err(pe)?[..])
                .create("output_labels")
                .map_err(pe)?;
            let full = f.create_group("full").map_err(pe)?;
            write_series(&full, "G", &tf.full, q, p).map_err(pe)?;
            let red = f.create_group("reduced").map_err(pe)?;
            for r in &tf.reduced {
                let g = red.create_group(&r.label).map_err(|e| pe(e).in_dataset(&format!("reduced/{}", r.label)))?;
                str_attr(&g, "method", &r.method).map_err(pe)?;
                g.new_attr::<u64>().create("n").and_then(|a| a.write_scalar(&(r.n as u64))).map_err(pe)?;
                str_attr(&g, "parameters", &r.parameters.to_string()).map_err(pe)?;
                write_series(&g, "G", &r.g, q, p).map_err(pe)?;
                g.new_dataset_builder().with_data(&r.relative_error[..]).create("relative_error").map_err(pe)?;
            }
            f.new_attr::<u8>().create("complete").and_then(|a| a.write_scalar(&1u8)).map_err(pe)?;
            Ok(())
        })();
    }
    if !comm.all_ok(res.is_ok()) {
        res?;
        return Err(IoError::Invalid("rank 0 could not write the transfer-function file".into()));
    }
    if comm.is_root() {
        res = std::fs::rename(tmp.path(), path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e });
    }
    if !comm.all_ok(res.is_ok()) {
        res?;
        return Err(IoError::Invalid("rank 0 could not finish the transfer-function file".into()));
    }
    Ok(())
}
