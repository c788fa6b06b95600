//! `femor info`: what a model file holds.

use std::path::PathBuf;

use anyhow::{Context, Result};
use femor_distmat::Comm;
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
pub struct Args {
    /// Model file (HDF5, from `femor import` or `femor generate`)
    model: PathBuf,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    let header = femor_io::h5store::read_header(&a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let sym = model.k.symmetry_error(comm)?;
    let mass = model.total_mass(comm)?;
    let bbox = model.bounding_box(comm);
    let v = json!({
        "name": header.name, "n": header.n, "nnz_k": header.nnz_k, "nnz_m": header.nnz_m,
        "sets": header.sets, "inputs": header.inputs, "outputs": header.outputs, "mass_kg": mass, "symmetry_error": sym,
        "bounding_box": bbox.map(|(lo, hi)| json!({"min": lo, "max": hi})),
        "units": header.units, "provenance": header.provenance, "mass_check": header.mass_facts,
        "peak_rss_bytes": util::peak_rss_per_rank(comm),
    });
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        println!("model      {}", header.name);
        println!("DOF        {}", header.n);
        println!("nnz        K {} / M {} (lower triangle incl. diagonal)", header.nnz_k, header.nnz_m);
        println!("symmetry   ‖K − Kᵀ‖max/‖K‖max = {sym:.3e}");
        println!("mass       {mass:.6} {}", header.units.mass);
        if let Some((lo, hi)) = bbox {
            println!(
                "bbox       [{:.4}, {:.4}] × [{:.4}, {:.4}] × [{:.4}, {:.4}] {}",
                lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], header.units.length
            );
        }
        match &header.mass_facts {
            Some(f) => println!(
                "M          null space of dimension {}, {} negative eigenvalue(s) (factored at import)",
                f.null_dimension, f.negative_eigenvalues
            ),
            None => println!("M          not checked (the file predates the check at import; femor eigen checks it)"),
        }
        for (name, size) in &header.sets {
            println!("set        {name}: {size} DOF");
        }
        for (name, p) in &header.inputs {
            println!("input      {name}: B with {p} column(s)");
        }
        for (name, q) in &header.outputs {
            println!("output     {name}: C with {q} row(s)");
        }
        println!("source     {}", header.provenance.source);
        for note in &header.provenance.notes {
            println!("note       {note}");
        }
    }
    Ok(())
}
