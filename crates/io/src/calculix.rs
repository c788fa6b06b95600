//! CalculiX import: `*FREQUENCY, SOLVER=MATRIXSTORAGE` output and the input deck.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! let comm = Comm::single();
//! let (k, m, dofs) = femor_io::calculix::read_matrices(&comm, "models/job_mat".as_ref()).unwrap();
//! let deck = femor_io::calculix::read_deck("models/job_mat.inp".as_ref()).unwrap();
//! println!("{} DOF, {} nodes, sets {:?}", k.nrows(), deck.nodes.len(), deck.nsets.keys());
//! ```
//!
//! `JOB.sti` and `JOB.mas` hold one `row col value` line per stored entry of the upper
//! triangle of K and M, in 1-based *equation* numbers; `JOB.dof` maps equation k (line k)
//! to `node.direction`. femor numbers DOF by sorting (node, direction): for a model whose
//! nodes 1..N all carry three DOF that is g = 3·(node − 1) + (direction − 1). Explicit
//! zeros are dropped. The deck gives node coordinates (`*NODE`, through `*INCLUDE`s) and
//! node sets (`*NSET`, with `GENERATE`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use femor_distmat::{Comm, DistCsr, RowMap};

use crate::mtx::{self, Field, MtxHeader, Symmetry, Triplets};
use crate::IoError;

/// The DOF of a CalculiX model in femor's order: (node id, direction) per DOF, and the
/// DOF of each equation.
#[derive(Clone, Debug, PartialEq)]
pub struct CalculixDofs {
    pub node_dir: Vec<(u64, u8)>,
    pub dof_of_equation: Vec<usize>,
}

pub(crate) fn path_with_ext(job: &Path, ext: &str) -> PathBuf {
    let mut s = job.as_os_str().to_os_string();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// Reads `JOB.dof` (small: one line per equation; read on every rank).
pub fn read_dof_file(path: &Path) -> Result<CalculixDofs, IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
    let mut eq: Vec<(u64, u8)> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let (n, d) = line.split_once('.').ok_or_else(|| IoError::Parse {
            path: path.display().to_string(),
            line: k as u64 + 1,
            msg: format!("expected `node.direction`, got {line:?}"),
        })?;
        let node: u64 = n.trim().parse().map_err(|_| IoError::Parse {
            path: path.display().to_string(),
            line: k as u64 + 1,
            msg: format!("bad node number {n:?}"),
        })?;
        let dir: u8 = d.trim().parse().ok().filter(|d| (1..=6).contains(d)).ok_or_else(|| IoError::Parse {
            path: path.display().to_string(),
            line: k as u64 + 1,
            msg: format!("bad direction {d:?} (1..6)"),
        })?;
        eq.push((node, dir));
    }
    if eq.is_empty() {
        return Err(IoError::Format { path: path.display().to_string(), msg: "no equations".into() });
    }
    let mut sorted: Vec<(u64, u8)> = eq.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(IoError::Format {
            path: path.display().to_string(),
            msg: format!("node {} direction {} appears twice", w[0].0, w[0].1),
        });
    }
    let dof_of_equation = eq.iter().map(|e| sorted.binary_search(e).unwrap()).collect();
    Ok(CalculixDofs { node_dir: sorted, dof_of_equation })
}

/// Reads one of `JOB.sti` / `JOB.mas` as a symmetric matrix in femor's DOF order.
fn read_storage_matrix(comm: &Comm, path: &Path, dofs: &CalculixDofs) -> Result<DistCsr, IoError> {
    let n = dofs.dof_of_equation.len();
    if !path.exists() {
        return Err(IoError::Io {
            path: path.display().to_string(),
            cause: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let header = MtxHeader {
        field: Field::Real,
        symmetry: Symmetry::Symmetric,
        nrows: n,
        ncols: n,
        nnz: u64::MAX,
        header_lines: 0,
        data_offset: 0,
        gzip: false,
    };
    // the file stores row ≤ col: read transposed, so the lower-triangle check applies
    let t = mtx::read_shares(comm, path, &header, true, true)?;
    let mut out = Triplets::default();
    for k in 0..t.rows.len() {
        if t.vals[k] == 0.0 {
            continue;
        }
        let (a, b) = (dofs.dof_of_equation[t.rows[k]], dofs.dof_of_equation[t.cols[k]]);
        let (i, j) = if a >= b { (a, b) } else { (b, a) };
        out.rows.push(i);
        out.cols.push(j);
        out.vals.push(t.vals[k]);
    }
    let map = RowMap::uniform(n, comm.size());
    let lower = DistCsr::from_triplets(comm, map.clone(), map, &out.rows, &out.cols, &out.vals)?;
    drop(out);
    Ok(mtx::expand_lower(comm, &lower)?)
}

/// Reads K (`JOB.sti`), M (`JOB.mas`) and the DOF map (`JOB.dof`). Collective.
pub fn read_matrices(comm: &Comm, job: &Path) -> Result<(DistCsr, DistCsr, CalculixDofs), IoError> {
    let dofs = read_dof_file(&path_with_ext(job, "dof"))?;
    let k = read_storage_matrix(comm, &path_with_ext(job, "sti"), &dofs)?;
    let m = read_storage_matrix(comm, &path_with_ext(job, "mas"), &dofs)?;
    Ok((k, m, dofs))
}

/// What an input deck defines: node coordinates, node sets and element connectivity.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Deck {
    /// node id → coordinates
    pub nodes: BTreeMap<u64, [f64; 3]>,
    /// set name (upper case, as CalculiX compares them) → node ids, ascending
    pub nsets: BTreeMap<String, Vec<u64>>,
    /// solid and shell elements ([`crate::mesh`]), in the deck's order
    pub cells: crate::mesh::Cells,
    /// element types the mesh does not keep (beams, springs, …) → count
    pub skipped_elements: BTreeMap<String, usize>,
}

/// Reads `*NODE`, `*NSET` and `*ELEMENT` blocks of a deck and its `*INCLUDE`s.
pub fn read_deck(path: &Path) -> Result<Deck, IoError> {
    let mut deck = Deck::default();
    read_deck_into(path, &mut deck, 0)?;
    for ids in deck.nsets.values_mut() {
        ids.sort_unstable();
        ids.dedup();
    }
    Ok(deck)
}

fn keyword_param(line: &str, key: &str) -> Option<String> {
    line.split(',').skip(1).find_map(|p| {
        let (k, v) = p.split_once('=')?;
        (k.trim().eq_ignore_ascii_case(key)).then(|| v.trim().to_string())
    })
}

/// The most nodes one `*NSET, GENERATE` line may name (a bound against a typo's range).
const MAX_GENERATED: u64 = 100_000_000;

fn read_deck_into(path: &Path, deck: &mut Deck, depth: usize) -> Result<(), IoError> {
    if depth > 16 {
        return Err(IoError::Format {
            path: path.display().to_string(),
            msg: "*INCLUDE nested more than 16 deep (a cycle?)".into(),
        });
    }
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
    enum Block {
        None,
        Node(Option<String>),
        Nset(String, bool),
        Element(Option<crate::mesh::CellKind>, String),
    }
    // the fields of an element line continued on the next (a trailing comma)
    let mut pending: Vec<u64> = Vec::new();
    let mut block = Block::None;
    let perr = |line: usize, msg: String| IoError::Parse { path: path.display().to_string(), line: line as u64 + 1, msg };
    for (ln, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with("**") {
            continue;
        }
        if let Some(kw) = line.strip_prefix('*') {
            if !pending.is_empty() {
                return Err(perr(ln, format!("element {} ends before all its nodes are listed", pending[0])));
            }
            let name = kw.split(',').next().unwrap_or("").trim().to_ascii_uppercase();
            block = match name.as_str() {
                "NODE" => Block::Node(keyword_param(line, "NSET").map(|s| s.to_ascii_uppercase())),
                "NSET" => {
                    let set =
                        keyword_param(line, "NSET").ok_or_else(|| perr(ln, "*NSET without NSET=".into()))?.to_ascii_uppercase();
                    let gen = line.to_ascii_uppercase().split(',').skip(1).any(|p| p.trim() == "GENERATE");
                    deck.nsets.entry(set.clone()).or_default();
                    Block::Nset(set, gen)
                }
                "INCLUDE" => {
                    let inc = keyword_param(line, "INPUT").ok_or_else(|| perr(ln, "*INCLUDE without INPUT=".into()))?;
                    let inc = inc.trim_matches('"');
                    let p = path.parent().unwrap_or(Path::new(".")).join(inc);
                    read_deck_into(&p, deck, depth + 1)?;
                    Block::None
                }
                "ELEMENT" => {
                    let ty = keyword_param(line, "TYPE").ok_or_else(|| perr(ln, "*ELEMENT without TYPE=".into()))?;
                    Block::Element(crate::mesh::CellKind::from_deck(&ty), ty.to_ascii_uppercase())
                }
                _ => Block::None,
            };
            continue;
        }
        match &block {
            Block::None => {}
            Block::Node(set) => {
                let f: Vec<&str> = line.split(',').map(|s| s.trim()).filter(|s| !s.is_empty()).collect();
                if f.len() < 2 {
                    return Err(perr(ln, format!("*NODE line needs `id, x[, y[, z]]`, got {line:?}")));
                }
                let id: u64 = f[0].parse().map_err(|_| perr(ln, format!("bad node id {:?}", f[0])))?;
                let mut x = [0.0f64; 3];
                for d in 0..3.min(f.len() - 1) {
                    x[d] = f[d + 1].parse().map_err(|_| perr(ln, format!("bad coordinate {:?}", f[d + 1])))?;
                    if !x[d].is_finite() {
                        return Err(perr(ln, format!("coordinate {:?} is not finite", f[d + 1])));
                    }
                }
                if let Some(old) = deck.nodes.insert(id, x) {
                    if old != x {
                        return Err(perr(
                            ln,
                            format!("node {id} is defined again with other coordinates ({old:?} before, {x:?} here)"),
                        ));
                    }
                }
                if let Some(s) = set {
                    deck.nsets.entry(s.clone()).or_default().push(id);
                }
            }
            Block::Nset(set, gen) => {
                let f: Vec<&str> = line.split(',').map(|s| s.trim()).filter(|s| !s.is_empty()).collect();
                let mut ids = Vec::new();
                if *gen {
                    let v: Vec<u64> = f
                        .iter()
                        .map(|s| s.parse::<u64>())
                        .collect::<Result<_, _>>()
                        .map_err(|_| perr(ln, format!("bad GENERATE line {line:?}")))?;
                    let (a, b, s) = match v.as_slice() {
                        [a, b] => (*a, *b, 1),
                        [a, b, s] if *s > 0 => (*a, *b, *s),
                        _ => return Err(perr(ln, format!("GENERATE needs `first, last[, step]`, got {line:?}"))),
                    };
                    if b < a || (b - a) / s >= MAX_GENERATED {
                        return Err(perr(
                            ln,
                            format!("GENERATE {a} … {b} step {s}: the range must ascend and name at most {MAX_GENERATED} nodes"),
                        ));
                    }
                    ids.extend((a..=b).step_by(s as usize));
                } else {
                    for t in f {
                        match t.parse::<u64>() {
                            Ok(id) => ids.push(id),
                            Err(_) => {
                                let other = deck.nsets.get(&t.to_ascii_uppercase()).ok_or_else(|| {
                                    perr(ln, format!("{t:?} is neither a node number nor a set defined before"))
                                })?;
                                ids.extend(other.iter().copied());
                            }
                        }
                    }
                }
                deck.nsets.get_mut(set).unwrap().extend(ids);
            }
            Block::Element(None, ty) => {
                if !line.ends_with(',') {
                    *deck.skipped_elements.entry(ty.clone()).or_default() += 1;
                }
            }
            Block::Element(Some(kind), _) => {
                let mut entries = 0;
                for t in line.split(',').map(|s| s.trim()).filter(|s| !s.is_empty()) {
                    pending.push(t.parse().map_err(|_| perr(ln, format!("bad element or node number {t:?}")))?);
                    entries += 1;
                }
                let want = 1 + kind.node_count();
                let short =
                    || perr(ln, format!("element {} lists {} nodes, a {kind:?} has {}", pending[0], pending.len() - 1, want - 1));
                // a line continues on the next when it ends with a comma or is full (16 entries)
                if pending.len() > want || (pending.len() < want && !line.ends_with(',') && entries < 16) {
                    return Err(short());
                }
                if pending.len() == want {
                    deck.cells.push(*kind, &pending[1..]).map_err(|m| perr(ln, m))?;
                    pending.clear();
                }
            }
        }
    }
    if !pending.is_empty() {
        return Err(perr(
            text.lines().count().saturating_sub(1),
            format!("element {} ends before all its nodes are listed", pending[0]),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deck_with_include_and_generate() {
        let d = std::env::temp_dir().join(format!("femor-ccx-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("mesh.inp"), "*NODE, NSET=NALL\n1, 0., 0., 0.\n2, 1.0, 0, 0\n3, 1, 1, 0\n*NSET, NSET=A\n1, 3,\n")
            .unwrap();
        std::fs::write(
            d.join("job.inp"),
            "** comment\n*INCLUDE, INPUT=mesh.inp\n*NSET,NSET=B, GENERATE\n1, 3, 2\n*nset, nset=C\nA, 2\n",
        )
        .unwrap();
        let deck = read_deck(&d.join("job.inp")).unwrap();
        assert_eq!(deck.nodes.len(), 3);
        assert_eq!(deck.nodes[&2], [1.0, 0.0, 0.0]);
        assert_eq!(deck.nsets["A"], vec![1, 3]);
        assert_eq!(deck.nsets["B"], vec![1, 3]);
        assert_eq!(deck.nsets["C"], vec![1, 2, 3]);
        assert_eq!(deck.nsets["NALL"], vec![1, 2, 3]);
        std::fs::write(d.join("bad.inp"), "*NSET, NSET=X\nNOPE\n").unwrap();
        let e = read_deck(&d.join("bad.inp")).unwrap_err().to_string();
        assert!(e.contains("bad.inp:2:") && e.contains("NOPE"), "{e}");
        std::fs::write(d.join("twice.inp"), "*NODE\n1, 0, 0, 0\n1, 0, 0, 0\n2, 1, 0, 0\n2, 1, 0.5, 0\n").unwrap();
        let e = read_deck(&d.join("twice.inp")).unwrap_err().to_string();
        assert!(e.contains("twice.inp:5:") && e.contains("node 2 is defined again"), "{e}");
        std::fs::write(d.join("huge.inp"), "*NSET, NSET=H, GENERATE\n1, 18446744073709551615\n").unwrap();
        let e = read_deck(&d.join("huge.inp")).unwrap_err().to_string();
        assert!(e.contains("huge.inp:2:") && e.contains("at most"), "{e}");
        std::fs::write(
            d.join("el.inp"),
            "*NODE\n1,0,0,0\n2,1,0,0\n3,0,1,0\n4,0,0,1\n*ELEMENT, TYPE=C3D4, ELSET=E\n1, 1, 2, 3, 4\n\
             *ELEMENT, TYPE=C3D4\n2, 1, 2,\n3, 4\n*ELEMENT, TYPE=B31\n3, 1, 2\n4, 2, 3\n",
        )
        .unwrap();
        let deck = read_deck(&d.join("el.inp")).unwrap();
        assert_eq!(deck.cells.len(), 2);
        assert_eq!(deck.cells.nodes, vec![1, 2, 3, 4, 1, 2, 3, 4]);
        assert_eq!(deck.skipped_elements["B31"], 2);
        std::fs::write(d.join("short.inp"), "*ELEMENT, TYPE=C3D10\n1, 1, 2, 3, 4\n").unwrap();
        let e = read_deck(&d.join("short.inp")).unwrap_err().to_string();
        assert!(e.contains("short.inp:2:") && e.contains("element 1 lists 4 nodes"), "{e}");
        std::fs::write(d.join("cut.inp"), "*ELEMENT, TYPE=C3D4\n1, 1, 2,\n*NODE\n1, 0, 0, 0\n").unwrap();
        let e = read_deck(&d.join("cut.inp")).unwrap_err().to_string();
        assert!(e.contains("cut.inp:3:") && e.contains("ends before"), "{e}");
        std::fs::write(d.join("job.dof"), "1.1\n1.2\n2.1\n").unwrap();
        let dofs = read_dof_file(&d.join("job.dof")).unwrap();
        assert_eq!(dofs.dof_of_equation, vec![0, 1, 2]);
        std::fs::write(d.join("job.sti"), "1 1 2.0\n1 2 -1.0\n2 2 2.0\n2 3 0.0\n3 3 5\n").unwrap();
        std::fs::write(d.join("job.mas"), "1 1 1.0\n3 3 1.0\n2 2 1.0\n").unwrap();
        let comm = Comm::single();
        let (k, m, _) = read_matrices(&comm, &d.join("job")).unwrap();
        assert_eq!(k.global_nnz(&comm), 5);
        assert_eq!(m.diagonal(), vec![1.0; 3]);
        std::fs::write(d.join("job.mas"), "1 1 1.0\n3 2 1.0\n").unwrap();
        let e = read_matrices(&comm, &d.join("job")).unwrap_err().to_string();
        assert!(e.contains("job.mas:2:"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
