//! One case run through factorization, refined solve, inertia, eigensolver and
//! reductions, and judged against its reference.

use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_multifrontal::{Analysis, AnalysisOptions, Factor, FactorOptions, RefineOptions};

use femor_mor::problem::Problem;
use femor_mor::session::Session;

use super::reference::*;
use super::types::*;

/// An expansion point for moment matching in a clear gap of the reference spectrum at or
/// above index k (geometric mean of two neighbours at least 2 % apart), in Hz.
pub(super) fn mm_point_hz(lam: &[f64], k: usize) -> f64 {
    let j = (k..lam.len().saturating_sub(1)).find(|&j| lam[j] > 0.0 && lam[j + 1] > 1.02 * lam[j]);
    j.map(|j| femor_mor::reduced::hz((lam[j] * lam[j + 1]).sqrt())).unwrap_or(100.0)
}

pub(super) fn lower(s: &str) -> String {
    s.to_lowercase()
}

pub(super) fn diagnosed(msg: &str, words: &[&str]) -> bool {
    let m = lower(msg);
    words.iter().all(|w| m.contains(&lower(w)))
}

/// Runs one case through every check (single rank). Never panics on a case's failure.
pub fn run_case(comm: &Comm, case: &HardCase, opts: &SuiteOptions) -> CaseResult {
    let mut r = CaseResult { name: case.name.clone(), category: case.category.into(), ..Default::default() };
    let mut fails: Vec<String> = vec![];
    let problem = match Problem::new(comm, &case.model, case.fixed.as_deref()) {
        Ok(p) => p,
        Err(e) => {
            r.verdict = format!("FAIL: problem: {e}");
            return r;
        }
    };
    r.n = problem.k.nrows();
    let reference = match &case.reference {
        CaseReference::Dense => {
            r.reference = "dense shift-invert eigenvalues, dense LU".into();
            reference_eigenvalues(&dense(&problem.k), &dense(&problem.m), case.multipliers)
        }
        CaseReference::Given { eigenvalues, source } => {
            r.reference = format!("{source} eigenvalues, faer sparse LU");
            Ok(eigenvalues.clone())
        }
    };
    let lam = match (&reference, &case.expect) {
        (Ok(l), _) => l.clone(),
        (Err(_), Expect::Diagnostic(_)) if matches!(case.shift, ShiftChoice::Value(_)) => vec![],
        (Err(e), _) => {
            r.verdict = format!("FAIL: dense reference: {e}");
            return r;
        }
    };
    // only the lowest eigenvalues are known for a given reference: beyond the last, no count
    let counts_known = |sigma: f64| match &case.reference {
        CaseReference::Dense => true,
        CaseReference::Given { .. } => lam.last().is_some_and(|&l| sigma < l),
    };
    let sigma = match case.shift {
        ShiftChoice::Between(k) => {
            // the first real gap at or above k among the elastic eigenvalues (midpoints of
            // a double eigenvalue, or of rigid-body modes at round-off, are eigenvalues)
            let top = lam[(k + 6).min(lam.len() - 1)].abs();
            let j = (k..lam.len() - 1).find(|&j| lam[j] > 1e-6 * top && lam[j + 1] > lam[j] * (1.0 + 1e-4)).unwrap_or(k);
            0.5 * (lam[j] + lam[j + 1])
        }
        ShiftChoice::Near(k, rel) => lam[k] * (1.0 + rel),
        ShiftChoice::At(k) => lam[k],
        ShiftChoice::AtComputed(k) => {
            let mut session = Session::new(comm, &problem);
            match session.lowest_modes(k + 1) {
                Ok(res) if res.solution.eigenvalues.len() > k => res.solution.eigenvalues[k],
                Ok(res) => {
                    r.verdict = format!(
                        "FAIL: the eigensolver returned {} eigenvalues, wanted {}",
                        res.solution.eigenvalues.len(),
                        k + 1
                    );
                    return r;
                }
                Err(e) => {
                    r.verdict = format!("FAIL: eigensolver for the shift: {e}");
                    return r;
                }
            }
        }
        ShiftChoice::Value(s) => s,
    };
    r.sigma = sigma;
    // --- factor, refined solve, inertia
    let t = Instant::now();
    let step = (|| -> Result<(), String> {
        let (a, _) = DistCsr::linear_combination(comm, 1.0, &problem.k, -sigma, &problem.m).map_err(|e| e.to_string())?;
        let a = a.with_symmetric(true);
        let analysis = Analysis::new(comm, &a, &AnalysisOptions::default()).map_err(|e| e.to_string())?;
        let fopts = FactorOptions {
            static_pivoting: opts.static_pivoting,
            scaling: opts.scaling,
            null_pivot_tol: opts.null_pivot_tol,
            ..Default::default()
        };
        let f = Factor::new(comm, &analysis, &a, &fopts).map_err(|e| e.to_string())?;
        let st = f.stats();
        r.delayed_pivots = st.delayed_pivots;
        r.two_by_two_pivots = st.two_by_two_pivots;
        r.static_pivots = st.static_pivots;
        r.notes.extend(st.warnings());
        r.inertia_negative = Some(st.inertia.negative);
        let b = DistMultiVec::from_fn(comm, a.row_map().clone(), 4, |i, c| (((i * 31 + c * 17) % 97) as f64) / 97.0 - 0.5);
        let (x, rep) = f.solve_refined(comm, &a, &b, &RefineOptions { tol: 1e-15, max_steps: 3 }).map_err(|e| e.to_string())?;
        r.backward_error_before = rep.initial_backward_error.iter().copied().fold(0.0, f64::max);
        r.backward_error_after = rep.backward_error.iter().copied().fold(0.0, f64::max);
        r.refinement_steps = rep.steps.iter().copied().max().unwrap_or(0);
        let bd = Mat::from_fn(a.nrows(), 4, |i, c| b.col(c)[i]);
        let xd = match &case.reference {
            CaseReference::Dense => dense(&a).partial_piv_lu().solve(&bd),
            CaseReference::Given { .. } => sparse_lu_solve(&a, &bd)?,
        };
        let xm = Mat::from_fn(a.nrows(), 4, |i, c| x.col(c)[i]);
        r.forward_error = (&xm - &xd).norm_l2() / xd.norm_l2().max(f64::MIN_POSITIVE);
        Ok(())
    })();
    r.factor_solve_s = t.elapsed().as_secs_f64();
    let expected_negative = lam.iter().filter(|&&l| l < sigma).count() + case.multipliers;
    if counts_known(sigma) {
        r.inertia_expected = Some(expected_negative);
    } else {
        fails.push(format!("σ = {sigma:.6e} lies above the last reference eigenvalue: no inertia reference"));
    }
    match (&step, &case.expect) {
        (Ok(()), Expect::Meets | Expect::MeetsOrDiagnostic(_)) => {
            if r.backward_error_after.is_nan() || r.backward_error_after > 1e-14 {
                fails.push(format!("backward error {:.1e} after {} steps", r.backward_error_after, r.refinement_steps));
            }
            if r.inertia_expected.is_some() && r.inertia_negative != r.inertia_expected {
                fails.push(format!("inertia: {} negative, reference {expected_negative}", r.inertia_negative.unwrap_or(0)));
            }
        }
        (Ok(()), Expect::Diagnostic(w)) => {
            fails.push(format!("expected a diagnostic ({}) but the factorization succeeded", w.join(", ")))
        }
        (Err(e), Expect::Diagnostic(w) | Expect::MeetsOrDiagnostic(w)) => {
            r.diagnostics.push(e.clone());
            if !diagnosed(e, w) {
                fails.push(format!("unclear diagnostic (wanted {}): {e}", w.join(", ")));
            }
        }
        (Err(e), Expect::Meets) => {
            r.diagnostics.push(e.clone());
            fails.push(format!("factor/solve failed: {e}"));
        }
    }
    // --- eigen and reductions
    if let (true, Some(expect)) = (opts.eigen, &case.eigen) {
        let out = (|| -> Result<(), String> {
            let mut session = Session::new(comm, &problem);
            session.ks.tol = opts.tol;
            session.factor_opts.static_pivoting = opts.static_pivoting;
            session.factor_opts.scaling = opts.scaling;
            session.factor_opts.null_pivot_tol = opts.null_pivot_tol;
            // singular M: femor's mass check against the independent null-space basis Z
            let null_basis = if case.singular_mass {
                let (z, zres) = mass_null_basis(comm, &problem.m, case.reference == CaseReference::Dense)?;
                r.mass_null_reference = Some(z.ncols());
                let mc = session.mass_check().map_err(|e| e.to_string())?;
                r.mass_null_femor = Some(mc.null_dimension);
                r.notes.push(format!(
                    "mass check: M is singular, {}-dimensional null space ({} infinite eigenvalues); reference basis residual ‖Mz‖/‖M‖₁ ≤ {zres:.1e}",
                    mc.null_dimension, mc.null_dimension
                ));
                Some(z)
            } else {
                None
            };
            let res = session.lowest_modes(case.nev).map_err(|e| e.to_string())?;
            let sol = &res.solution;
            r.eigen_pairs = sol.eigenvalues.len();
            r.eigen_max_residual = sol.residuals.iter().copied().fold(0.0, f64::max);
            let phi = &sol.vectors;
            let g = DistMultiVec::gram_a(comm, phi, &problem.m, phi).map_err(|e| e.to_string())?;
            r.m_orthonormality_error = (0..g.nrows())
                .flat_map(|i| (0..g.ncols()).map(move |j| (i, j)))
                .map(|(i, j)| (g[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs())
                .fold(0.0, f64::max);
            if let Some(z) = null_basis.as_ref().filter(|z| z.ncols() > 0) {
                let c = null_mass_components(comm, &problem.k, z, phi)?;
                r.infinite_component = Some(c.into_iter().fold(0.0, f64::max));
            }
            let scale = lam.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
            let mut worst = 0.0f64;
            for (j, &l) in sol.eigenvalues.iter().enumerate() {
                let Some(&refl) = lam.get(j) else {
                    worst = f64::INFINITY;
                    continue;
                };
                // rigid-body and mechanism modes: λ ≈ 0 is round-off; compare against the spectrum's scale
                let err = if refl.abs() < 1e-8 * scale {
                    (l - refl).abs() / scale
                } else {
                    // a negative λ where the reference has a positive one is a frequency error of 1
                    (l.max(0.0).sqrt() - refl.sqrt()).abs() / refl.sqrt()
                };
                worst = if err.is_nan() { f64::INFINITY } else { worst.max(err) };
            }
            r.eigen_max_frequency_error = worst;
            drop(session);
            // reductions through the configured pipeline (modal + static, CB, moment matching)
            let mut methods = format!("[[methods]]\nkind = \"modal\"\nn = {}\nstatic_correction = true\n", case.nev);
            if let Some(i) = &case.interface {
                methods.push_str(&format!(
                    "[[methods]]\nkind = \"craig-bampton\"\ninterface = \"{i}\"\nn = 8\n[[methods]]\nkind = \"moment-matching\"\ninterface = \"{i}\"\nfrequencies_hz = [{:e}]\nmoments = [2]\n",
                    mm_point_hz(&lam, case.nev / 2)
                ));
            }
            let iface = case.interface.clone().unwrap_or_else(|| "interface".into());
            let cfg = format!(
                "model = \"case.h5\"\n{methods}[tfc]\npoints = 20\nreference_modes = {}\ninterface = \"{iface}\"\n",
                case.nev
            );
            let mut config = femor_io::config::RunConfig::from_toml_str(&cfg, "stability case").map_err(|e| e.to_string())?;
            config.solver.static_pivoting = opts.static_pivoting;
            let report = femor_mor::pipeline::run(comm, &case.model, &config, |_| {}).map_err(|e| e.to_string())?;
            for m in &report.methods {
                let (med, max) = m.curve.as_ref().map(|c| (c.median, c.max)).unwrap_or((f64::NAN, f64::NAN));
                r.reductions.push((m.label.clone(), med, max));
            }
            Ok(())
        })();
        match (out, expect) {
            (Ok(()), Expect::Meets | Expect::MeetsOrDiagnostic(_)) => {
                if r.eigen_max_residual > opts.tol {
                    fails.push(format!("eigen residual {:.1e} > τ", r.eigen_max_residual));
                }
                if r.eigen_max_frequency_error > 1e-6 {
                    fails.push(format!("frequency error {:.1e} against the reference", r.eigen_max_frequency_error));
                }
                if r.m_orthonormality_error > M_ORTHONORMALITY_TOL {
                    fails.push(format!("eigenvectors not M-orthonormal: |ΦᵀMΦ − I| = {:.1e}", r.m_orthonormality_error));
                }
                if r.mass_null_femor != r.mass_null_reference {
                    fails.push(format!(
                        "null(M): femor's mass check says {:?} dimensions, the reference {:?}",
                        r.mass_null_femor, r.mass_null_reference
                    ));
                }
                if let Some(c) = r.infinite_component.filter(|&c| c.is_nan() || c > opts.tol) {
                    fails.push(format!("eigenvectors not purified: a component {c:.1e} along null(M)"));
                }
                for (m, med, max) in &r.reductions {
                    if !med.is_finite() || !max.is_finite() {
                        fails.push(format!("{m}: TF error not finite"));
                    }
                }
            }
            (Ok(()), Expect::Diagnostic(w)) => {
                fails.push(format!("eigen/reduce: expected a diagnostic ({}) but all succeeded", w.join(", ")))
            }
            (Err(e), Expect::Diagnostic(w) | Expect::MeetsOrDiagnostic(w)) => {
                if !diagnosed(&e, w) {
                    fails.push(format!("eigen/reduce: unclear diagnostic (wanted {}): {e}", w.join(", ")));
                }
                r.diagnostics.push(e);
            }
            (Err(e), Expect::Meets) => {
                fails.push(format!("eigen/reduce failed: {e}"));
                r.diagnostics.push(e);
            }
        }
    }
    r.ok = fails.is_empty();
    r.warned = !r.ok && (!r.diagnostics.is_empty() || r.notes.iter().any(|n| n.starts_with("static pivoting replaced")));
    r.verdict = if r.ok {
        if r.diagnostics.is_empty() {
            "meets the tolerance".into()
        } else {
            "stopped with a clear diagnostic".into()
        }
    } else {
        format!("FAIL: {}", fails.join("; "))
    };
    r
}
