//! `femor generate`: a parametric 3D elasticity model into an HDF5 model file.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use femor_distmat::Comm;
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Material, Shape};
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
pub struct Args {
    /// bar, plate or crankshaft
    #[arg(long, default_value = "crankshaft")]
    shape: Shape,
    /// Wanted number of DOF (the closest mesh resolution is used).
    #[arg(long, default_value_t = 30_000)]
    dofs: usize,
    /// hex20 or tet10
    #[arg(long, default_value = "tet10")]
    element: ElementKind,
    /// Young's modulus in Pa
    #[arg(long, default_value_t = 210e9)]
    young: f64,
    /// Poisson's ratio
    #[arg(long, default_value_t = 0.3)]
    poisson: f64,
    /// Density in kg/m³
    #[arg(long, default_value_t = 7850.0)]
    density: f64,
    /// Input matrix B NAME=FILE (Matrix Market N × p or CSV `node,direction,value,column`); repeatable
    #[arg(long = "input", value_parser = femor_io::loads::parse_named_file)]
    inputs: Vec<(String, PathBuf)>,
    /// Output matrix C NAME=FILE (Matrix Market q × N or CSV `node,direction,value,row`); repeatable
    #[arg(long = "output", value_parser = femor_io::loads::parse_named_file)]
    outputs: Vec<(String, PathBuf)>,
    /// Output model file
    #[arg(short = 'o', long = "out")]
    output: PathBuf,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    let files = femor_io::paths::Inputs::new(a.inputs.iter().chain(&a.outputs).map(|(_, p)| p.as_path()));
    files.check_output_all(comm, &a.output)?;
    let mut spec = GeneratorSpec::new(a.shape, a.element, a.dofs);
    spec.material = Material { e: a.young, nu: a.poisson, rho: a.density };
    let pb = util::spinner(comm, "generating");
    let t = Instant::now();
    let mut model = generate(comm, &spec).context("generating the model")?;
    let t_gen = util::secs(t);
    crate::cmd_import::attach_loads(comm, &mut model, &a.inputs, &a.outputs)?;
    pb.set_message("mass check");
    let t_mass = util::add_mass_facts(comm, &mut model)?;
    pb.set_message("writing");
    let t = Instant::now();
    femor_io::h5store::write_model(comm, &model, &a.output).with_context(|| format!("writing {}", a.output.display()))?;
    let t_write = util::secs(t);
    pb.finish_and_clear();
    let nnz = model.k.global_nnz(comm);
    let v = json!({
        "n": model.n(), "nnz_full_k": nnz, "name": model.name, "output": a.output,
        "times_s": {"generate": t_gen, "mass_check": t_mass, "write": t_write},
        "dofs_per_minute": model.n() as f64 / t_gen * 60.0,
        "peak_rss_bytes": util::peak_rss_per_rank(comm),
    });
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        eprintln!(
            "generated {} ({} DOF, {} stored entries of K) in {:.2} s, written in {:.2} s → {}",
            model.name,
            model.n(),
            nnz,
            t_gen,
            t_write,
            a.output.display()
        );
    }
    Ok(())
}
