//! `femor tfc`: the transfer-function error of a stored reduced model against the full one.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_mor::reduced::hz;
use femor_mor::session::Session;
use femor_mor::tfc::{error_curve, frequency_grid, full_transfer, reduced_transfer_function, RanksPerPoint};
use femor_mor::Problem;
use serde_json::json;

use crate::{reduce_out, util};

#[derive(clap::Args)]
#[command(after_help = "Example:\n  femor tfc crank.h5 crank-reduced.h5 --f-max 3000 --points 300 --csv tf.csv\n\n\
G(f) = Bᵀ(K − (2πf)²M)⁻¹B with B the unit loads at the interface set, one factorization per\n\
frequency (the analysis reused; under mpirun the points are spread over groups of ranks,\n\
see --ranks-per-frequency), against G̃(f) = Brᵀ(Kr − (2πf)²Mr)⁻¹Br of the result file.")]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Result file of `femor reduce`
    result: PathBuf,
    /// Upper end of the band in Hz (default: 1.2 × the reduced model's highest frequency below 1e6 Hz)
    #[arg(long)]
    f_max: Option<f64>,
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Interface DOF set of the inputs (must be the one the result was reduced for)
    #[arg(long, default_value = "interface")]
    interface: String,
    /// Full-model eigenfrequencies to compute for the resonance bands (0: none)
    #[arg(long, default_value_t = 0)]
    reference_modes: usize,
    /// Write f, ‖G‖, ‖G̃‖, error as CSV here
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Ranks per full-model factorization; the frequency points are spread over the groups
    /// this makes (0: automatic, the fewest ranks whose factorizations fit in memory)
    #[arg(long, default_value_t = 0)]
    ranks_per_frequency: usize,
    #[arg(long)]
    json: bool,
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    util::set_threads(a.threads)?;
    if let Some(p) = &a.csv {
        femor_io::paths::Inputs::new([a.model.as_path(), a.result.as_path()]).check_output_all(comm, p)?;
    }
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let red = femor_io::result::read_result(&a.result).with_context(|| format!("reading {}", a.result.display()))?;
    femor_io::result::check_reduced_from(comm, &red, &a.result, &model, &a.model)?;
    let problem = Problem::new(comm, &model, None)?;
    let set = femor_mor::problem::named_set(&model, &a.interface)?;
    if set.len() != red.br.ncols() {
        bail!(
            "{}: Br has {} columns but the set {:?} of {} has {} DOF",
            a.result.display(),
            red.br.ncols(),
            a.interface,
            a.model.display(),
            set.len()
        );
    }
    if a.points == 0 {
        bail!("--points must be at least 1");
    }
    let f_max = match a.f_max {
        Some(f) if f > 0.0 => f,
        Some(f) => bail!("--f-max must be positive, got {f}"),
        None => 1.2 * red.frequencies_hz.iter().cloned().filter(|&f| f < 1e6).fold(0.0, f64::max),
    };
    if f_max <= 0.0 {
        bail!("no positive frequency in the result file: give --f-max");
    }
    let b = problem.unit_loads(comm, &problem.rows_of(set, &a.interface)?);
    let mut session = Session::new(comm, &problem);
    let reference: Vec<f64> = if a.reference_modes > 0 {
        session.lowest_modes(a.reference_modes)?.solution.eigenvalues.iter().map(|&l| hz(l)).collect()
    } else {
        vec![]
    };
    let pb = util::spinner(comm, "full transfer function");
    let full =
        full_transfer(&mut session, &b, &frequency_grid(f_max, a.points), RanksPerPoint::from_config(a.ranks_per_frequency))?;
    pb.finish_and_clear();
    let redtf = reduced_transfer_function(&red.kr, &red.mr, &red.br, &full.frequencies_hz);
    let c = error_curve(&full, &redtf, &reference);
    let (gn, rn) = (full.norms(), redtf.norms());
    if let (Some(p), true) = (&a.csv, comm.is_root()) {
        let mut s = String::from("frequency_hz,full_norm,reduced_norm,relative_error\n");
        for i in 0..gn.len() {
            s.push_str(&format!("{:.9e},{:.9e},{:.9e},{:.9e}\n", full.frequencies_hz[i], gn[i], rn[i], c.relative_error[i]));
        }
        reduce_out::write_atomic(p, &s)?;
    }
    let v = json!({"model": a.model.display().to_string(), "result": a.result.display().to_string(), "method": red.method,
        "n": red.kr.nrows(), "points": full.frequencies_hz.len(), "f_max_hz": f_max,
        "median": c.median, "max": c.max, "max_off_resonance": c.max_off_resonance, "near_resonance_points": c.near_resonance_points,
        "groups": full.groups, "factorizations": full.factorizations, "times_s": {"full": full.time_s, "reduced": redtf.time_s}, "peak_rss_bytes": util::peak_rss_per_rank(comm)});
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        println!(
            "{} (n = {}) vs {} over (0, {f_max:.1}] Hz, {} points: median relative error {:.2e}, max {:.2e} (off resonance {:.2e}, {} points near a resonance); full {:.2} s, reduced {:.3} s",
            red.method,
            red.kr.nrows(),
            a.model.display(),
            full.frequencies_hz.len(),
            c.median,
            c.max,
            c.max_off_resonance,
            c.near_resonance_points,
            full.time_s,
            redtf.time_s
        );
    }
    Ok(())
}
