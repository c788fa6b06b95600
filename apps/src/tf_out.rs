//! The inputs and outputs of a transfer function at the application edge: B and C from
//! their recorded names, labels for their columns and rows, the transfer-function file and
//! the plots of single entries G[i, j].

use std::path::Path;

use anyhow::{bail, Context, Result};
use femor_distmat::{Comm, DistMultiVec};
use femor_io::loads::Role;
use femor_io::tfstore::{TfFile, TfReduced, TfSeries};
use femor_io::FeModel;
use femor_mor::tfc::TransferFunction;
use femor_mor::Problem;

/// B and Cᵀ (`None`: collocated) with their names (`set:NAME` / `input:NAME`,
/// `collocated` / `output:NAME`) and labels.
pub struct Io {
    pub b: DistMultiVec,
    pub ct: Option<DistMultiVec>,
    pub inputs: String,
    pub outputs: String,
    pub input_labels: Vec<String>,
    pub output_labels: Vec<String>,
}

/// Labels `NAME[k]` (k from 1) of a named matrix's `count` columns.
fn indexed(name: &str, count: usize) -> Vec<String> {
    (1..=count).map(|k| format!("{name}[{k}]")).collect()
}

/// `node N x|y|z|rx|ry|rz` for each DOF of a set, in the set's order. Collective.
fn dof_labels(comm: &Comm, model: &FeModel, set: &[usize]) -> Vec<String> {
    let r = model.k.row_map().range(comm.rank());
    let mine: Vec<u64> = set
        .iter()
        .enumerate()
        .filter(|(_, g)| r.contains(g))
        .flat_map(|(k, &g)| [k as u64, model.dofs.node[g - r.start], model.dofs.dir[g - r.start] as u64])
        .collect();
    let mut labels = vec![String::new(); set.len()];
    const DIRS: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];
    for part in comm.allgatherv(&mine) {
        for t in part.chunks_exact(3) {
            labels[t[0] as usize] = format!("node {} {}", t[1], DIRS.get(t[2] as usize - 1).unwrap_or(&"?"));
        }
    }
    labels
}

/// Resolves B from `inputs` (`input:NAME` or `set:NAME`) and C from `outputs`
/// (`output:NAME` or `collocated`). Collective.
pub fn resolve(comm: &Comm, model: &FeModel, problem: &Problem, inputs: &str, outputs: &str) -> Result<Io> {
    let (b, input_labels) = match inputs.split_once(':') {
        Some(("input", name)) => {
            let a = model.loads.get(Role::Input, name)?;
            (problem.load_vectors(comm, a)?, indexed(name, a.ncols()))
        }
        Some(("set", name)) => {
            let set = femor_mor::problem::named_set(model, name)?;
            (problem.unit_loads(comm, &problem.rows_of(set, name)?), dof_labels(comm, model, set))
        }
        _ => bail!("inputs {inputs:?}: expected input:NAME or set:NAME"),
    };
    let (ct, output_labels) = match outputs.split_once(':') {
        Some(("output", name)) => {
            let a = model.loads.get(Role::Output, name)?;
            (Some(problem.load_vectors(comm, a)?), indexed(name, a.ncols()))
        }
        None if outputs == "collocated" => (None, input_labels.clone()),
        _ => bail!("outputs {outputs:?}: expected output:NAME or collocated"),
    };
    Ok(Io { b, ct, inputs: inputs.into(), outputs: outputs.into(), input_labels, output_labels })
}

/// A transfer function as a file series.
pub fn series(t: &TransferFunction) -> TfSeries {
    TfSeries { re: t.g.clone(), im: t.g_im.clone() }
}

/// Assembles the transfer-function file's contents.
pub fn tf_file(
    io: &Io,
    full: &TransferFunction,
    reduced: Vec<TfReduced>,
    damping: serde_json::Value,
    provenance: serde_json::Value,
) -> TfFile {
    TfFile {
        frequencies_hz: full.frequencies_hz.clone(),
        full: series(full),
        reduced,
        inputs: io.inputs.clone(),
        outputs: io.outputs.clone(),
        input_labels: io.input_labels.clone(),
        output_labels: io.output_labels.clone(),
        damping,
        provenance,
    }
}

/// An entry `G[i,j]` (output i, input j, both from 1) checked against q × p: 0-based.
pub fn parse_entry(s: &str, q: usize, p: usize) -> Result<(usize, usize)> {
    let inner = s.trim().strip_prefix("G[").and_then(|t| t.strip_suffix(']'));
    let Some((i, j)) = inner.and_then(|t| t.split_once(',')) else {
        bail!("--plot {s:?}: expected G[i,j] (output i, input j, counted from 1)");
    };
    let num = |t: &str| t.trim().parse::<usize>().with_context(|| format!("--plot {s:?}: {t:?} is not an index"));
    let (i, j) = (num(i)?, num(j)?);
    if !(1..=q).contains(&i) || !(1..=p).contains(&j) {
        bail!("--plot {s:?}: G is {q} × {p} (outputs × inputs, counted from 1)");
    }
    Ok((i - 1, j - 1))
}

/// |G[i,j]| over f (and its phase in degrees where damped) of the full model and each
/// reduced one.
pub fn entry_charts(
    entry: (usize, usize),
    full: &TransferFunction,
    reduced: &[(String, TransferFunction)],
) -> Vec<(String, femor_cli::plot::Chart)> {
    use femor_cli::plot::{Chart, Series};
    let (i, j) = entry;
    let value = |t: &TransferFunction, k: usize| {
        let re = t.g[k][(i, j)];
        let im = t.g_im.get(k).map_or(0.0, |m| m[(i, j)]);
        (re.hypot(im), im.atan2(re).to_degrees())
    };
    let all: Vec<(&str, &TransferFunction)> =
        std::iter::once(("full", full)).chain(reduced.iter().map(|(l, t)| (l.as_str(), t))).collect();
    let series = |phase: bool| -> Vec<Series> {
        all.iter()
            .map(|(name, t)| Series {
                name: name.to_string(),
                points: (0..t.g.len())
                    .map(|k| {
                        let (m, a) = value(t, k);
                        (t.frequencies_hz[k], if phase { a } else { m })
                    })
                    .collect(),
                markers: full.frequencies_hz.len() < 8,
            })
            .collect()
    };
    let stem = format!("G_{}_{}", i + 1, j + 1);
    let mut charts = vec![(
        stem.clone(),
        Chart {
            title: format!("|G[{},{}]|", i + 1, j + 1),
            x_label: "f [Hz]".into(),
            y_label: "magnitude".into(),
            log_x: false,
            log_y: true,
            series: series(false),
        },
    )];
    if full.is_complex() {
        charts.push((
            format!("{stem}_phase"),
            Chart {
                title: format!("phase of G[{},{}]", i + 1, j + 1),
                x_label: "f [Hz]".into(),
                y_label: "phase [deg]".into(),
                log_x: false,
                log_y: false,
                series: series(true),
            },
        ));
    }
    charts
}

/// Writes a chart as SVG and PNG into `dir` (rank 0), each file atomically.
pub fn write_chart(
    dir: &Path,
    stem: &str,
    chart: &femor_cli::plot::Chart,
    inputs: &femor_io::paths::Inputs,
) -> Result<Vec<std::path::PathBuf>> {
    let mut out = crate::reduce_out::Outputs::new(inputs);
    out.chart(dir, stem, chart)?;
    Ok(out.written)
}
