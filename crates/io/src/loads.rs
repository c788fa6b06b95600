//! A model's named inputs B (N × p) and outputs C (q × N): read from a Matrix Market
//! matrix or a CSV force pattern (`node,direction,value,column`) through the DOF table,
//! kept distributed by DOF rows (an output as Cᵀ, N × q) and stored in the model file.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
//! use femor_io::loads::{read_load, Role};
//! let comm = Comm::single();
//! let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
//! let dir = std::env::temp_dir().join(format!("loads-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let p = dir.join("b.csv");
//! let node = model.dofs.node[0];
//! std::fs::write(&p, format!("node,direction,value,column\n{node},1,2.5,1\n{node},2,1.0,2\n")).unwrap();
//! let b = read_load(&comm, &p, Role::Input, &model).unwrap();
//! assert_eq!((b.nrows(), b.ncols()), (model.n(), 2));
//! ```

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use femor_distmat::{Comm, DistCsr, DistMultiVec, ReduceOp, RowMap};

use crate::model::FeModel;
use crate::mtx;
use crate::IoError;

/// Largest number of columns of B (rows of C) accepted.
pub const MAX_COLUMNS: usize = 100_000;

/// Whether a matrix is an input B (N × p) or an output C (q × N).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Input,
    Output,
}

impl Role {
    /// "input" or "output".
    pub fn word(self) -> &'static str {
        match self {
            Role::Input => "input",
            Role::Output => "output",
        }
    }
}

/// The named inputs (B, N × p) and outputs (stored as Cᵀ, N × q) of a model, every matrix
/// distributed by the model's DOF rows.
#[derive(Clone, Debug, Default)]
pub struct Loads {
    pub inputs: BTreeMap<String, DistCsr>,
    pub outputs: BTreeMap<String, DistCsr>,
}

impl Loads {
    /// The map of a role.
    pub fn of(&self, role: Role) -> &BTreeMap<String, DistCsr> {
        match role {
            Role::Input => &self.inputs,
            Role::Output => &self.outputs,
        }
    }

    /// Looks a matrix up by name; the error lists the names the model has.
    pub fn get(&self, role: Role, name: &str) -> Result<&DistCsr, IoError> {
        let map = self.of(role);
        map.get(name).ok_or_else(|| {
            let known = if map.is_empty() {
                format!("the model has no {} matrices (add them with `femor import --{} NAME=FILE`)", role.word(), role.word())
            } else {
                format!("the model's {}s are: {}", role.word(), map.keys().cloned().collect::<Vec<_>>().join(", "))
            };
            IoError::Invalid(format!("no {} named {name:?}: {known}", role.word()))
        })
    }
}

/// A NAME=FILE argument: the name checked as a set name is.
pub fn parse_named_file(s: &str) -> Result<(String, std::path::PathBuf), String> {
    let (n, f) = s.split_once('=').ok_or_else(|| format!("expected NAME=FILE, got {s:?}"))?;
    crate::model::check_set_name(n)?;
    if f.is_empty() {
        return Err(format!("{n}=: the file name is empty"));
    }
    Ok((n.to_string(), std::path::PathBuf::from(f)))
}

/// Reads B or C for `model` from a Matrix Market file (B: N × p; C: q × N; duplicates
/// summed) or a `.csv` force pattern. Every column of B (row of C) must hold an entry.
/// Collective.
pub fn read_load(comm: &Comm, path: &Path, role: Role, model: &FeModel) -> Result<DistCsr, IoError> {
    let is_csv = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let (rows, cols, vals, p) =
        if is_csv { csv_triplets(comm, path, model)? } else { mtx_triplets(comm, path, role, model.n())? };
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg };
    let mut count = vec![0u64; p];
    for &c in &cols {
        count[c] += 1;
    }
    comm.allreduce_slice(&mut count, ReduceOp::Sum);
    let what = match role {
        Role::Input => "column of B",
        Role::Output => "row of C",
    };
    if let Some(c) = count.iter().position(|&k| k == 0) {
        return Err(bad(format!("{what} {} holds no entry (an empty load case)", c + 1)));
    }
    let a = DistCsr::from_triplets(comm, model.k.row_map().clone(), RowMap::uniform(p, comm.size()), &rows, &cols, &vals)?;
    Ok(a)
}

type Trip = (Vec<usize>, Vec<usize>, Vec<f64>, usize);

/// Triplets (model DOF, column, value) of a Matrix Market B or C, each rank its share.
fn mtx_triplets(comm: &Comm, path: &Path, role: Role, n: usize) -> Result<Trip, IoError> {
    let bad = |msg: String| IoError::Format { path: path.display().to_string(), msg };
    let h = mtx::read_header(path)?;
    if h.symmetry == mtx::Symmetry::Symmetric {
        return Err(bad("a symmetric file; inputs and outputs are general (N × p, q × N) matrices".into()));
    }
    let (dofs, p) = match role {
        Role::Input => (h.nrows, h.ncols),
        Role::Output => (h.ncols, h.nrows),
    };
    if dofs != n {
        return Err(bad(match role {
            Role::Input => format!("B is {} × {}, but the model has {n} DOF (B must have N = {n} rows)", h.nrows, h.ncols),
            Role::Output => format!("C is {} × {}, but the model has {n} DOF (C must have N = {n} columns)", h.nrows, h.ncols),
        }));
    }
    if p == 0 || h.nnz == 0 {
        return Err(bad(format!("an empty {} matrix ({} × {}, {} entries)", role.word(), h.nrows, h.ncols, h.nnz)));
    }
    if p > MAX_COLUMNS {
        return Err(bad(format!("{p} load cases; at most {MAX_COLUMNS} are accepted")));
    }
    let (_, t) = mtx::read_triplets(comm, path)?;
    Ok(match role {
        Role::Input => (t.rows, t.cols, t.vals, p),
        Role::Output => (t.cols, t.rows, t.vals, p),
    })
}

/// One line of a force pattern.
struct PatternRow {
    line: u64,
    node: u64,
    dir: u8,
    value: f64,
    column: usize,
}

/// Parses `node,direction,value,column` lines after a header (columns count from 1).
fn parse_pattern(path: &Path) -> Result<Vec<PatternRow>, IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
    let mut out = Vec::new();
    let mut seen: HashMap<(u64, u8, usize), u64> = HashMap::new();
    for (ln, line) in text.lines().enumerate().skip(1) {
        let t = line.split('#').next().unwrap_or("").trim();
        if t.is_empty() {
            continue;
        }
        let line_no = ln as u64 + 1;
        let perr = |msg: String| IoError::Parse { path: path.display().to_string(), line: line_no, msg };
        let f: Vec<&str> = t.split(',').map(str::trim).collect();
        if f.len() != 4 {
            return Err(perr(format!("expected 4 fields `node,direction,value,column`, got {} in {t:?}", f.len())));
        }
        let node = f[0].parse::<u64>().map_err(|_| perr(format!("node: expected a node id, got {:?}", f[0])))?;
        let dir = match f[1].parse::<u8>() {
            Ok(d) if (1..=6).contains(&d) => d,
            _ => return Err(perr(format!("direction: expected 1–6, got {:?}", f[1]))),
        };
        let value = match f[2].parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            _ => return Err(perr(format!("value: expected a finite number, got {:?}", f[2]))),
        };
        let column = match f[3].parse::<usize>() {
            Ok(c) if (1..=MAX_COLUMNS).contains(&c) => c - 1,
            _ => return Err(perr(format!("column: expected 1–{MAX_COLUMNS} (columns count from 1), got {:?}", f[3]))),
        };
        if let Some(first) = seen.insert((node, dir, column), line_no) {
            return Err(perr(format!(
                "node {node}, direction {dir}, column {} is given again (first on line {first})",
                column + 1
            )));
        }
        out.push(PatternRow { line: line_no, node, dir, value, column });
    }
    Ok(out)
}

/// Triplets of a CSV force pattern: every rank parses the file and keeps the entries at
/// its own DOF; an entry no rank owns is an error naming its line, node and direction.
fn csv_triplets(comm: &Comm, path: &Path, model: &FeModel) -> Result<Trip, IoError> {
    let parsed = parse_pattern(path);
    let rows = crate::agree(comm, parsed)?;
    if rows.is_empty() {
        return Err(IoError::Format { path: path.display().to_string(), msg: "an empty force pattern (no entry lines)".into() });
    }
    let start = model.k.row_map().start(comm.rank());
    let mine: HashMap<(u64, u8), usize> =
        model.dofs.node.iter().zip(&model.dofs.dir).enumerate().map(|(i, (&nd, &d))| ((nd, d), start + i)).collect();
    let has_node: std::collections::HashSet<u64> = model.dofs.node.iter().copied().collect();
    // per entry: 2 found here, 1 the node is here without that direction, 0 neither
    let mut found: Vec<u64> = rows
        .iter()
        .map(|r| if mine.contains_key(&(r.node, r.dir)) { 2 } else { u64::from(has_node.contains(&r.node)) })
        .collect();
    comm.allreduce_slice(&mut found, ReduceOp::Max);
    if let Some((r, &f)) = rows.iter().zip(&found).find(|(_, &f)| f < 2) {
        let msg = if f == 1 {
            format!("node {} has no DOF in direction {}", r.node, r.dir)
        } else {
            format!("node {} is not in the model", r.node)
        };
        return Err(IoError::Parse { path: path.display().to_string(), line: r.line, msg });
    }
    let p = rows.iter().map(|r| r.column + 1).max().unwrap_or(0);
    let (mut dofs, mut cols, mut vals) = (vec![], vec![], vec![]);
    for r in &rows {
        if let Some(&g) = mine.get(&(r.node, r.dir)) {
            dofs.push(g);
            cols.push(r.column);
            vals.push(r.value);
        }
    }
    Ok((dofs, cols, vals, p))
}

/// B (or Cᵀ) as a dense multivector on its own row map: column c holds the matrix's
/// column c at this rank's rows.
pub fn to_multivec(comm: &Comm, a: &DistCsr) -> DistMultiVec {
    let mut b = DistMultiVec::zeros(comm, a.row_map().clone(), a.ncols());
    let nloc = a.local_nrows();
    let data = b.local_data_mut();
    for i in 0..nloc {
        for (j, v) in a.row(i) {
            data[j * nloc + i] += v;
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{generate, ElementKind, GeneratorSpec, Shape};

    fn setup(tag: &str) -> (Comm, FeModel, std::path::PathBuf) {
        let comm = Comm::single();
        let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 600)).unwrap();
        let dir = std::env::temp_dir().join(format!("femor-loads-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        (comm, model, dir)
    }

    fn err(comm: &Comm, model: &FeModel, path: &Path, text: &str, role: Role) -> String {
        std::fs::write(path, text).unwrap();
        read_load(comm, path, role, model).unwrap_err().to_string()
    }

    /// Every bad B or C is refused naming the file (and line) and what is wrong.
    #[test]
    fn bad_inputs_and_outputs_are_refused_with_the_reason() {
        let (comm, model, dir) = setup("bad");
        let n = model.n();
        let node = model.dofs.node[0];
        let csv = dir.join("b.csv");
        let mtx = dir.join("b.mtx");
        let h = "node,direction,value,column\n";
        for (text, want) in [
            (format!("{h}999999,1,1.0,1\n"), "b.csv:2: node 999999 is not in the model"),
            (format!("{h}{node},4,1.0,1\n"), "b.csv:2: node {node} has no DOF in direction 4"),
            (format!("{h}{node},1,nan,1\n"), "b.csv:2: value"),
            (format!("{h}{node},1,1.0,0\n"), "columns count from 1"),
            (format!("{h}{node},1,1.0,1\n{node},1,2.0,1\n"), "b.csv:3: node"),
            (format!("{h}{node},1,1.0,1\n{node},2,2.0,3\n"), "column of B 2 holds no entry"),
            (h.to_string(), "empty force pattern"),
            (format!("{h}{node},1,1.0\n"), "expected 4 fields"),
        ] {
            let want = want.replace("{node}", &node.to_string());
            let e = err(&comm, &model, &csv, &text, Role::Input);
            assert!(e.contains(&want), "{text:?}: {e}");
        }
        let banner = "%%MatrixMarket matrix coordinate real general\n";
        for (text, role, want) in [
            (format!("{banner}{} 2 1\n1 1 1.0\n", n + 1), Role::Input, "B must have N"),
            (format!("{banner}2 {} 1\n1 1 1.0\n", n - 1), Role::Output, "C must have N"),
            (format!("{banner}{n} 2 0\n"), Role::Input, "empty input"),
            (format!("{banner}{n} 2 2\n1 1 1.0\n2 2 nan\n"), Role::Input, "not finite"),
            (format!("{banner}{n} 3 2\n1 1 1.0\n2 3 1.0\n"), Role::Input, "column of B 2 holds no entry"),
            ("%%MatrixMarket matrix coordinate real symmetric\n3 3 1\n1 1 1.0\n".to_string(), Role::Input, "symmetric"),
        ] {
            let e = err(&comm, &model, &mtx, &text, role);
            assert!(e.contains(want) && e.contains("b.mtx"), "{text:?}: {e}");
        }
        assert!(parse_named_file("a/b=x.csv").is_err() && parse_named_file("b=").is_err() && parse_named_file("b").is_err());
        let known = Loads::default().get(Role::Output, "c").unwrap_err().to_string();
        assert!(known.contains("no output matrices"), "{known}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A CSV pattern and a Matrix Market C read to the same entries, and both survive the
    /// model file.
    #[test]
    fn patterns_and_matrix_market_read_and_round_trip_the_model_file() {
        let (comm, mut model, dir) = setup("ok");
        let n = model.n();
        let (n0, n1) = (model.dofs.node[0], model.dofs.node[5]);
        let (d0, d1) = (model.dofs.dir[0], model.dofs.dir[5]);
        std::fs::write(
            dir.join("b.csv"),
            format!("node,direction,value,column\n{n0},{d0},2.5,1\n# a comment\n\n{n1},{d1},-1.0,2\n"),
        )
        .unwrap();
        let b = read_load(&comm, &dir.join("b.csv"), Role::Input, &model).unwrap();
        assert_eq!((b.nrows(), b.ncols()), (n, 2));
        let bd = to_multivec(&comm, &b);
        assert_eq!((bd.col(0)[0], bd.col(1)[5], bd.col(0)[5]), (2.5, -1.0, 0.0));
        std::fs::write(
            dir.join("c.mtx"),
            format!("%%MatrixMarket matrix coordinate real general\n3 {n} 4\n1 1 1.0\n2 6 3.0\n3 6 1.0\n3 6 1.0\n"),
        )
        .unwrap();
        let c = read_load(&comm, &dir.join("c.mtx"), Role::Output, &model).unwrap();
        let cd = to_multivec(&comm, &c);
        assert_eq!((cd.ncols(), cd.col(0)[0], cd.col(1)[5], cd.col(2)[5]), (3, 1.0, 3.0, 2.0), "duplicates summed");
        model.loads.inputs.insert("forces".into(), b);
        model.loads.outputs.insert("sensors".into(), c);
        let path = dir.join("m.h5");
        crate::h5store::write_model(&comm, &model, &path).unwrap();
        let h = crate::h5store::read_header(&path).unwrap();
        assert_eq!((h.inputs["forces"], h.outputs["sensors"]), (2, 3));
        let back = crate::h5store::read_model(&comm, &path).unwrap();
        let again = to_multivec(&comm, &back.loads.inputs["forces"]);
        assert_eq!(again.local_data(), bd.local_data());
        assert_eq!(to_multivec(&comm, &back.loads.outputs["sensors"]).local_data(), cd.local_data());
        // a damaged column index is refused naming the dataset
        hdf5::File::open_rw(&path).unwrap().dataset("inputs/forces/indices").unwrap().write_slice(&[7u64], 0..1).unwrap();
        let e = crate::h5store::read_model(&comm, &path).unwrap_err().to_string();
        assert!(e.contains("inputs/forces/indices") && e.contains("out of range"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
