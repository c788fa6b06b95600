//! `femor eigen`: the lowest (or nearest-σ) eigenpairs of K φ = λ M φ with true residuals
//! and the inertia proof that none was missed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_eigen::{
    eigenpairs_in_window, mass_check, nearest_eigenpairs, DriverOptions, KrylovSchurOptions, MassCheck, ShiftedMatrix,
};
use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  femor eigen crank.h5 --nev 40 --json\n  femor eigen crank.h5 --nev 40 --fix clamped --block-size 4\n  femor eigen crank.h5 --window 5000,8000\n\n\
The default shift is σ = −1e-6·‖K‖₁/‖M‖₁ (below the spectrum, so K − σM is positive definite\n\
also for a free-free body). With --shift σ the n_EV eigenvalues nearest σ on both sides are\n\
returned (SLEPc's target magnitude); a cluster that n_EV would cut is returned whole. At or\n\
below 0 they are the lowest n_EV of a positive semi-definite K: the factor is then made at the\n\
default shift where it proves that shift below the spectrum (\"factor_shift\" in --json). The\n\
completeness check counts the eigenvalues in (σ − r, σ + r), r between the farthest returned\n\
and the next, by the inertia of K − (σ ± r)M, and compares with the number found; a failed\n\
check ends with exit status 1 after the results are printed."
)]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Number of eigenpairs n_EV
    #[arg(long, default_value_t = 20)]
    nev: usize,
    /// All eigenpairs with frequency in (LO, HI) Hz instead of the n_EV lowest, proven
    /// complete by the inertia counts at both ends (shift-invert at the window's middle)
    #[arg(long, value_delimiter = ',', value_name = "LO_HZ,HI_HZ", conflicts_with = "shift")]
    window: Option<Vec<f64>>,
    /// Target σ in rad²/s²: the n_EV eigenvalues nearest σ on both sides, |λ − σ| smallest
    /// (default: below the spectrum, i.e. the lowest)
    #[arg(long, allow_hyphen_values = true)]
    shift: Option<f64>,
    /// Block size n_BS (default: 8 where the factor exceeds 512 MiB a rank, else 1; 1 with
    /// --num-blocks)
    #[arg(long)]
    block_size: Option<usize>,
    /// Number of blocks n_B (basis size n_K = n_BS·n_B; default 3·n_EV)
    #[arg(long)]
    num_blocks: Option<usize>,
    /// Tolerance τ on the true relative residual
    #[arg(long, default_value_t = 1e-8)]
    tol: f64,
    #[arg(long, default_value_t = 100)]
    max_restarts: usize,
    /// Clamp the DOF of this named set (the clamped variant of the model)
    #[arg(long)]
    fix: Option<String>,
    /// Replace the rigid-body modes by exact ones from the node coordinates (free bodies)
    #[arg(long)]
    rigid_exact: bool,
    /// Skip the inertia completeness check (saves one factorization)
    #[arg(long)]
    no_check: bool,
    /// Skip the check for a singular mass matrix (saves one factorization)
    #[arg(long)]
    no_mass_check: bool,
    /// Threads (default: all cores)
    #[arg(long)]
    threads: Option<usize>,
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    util::set_threads(a.threads)?;
    let t_total = Instant::now();
    let mut model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let t_read = util::secs(t_total);
    // one copy of K and M: the problem's (the model keeps its tables)
    let problem = femor_mor::Problem::take_from(comm, &mut model, a.fix.as_deref())?;
    if a.rigid_exact && a.fix.is_some() {
        bail!("--rigid-exact is for free bodies; the model is clamped with --fix");
    }
    let (k, m) = (&problem.k, &problem.m);
    let block = a.block_size.unwrap_or(1);
    let mut ks = KrylovSchurOptions {
        nev: a.nev,
        block_size: block,
        basis_size: a.num_blocks.map(|nb| nb * block),
        tol: a.tol,
        max_restarts: a.max_restarts,
        seed: 1,
    };
    // every request is checked before the first factorization
    if a.window.is_none() {
        ks.validate_request(k.nrows()).map_err(|e| anyhow::anyhow!("--nev/--block-size/--num-blocks/--tol: {e}"))?;
    }
    if let Some(s) = a.shift.filter(|s| !s.is_finite()) {
        bail!("--shift {s}: the shift must be a finite number (rad²/s²)");
    }
    let target = a.shift.unwrap_or_else(|| femor_eigen::default_shift(comm, k, m));
    let pb = util::spinner(comm, "analysis");
    let t = Instant::now();
    let mut shifted = ShiftedMatrix::new(comm, k, m, target)?;
    let analysis = Analysis::new(comm, &shifted.a, &AnalysisOptions::default())?;
    let t_an = util::secs(t);
    if a.block_size.is_none() && a.num_blocks.is_none() && a.window.is_none() {
        ks.block_size = femor_eigen::auto_block_size(analysis.prediction().factor_bytes / comm.size() as u64, a.nev);
    }
    let fopts = FactorOptions::default();
    // M's facts from the model file where they hold for this problem: a clamped part of a
    // positive definite M is positive definite; otherwise M is factored here
    let stored = model.mass_facts.as_ref().filter(|f| a.fix.is_none() || (f.null_dimension == 0 && f.negative_eigenvalues == 0));
    let (mass, mass_source) = if a.no_mass_check {
        (None, "skipped")
    } else if let Some(f) = stored {
        let mc = MassCheck {
            null_dimension: f.null_dimension,
            negative_eigenvalues: f.negative_eigenvalues,
            null_pivot_dofs: if a.fix.is_none() { f.null_pivot_dofs.clone() } else { vec![] },
        };
        (Some(mc), "model file")
    } else {
        pb.set_message("mass check");
        (Some(mass_check(comm, &mut shifted, k, m, &analysis, &fopts)?), "factored")
    };
    pb.set_message("factorization");
    let t = Instant::now();
    let (factor, sigma) = shifted.factor_for_target(comm, k, m, &analysis, &fopts, target)?;
    let t_fac = util::secs(t);
    let deflate = if a.rigid_exact {
        let rb = problem.rigid_body_modes(comm, &model)?;
        let n = rb.ncols();
        Some((rb, vec![0.0; n]))
    } else {
        None
    };
    pb.set_message("Krylov–Schur");
    let dopts = DriverOptions { ks, check: !a.no_check, factor: fopts.clone(), target: Some(target), ..Default::default() };
    let r = if let Some(w) = &a.window {
        let &[lo, hi] = w.as_slice() else { bail!("--window takes two frequencies, LO_HZ,HI_HZ") };
        if !(lo >= 0.0 && lo < hi) {
            bail!("--window {lo},{hi}: give 0 ≤ LO_HZ < HI_HZ");
        }
        if a.rigid_exact {
            bail!("--rigid-exact deflates the rigid-body modes at 0 Hz; a window does not need it");
        }
        let to_lambda = |f: f64| (2.0 * std::f64::consts::PI * f).powi(2);
        // a window from 0 Hz starts just below the spectrum, so that rigid-body modes count
        let lo_l = if lo == 0.0 { sigma } else { to_lambda(lo) };
        eigenpairs_in_window(comm, k, m, &analysis, &mut shifted, lo_l, to_lambda(hi), &dopts)?
    } else {
        nearest_eigenpairs(
            comm,
            k,
            m,
            &analysis,
            &mut shifted,
            &factor,
            sigma,
            deflate.as_ref().map(|(v, l)| (v, l.as_slice())),
            &dopts,
        )?
    };
    pb.finish_and_clear();
    let sol = &r.solution;
    let st = &sol.stats;
    let freqs: Vec<f64> = sol.eigenvalues.iter().map(|&l| femor_mor::reduced::hz(l)).collect();
    let v = json!({
        "model": a.model.display().to_string(), "n": k.nrows(), "fixed_set": a.fix, "shift": target, "factor_shift": sigma,
        "nev": a.nev, "block_size": st.block_size, "basis_size": st.basis_size, "num_blocks": st.num_blocks, "tol": a.tol,
        "eigenvalues": sol.eigenvalues, "frequencies_hz": freqs, "residuals": sol.residuals,
        "n_solves": st.n_solves, "n_restarts": st.n_restarts, "rounds": r.rounds,
        "complete": r.completeness.as_ref().map(|c| c.complete), "completeness": r.completeness, "notes": r.notes,
        "mass_null_dimension": mass.as_ref().map(|c| c.null_dimension), "mass_check": mass, "mass_check_source": mass_source,
        "times_s": {"read": t_read, "analysis": t_an, "factor": t_fac, "solve": st.time_solve_s, "orthogonalization": st.time_orthogonalization_s,
                    "dense": st.time_dense_s, "residuals": st.time_residual_s, "check": r.time_check_s,
                    "total": util::secs(t_total)},
        "peak_rss_bytes": util::peak_rss_per_rank(comm),
    });
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        println!(
            "{} eigenpairs of {} (n = {}{}), σ = {target:.4e}",
            sol.eigenvalues.len(),
            a.model.display(),
            k.nrows(),
            a.fix.as_ref().map(|s| format!(", set {s:?} clamped")).unwrap_or_default()
        );
        println!("{:>5} {:>16} {:>14} {:>10}", "mode", "λ [rad²/s²]", "f [Hz]", "residual");
        for (j, (&l, &res)) in sol.eigenvalues.iter().zip(&sol.residuals).enumerate() {
            println!("{:>5} {:>16.8e} {:>14.6} {:>10.2e}", j + 1, l, freqs[j], res);
        }
        println!(
            "n_sol = {}, restarts = {}, n_K = {} (n_BS = {}), time: factor {t_fac:.2} s, solves {:.2} s, orthogonalization {:.2} s, total {:.2} s",
            st.n_solves, st.n_restarts, st.basis_size, st.block_size, st.time_solve_s, st.time_orthogonalization_s, util::secs(t_total)
        );
        if let Some(c) = &r.completeness {
            println!("completeness: {}", c.message);
        }
        for note in &r.notes {
            println!("note: {note}");
        }
        if let Some(mc) = &mass {
            if mc.null_dimension > 0 {
                println!("note: M is singular (null space of dimension {}): (K, M) has as many infinite eigenvalues; the vectors are purified", mc.null_dimension);
            }
            if mc.negative_eigenvalues > 0 {
                println!("warning: M has {} negative eigenvalue(s): not a mass matrix", mc.negative_eigenvalues);
            }
        }
    }
    if let Some(c) = r.completeness.as_ref().filter(|c| !c.complete) {
        bail!("the completeness check failed: {}", c.message);
    }
    Ok(())
}
