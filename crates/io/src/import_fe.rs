//! Importing the matrix files of commercial FE codes (Nastran OP4, Harwell–Boeing from
//! ANSYS, Abaqus matrix output) with their DOF maps, node tables and sets, through the
//! same checks as the Matrix Market import.
//!
//! ```no_run
//! use femor_distmat::Comm;
//! use femor_io::import::ImportOptions;
//! use femor_io::import_fe::{import_fe, FeFormat, FeImport};
//! let comm = Comm::single();
//! let spec = FeImport {
//!     format: FeFormat::Op4 { file: "kaa.op4".into(), k_name: "KAAX".into(), m_name: "MAAX".into() },
//!     dof_map: Some("dofs.csv".into()),
//!     ..Default::default()
//! };
//! let (model, report) = import_fe(&comm, &spec, &ImportOptions::default()).unwrap();
//! println!("{} DOF; {:?}", model.n(), report.warnings);
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use femor_distmat::Comm;

use crate::fe_formats::{abaqus, dofmap, hb, on_root, op4, symmetric_csr, RootMatrix, Stored};
use crate::import::{
    check_and_build, collect_sets, local_dof_table, local_node_table, provenance, read_dof_csv, read_node_csv, ImportOptions,
    ImportReport,
};
use crate::model::FeModel;
use crate::IoError;

/// Which files hold K and M.
#[derive(Clone, Debug, PartialEq)]
pub enum FeFormat {
    /// one OUTPUT4 file holding both, chosen by name
    Op4 { file: PathBuf, k_name: String, m_name: String },
    /// two Harwell–Boeing files (`HBMAT, …, STIFF` and `MASS`)
    Hb { k: PathBuf, m: PathBuf },
    /// two Abaqus `*MATRIX OUTPUT` files (`_STIF1.mtx`, `_MASS1.mtx`)
    Abaqus { k: PathBuf, m: PathBuf },
}

impl FeFormat {
    /// The files holding K and M (the same file for OP4).
    pub fn km_files(&self) -> (&Path, &Path) {
        match self {
            FeFormat::Op4 { file, .. } => (file, file),
            FeFormat::Hb { k, m } | FeFormat::Abaqus { k, m } => (k, m),
        }
    }
}

impl Default for FeFormat {
    fn default() -> Self {
        FeFormat::Hb { k: PathBuf::new(), m: PathBuf::new() }
    }
}

/// An import from one of the [`FeFormat`]s.
#[derive(Clone, Debug, Default)]
pub struct FeImport {
    pub format: FeFormat,
    /// DOF map in matrix row order: CSV `grid,component`, or femor's `dof,node_id,direction`
    pub dof_map: Option<PathBuf>,
    /// ANSYS `.mapping` file (equation → node, DOF label)
    pub mapping: Option<PathBuf>,
    /// node coordinates: CSV `node_id,x,y,z`
    pub nodes: Option<PathBuf>,
    /// input deck (`*NODE`, `*NSET`, `*INCLUDE`) for coordinates and node sets
    pub inp: Option<PathBuf>,
    /// named DOF sets: one 0-based DOF per line
    pub sets: Vec<(String, PathBuf)>,
    /// deck node sets to import as DOF sets
    pub nsets: Vec<String>,
}

/// What the files held, on rank 0: K, M, the DOF map if the files name their DOF, notes.
struct Parsed {
    k: RootMatrix,
    m: RootMatrix,
    labels: Option<Vec<(u64, u8)>>,
    note: String,
}

fn parse(spec: &FeImport) -> Result<Parsed, IoError> {
    let p = parse_files(spec)?;
    // every row of K holds at least its diagonal: a size beyond the entries is a wrong
    // header or a cut file (and would allocate for rows that do not exist)
    if p.k.nrows > p.k.vals.len() {
        return Err(IoError::Format {
            path: spec.format.km_files().0.display().to_string(),
            msg: format!(
                "K has {} rows but only {} nonzero entries: rows without any entry (a wrong size or a cut file)",
                p.k.nrows,
                p.k.vals.len()
            ),
        });
    }
    Ok(p)
}

fn parse_files(spec: &FeImport) -> Result<Parsed, IoError> {
    match &spec.format {
        FeFormat::Op4 { file, k_name, m_name } => {
            let mut v = op4::read(file, &[k_name, m_name])?.into_iter();
            let (Some(k), Some(m)) = (v.next(), v.next()) else {
                return Err(IoError::Invalid(format!("{}: K and M were not both read", file.display())));
            };
            let note = format!(
                "source format: Nastran OUTPUT4 ({:?}), {} {:?} type {} form {}, {} {:?} type {} form {}",
                k.encoding, k.name, k.layout, k.ntype, k.form, m.name, m.layout, m.ntype, m.form
            );
            Ok(Parsed { k: k.matrix, m: m.matrix, labels: None, note })
        }
        FeFormat::Hb { k, m } => {
            Ok(Parsed { k: hb::read(k)?, m: hb::read(m)?, labels: None, note: "source format: Harwell–Boeing".into() })
        }
        FeFormat::Abaqus { k, m } => match (abaqus::read(k)?, abaqus::read(m)?) {
            (abaqus::Entries::Labelled(ek), abaqus::Entries::Labelled(em)) => {
                if spec.dof_map.is_some() || spec.mapping.is_some() {
                    return Err(IoError::Invalid(format!(
                        "{} names its DOF (FORMAT=MATRIX INPUT): give no DOF map",
                        k.display()
                    )));
                }
                let labels = abaqus::labels(&[&ek, &em]);
                let (km, mm) = (abaqus::to_matrix(&ek, &labels), abaqus::to_matrix(&em, &labels));
                Ok(Parsed { k: km, m: mm, labels: Some(labels), note: "source format: Abaqus matrix input (labelled)".into() })
            }
            (abaqus::Entries::Coordinate(ek, nk), abaqus::Entries::Coordinate(em, nm)) => {
                let n = nk.max(nm);
                let (km, mm) = (abaqus::coordinate_matrix(k, &ek, n)?, abaqus::coordinate_matrix(m, &em, n)?);
                Ok(Parsed { k: km, m: mm, labels: None, note: "source format: Abaqus coordinate".into() })
            }
            _ => Err(IoError::Invalid(format!(
                "{} and {} are in different Abaqus forms (labelled and coordinate)",
                k.display(),
                m.display()
            ))),
        },
    }
}

/// The DOF map of an `n`-DOF model from the spec's files (every rank reads them).
fn dof_map(spec: &FeImport, n: usize) -> Result<Vec<(u64, u8)>, IoError> {
    match (&spec.dof_map, &spec.mapping) {
        (Some(_), Some(_)) => {
            Err(IoError::Invalid("give either a DOF map (--dof-map) or an ANSYS mapping (--mapping), not both".into()))
        }
        (None, Some(p)) => dofmap::read_ansys_mapping(p, n),
        (Some(p), None) => {
            // the header line alone tells the two layouts apart
            let mut header = String::new();
            std::fs::File::open(p)
                .and_then(|f| std::io::BufRead::read_line(&mut std::io::BufReader::new(f), &mut header))
                .map_err(|e| IoError::Io { path: p.display().to_string(), cause: e })?;
            match header.lines().next().map(|l| l.split(',').count()) {
                Some(3) => read_dof_csv(p, n),
                _ => dofmap::read_grid_csv(p, n),
            }
        }
        (None, None) => Ok((0..n).map(|g| ((g / 3) as u64 + 1, (g % 3) as u8 + 1)).collect()),
    }
}

/// The files an import reads, in the order a user named them.
fn files(spec: &FeImport) -> Vec<&Path> {
    let (k, m) = spec.format.km_files();
    let mut f: Vec<&Path> = if matches!(spec.format, FeFormat::Op4 { .. }) { vec![k] } else { vec![k, m] };
    f.extend([&spec.dof_map, &spec.mapping, &spec.nodes, &spec.inp].into_iter().flatten().map(|p| p.as_path()));
    f.extend(spec.sets.iter().map(|s| s.1.as_path()));
    f
}

/// The command line that names these files.
fn command(spec: &FeImport) -> String {
    let mut c = match &spec.format {
        FeFormat::Op4 { file, k_name, m_name } => {
            format!("femor import --op4 {} --k-name {k_name} --m-name {m_name}", file.display())
        }
        FeFormat::Hb { k, m } => format!("femor import --hb-k {} --hb-m {}", k.display(), m.display()),
        FeFormat::Abaqus { k, m } => format!("femor import --abaqus-k {} --abaqus-m {}", k.display(), m.display()),
    };
    for (flag, p) in [("--dof-map", &spec.dof_map), ("--mapping", &spec.mapping), ("--nodes", &spec.nodes), ("--inp", &spec.inp)]
    {
        if let Some(p) = p {
            c.push_str(&format!(" {flag} {}", p.display()));
        }
    }
    c
}

/// Imports K and M from an FE code's matrix files (collective; the files are parsed on
/// rank 0 and spread over the ranks).
pub fn import_fe(comm: &Comm, spec: &FeImport, opts: &ImportOptions) -> Result<(FeModel, ImportReport), IoError> {
    let mut report = ImportReport::default();
    let parsed = on_root(comm, || parse(spec))?;
    let mut n = [parsed.as_ref().map_or(0, |p| p.k.nrows as u64)];
    comm.broadcast(&mut n, 0);
    let n = n[0] as usize;
    let (kpath, mpath) = spec.format.km_files();
    let mut labelled = [u8::from(parsed.as_ref().is_some_and(|p| p.labels.is_some()))];
    comm.broadcast(&mut labelled, 0);
    let all: Vec<(u64, u8)> = if labelled[0] == 1 {
        let lab = parsed.as_ref().and_then(|p| p.labels.clone()).unwrap_or_default();
        let (mut nodes, mut dirs): (Vec<u64>, Vec<u8>) = lab.into_iter().unzip();
        comm.broadcast_vec(&mut nodes, 0);
        comm.broadcast_vec(&mut dirs, 0);
        nodes.into_iter().zip(dirs).collect()
    } else {
        crate::agree(comm, dof_map(spec, n))?
    };
    let (k, m, note) = match parsed {
        Some(p) => (Some(p.k), Some(p.m), p.note),
        None => (None, None, String::new()),
    };
    let (k, sk) = symmetric_csr(comm, k, n, kpath)?;
    let (m, sm) = symmetric_csr(comm, m, n, mpath)?;
    let stored: Vec<String> = [(sk, kpath, "K"), (sm, mpath, "M")]
        .iter()
        .filter(|e| e.0 == Stored::OneTriangle)
        .map(|(_, p, what)| format!("{}: {what} holds one triangle, mirrored", p.display()))
        .collect();
    let dofs = local_dof_table(comm, &k, &all);
    let (k, m, dofs) = check_and_build(comm, k, m, (kpath, mpath), dofs, opts, &mut report)?;
    let deck = match &spec.inp {
        Some(p) => Some(crate::calculix::read_deck(p)?),
        None => None,
    };
    let coords: Option<BTreeMap<u64, [f64; 3]>> = match (&spec.nodes, &deck) {
        (Some(_), Some(_)) => {
            return Err(IoError::Invalid("give node coordinates either as --nodes or in the deck (--inp), not both".into()))
        }
        (Some(p), None) => Some(read_node_csv(p)?),
        (None, Some(d)) => Some(d.nodes.clone()),
        (None, None) => None,
    };
    let nodes = match coords {
        Some(c) => {
            if let Some(e) = all.iter().find(|e| !c.contains_key(&e.0)) {
                let from = spec.nodes.as_ref().or(spec.inp.as_ref()).map(|p| p.display().to_string()).unwrap_or_default();
                return Err(IoError::Invalid(format!("{from}: node {} carries DOF but has no coordinates", e.0)));
            }
            Some(local_node_table(&dofs, &c))
        }
        None => None,
    };
    let sets = collect_sets(&spec.sets, &spec.nsets, deck.as_ref(), n, &all)?;
    let mut prov = provenance(comm, command(spec), &files(spec))?;
    let mut note = [note.into_bytes()].concat();
    comm.broadcast_vec(&mut note, 0);
    prov.notes = std::iter::once(String::from_utf8_lossy(&note).to_string())
        .chain(stored)
        .chain(report.warnings.iter().cloned())
        .collect();
    let name = kpath.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let mut model = FeModel::imported(name, (k, m), dofs, nodes, sets, prov);
    let dof_nodes: std::collections::BTreeSet<u64> = all.iter().map(|e| e.0).collect();
    model.mesh = crate::import::deck_mesh(comm, deck.as_ref(), &dof_nodes, &mut report);
    Ok((model, report))
}
