//! `femor reduce CONFIG`: the configured reductions, their transfer-function errors,
//! result files, tables and plots.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use femor_distmat::Comm;
use femor_io::config::RunConfig;

use crate::{reduce_out, util};

#[derive(clap::Args)]
#[command(after_help = "Example (run.toml):\n\
  model = \"crank.h5\"\n\
  [[methods]]\n  kind = \"modal\"\n  n = 20\n  static_correction = true\n\
  [[methods]]\n  kind = \"craig-bampton\"\n  interface = \"interface\"\n  n = 10\n\
  [[methods]]\n  kind = \"moment-matching\"\n  interface = \"interface\"\n  frequencies_hz = [100.0, 2000.0]\n  moments = [2]\n\
  [tfc]\n  points = 200\n\
  [output]\n  file = \"crank-reduced.h5\"\n  plots_dir = \"plots\"\n\n\
  femor reduce run.toml            (or: mpiexec -n 4 femor reduce run.toml --json)\n\
  femor reduce run.toml --target-error 1e-6 --band 0,5000\n\
                                   (one adaptive method instead of the configured ones:\n\
                                   femor picks the size, the result holds a certificate)\n\n\
Every key is documented in docs/config.md. One analysis serves every shift, the modes are\n\
computed once for all methods, and steps nobody asked for (e.g. the transfer function with\n\
tfc.enabled = false) do not run.")]
pub struct Args {
    /// Configuration file (TOML, or XML with the same structure)
    config: PathBuf,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
    /// Threads per rank (default: solver.threads, 0 = all cores)
    #[arg(long)]
    threads: Option<usize>,
    /// Reduce to this relative TF error over --band instead of the configured methods (one
    /// adaptive method with the inputs of [tfc])
    #[arg(long, requires = "band")]
    target_error: Option<f64>,
    /// The band F1,F2 (Hz) of --target-error
    #[arg(long, value_delimiter = ',', requires = "target_error", allow_negative_numbers = true)]
    band: Option<Vec<f64>>,
    /// Largest basis of --target-error (default: 40 columns per input, at least 200)
    #[arg(long, requires = "target_error")]
    max_size: Option<usize>,
    /// A target not met within the size cap is not an error (the best model and its
    /// certificate are written either way)
    #[arg(long)]
    allow_partial: bool,
}

/// The configuration with the command line's adaptive method in place of its methods.
fn with_adaptive(mut config: RunConfig, a: &Args) -> Result<RunConfig> {
    if let (Some(eps), Some(band)) = (a.target_error, &a.band) {
        let [f1, f2] = band[..] else {
            anyhow::bail!("--band F1,F2 takes two frequencies in Hz, got {} value(s)", band.len());
        };
        let text = format!(
            "model = \"m\"\n[[methods]]\nkind = \"adaptive\"\ntarget_error = {eps:e}\nband_hz = [{:e}, {:e}]\n{}",
            f1,
            f2,
            a.max_size.map(|c| format!("max_size = {c}\n")).unwrap_or_default()
        );
        let m = RunConfig::from_toml_str(&text, "the command line (--target-error, --band)")?;
        config.methods = m.methods;
    }
    if a.allow_partial {
        for m in config.methods.iter_mut().filter(|m| m.kind == femor_io::config::MethodKind::Adaptive) {
            m.allow_partial = true;
        }
    }
    Ok(config)
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    let config = with_adaptive(RunConfig::from_path(&a.config)?, &a)?;
    let threads = a.threads.or((config.solver.threads > 0).then_some(config.solver.threads));
    util::set_threads(threads)?;
    // the model path is relative to the configuration file
    let base = a.config.parent().unwrap_or(Path::new("."));
    let model_path = base.join(&config.model);
    // no output may be an input: checked before any numeric work
    let inputs = femor_io::paths::Inputs::new([a.config.as_path(), model_path.as_path()]);
    let file = base.join(&config.output.file);
    let labels: Vec<String> = config.methods.iter().map(femor_mor::pipeline::label).collect();
    reduce_out::check_result_paths(comm, &inputs, &file, &labels)?;
    let model = femor_io::h5store::read_model(comm, &model_path).with_context(|| format!("reading {}", model_path.display()))?;
    let pb = util::spinner(comm, "reduce");
    let report = femor_mor::pipeline::run(comm, &model, &config, |s| pb.set_message(s.to_string()))
        .with_context(|| format!("reducing {} as configured in {}", model_path.display(), a.config.display()))?;
    pb.finish_and_clear();
    let plots = (!config.output.plots_dir.is_empty()).then(|| base.join(&config.output.plots_dir));
    let written =
        reduce_out::write_outputs(comm, &report, &model_path.display().to_string(), &model, &file, plots.as_deref(), &inputs)?;
    let mut v = reduce_out::summary_json(&report);
    v["model"] = serde_json::json!(model_path.display().to_string());
    v["n"] = serde_json::json!(model.n());
    v["ranks"] = serde_json::json!(comm.size());
    v["written"] = serde_json::json!(written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>());
    v["peak_rss_bytes"] = serde_json::json!(util::peak_rss_per_rank(comm));
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        println!("{}: {} DOF, {} method(s), {} rank(s)", model_path.display(), model.n(), report.methods.len(), comm.size());
        reduce_out::print_table(&report);
        for p in &written {
            println!("wrote {}", p.display());
        }
    }
    // a target not met: the best model is written, and the exit status says so
    for (m, c) in report.methods.iter().zip(&config.methods) {
        if let Some(cert) = m.certificate.as_ref().filter(|cert| !cert.certified() && !c.allow_partial) {
            anyhow::bail!(
                "{}: {} (the best model is in the result file; --allow-partial makes this exit 0)",
                m.label,
                cert.message
            );
        }
    }
    Ok(())
}
