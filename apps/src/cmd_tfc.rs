//! `femor tfc`: the transfer function of the full model against stored reduced models,
//! with its error per point, as a table, an HDF5 transfer-function file and plots.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_io::config::Spacing;
use femor_io::result::ReducedModel;
use femor_io::tfstore::TfReduced;
use femor_mor::damped::{damped_full_transfer, damped_reduced_transfer, Rayleigh};
use femor_mor::reduced::hz;
use femor_mor::session::Session;
use femor_mor::tfc::{band_points, error_curve, full_transfer, reduced_transfer_function, RanksPerPoint, TransferFunction};
use femor_mor::Problem;
use serde_json::json;

use crate::{reduce_out, tf_out, util};

#[derive(clap::Args)]
#[command(after_help = "Examples:\n  femor tfc crank.h5 crank-reduced.h5 --f-max 3000 --points 300 --csv tf.csv\n  \
femor tfc gear.h5 gear-cb.h5 gear-mm.h5 --f-min 55 --f-max 65 --points 101 --out tf.h5 --plot 'G[3,5]'\n  \
femor tfc gear.h5 gear-mm.h5 --frequencies 61 --rayleigh 2.0,1e-6 --out tf61.h5\n\n\
G(f) = C(K − (2πf)²M)⁻¹B, one factorization per frequency (the analysis reused; under mpirun\n\
the points are spread over groups of ranks, see --ranks-per-frequency), against\n\
G̃(f) = Cr(Kr − (2πf)²Mr)⁻¹Br of each result file. B and C are those the results were\n\
reduced for (a named input and output of the model, or unit loads at a DOF set with C = Bᵀ),\n\
unless --inputs / --outputs / --interface say otherwise. With --rayleigh α,β the transfer\n\
function is damped, D = αM + βK, and complex.")]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Result files of `femor reduce` (one or more, all reduced for the same B and C)
    #[arg(required = true, num_args = 1..)]
    results: Vec<PathBuf>,
    /// Lower end of the band in Hz (default: the grid f_max·i/points, i = 1 … points)
    #[arg(long)]
    f_min: Option<f64>,
    /// Upper end of the band in Hz (default: 1.2 × the reduced models' highest frequency below 1e6 Hz)
    #[arg(long)]
    f_max: Option<f64>,
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Spacing of the points between --f-min and --f-max
    #[arg(long, value_enum, default_value_t = SpacingArg::Linear)]
    spacing: SpacingArg,
    /// Explicit frequencies in Hz, comma-separated (instead of a band)
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["f_min", "f_max"])]
    frequencies: Vec<f64>,
    /// Rayleigh damping α,β: D = αM + βK (G is then complex)
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    rayleigh: Vec<f64>,
    /// The model's named input matrix B (default: what the results were reduced for)
    #[arg(long)]
    inputs: Option<String>,
    /// The model's named output matrix C (default: what the results were reduced for)
    #[arg(long)]
    outputs: Option<String>,
    /// Unit-load inputs at this DOF set with C = Bᵀ (for results that do not record their inputs)
    #[arg(long, default_value = "interface")]
    interface: String,
    /// Full-model eigenfrequencies to compute for the resonance bands (0: none)
    #[arg(long, default_value_t = 0)]
    reference_modes: usize,
    /// Write f, ‖G‖, then ‖G̃‖ and the error of each result, as CSV here
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the transfer-function file (HDF5: frequencies, G, every G̃ and its errors)
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plot an entry G[i,j] (output i, input j, from 1) of the full and reduced models; repeatable
    #[arg(long = "plot")]
    plots: Vec<String>,
    /// Plot the certificate of every adaptive result (estimate, check points, target and the
    /// true error on this grid) into --plot-dir
    #[arg(long)]
    certificate: bool,
    /// Directory for the plots (SVG and PNG)
    #[arg(long, default_value = ".")]
    plot_dir: PathBuf,
    /// Ranks per full-model factorization; the frequency points are spread over the groups
    /// this makes (0: automatic, the fewest ranks whose factorizations fit in memory)
    #[arg(long, default_value_t = 0)]
    ranks_per_frequency: usize,
    #[arg(long)]
    json: bool,
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SpacingArg {
    Linear,
    Log,
}

impl SpacingArg {
    fn spacing(self) -> Spacing {
        match self {
            SpacingArg::Linear => Spacing::Linear,
            SpacingArg::Log => Spacing::Log,
        }
    }
}

/// What B and C are: the options first, then what the first result recorded.
fn io_names(a: &Args, first: &ReducedModel) -> (String, String) {
    let inputs = match (&a.inputs, first.inputs.as_str()) {
        (Some(n), _) => format!("input:{n}"),
        (None, "") => format!("set:{}", a.interface),
        (None, rec) => rec.to_string(),
    };
    let outputs = match (&a.outputs, first.outputs.as_str()) {
        (Some(n), _) => format!("output:{n}"),
        (None, "") => "collocated".to_string(),
        (None, rec) => rec.to_string(),
    };
    (inputs, outputs)
}

/// Checks the band options before any reading.
fn check_options(a: &Args) -> Result<Option<Rayleigh>> {
    if a.points == 0 {
        bail!("--points must be at least 1");
    }
    femor_io::config::check_band(a.f_min, a.f_max, a.spacing.spacing(), &a.frequencies).map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.replace("tfc.f_min_hz", "--f-min")
                .replace("tfc.f_max_hz", "--f-max")
                .replace("tfc.frequencies_hz", "--frequencies")
                .replace("tfc.spacing", "--spacing")
        )
    })?;
    if let Some(f) = a.f_max.filter(|f| !(f.is_finite() && *f > 0.0)) {
        bail!("--f-max must be a positive frequency, got {f}");
    }
    match a.rayleigh.as_slice() {
        [] => Ok(None),
        &[alpha, beta] => Ok(Some(Rayleigh::new(alpha, beta).map_err(|e| anyhow::anyhow!("--rayleigh: {e}"))?)),
        v => bail!("--rayleigh takes α,β, got {v:?}"),
    }
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    util::set_threads(a.threads)?;
    let damping = check_options(&a)?;
    let entries_given = !a.plots.is_empty();
    let inputs = femor_io::paths::Inputs::new(std::iter::once(a.model.as_path()).chain(a.results.iter().map(|p| p.as_path())));
    for p in a.csv.iter().chain(&a.out) {
        inputs.check_output_all(comm, p)?;
    }
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let mut reds = Vec::new();
    for path in &a.results {
        let red = femor_io::result::read_result(path).with_context(|| format!("reading {}", path.display()))?;
        femor_io::result::check_reduced_from(comm, &red, path, &model, &a.model)?;
        reds.push(red);
    }
    if a.certificate && reds.iter().all(|r| r.certificate.is_none()) {
        bail!("--certificate: none of the result files is an adaptive reduction (none holds a certificate)");
    }
    let problem = Problem::new(comm, &model, None)?;
    let (in_name, out_name) = io_names(&a, &reds[0]);
    let io = tf_out::resolve(comm, &model, &problem, &in_name, &out_name)?;
    let (p, q) = (io.b.ncols(), io.ct.as_ref().map_or(io.b.ncols(), |c| c.ncols()));
    for (red, path) in reds.iter().zip(&a.results) {
        if red.br.ncols() != p || red.cr.nrows() != q || red.cr.ncols() != red.kr.nrows() {
            bail!(
                "{}: Br has {} columns and Cr {} rows, but B ({in_name}) has {p} columns and C ({out_name}) {q} rows: the result was reduced for other inputs or outputs",
                path.display(),
                red.br.ncols(),
                red.cr.nrows()
            );
        }
    }
    let entries = a.plots.iter().map(|s| tf_out::parse_entry(s, q, p)).collect::<Result<Vec<_>>>()?;
    let f_max = match a.f_max {
        Some(f) => f,
        None if !a.frequencies.is_empty() => a.frequencies.iter().cloned().fold(0.0, f64::max),
        None => 1.2 * reds.iter().flat_map(|r| r.frequencies_hz.iter().cloned()).filter(|&f| f < 1e6).fold(0.0, f64::max),
    };
    if f_max <= 0.0 {
        bail!("no positive frequency in the result files: give --f-max");
    }
    let grid = band_points(a.f_min, f_max, a.points, a.spacing.spacing(), &a.frequencies)?;
    let mut session = Session::new(comm, &problem);
    let reference: Vec<f64> = if a.reference_modes > 0 {
        session.lowest_modes(a.reference_modes)?.solution.eigenvalues.iter().map(|&l| hz(l)).collect()
    } else {
        vec![]
    };
    let pb = util::spinner(comm, "full transfer function");
    let full = match &damping {
        None => full_transfer(&mut session, &io.b, io.ct.as_ref(), &grid, RanksPerPoint::from_config(a.ranks_per_frequency))?,
        Some(d) => damped_full_transfer(&mut session, &io.b, io.ct.as_ref(), &grid, d)?,
    };
    pb.finish_and_clear();
    let labels: Vec<String> =
        a.results.iter().map(|p| p.file_stem().map_or("reduced".into(), |s| s.to_string_lossy().into_owned())).collect();
    let mut reduced: Vec<(String, TransferFunction)> = Vec::new();
    let mut summaries = Vec::new();
    for (k, red) in reds.iter().enumerate() {
        let t = match &damping {
            None => reduced_transfer_function(&red.kr, &red.mr, &red.br, &red.cr, &full.frequencies_hz),
            Some(d) => damped_reduced_transfer(&red.kr, &red.mr, &red.br, &red.cr, &full.frequencies_hz, d),
        };
        let c = error_curve(&full, &t, &reference);
        summaries.push((c, t.time_s));
        let label = if labels[..k].contains(&labels[k]) { format!("{}-{k}", labels[k]) } else { labels[k].clone() };
        reduced.push((label, t));
    }
    let damping_json = damping.as_ref().map_or(serde_json::Value::Null, |d| json!({"rayleigh": [d.alpha, d.beta]}));
    if let Some(path) = &a.out {
        let list = reds
            .iter()
            .zip(&reduced)
            .zip(&summaries)
            .map(|((red, (label, t)), (c, _))| TfReduced {
                label: label.clone(),
                method: red.method.clone(),
                n: red.kr.nrows(),
                parameters: red.parameters.clone(),
                g: tf_out::series(t),
                relative_error: c.relative_error.clone(),
            })
            .collect();
        let prov = json!({"model": a.model.display().to_string(), "model_fingerprint": model.fingerprint(comm),
            "results": a.results.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(), "femor": env!("CARGO_PKG_VERSION"),
            "created": femor_io::utc_now(), "ranks": comm.size(), "times_s": {"full": full.time_s}, "factorizations": full.factorizations});
        let file = tf_out::tf_file(&io, &full, list, damping_json.clone(), prov);
        femor_io::tfstore::write_tf_file(comm, &file, path).with_context(|| format!("writing {}", path.display()))?;
    }
    let gn = full.norms();
    if let (Some(path), true) = (&a.csv, comm.is_root()) {
        let mut s = String::from("frequency_hz,full_norm");
        for (label, _) in &reduced {
            s.push_str(&format!(",{label}_norm,{label}_relative_error"));
        }
        s.push('\n');
        let norms: Vec<Vec<f64>> = reduced.iter().map(|(_, t)| t.norms()).collect();
        for i in 0..gn.len() {
            s.push_str(&format!("{:.9e},{:.9e}", full.frequencies_hz[i], gn[i]));
            for (n, (c, _)) in norms.iter().zip(&summaries) {
                s.push_str(&format!(",{:.9e},{:.9e}", n[i], c.relative_error[i]));
            }
            s.push('\n');
        }
        reduce_out::write_atomic(path, &s)?;
    }
    let mut plots_written = Vec::new();
    if (entries_given || a.certificate) && comm.is_root() {
        std::fs::create_dir_all(&a.plot_dir).with_context(|| format!("creating {}", a.plot_dir.display()))?;
        for &e in &entries {
            for (stem, chart) in tf_out::entry_charts(e, &full, &reduced) {
                plots_written.extend(tf_out::write_chart(&a.plot_dir, &stem, &chart, &inputs)?);
            }
        }
    }
    if a.certificate && comm.is_root() {
        for ((red, (label, _)), (c, _)) in reds.iter().zip(&reduced).zip(&summaries) {
            let Some(cert) = &red.certificate else { continue };
            let truth: Vec<(f64, f64)> = full.frequencies_hz.iter().copied().zip(c.relative_error.iter().copied()).collect();
            let chart = crate::cert_plot::certificate_chart(label, cert, Some(&truth));
            plots_written.extend(tf_out::write_chart(&a.plot_dir, &format!("certificate-{label}"), &chart, &inputs)?);
        }
    }
    report(comm, &a, &full, &reduced, &summaries, (&in_name, &out_name, p, q), &damping_json, &plots_written);
    Ok(())
}

type Summary = (femor_mor::tfc::ErrorCurve, f64);

/// The JSON object or the lines on stderr.
#[allow(clippy::too_many_arguments)]
fn report(
    comm: &Comm,
    a: &Args,
    full: &TransferFunction,
    reduced: &[(String, TransferFunction)],
    summaries: &[Summary],
    io: (&str, &str, usize, usize),
    damping: &serde_json::Value,
    plots: &[PathBuf],
) {
    let f = &full.frequencies_hz;
    let (f0, f1) = (f.first().copied().unwrap_or(0.0), f.last().copied().unwrap_or(0.0));
    let per_model: Vec<serde_json::Value> = reduced
        .iter()
        .zip(summaries)
        .map(|((label, _), (c, t))| {
            json!({"label": label, "median": c.median, "max": c.max, "max_off_resonance": c.max_off_resonance,
            "near_resonance_points": c.near_resonance_points, "time_s": t})
        })
        .collect();
    let first = summaries.first().map(|s| &s.0);
    let v = json!({"model": a.model.display().to_string(), "results": a.results.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "inputs": io.0, "outputs": io.1, "p": io.2, "q": io.3, "damping": damping,
        "points": f.len(), "f_min_hz": f0, "f_max_hz": f1, "reduced": per_model,
        "median": first.map(|c| c.median), "max": first.map(|c| c.max), "max_off_resonance": first.map(|c| c.max_off_resonance),
        "groups": full.groups, "factorizations": full.factorizations, "times_s": {"full": full.time_s, "per_point": full.time_s / f.len().max(1) as f64},
        "out": a.out.as_ref().map(|p| p.display().to_string()), "plots": plots,
        "peak_rss_bytes": util::peak_rss_per_rank(comm)});
    if a.json {
        util::print_json(comm, &v);
        return;
    }
    if !comm.is_root() {
        return;
    }
    println!(
        "{} × {} transfer function ({} → {}), {} points in [{f0:.4}, {f1:.4}] Hz{}; full model {:.2} s",
        io.3,
        io.2,
        io.0,
        io.1,
        f.len(),
        if damping.is_null() { String::new() } else { format!(", damped {damping}") },
        full.time_s
    );
    for ((label, _), (c, _)) in reduced.iter().zip(summaries) {
        println!(
            "  {label}: median relative error {:.2e}, max {:.2e} (off resonance {:.2e}, {} points near a resonance)",
            c.median, c.max, c.max_off_resonance, c.near_resonance_points
        );
    }
    for p in plots.iter().chain(&a.out).map(|p| p.as_path()).chain(a.csv.as_deref()) {
        println!("  wrote {}", Path::new(p).display());
    }
}
