//! Building an [`FeModel`] from user files: Matrix Market pairs or CalculiX jobs, with
//! node tables, DOF tables and named DOF sets, and the checks real FE data needs.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! use femor_io::import::{import_mtx, MtxImport, ImportOptions};
//! let comm = Comm::single();
//! let spec = MtxImport { k: "K.mtx.gz".into(), m: "M.mtx.gz".into(), nodes: None, dofs: None, sets: vec![] };
//! let (model, report) = import_mtx(&comm, &spec, &ImportOptions::default()).unwrap();
//! for w in &report.warnings { eprintln!("warning: {w}"); }
//! ```

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use femor_distmat::{Comm, DistCsr, ReduceOp};
use sha2::{Digest, Sha256};

use crate::calculix;
use crate::model::{DofTable, FeModel, NodeTable, Provenance, SourceFile};
use crate::mtx::{self, Triangle};
use crate::IoError;

/// Matrix Market input files.
#[derive(Clone, Debug, Default)]
pub struct MtxImport {
    pub k: PathBuf,
    pub m: PathBuf,
    /// `node_id,x,y,z` (header line)
    pub nodes: Option<PathBuf>,
    /// `dof,node_id,direction` (header line); default: 3 DOF per node, g = 3(node−1)+dir−1
    pub dofs: Option<PathBuf>,
    /// named DOF sets: one 0-based DOF per line, `#` comments
    pub sets: Vec<(String, PathBuf)>,
}

/// CalculiX input: `JOB.sti`, `JOB.mas`, `JOB.dof`, the deck for nodes and `*NSET`s.
#[derive(Clone, Debug, Default)]
pub struct CalculixImport {
    pub job: PathBuf,
    pub inp: Option<PathBuf>,
    pub sets: Vec<(String, PathBuf)>,
    /// deck node sets to import as DOF sets (every DOF of their nodes), by name
    pub nsets: Vec<String>,
}

/// Checks an import applies.
#[derive(Clone, Debug)]
pub struct ImportOptions {
    /// ‖K − Kᵀ‖max/‖K‖max above which a general K is refused (below: symmetrized, warned)
    pub symmetry_tol: f64,
    /// accept DOF whose row of M is zero (massless DOF such as Lagrange multipliers)
    pub allow_massless: bool,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions { symmetry_tol: 1e-6, allow_massless: false }
    }
}

/// What an import noticed.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ImportReport {
    pub warnings: Vec<String>,
    pub symmetry_error_k: f64,
    pub symmetry_error_m: f64,
}

fn sha256_file(path: &Path) -> Result<SourceFile, IoError> {
    let mut f = std::fs::File::open(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
        if n == 0 {
            break;
        }
        bytes += n as u64;
        h.update(&buf[..n]);
    }
    let digest = h.finalize();
    Ok(SourceFile { path: path.display().to_string(), bytes, sha256: digest.iter().map(|b| format!("{b:02x}")).collect() })
}

/// Provenance of the given files (hashed on rank 0 only, which writes it).
pub(crate) fn provenance(comm: &Comm, source: String, files: &[&Path]) -> Result<Provenance, IoError> {
    let mut list = Vec::new();
    if comm.is_root() {
        for f in files {
            list.push(sha256_file(f)?);
        }
    }
    Ok(Provenance {
        source,
        files: list,
        femor_version: env!("CARGO_PKG_VERSION").into(),
        created: crate::utc_now(),
        notes: vec![],
    })
}

/// Reads a DOF set file: one 0-based index per line, `#` comments, blank lines allowed.
pub fn read_set_file(path: &Path, n: usize) -> Result<Vec<usize>, IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
    let mut v = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let t = line.split('#').next().unwrap_or("").trim();
        if t.is_empty() {
            continue;
        }
        let perr = |msg: String| IoError::Parse { path: path.display().to_string(), line: ln as u64 + 1, msg };
        let d: usize = t.parse().map_err(|_| perr(format!("expected a 0-based DOF index, got {t:?}")))?;
        if d >= n {
            return Err(perr(format!("DOF {d} is out of range (the model has {n} DOF)")));
        }
        v.push(d);
    }
    v.sort_unstable();
    if let Some(w) = v.windows(2).find(|w| w[0] == w[1]) {
        return Err(IoError::Format { path: path.display().to_string(), msg: format!("DOF {} is listed twice", w[0]) });
    }
    Ok(v)
}

/// One data line of a CSV table: its line number, its integer fields, then its real ones.
struct CsvRow {
    line: u64,
    ints: Vec<u64>,
    reals: Vec<f64>,
}

/// A CSV with a header line: `n_int` non-negative integer fields (ids, indices), then
/// `n_real` finite numbers on every non-empty line.
fn read_csv(path: &Path, n_int: usize, n_real: usize) -> Result<Vec<CsvRow>, IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let perr = |msg: String| IoError::Parse { path: path.display().to_string(), line: ln as u64 + 1, msg };
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != n_int + n_real {
            return Err(perr(format!("expected {} fields, got {} in {line:?}", n_int + n_real, f.len())));
        }
        let ints = f[..n_int]
            .iter()
            .enumerate()
            .map(|(c, t)| {
                t.parse::<u64>().map_err(|_| perr(format!("field {}: expected a non-negative integer, got {t:?}", c + 1)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let reals = f[n_int..]
            .iter()
            .enumerate()
            .map(|(c, t)| match t.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(perr(format!("field {}: expected a finite number, got {t:?}", n_int + c + 1))),
            })
            .collect::<Result<Vec<_>, _>>()?;
        out.push(CsvRow { line: ln as u64 + 1, ints, reals });
    }
    Ok(out)
}

/// The node table `id,x,y,z`: a node listed twice must have the same coordinates.
pub(crate) fn read_node_csv(path: &Path) -> Result<BTreeMap<u64, [f64; 3]>, IoError> {
    let mut coords = BTreeMap::new();
    for r in read_csv(path, 1, 3)? {
        let x = [r.reals[0], r.reals[1], r.reals[2]];
        if let Some(old) = coords.insert(r.ints[0], x) {
            if old != x {
                return Err(IoError::Parse {
                    path: path.display().to_string(),
                    line: r.line,
                    msg: format!("node {} is listed again with other coordinates ({old:?} before, {x:?} here)", r.ints[0]),
                });
            }
        }
    }
    Ok(coords)
}

/// The DOF table `dof,node,direction` of an `n`-DOF model: every DOF once, every
/// (node, direction) once, directions 1–6.
pub(crate) fn read_dof_csv(path: &Path, n: usize) -> Result<Vec<(u64, u8)>, IoError> {
    let rows = read_csv(path, 3, 0)?;
    if rows.len() != n {
        return Err(IoError::Format {
            path: path.display().to_string(),
            msg: format!("{} DOF rows for a {n}-DOF model", rows.len()),
        });
    }
    let mut all = vec![(0u64, 0u8); n];
    let mut line_of = vec![0u64; n];
    let mut owner: BTreeMap<(u64, u8), (u64, u64)> = BTreeMap::new();
    for r in &rows {
        let (g, node, dir) = (r.ints[0], r.ints[1], r.ints[2]);
        let perr = |msg: String| IoError::Parse { path: path.display().to_string(), line: r.line, msg };
        if g >= n as u64 {
            return Err(perr(format!("DOF {g} is out of range (the model has {n} DOF, numbered from 0)")));
        }
        if !(1..=6).contains(&dir) {
            return Err(perr(format!("DOF {g}: direction {dir} is not 1–6")));
        }
        let g = g as usize;
        if all[g].1 != 0 {
            return Err(perr(format!("DOF {g} is listed again (first on line {})", line_of[g])));
        }
        if let Some((other, line)) = owner.insert((node, dir as u8), (g as u64, r.line)) {
            return Err(perr(format!("DOF {g} and DOF {other} (line {line}) are both node {node} direction {dir}")));
        }
        all[g] = (node, dir as u8);
        line_of[g] = r.line;
    }
    Ok(all)
}

/// Rows of `a` that are entirely zero (this rank's, as global indices).
fn zero_rows(a: &DistCsr, start: usize) -> Vec<usize> {
    (0..a.local_nrows()).filter(|&i| a.row(i).all(|(_, v)| v == 0.0)).map(|i| start + i).collect()
}

/// The error of the lowest rank that has an example (`msg`); the others name it. Collective.
fn first_report(comm: &Comm, msg: Option<String>, what: &str) -> IoError {
    match comm.first_failure(msg.as_deref()) {
        Some((rank, message)) if rank != comm.rank() => IoError::OnOtherRank { rank, message },
        Some((_, m)) => IoError::Invalid(m),
        None => IoError::Invalid(format!("{what} (no rank kept an example)")),
    }
}

/// The checks of every import: dimensions, symmetry, orphan and massless DOF.
pub(crate) fn check_and_build(
    comm: &Comm,
    mut k: DistCsr,
    mut m: DistCsr,
    names: (&Path, &Path),
    dofs: DofTable,
    opts: &ImportOptions,
    report: &mut ImportReport,
) -> Result<(DistCsr, DistCsr, DofTable), IoError> {
    if k.nrows() != m.nrows() || k.ncols() != k.nrows() || m.ncols() != m.nrows() {
        return Err(IoError::Invalid(format!(
            "K ({}) is {} × {} but M ({}) is {} × {}: they must be square and of one size",
            names.0.display(),
            k.nrows(),
            k.ncols(),
            names.1.display(),
            m.nrows(),
            m.ncols()
        )));
    }
    let mut exact = [false; 2];
    for (a, name, slot) in [(&mut k, names.0, 0), (&mut m, names.1, 1)] {
        if a.is_symmetric() {
            continue;
        }
        let err = a.symmetry_error(comm)?;
        if slot == 0 {
            report.symmetry_error_k = err;
        } else {
            report.symmetry_error_m = err;
        }
        if err > opts.symmetry_tol {
            return Err(IoError::Format {
                path: name.display().to_string(),
                msg: format!("the matrix is not symmetric: ‖A − Aᵀ‖max/‖A‖max = {err:.3e} > {:.1e}", opts.symmetry_tol),
            });
        }
        if err == 0.0 {
            // both triangles stored and equal: nothing to average
            exact[slot] = true;
            continue;
        }
        if err > 0.0 {
            report
                .warnings
                .push(format!("{}: not exactly symmetric (‖A − Aᵀ‖max/‖A‖max = {err:.3e}); using (A + Aᵀ)/2", name.display()));
        }
        let t = a.transpose(comm)?;
        let (s, _) = DistCsr::linear_combination(comm, 0.5, a, 0.5, &t)?;
        *a = s.with_symmetric(true);
    }
    if exact[0] {
        k = k.with_symmetric(true);
    }
    if exact[1] {
        m = m.with_symmetric(true);
    }
    let start = k.row_map().start(comm.rank());
    let describe = |rows: &[usize]| -> String {
        rows.iter()
            .take(10)
            .map(|&g| format!("DOF {g} (node {} dir {})", dofs.node[g - start], dofs.dir[g - start]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let negative: Vec<usize> = m.diagonal().iter().enumerate().filter(|e| *e.1 < 0.0).map(|e| start + e.0).collect();
    let n_negative = comm.allreduce(negative.len() as u64, ReduceOp::Sum);
    if n_negative > 0 {
        let msg = (!negative.is_empty()).then(|| {
            format!(
                "{}: M has {n_negative} negative diagonal entries, so it is not a mass matrix (positive semidefinite), e.g. {}",
                names.1.display(),
                describe(&negative)
            )
        });
        return Err(first_report(comm, msg, "negative diagonal entries of M"));
    }
    let zk = zero_rows(&k, start);
    let zm = zero_rows(&m, start);
    let orphans: Vec<usize> = zk.iter().copied().filter(|g| zm.binary_search(g).is_ok()).collect();
    let count = |v: &[usize]| comm.allreduce(v.len() as u64, ReduceOp::Sum);
    let (n_orphan, n_massless, n_nostiff) = (count(&orphans), count(&zm), count(&zk));
    let local_msg = if !orphans.is_empty() {
        Some(format!("orphan nodes: {n_orphan} DOF have no stiffness and no mass, e.g. {}", describe(&orphans)))
    } else if !zm.is_empty() && !opts.allow_massless {
        Some(format!("{n_massless} DOF have a zero row in M (massless; pass --allow-massless to accept), e.g. {}", describe(&zm)))
    } else if !zk.is_empty() {
        Some(format!("{n_nostiff} DOF have a zero row in K (no stiffness), e.g. {}", describe(&zk)))
    } else {
        None
    };
    let bad = n_orphan > 0 || (n_massless > 0 && !opts.allow_massless) || n_nostiff > 0;
    if bad {
        return Err(first_report(comm, local_msg, "bad rows in K or M"));
    }
    if n_massless > 0 {
        report.warnings.push(format!("{n_massless} massless DOF accepted"));
    }
    Ok((k, m, dofs))
}

pub(crate) fn local_dof_table(comm: &Comm, k: &DistCsr, all: &[(u64, u8)]) -> DofTable {
    let r = k.row_map().range(comm.rank());
    DofTable { node: all[r.clone()].iter().map(|e| e.0).collect(), dir: all[r].iter().map(|e| e.1).collect() }
}

pub(crate) fn local_node_table(dofs: &DofTable, coords: &BTreeMap<u64, [f64; 3]>) -> NodeTable {
    let mut ids: Vec<u64> = dofs.node.clone();
    ids.sort_unstable();
    ids.dedup();
    let mut t = NodeTable::default();
    for id in ids {
        if let Some(c) = coords.get(&id) {
            t.ids.push(id);
            t.coords.push(*c);
        }
    }
    t
}

/// Node-based sets as DOF sets: every DOF of the named nodes, for DOF in any order;
/// unknown nodes are errors.
fn node_set_dofs(name: &str, nodes: &[u64], all: &[(u64, u8)]) -> Result<Vec<usize>, IoError> {
    let want: std::collections::HashSet<u64> = nodes.iter().copied().collect();
    let out: Vec<usize> = all.iter().enumerate().filter(|e| want.contains(&e.1 .0)).map(|e| e.0).collect();
    let have: std::collections::HashSet<u64> = out.iter().map(|&g| all[g].0).collect();
    if let Some(id) = nodes.iter().find(|id| !have.contains(id)) {
        return Err(IoError::Invalid(format!("set {name} names node {id}, which has no DOF in the model")));
    }
    Ok(out)
}

/// The DOF sets of an import: set files (`--set NAME=FILE`) and the deck's node sets
/// (`--nset NAME`), over the DOF map `all` of an `n`-DOF model.
pub(crate) fn collect_sets(
    files: &[(String, PathBuf)],
    nsets: &[String],
    deck: Option<&calculix::Deck>,
    n: usize,
    all: &[(u64, u8)],
) -> Result<BTreeMap<String, Vec<usize>>, IoError> {
    let mut sets = BTreeMap::new();
    for (name, p) in files {
        add_set(&mut sets, name, read_set_file(p, n)?)?;
    }
    for name in nsets {
        let d = deck.ok_or_else(|| IoError::Invalid(format!("node set {name} needs the input deck (--inp)")))?;
        let ids = d.nsets.get(&name.to_ascii_uppercase()).ok_or_else(|| {
            IoError::Invalid(format!(
                "the deck defines no node set {name}; it defines {}",
                d.nsets.keys().cloned().collect::<Vec<_>>().join(", ")
            ))
        })?;
        add_set(&mut sets, name, node_set_dofs(name, ids, all)?)?;
    }
    Ok(sets)
}

/// Imports a Matrix Market pair (collective).
pub fn import_mtx(comm: &Comm, spec: &MtxImport, opts: &ImportOptions) -> Result<(FeModel, ImportReport), IoError> {
    let mut report = ImportReport::default();
    let (k, dk) = mtx::read_matrix_counted(comm, &spec.k, Triangle::Both)?;
    let (m, dm) = mtx::read_matrix_counted(comm, &spec.m, Triangle::Both)?;
    for (d, p) in [(dk, &spec.k), (dm, &spec.m)] {
        if d > 0 {
            report.warnings.push(format!("{}: {d} entries repeat an earlier (row, column) and were summed into it", p.display()));
        }
    }
    let n = k.nrows();
    let all: Vec<(u64, u8)> = match &spec.dofs {
        Some(p) => read_dof_csv(p, n)?,
        None => (0..n).map(|g| ((g / 3) as u64 + 1, (g % 3) as u8 + 1)).collect(),
    };
    let dofs = local_dof_table(comm, &k, &all);
    let (k, m, dofs) = check_and_build(comm, k, m, (&spec.k, &spec.m), dofs, opts, &mut report)?;
    let nodes = match &spec.nodes {
        Some(p) => {
            let coords = read_node_csv(p)?;
            let mut missing: Vec<u64> = all.iter().map(|e| e.0).filter(|id| !coords.contains_key(id)).collect();
            missing.dedup();
            if !missing.is_empty() {
                return Err(IoError::Format {
                    path: p.display().to_string(),
                    msg: format!("{} nodes of the DOF table have no coordinates, e.g. node {}", missing.len(), missing[0]),
                });
            }
            Some(local_node_table(&dofs, &coords))
        }
        None => None,
    };
    let mut sets = BTreeMap::new();
    for (name, p) in &spec.sets {
        add_set(&mut sets, name, read_set_file(p, n)?)?;
    }
    let mut files: Vec<&Path> = vec![&spec.k, &spec.m];
    files.extend(spec.nodes.iter().map(|p| p.as_path()));
    files.extend(spec.dofs.iter().map(|p| p.as_path()));
    files.extend(spec.sets.iter().map(|s| s.1.as_path()));
    let mut prov = provenance(comm, format!("femor import --k {} --m {}", spec.k.display(), spec.m.display()), &files)?;
    prov.notes = report.warnings.clone();
    let name = spec.k.file_stem().map(|s| s.to_string_lossy().trim_end_matches(".mtx").to_string()).unwrap_or_default();
    Ok((FeModel::imported(name, (k, m), dofs, nodes, sets, prov), report))
}

/// Adds the DOF set `name`: an error when the name cannot be stored or is given twice.
fn add_set(sets: &mut BTreeMap<String, Vec<usize>>, name: &str, dofs: Vec<usize>) -> Result<(), IoError> {
    crate::model::check_set_name(name).map_err(IoError::Invalid)?;
    if sets.insert(name.to_string(), dofs).is_some() {
        return Err(IoError::Invalid(format!("the DOF set {name:?} is given twice (--set and --nset names must differ)")));
    }
    Ok(())
}

/// Imports a CalculiX job (collective).
pub fn import_calculix(comm: &Comm, spec: &CalculixImport, opts: &ImportOptions) -> Result<(FeModel, ImportReport), IoError> {
    let mut report = ImportReport::default();
    let (k, m, cdofs) = calculix::read_matrices(comm, &spec.job)?;
    let n = k.nrows();
    let dofs = local_dof_table(comm, &k, &cdofs.node_dir);
    let sti = calculix::path_with_ext(&spec.job, "sti");
    let mas = calculix::path_with_ext(&spec.job, "mas");
    let (k, m, dofs) = check_and_build(comm, k, m, (&sti, &mas), dofs, opts, &mut report)?;
    let deck = match &spec.inp {
        Some(p) => Some(calculix::read_deck(p)?),
        None => None,
    };
    let nodes = match &deck {
        Some(d) => {
            if let Some(e) = cdofs.node_dir.iter().find(|e| !d.nodes.contains_key(&e.0)) {
                return Err(IoError::Invalid(format!("node {} carries DOF but has no *NODE line in the deck", e.0)));
            }
            Some(local_node_table(&dofs, &d.nodes))
        }
        None => None,
    };
    let sets = collect_sets(&spec.sets, &spec.nsets, deck.as_ref(), n, &cdofs.node_dir)?;
    let dof = calculix::path_with_ext(&spec.job, "dof");
    let mut files: Vec<&Path> = vec![&sti, &mas, &dof];
    files.extend(spec.inp.iter().map(|p| p.as_path()));
    files.extend(spec.sets.iter().map(|s| s.1.as_path()));
    let mut prov = provenance(comm, format!("femor import --calculix {}", spec.job.display()), &files)?;
    prov.notes = report.warnings.clone();
    let name = spec.job.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let mut model = FeModel::imported(name, (k, m), dofs, nodes, sets, prov);
    let dof_nodes: std::collections::BTreeSet<u64> = cdofs.node_dir.iter().map(|e| e.0).collect();
    model.mesh = deck_mesh(comm, deck.as_ref(), &dof_nodes, &mut report);
    Ok((model, report))
}

/// The deck's cells whose nodes all carry DOF, on rank 0 (None elsewhere or without
/// cells); cells left out and element types not kept are reported as warnings.
pub(crate) fn deck_mesh(
    comm: &Comm,
    deck: Option<&calculix::Deck>,
    dof_nodes: &std::collections::BTreeSet<u64>,
    report: &mut ImportReport,
) -> Option<crate::mesh::Cells> {
    let deck = deck?;
    for (ty, count) in &deck.skipped_elements {
        report.warnings.push(format!("{count} elements of type {ty} are not kept in the mesh (no surface)"));
    }
    let cells = deck.cells.keep(|id| dof_nodes.contains(&id));
    let dropped = deck.cells.len() - cells.len();
    if dropped > 0 {
        report.warnings.push(format!("{dropped} elements have nodes without DOF and are not kept in the mesh"));
    }
    (comm.is_root() && !cells.is_empty()).then_some(cells)
}
