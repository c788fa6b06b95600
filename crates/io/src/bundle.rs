//! Plain exports of a reduced body: named dense arrays plus scalar attributes, written as
//! one HDF5 file or as a directory of Matrix Market files with a JSON index, so that
//! Python, Julia and Matlab users load them in one line
//! (`h5py.File(p)["Me"][()]`, `scipy.io.mmread("body/Me.mtx")`, `json.load(open("body/body.json"))`).
//!
//! ```
//! use femor_io::bundle::{read_h5, write_h5, Array, Bundle};
//! let mut b = Bundle::new("femor-body");
//! b.attrs.insert("mass".into(), serde_json::json!(7.5));
//! b.arrays.push(Array::new("Me", vec![2, 2], vec![1.0, 0.0, 0.0, 1.0], "modal mass"));
//! let p = std::env::temp_dir().join(format!("doc-bundle-{}.h5", std::process::id()));
//! write_h5(&b, &p).unwrap();
//! assert_eq!(read_h5(&p).unwrap(), b);
//! # std::fs::remove_file(&p).unwrap();
//! ```
//!
//! HDF5 layout: root attributes `format` (the bundle's kind), `format_version` = 1 and
//! `attrs` (a JSON object); one dataset per array with its shape (row-major, C order) and a
//! `doc` attribute. Matrix Market layout: `<name>.mtx` per array in dense `array` format
//! (arrays of rank 3 stored as (d₀·d₁) × d₂, their shape in the index), and `body.json`
//! holding `format`, `attrs` and, per array, its file, shape and doc. Both are written to
//! temporary names and renamed when complete.

use std::path::Path;
use std::str::FromStr;

use hdf5::types::VarLenUnicode;

use crate::IoError;

/// One named dense array, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
    /// one line saying what it is
    pub doc: String,
}

impl Array {
    pub fn new(name: &str, shape: Vec<usize>, data: Vec<f64>, doc: &str) -> Array {
        assert_eq!(shape.iter().product::<usize>(), data.len(), "array {name}: shape and data disagree");
        Array { name: name.into(), shape, data, doc: doc.into() }
    }

    /// From a faer matrix.
    pub fn from_mat(name: &str, m: &faer::Mat<f64>, doc: &str) -> Array {
        let data = (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| (i, j))).map(|(i, j)| m[(i, j)]).collect();
        Array::new(name, vec![m.nrows(), m.ncols()], data, doc)
    }
}

/// What an export holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Bundle {
    /// e.g. `femor-body`
    pub format: String,
    pub attrs: serde_json::Map<String, serde_json::Value>,
    pub arrays: Vec<Array>,
}

impl Bundle {
    pub fn new(format: &str) -> Bundle {
        Bundle { format: format.into(), attrs: serde_json::Map::new(), arrays: vec![] }
    }

    pub fn array(&self, name: &str) -> Option<&Array> {
        self.arrays.iter().find(|a| a.name == name)
    }
}

fn h5e(path: &Path, e: hdf5::Error) -> IoError {
    IoError::Format { path: path.display().to_string(), msg: e.to_string() }
}

fn str_attr(loc: &hdf5::Location, name: &str, v: &str) -> hdf5::Result<()> {
    let s = VarLenUnicode::from_str(v).map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&s)
}

fn check(b: &Bundle) -> Result<(), IoError> {
    for a in &b.arrays {
        if a.shape.iter().product::<usize>() != a.data.len() {
            return Err(IoError::Invalid(format!("export array {}: shape {:?} but {} values", a.name, a.shape, a.data.len())));
        }
        if let Some(x) = a.data.iter().find(|x| !x.is_finite()) {
            return Err(IoError::Invalid(format!("export array {} holds {x}", a.name)));
        }
        if a.name.is_empty() || !a.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(IoError::Invalid(format!("export array name {:?} is not a plain identifier", a.name)));
        }
    }
    Ok(())
}

/// Writes the bundle as one HDF5 file.
pub fn write_h5(b: &Bundle, path: &Path) -> Result<(), IoError> {
    check(b)?;
    let tmp = crate::paths::local_temp(path);
    let tmp = tmp.path();
    let pe = |e| h5e(path, e);
    (|| {
        let f = hdf5::File::create(tmp).map_err(pe)?;
        str_attr(&f, "format", &b.format).map_err(pe)?;
        f.new_attr::<u64>().create("format_version").and_then(|a| a.write_scalar(&1u64)).map_err(pe)?;
        str_attr(&f, "attrs", &serde_json::Value::Object(b.attrs.clone()).to_string()).map_err(pe)?;
        for a in &b.arrays {
            let ds = f.new_dataset::<f64>().shape(a.shape.clone()).create(a.name.as_str()).map_err(pe)?;
            if !a.data.is_empty() {
                ds.write_raw(&a.data).map_err(pe)?;
            }
            str_attr(&ds, "doc", &a.doc).map_err(pe)?;
        }
        drop(f);
        std::fs::rename(tmp, path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })
    })()
}

/// Reads a bundle written by [`write_h5`].
pub fn read_h5(path: &Path) -> Result<Bundle, IoError> {
    let pe = |e| h5e(path, e);
    let f = hdf5::File::open(path).map_err(pe)?;
    let s = |name: &str| -> Result<String, IoError> {
        Ok(f.attr(name).and_then(|a| a.read_scalar::<VarLenUnicode>()).map_err(pe)?.as_str().to_string())
    };
    let format = s("format")?;
    let attrs = match serde_json::from_str(&s("attrs")?) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => return Err(IoError::Format { path: path.display().to_string(), msg: "attrs is not a JSON object".into() }),
    };
    let mut arrays = vec![];
    for name in f.member_names().map_err(pe)? {
        let ds = f.dataset(&name).map_err(pe)?;
        let shape = ds.shape();
        let data: Vec<f64> = if shape.iter().product::<usize>() == 0 { vec![] } else { ds.read_raw::<f64>().map_err(pe)? };
        let doc = ds.attr("doc").and_then(|a| a.read_scalar::<VarLenUnicode>()).map_err(pe)?.as_str().to_string();
        arrays.push(Array { name, shape, data, doc });
    }
    // keep the writer's order where it is recorded
    if let Some(serde_json::Value::Array(order)) = attrs.get("array_order") {
        let pos = |n: &str| order.iter().position(|x| x.as_str() == Some(n)).unwrap_or(usize::MAX);
        arrays.sort_by_key(|a| pos(&a.name));
    }
    Ok(Bundle { format, attrs, arrays })
}

use crate::paths::write_atomic;

/// The files [`write_mtx_dir`] writes into `dir`.
pub fn mtx_dir_files(b: &Bundle, dir: &Path) -> Vec<std::path::PathBuf> {
    b.arrays.iter().map(|a| dir.join(format!("{}.mtx", a.name))).chain([dir.join("body.json")]).collect()
}

/// Writes the bundle as `dir/<name>.mtx` files plus `dir/body.json` (the index, written last).
pub fn write_mtx_dir(b: &Bundle, dir: &Path) -> Result<(), IoError> {
    check(b)?;
    std::fs::create_dir_all(dir).map_err(|e| IoError::Io { path: dir.display().to_string(), cause: e })?;
    let mut index = serde_json::Map::new();
    for a in &b.arrays {
        let (rows, cols) = match a.shape.len() {
            0 => (1, 1),
            1 => (a.shape[0], 1),
            2 => (a.shape[0], a.shape[1]),
            3 => (a.shape[0] * a.shape[1], a.shape[2]),
            r => return Err(IoError::Invalid(format!("export array {} has rank {r} (at most 3)", a.name))),
        };
        let mut s = String::with_capacity(24 * a.data.len() + 200);
        s.push_str("%%MatrixMarket matrix array real general\n");
        s.push_str(&format!("% {}: {} (shape {:?}, row-major)\n", a.name, a.doc.replace('\n', " "), a.shape));
        s.push_str(&format!("{rows} {cols}\n"));
        // array format lists column by column
        for j in 0..cols {
            for i in 0..rows {
                s.push_str(&format!("{:e}\n", a.data[i * cols + j]));
            }
        }
        let file = format!("{}.mtx", a.name);
        write_atomic(&dir.join(&file), s.as_bytes())?;
        index.insert(a.name.clone(), serde_json::json!({"file": file, "shape": a.shape, "doc": a.doc}));
    }
    let json = serde_json::json!({"format": b.format, "format_version": 1, "attrs": b.attrs, "arrays": index});
    let text = serde_json::to_string_pretty(&json).expect("JSON");
    write_atomic(&dir.join("body.json"), text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn h5_and_mtx_round_trip() {
        let dir = std::env::temp_dir().join(format!("femor-bundle-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut b = Bundle::new("femor-body");
        b.attrs.insert("mass".into(), serde_json::json!(2.5));
        b.attrs.insert("array_order".into(), serde_json::json!(["phi", "Me"]));
        b.arrays.push(Array::new("phi", vec![2, 3, 2], (0..12).map(|x| x as f64 * 0.5).collect(), "shapes"));
        b.arrays.push(Array::new("Me", vec![2, 2], vec![1.0, 2.0, 2.0, 5.0], "mass"));
        write_h5(&b, &dir.join("b.h5")).unwrap();
        assert_eq!(read_h5(&dir.join("b.h5")).unwrap(), b);
        write_mtx_dir(&b, &dir.join("mtx")).unwrap();
        let me = std::fs::read_to_string(dir.join("mtx/Me.mtx")).unwrap();
        let vals: Vec<&str> = me.lines().skip(3).collect();
        assert_eq!(vals, ["1e0", "2e0", "2e0", "5e0"]);
        let phi = std::fs::read_to_string(dir.join("mtx/phi.mtx")).unwrap();
        assert!(phi.lines().nth(2) == Some("6 2"));
        let idx: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("mtx/body.json")).unwrap()).unwrap();
        assert_eq!(idx["arrays"]["phi"]["shape"], serde_json::json!([2, 3, 2]));
        assert_eq!(idx["attrs"]["mass"], serde_json::json!(2.5));
        let mut bad = b.clone();
        bad.arrays[1].data[0] = f64::NAN;
        assert!(write_h5(&bad, &dir.join("c.h5")).unwrap_err().to_string().contains("Me"));
        assert!(!dir.join("c.h5").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
