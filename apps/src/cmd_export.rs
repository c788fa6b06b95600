//! `femor export`: a reduced body for a multibody code (SID) or for scripts (HDF5, Matrix Market + JSON).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_io::sid::{write_sid, M1Order};
use femor_mor::export::{prepare_body, ExportBasis, ExportOptions};
use serde_json::json;

use crate::util;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Standard Input Data (`.SID_FEM`), for SIMPACK, Neweul-M², Modelica EMBS
    Sid,
    /// one HDF5 file (layout in the README)
    H5,
    /// a directory of Matrix Market files with a JSON index
    Mtx,
    /// one HDF5 file in the terms of Exudyn's ObjectFFRFreducedOrder (load it with python/femor_exudyn.py)
    Exudyn,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Basis {
    /// eigenvectors of the reduced model (Me = I, Ke diagonal), rigid-body modes dropped
    Modal,
    /// the reduction's own coordinates
    Reduced,
}

#[derive(clap::Args)]
#[command(after_help = "Example:\n  femor export crank.h5 crank-reduced.h5 --format sid --out crank.SID_FEM --damping 0.02\n\n\
The result file must hold V (`output.write_v = true` in the run configuration). The output\n\
nodes are the nodes of the DOF set --nodes (default: interface) plus --node-ids. Mass invariants\n\
come from the model's mass matrix and node coordinates; the second-order ones are exact for\n\
solid-element models and lumped otherwise (the output says which).")]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Result file of `femor reduce` (with V)
    result: PathBuf,
    #[arg(long, value_enum, default_value = "sid")]
    format: Format,
    /// Output file (sid, h5) or directory (mtx)
    #[arg(long)]
    out: PathBuf,
    /// DOF set whose nodes are output nodes ("" for none)
    #[arg(long, default_value = "interface")]
    nodes: String,
    /// Further output node ids, comma separated
    #[arg(long, value_delimiter = ',')]
    node_ids: Vec<u64>,
    /// Origin of the body reference frame (model coordinates), x,y,z
    #[arg(long, value_delimiter = ',', default_value = "0,0,0")]
    reference: Vec<f64>,
    /// Modal damping ratio of every elastic mode
    #[arg(long, default_value_t = 0.0)]
    damping: f64,
    /// Keep rigid-body modes among the coordinates (modal basis)
    #[arg(long)]
    keep_rigid: bool,
    #[arg(long, value_enum, default_value = "modal")]
    basis: Basis,
    /// Index order of SID first-order terms: row-mode-col (PY_SID, EMBS) or row-col-mode (welib)
    #[arg(long, default_value = "row-mode-col")]
    sid_m1_order: M1Order,
    /// Export the outer surface of the model's mesh (its nodes become output nodes; exudyn: triangles for drawing)
    #[arg(long)]
    surface: bool,
    /// DOF sets whose nodes become Exudyn markers, comma separated (default: the --nodes set)
    #[arg(long, value_delimiter = ',')]
    markers: Option<Vec<String>>,
    #[arg(long)]
    json: bool,
    #[arg(long)]
    threads: Option<usize>,
}

/// The node ids of the DOF in `set`, ascending, or an error naming the known sets. Collective.
fn nodes_of_set(comm: &Comm, model: &femor_io::FeModel, name: &str) -> Result<Vec<u64>> {
    model.nodes_of_set(comm, name).with_context(|| {
        format!("the model has no DOF set {name:?} (it has: {})", model.sets.keys().cloned().collect::<Vec<_>>().join(", "))
    })
}

/// The model file's mesh, or an error saying that the file has none.
fn mesh(path: &std::path::Path) -> Result<femor_io::mesh::Cells> {
    femor_io::mesh::read_h5(path)?.with_context(|| {
        format!(
            "{}: --surface needs the element connectivity, and this model file has none (import from a deck with *ELEMENT              lines, e.g. `femor import --calculix JOB --inp JOB.inp`, or generate the model)",
            path.display()
        )
    })
}

/// The outer surface of `cells`. Collective.
fn surface(
    comm: &Comm,
    path: &std::path::Path,
    cells: &femor_io::mesh::Cells,
    model: &femor_io::FeModel,
) -> Result<Vec<femor_io::mesh::Triangle>> {
    let xyz = model.all_node_coords(comm);
    let tris = cells.outer_surface(|id| xyz.get(&id).copied()).map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
    Ok(tris)
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    util::set_threads(a.threads)?;
    if a.reference.len() != 3 {
        bail!("--reference needs three coordinates x,y,z, got {}", a.reference.len());
    }
    let inputs = femor_io::paths::Inputs::new([a.model.as_path(), a.result.as_path()]);
    inputs.check_output_all(comm, &a.out)?;
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    if model.nodes.is_none() {
        bail!("{}: the model has no node coordinates; an export with mass invariants (SID) needs them", a.model.display());
    }
    let cells = if a.surface { Some(mesh(&a.model)?) } else { None };
    let red = femor_io::result::read_result(&a.result).with_context(|| format!("reading {}", a.result.display()))?;
    femor_io::result::check_reduced_from(comm, &red, &a.result, &model, &a.model)?;
    let n = red.kr.nrows();
    let v = femor_io::result::read_v_columns(comm, &a.result, model.k.row_map().clone(), 0, n).with_context(|| {
        format!("reading V from {} (write it with `output.write_v = true` in the run configuration)", a.result.display())
    })?;
    if a.format == Format::Exudyn && (a.keep_rigid || a.basis == Basis::Reduced) {
        bail!("--format exudyn needs elastic coordinates free of rigid-body motion (Exudyn's floating frame carries it): drop --keep-rigid and --basis reduced");
    }
    if a.markers.is_some() && a.format != Format::Exudyn {
        bail!("--markers applies to --format exudyn only");
    }
    let mut ids = if a.nodes.is_empty() { vec![] } else { nodes_of_set(comm, &model, &a.nodes)? };
    ids.extend(&a.node_ids);
    let mut markers: Vec<(String, Vec<u64>)> = Vec::new();
    let marker_sets = a.markers.clone().unwrap_or_else(|| if a.nodes.is_empty() { vec![] } else { vec![a.nodes.clone()] });
    for name in marker_sets.iter().filter(|s| !s.is_empty()) {
        let set = nodes_of_set(comm, &model, name)?;
        ids.extend(&set);
        markers.push((name.clone(), set));
    }
    let triangles = match &cells {
        Some(c) => surface(comm, &a.model, c, &model)?,
        None => vec![],
    };
    ids.extend(triangles.iter().flatten());
    ids.sort_unstable();
    ids.dedup();
    let opts = ExportOptions {
        reference: [a.reference[0], a.reference[1], a.reference[2]],
        damping_ratio: a.damping,
        keep_rigid: a.keep_rigid,
        basis: if a.basis == Basis::Modal { ExportBasis::Modal } else { ExportBasis::AsReduced },
    };
    let t = std::time::Instant::now();
    let body = prepare_body(comm, &model, &red, &v, &ids, &opts)?;
    let time_s = util::secs(t);
    let mut bundle = body.to_bundle();
    if !triangles.is_empty() {
        let ids: Vec<f64> = triangles.iter().flatten().map(|&id| id as f64).collect();
        bundle.arrays.push(femor_io::bundle::Array::new(
            "surface",
            vec![triangles.len(), 3],
            ids,
            "outer surface triangles (node ids, counter-clockwise seen from outside)",
        ));
    }
    let model_fingerprint = model.fingerprint(comm);
    let v_coordinates = femor_io::layout::to_json(&red.coordinates);
    bundle.attrs.insert("v_coordinates".into(), v_coordinates.clone());
    bundle.attrs.insert("model_fingerprint".into(), model_fingerprint.clone().into());
    if a.format == Format::Mtx {
        for p in femor_io::bundle::mtx_dir_files(&bundle, &a.out) {
            inputs.check_output_all(comm, &p)?;
        }
    }
    if comm.is_root() {
        let comment = format!(
            "femor {} export of {} ({} of {}); second-order invariants {}",
            env!("CARGO_PKG_VERSION"),
            a.result.display(),
            red.method,
            model.name,
            if body.invariants.second_order == femor_mor::invariants::Exactness::Exact { "exact" } else { "lumped" }
        );
        match a.format {
            Format::Sid => write_sid(&body.to_sid(&comment), &a.out, a.sid_m1_order)?,
            Format::H5 => femor_io::bundle::write_h5(&bundle, &a.out)?,
            Format::Mtx => femor_io::bundle::write_mtx_dir(&bundle, &a.out)?,
            Format::Exudyn => {
                let mut b = femor_mor::exudyn::exudyn_bundle(&body, &triangles, &markers)?;
                b.attrs.insert("comment".into(), comment.clone().into());
                b.attrs.insert("model_fingerprint".into(), model_fingerprint.clone().into());
                b.attrs.insert("v_coordinates".into(), v_coordinates.clone());
                femor_io::bundle::write_h5(&b, &a.out)?
            }
        }
    }
    comm.barrier();
    let inv = &body.invariants;
    let v = json!({"out": a.out.display().to_string(), "format": format!("{:?}", a.format).to_lowercase(), "nq": body.nq(),
        "dropped_rigid_modes": body.dropped_rigid, "nodes": ids.len(), "mass": inv.mass, "centre_of_mass": inv.centre_of_mass(),
        "inertia": inv.inertia, "second_order": inv.second_order, "frequencies_hz": body.frequencies_hz, "time_s": time_s});
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        let c = inv.centre_of_mass();
        println!(
            "{}: {} coordinates ({} rigid-body modes dropped), {} nodes; m = {:.6e}, c = ({:.4e}, {:.4e}, {:.4e}), second-order invariants {:?}",
            a.out.display(),
            body.nq(),
            body.dropped_rigid,
            ids.len(),
            inv.mass,
            c[0],
            c[1],
            c[2],
            inv.second_order
        );
    }
    Ok(())
}
