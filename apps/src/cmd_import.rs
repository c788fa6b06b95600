//! `femor import`: Matrix Market, CalculiX, Nastran OP4, Harwell–Boeing or Abaqus files
//! into one HDF5 model file.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_io::import::{import_calculix, import_mtx, CalculixImport, ImportOptions, MtxImport};
use femor_io::import_fe::{import_fe, FeFormat, FeImport};
use femor_io::loads::{read_load, Role};
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  femor import --k K.mtx.gz --m M.mtx.gz --nodes nodes.csv --dofs dofs.csv --set interface=interface.txt --input bearings=B.mtx --output sensors=C.csv -o model.h5\n  femor import --calculix models/job_mat --inp models/job_mat.inp --nset NEND -o model.h5\n  femor import --op4 kaa.op4 --k-name KAAX --m-name MAAX --dof-map grids.csv --nodes nodes.csv -o model.h5\n  femor import --hb-k K.matrix --hb-m M.matrix --mapping K.mapping -o model.h5\n  femor import --abaqus-k job_STIF1.mtx --abaqus-m job_MASS1.mtx --inp job.inp --nset BEARING -o model.h5"
)]
pub struct Args {
    /// Stiffness matrix (Matrix Market, optionally .gz)
    #[arg(long, requires = "m", conflicts_with = "calculix")]
    k: Option<PathBuf>,
    /// Mass matrix (Matrix Market, optionally .gz)
    #[arg(long, requires = "k")]
    m: Option<PathBuf>,
    /// Node coordinates: CSV `node_id,x,y,z` with a header line
    #[arg(long)]
    nodes: Option<PathBuf>,
    /// DOF table: CSV `dof,node_id,direction` with a header line
    #[arg(long)]
    dofs: Option<PathBuf>,
    /// CalculiX job path without extension (reads JOB.sti, JOB.mas, JOB.dof)
    #[arg(long)]
    calculix: Option<PathBuf>,
    /// Input deck (CalculiX or Abaqus) for node coordinates and *NSETs (default JOB.inp for --calculix)
    #[arg(long)]
    inp: Option<PathBuf>,
    /// Nastran OUTPUT4 file (ASCII or binary) holding K and M
    #[arg(long)]
    op4: Option<PathBuf>,
    /// Name of K in the OP4 file
    #[arg(long, default_value = "KAAX")]
    k_name: String,
    /// Name of M in the OP4 file
    #[arg(long, default_value = "MAAX")]
    m_name: String,
    /// Harwell–Boeing stiffness matrix (RSA or RUA, e.g. from ANSYS HBMAT)
    #[arg(long, requires = "hb_m")]
    hb_k: Option<PathBuf>,
    /// Harwell–Boeing mass matrix
    #[arg(long, requires = "hb_k")]
    hb_m: Option<PathBuf>,
    /// Abaqus *MATRIX OUTPUT stiffness file (JOB_STIF1.mtx; MATRIX INPUT or COORDINATE form)
    #[arg(long, requires = "abaqus_m")]
    abaqus_k: Option<PathBuf>,
    /// Abaqus *MATRIX OUTPUT mass file (JOB_MASS1.mtx)
    #[arg(long, requires = "abaqus_k")]
    abaqus_m: Option<PathBuf>,
    /// DOF map in matrix row order for OP4, Harwell–Boeing and Abaqus COORDINATE files: CSV `grid,component` or `dof,node_id,direction`, with a header line
    #[arg(long)]
    dof_map: Option<PathBuf>,
    /// ANSYS .mapping file (equation, node, DOF label) for a Harwell–Boeing import
    #[arg(long)]
    mapping: Option<PathBuf>,
    /// Named DOF set NAME=FILE (one 0-based DOF per line, # comments); repeatable
    #[arg(long = "set", value_parser = parse_set)]
    sets: Vec<(String, PathBuf)>,
    /// Input matrix B NAME=FILE: Matrix Market N × p (columns = load cases) or CSV force pattern `node,direction,value,column` (columns from 1); repeatable
    #[arg(long = "input", value_parser = femor_io::loads::parse_named_file)]
    inputs: Vec<(String, PathBuf)>,
    /// Output matrix C NAME=FILE: Matrix Market q × N or CSV `node,direction,value,row` (rows from 1); repeatable
    #[arg(long = "output", value_parser = femor_io::loads::parse_named_file)]
    outputs: Vec<(String, PathBuf)>,
    /// A deck node set to import as a DOF set (CalculiX); repeatable
    #[arg(long = "nset")]
    nsets: Vec<String>,
    /// Accept DOF whose row of M is zero (massless)
    #[arg(long)]
    allow_massless: bool,
    /// Output model file
    #[arg(short = 'o', long = "out")]
    output: PathBuf,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
}

fn parse_set(s: &str) -> Result<(String, PathBuf), String> {
    let (n, f) = s.split_once('=').ok_or_else(|| format!("expected NAME=FILE, got {s:?}"))?;
    femor_io::model::check_set_name(n)?;
    Ok((n.to_string(), PathBuf::from(f)))
}

/// The files named on the command line (the CalculiX job's three files included).
fn named_inputs(a: &Args) -> femor_io::paths::Inputs {
    let mut inputs = femor_io::paths::Inputs::default();
    for p in [&a.k, &a.m, &a.nodes, &a.dofs, &a.inp, &a.op4, &a.hb_k, &a.hb_m, &a.abaqus_k, &a.abaqus_m, &a.dof_map, &a.mapping]
        .into_iter()
        .flatten()
    {
        inputs.add(p);
    }
    for (_, p) in a.sets.iter().chain(&a.inputs).chain(&a.outputs) {
        inputs.add(p);
    }
    if let Some(job) = &a.calculix {
        for ext in ["sti", "mas", "dof", "inp"] {
            let mut p = job.as_os_str().to_os_string();
            p.push(format!(".{ext}"));
            inputs.add(std::path::Path::new(&p));
        }
    }
    inputs
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    named_inputs(&a).check_output_all(comm, &a.output)?;
    let opts = ImportOptions { allow_massless: a.allow_massless, ..Default::default() };
    let pb = util::spinner(comm, "importing");
    let t = Instant::now();
    let fe = match (&a.op4, &a.hb_k, &a.hb_m, &a.abaqus_k, &a.abaqus_m) {
        (Some(f), None, None, None, None) => {
            Some(FeFormat::Op4 { file: f.clone(), k_name: a.k_name.clone(), m_name: a.m_name.clone() })
        }
        (None, Some(k), Some(m), None, None) => Some(FeFormat::Hb { k: k.clone(), m: m.clone() }),
        (None, None, None, Some(k), Some(m)) => Some(FeFormat::Abaqus { k: k.clone(), m: m.clone() }),
        (None, None, None, None, None) => None,
        _ => bail!("give one input format: --k/--m, --calculix, --op4, --hb-k/--hb-m or --abaqus-k/--abaqus-m"),
    };
    if fe.is_none() && (a.dof_map.is_some() || a.mapping.is_some()) {
        bail!("--dof-map and --mapping go with --op4, --hb-k/--hb-m or --abaqus-k/--abaqus-m (Matrix Market takes --dofs)");
    }
    let (mut model, report) = match (&a.k, &a.m, &a.calculix, fe) {
        (None, None, None, Some(format)) => {
            if a.dofs.is_some() {
                bail!("--dofs is the Matrix Market DOF table; give --dof-map with this format");
            }
            let spec = FeImport {
                format,
                dof_map: a.dof_map.clone(),
                mapping: a.mapping.clone(),
                nodes: a.nodes.clone(),
                inp: a.inp.clone(),
                sets: a.sets.clone(),
                nsets: a.nsets.clone(),
            };
            import_fe(comm, &spec, &opts)?
        }
        (Some(k), Some(m), None, None) => {
            let spec =
                MtxImport { k: k.clone(), m: m.clone(), nodes: a.nodes.clone(), dofs: a.dofs.clone(), sets: a.sets.clone() };
            import_mtx(comm, &spec, &opts)?
        }
        (None, None, Some(job), None) => {
            let inp = a.inp.clone().or_else(|| {
                let mut p = job.as_os_str().to_os_string();
                p.push(".inp");
                let p = PathBuf::from(p);
                p.exists().then_some(p)
            });
            let spec = CalculixImport { job: job.clone(), inp, sets: a.sets.clone(), nsets: a.nsets.clone() };
            import_calculix(comm, &spec, &opts)?
        }
        _ => bail!("give one input format: --k/--m, --calculix, --op4, --hb-k/--hb-m or --abaqus-k/--abaqus-m"),
    };
    let t_read = util::secs(t);
    for w in &report.warnings {
        if comm.is_root() {
            tracing::warn!("{w}");
        }
    }
    // every file the import read (a deck's *INCLUDE files too)
    femor_io::paths::Inputs::new(model.provenance.files.iter().map(|f| std::path::Path::new(&f.path)))
        .check_output_all(comm, &a.output)?;
    pb.set_message("inputs and outputs");
    attach_loads(comm, &mut model, &a.inputs, &a.outputs)?;
    pb.set_message("mass check");
    let t_mass = util::add_mass_facts(comm, &mut model)?;
    pb.set_message("writing");
    let t = Instant::now();
    femor_io::h5store::write_model(comm, &model, &a.output).with_context(|| format!("writing {}", a.output.display()))?;
    let t_write = util::secs(t);
    pb.finish_and_clear();
    let v = json!({
        "n": model.n(), "nnz_full_k": model.k.global_nnz(comm), "output": a.output, "warnings": report.warnings,
        "symmetry_error_k": report.symmetry_error_k, "sets": model.sets.iter().map(|(k, v)| (k.clone(), v.len())).collect::<std::collections::BTreeMap<_, _>>(),
        "mass_check": model.mass_facts,
        "inputs": model.loads.inputs.iter().map(|(k, b)| (k.clone(), b.ncols())).collect::<std::collections::BTreeMap<_, _>>(),
        "outputs": model.loads.outputs.iter().map(|(k, c)| (k.clone(), c.ncols())).collect::<std::collections::BTreeMap<_, _>>(),
        "times_s": {"read": t_read, "mass_check": t_mass, "write": t_write}, "peak_rss_bytes": util::peak_rss_per_rank(comm),
    });
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        eprintln!("imported {} DOF in {t_read:.2} s, written in {t_write:.2} s → {}", model.n(), a.output.display());
        mass_notes(model.mass_facts.as_ref());
    }
    Ok(())
}

/// Reads the named input matrices B and output matrices C into the model. Collective.
pub(crate) fn attach_loads(
    comm: &Comm,
    model: &mut femor_io::FeModel,
    inputs: &[(String, PathBuf)],
    outputs: &[(String, PathBuf)],
) -> Result<()> {
    for (list, role) in [(inputs, Role::Input), (outputs, Role::Output)] {
        let mut seen = std::collections::BTreeSet::new();
        for (name, file) in list {
            if !seen.insert(name) {
                bail!("the {} name {name:?} is given twice", role.word());
            }
            let b = read_load(comm, file, role, model).with_context(|| format!("{} {name}", role.word()))?;
            let target = if role == Role::Input { &mut model.loads.inputs } else { &mut model.loads.outputs };
            target.insert(name.clone(), b);
        }
    }
    Ok(())
}

/// What the mass check found, where a user must know it.
pub(crate) fn mass_notes(facts: Option<&femor_io::MassFacts>) {
    let Some(f) = facts else { return };
    if f.null_dimension > 0 {
        eprintln!(
            "note: M is singular (null space of dimension {}, first null pivots at DOF {:?}): (K, M) has as many infinite eigenvalues",
            f.null_dimension,
            &f.null_pivot_dofs[..f.null_pivot_dofs.len().min(10)]
        );
    }
    if f.negative_eigenvalues > 0 {
        eprintln!("warning: M has {} negative eigenvalue(s): not a mass matrix", f.negative_eigenvalues);
    }
}
