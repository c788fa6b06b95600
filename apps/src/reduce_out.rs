//! What `femor reduce` and `femor demo` write and print: result files per method, CSV
//! tables, SVG plots and the summary table.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use femor_cli::plot::{Chart, Series};
use femor_distmat::Comm;
use femor_io::paths::Inputs;
use femor_io::result::{write_result, ReducedModel};
use femor_mor::pipeline::{error_table, RunReport};
use serde_json::json;

/// The configuration's name of a method kind (`modal`, `craig-bampton`, `moment-matching`).
pub fn kind_name(k: femor_io::config::MethodKind) -> &'static str {
    match k {
        femor_io::config::MethodKind::Modal => "modal",
        femor_io::config::MethodKind::CraigBampton => "craig-bampton",
        femor_io::config::MethodKind::MomentMatching => "moment-matching",
        femor_io::config::MethodKind::Adaptive => "adaptive",
    }
}

/// Result file of method k: the configured file itself when there is one method.
pub fn result_path(file: &Path, k: usize, label: &str, count: usize) -> PathBuf {
    if count == 1 {
        return file.to_path_buf();
    }
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "reduced".into());
    let ext = file.extension().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "h5".into());
    file.with_file_name(format!("{stem}-{k}-{label}.{ext}"))
}

/// Writes a text file atomically.
pub fn write_atomic(path: &Path, text: &str) -> Result<()> {
    crate::util::write_atomic(path, text.as_bytes())
}

/// The files a run writes: each one checked against the run's inputs, then written
/// atomically and recorded.
pub struct Outputs<'a> {
    inputs: &'a Inputs,
    pub written: Vec<PathBuf>,
}

impl<'a> Outputs<'a> {
    pub fn new(inputs: &'a Inputs) -> Outputs<'a> {
        Outputs { inputs, written: Vec::new() }
    }

    /// Writes `bytes` to `path` unless `path` is an input.
    pub fn write(&mut self, path: PathBuf, bytes: &[u8]) -> Result<()> {
        self.inputs.check_output(&path)?;
        crate::util::write_atomic(&path, bytes)?;
        self.written.push(path);
        Ok(())
    }

    /// Writes `chart` as `stem.svg` and `stem.png` in `dir`. A PNG that cannot be rendered
    /// (no system font) is a warning: the SVG, which needs none, is still written.
    pub fn chart(&mut self, dir: &Path, stem: &str, chart: &femor_cli::plot::Chart) -> Result<()> {
        self.write(dir.join(format!("{stem}.svg")), chart.to_svg().as_bytes())?;
        match chart.to_png() {
            Ok(png) => self.write(dir.join(format!("{stem}.png")), &png)?,
            Err(e) => eprintln!("warning: {stem}.png not written: {e}"),
        }
        Ok(())
    }
}

/// Checks the result files a run will write for `methods` against `inputs`, before any
/// numeric work.
pub fn check_result_paths(comm: &Comm, inputs: &Inputs, file: &Path, labels: &[String]) -> Result<()> {
    for (k, l) in labels.iter().enumerate() {
        inputs.check_output_all(comm, &result_path(file, k, l, labels.len()))?;
    }
    Ok(())
}

/// Writes the result files, CSV and plots; returns the written paths. Collective.
pub fn write_outputs(
    comm: &Comm,
    report: &RunReport,
    model_path: &str,
    model: &femor_io::FeModel,
    file: &Path,
    plots_dir: Option<&Path>,
    inputs: &Inputs,
) -> Result<Vec<PathBuf>> {
    let mut out = Outputs::new(inputs);
    let fingerprint = model.fingerprint(comm);
    let count = report.methods.len();
    for (k, m) in report.methods.iter().enumerate() {
        let (cols, table) = match &report.full_tf {
            Some(full) => error_table(full, m),
            None => (vec![], faer::Mat::zeros(0, 0)),
        };
        let r = ReducedModel {
            method: kind_name(m.kind).into(),
            parameters: m.parameters.clone(),
            timings: json!({"basis": m.time_basis_s, "projection": m.time_project_s}),
            provenance: json!({"model": model_path, "model_fingerprint": fingerprint, "femor": env!("CARGO_PKG_VERSION"),
                "created": femor_io::utc_now(), "ranks": comm.size()}),
            n_full: model.n() as u64,
            mr: m.reduced.mr.clone(),
            kr: m.reduced.kr.clone(),
            br: m.reduced.br.clone(),
            cr: m.reduced.cr.clone(),
            inputs: report.inputs.clone(),
            outputs: report.outputs.clone(),
            frequencies_hz: m.frequencies_hz.clone(),
            error_columns: cols,
            error_table: table,
            certificate: m.certificate.clone(),
            coordinates: m.coordinates.clone(),
        };
        let path = result_path(file, k, &m.label, count);
        inputs.check_output_all(comm, &path)?;
        write_result(comm, &r, m.v.as_ref(), Some(model), &path).with_context(|| format!("writing {}", path.display()))?;
        out.written.push(path);
    }
    let (Some(dir), true) = (plots_dir, comm.is_root()) else {
        return Ok(out.written);
    };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    if let Some(full) = &report.full_tf {
        // tf.csv: f, ‖G‖ full, then ‖G̃‖ and the error per method
        let mut csv = String::from("frequency_hz,full_norm");
        for m in &report.methods {
            csv.push_str(&format!(",{0}_norm,{0}_relative_error", m.label));
        }
        csv.push('\n');
        let gn = full.norms();
        let rn: Vec<Vec<f64>> =
            report.methods.iter().map(|m| m.reduced_tf.as_ref().map(|t| t.norms()).unwrap_or_default()).collect();
        for (i, f) in full.frequencies_hz.iter().enumerate() {
            csv.push_str(&format!("{f:.9e},{:.9e}", gn[i]));
            for (j, m) in report.methods.iter().enumerate() {
                let e = m.curve.as_ref().map(|c| c.relative_error[i]).unwrap_or(f64::NAN);
                csv.push_str(&format!(",{:.9e},{e:.9e}", rn[j].get(i).copied().unwrap_or(f64::NAN)));
            }
            csv.push('\n');
        }
        out.write(dir.join("tf.csv"), csv.as_bytes())?;
        let mut series = vec![Series {
            name: "full".into(),
            points: full.frequencies_hz.iter().copied().zip(gn.iter().copied()).collect(),
            markers: false,
        }];
        for (j, m) in report.methods.iter().enumerate() {
            series.push(Series {
                name: m.label.clone(),
                points: full.frequencies_hz.iter().copied().zip(rn[j].iter().copied()).collect(),
                markers: false,
            });
        }
        let chart = Chart {
            title: "transfer function at the interface".into(),
            x_label: "f [Hz]".into(),
            y_label: "‖G(f)‖_F [m/N]".into(),
            log_x: false,
            log_y: true,
            series,
        };
        out.chart(dir, "tf", &chart)?;
        let series = report
            .methods
            .iter()
            .filter_map(|m| {
                m.curve.as_ref().map(|c| Series {
                    name: m.label.clone(),
                    points: full.frequencies_hz.iter().copied().zip(c.relative_error.iter().map(|&e| e.max(1e-17))).collect(),
                    markers: false,
                })
            })
            .collect();
        let chart = Chart {
            title: "relative transfer-function error ‖G − G̃‖_F / ‖G‖_F".into(),
            x_label: "f [Hz]".into(),
            y_label: "relative error".into(),
            log_x: false,
            log_y: true,
            series,
        };
        out.chart(dir, "tf-error", &chart)?;
    }
    for m in &report.methods {
        if let Some(c) = &m.certificate {
            let truth: Option<Vec<(f64, f64)>> = report
                .full_tf
                .as_ref()
                .zip(m.curve.as_ref())
                .map(|(f, cv)| f.frequencies_hz.iter().copied().zip(cv.relative_error.iter().copied()).collect());
            out.chart(
                dir,
                &format!("{}-certificate", m.label),
                &crate::cert_plot::certificate_chart(&m.label, c, truth.as_deref()),
            )?;
        }
    }
    // block PCG convergence per constraint mode (Craig–Bampton with cms.constraint_solver = "pcg-amg")
    for m in &report.methods {
        let Some(hist) = m.parameters["iterative"]["history"].as_array() else {
            continue;
        };
        let cols: Vec<Vec<f64>> = hist
            .iter()
            .map(|h| h.as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default())
            .collect();
        let len = cols.iter().map(|c| c.len()).max().unwrap_or(0);
        let mut csv = String::from("iteration");
        for j in 0..cols.len() {
            csv.push_str(&format!(",column_{j}"));
        }
        csv.push('\n');
        for it in 0..len {
            csv.push_str(&it.to_string());
            for c in &cols {
                match c.get(it) {
                    Some(v) => csv.push_str(&format!(",{v:.6e}")),
                    None => csv.push(','),
                }
            }
            csv.push('\n');
        }
        out.write(dir.join(format!("{}-pcg.csv", m.label)), csv.as_bytes())?;
        let series = cols
            .iter()
            .enumerate()
            .map(|(j, c)| Series {
                name: format!("column {j}"),
                points: c.iter().enumerate().map(|(i, &r)| (i as f64, r.max(1e-17))).collect(),
                markers: false,
            })
            .collect();
        let chart = Chart {
            title: format!("{}: block PCG-AMG, constraint modes", m.label),
            x_label: "iteration".into(),
            y_label: "‖b_j − K_ii ψ_j‖ / ‖b_j‖".into(),
            log_x: false,
            log_y: true,
            series,
        };
        out.chart(dir, &format!("{}-pcg", m.label), &chart)?;
    }
    // eigenfrequencies: full vs each method
    let mut csv = String::from("mode,full_hz");
    for m in &report.methods {
        csv.push_str(&format!(",{}_hz", m.label));
    }
    csv.push('\n');
    for (j, f) in report.reference_hz.iter().enumerate() {
        csv.push_str(&format!("{},{f:.9e}", j + 1));
        for m in &report.methods {
            csv.push_str(&format!(",{}", m.frequencies_hz.get(j).map(|x| format!("{x:.9e}")).unwrap_or_default()));
        }
        csv.push('\n');
    }
    out.write(dir.join("frequencies.csv"), csv.as_bytes())?;
    Ok(out.written)
}

/// The summary as JSON (one entry per method).
pub fn summary_json(report: &RunReport) -> serde_json::Value {
    let methods: Vec<serde_json::Value> = report
        .methods
        .iter()
        .map(|m| {
            json!({
                "label": m.label, "kind": kind_name(m.kind), "n": m.reduced.kr.nrows(),
                "parameters": m.parameters,
                "times_s": {"basis": m.time_basis_s, "projection": m.time_project_s, "reduced_tf": m.reduced_tf.as_ref().map(|t| t.time_s)},
                "tf_error": m.curve.as_ref().map(|c| json!({"median": c.median, "max_off_resonance": c.max_off_resonance, "max": c.max,
                    "near_resonance_points": c.near_resonance_points})),
                "frequency_errors": m.frequency_errors,
                "max_frequency_error": m.frequency_errors.iter().cloned().fold(0.0, f64::max),
                "frequencies_hz": m.frequencies_hz.iter().take(40).collect::<Vec<_>>(),
                "asymmetry": {"mr": m.reduced.asymmetry_m, "kr": m.reduced.asymmetry_k},
            })
        })
        .collect();
    json!({
        "methods": methods, "inputs": report.inputs, "outputs": report.outputs,
        "reference_hz": report.reference_hz, "reference_complete": report.reference_complete,
        "tf_points": report.full_tf.as_ref().map(|t| t.frequencies_hz.len()),
        "tf_band_hz": report.full_tf.as_ref().and_then(|t| t.frequencies_hz.last().copied()),
        "times_s": {"analysis": report.timings.analysis_s, "factorizations": report.timings.factor_s, "eigen": report.timings.eigen_s,
                    "full_tf": report.full_tf.as_ref().map(|t| t.time_s), "total": report.time_total_s},
        "factorizations": report.timings.factorizations,
    })
}

/// The summary table (markdown).
pub fn print_table(report: &RunReport) {
    println!("\n| method | n | basis (s) | projection (s) | median TF error | max TF error (off resonance) | max error f₁…f₂₀ (flexible) |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for m in &report.methods {
        let (med, max) = m
            .curve
            .as_ref()
            .map(|c| (format!("{:.2e}", c.median), format!("{:.2e}", c.max_off_resonance)))
            .unwrap_or(("–".into(), "–".into()));
        let fe = m.frequency_errors.iter().cloned().fold(0.0, f64::max);
        println!(
            "| {} | {} | {:.3} | {:.3} | {med} | {max} | {} |",
            m.label,
            m.reduced.kr.nrows(),
            m.time_basis_s,
            m.time_project_s,
            if m.frequency_errors.is_empty() { "–".into() } else { format!("{fe:.2e}") }
        );
    }
    let t = &report.timings;
    println!(
        "\nshared work: analysis {:.3} s, {} factorizations {:.3} s, eigensolver {:.3} s{}; total {:.2} s",
        t.analysis_s,
        t.factorizations,
        t.factor_s,
        t.eigen_s,
        report
            .full_tf
            .as_ref()
            .map(|f| format!(", full transfer function ({} points) {:.2} s", f.frequencies_hz.len(), f.time_s))
            .unwrap_or_default(),
        report.time_total_s
    );
    for m in &report.methods {
        if let Some(c) = &m.certificate {
            println!("{}: {}", m.label, c.message);
        }
    }
    if let Some(c) = report.reference_complete {
        println!(
            "reference modes of the full model: {} ({})",
            report.reference_hz.len(),
            if c { "no eigenvalue missed, by the inertia count" } else { "INCOMPLETE by the inertia count" }
        );
    }
}
