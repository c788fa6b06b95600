//! Suite `export`: what a multibody export costs next to the reduction it exports, and
//! what lumping the second-order invariants would cost in accuracy. On the shared model:
//! the lowest n modes (n = 26, 46, 86: 20, 40, 80 elastic ones), then for each n the export
//! (mass invariants, modal damping, interface node shapes; rigid-body modes dropped) and the
//! SID file; the exact (consistent-mass) second-order invariants against lumped ones; and
//! RBE3-like reference nodes at both end journals (coupling time, frequencies unchanged).

use std::time::Instant;

use anyhow::Result;
use faer::Mat;
use femor_distmat::Comm;
use femor_io::couple::{couple, CouplingKind, ReferenceNode};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_io::result::ReducedModel;
use femor_io::sid::{sid_text, M1Order};
use femor_mor::export::{prepare_body, ExportOptions};
use femor_mor::invariants::mass_invariants_with;
use femor_mor::project::project;
use femor_mor::session::Session;
use femor_mor::Problem;
use serde_json::{json, Value};

use crate::util::{self, median_spread};

fn rel(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (a - b).norm_l2() / b.norm_l2().max(f64::MIN_POSITIVE)
}

pub fn drive(quick: bool, reps: usize) -> Result<(Value, String)> {
    let comm = Comm::single();
    let (name, model) = match super::shared_model_spec(true).filter(|_| !quick) {
        Some(spec) => {
            ("crankshaft-s (shared, 32 817 DOF)".to_string(), femor_io::import::import_mtx(&comm, &spec, &Default::default())?.0)
        }
        None => {
            let g = generate(&comm, &GeneratorSpec::new(Shape::Crankshaft, ElementKind::Tet10, 8_000))?;
            (format!("generated tet10 crankshaft ({} DOF)", g.n()), g)
        }
    };
    let sizes: &[usize] = if quick { &[16] } else { &[26, 46, 86] };
    let nmax = *sizes.last().unwrap();
    let problem = Problem::new(&comm, &model, None)?;
    let mut session = Session::new(&comm, &problem);
    let t = Instant::now();
    let modes = session.lowest_modes(nmax)?.solution.vectors.clone();
    let eigen_s = util::secs(t);
    let ids: Vec<u64> = {
        let mut v: Vec<u64> = model.sets["interface"].iter().map(|&g| model.dofs.node[g]).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let mut rows = vec![];
    let mut md = format!(
        "Model: {name}; the lowest {nmax} modes in {eigen_s:.2} s (analysis, factorization, Krylov–Schur). For each n: the export of the first n modes (rigid-body modes dropped) with the {} interface nodes — mass invariants, modal damping, node shapes — and the SID text; median of {reps} repetitions, 1 rank × {} threads. 'lumped vs exact' is the relative difference ‖·_lumped − ·_exact‖_F/‖·_exact‖_F of the second-order invariants if point masses (row sums of M) replaced the consistent mass.\n\n\
| n (elastic) | export (s) | of it: invariants (s) | export / eigensolve | SID lines | SID bytes | mass (kg) | second order | K_r lumped vs exact | C4 lumped vs exact | K_ω lumped vs exact |\n|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|\n",
        ids.len(),
        rayon::current_num_threads()
    );
    for &n in sizes {
        let v = modes.columns(0, n);
        let b = femor_distmat::DistMultiVec::zeros(&comm, v.map().clone(), 0);
        let p = project(&comm, &model.k, &model.m, &b, None, &v)?;
        let red = ReducedModel { method: "modal".into(), mr: p.mr, kr: p.kr, n_full: model.n() as u64, ..Default::default() };
        let mut times = vec![];
        let mut inv_times = vec![];
        let mut body = None;
        for _ in 0..reps {
            let t = Instant::now();
            body =
                Some(prepare_body(&comm, &model, &red, &v, &ids, &ExportOptions { damping_ratio: 0.02, ..Default::default() })?);
            times.push(util::secs(t));
        }
        let body = body.expect("one repetition");
        let (_, x) = femor_mor::reduced::reduced_eigenpairs(red.kr.as_ref(), red.mr.as_ref())?;
        let keep = Mat::from_fn(n, body.nq(), |i, j| x[(i, j + body.dropped_rigid)]);
        let phi = v.mul_small(keep.as_ref())?;
        for _ in 0..reps {
            let t = Instant::now();
            mass_invariants_with(&comm, &model, &phi, [0.0; 3], false)?;
            inv_times.push(util::secs(t));
        }
        let exact = &body.invariants;
        let lumped = mass_invariants_with(&comm, &model, &phi, [0.0; 3], true)?;
        let kr = (0..3).map(|a| rel(&lumped.kr[a], &exact.kr[a])).fold(0.0, f64::max);
        let c4m = |i: &femor_mor::invariants::MassInvariants| Mat::from_fn(i.c4.len(), 9, |k, e| i.c4[k][e / 3][e % 3]);
        let c4 = rel(&c4m(&lumped), &c4m(exact));
        let kom = (0..6).map(|c| rel(&lumped.kom[c], &exact.kom[c])).fold(0.0, f64::max);
        let text = sid_text(&body.to_sid("bench"), M1Order::RowModeCol)?;
        let (tm, tlo, thi) = median_spread(&times);
        let (im, _, _) = median_spread(&inv_times);
        md.push_str(&format!(
            "| {n} ({}) | {tm:.3} ({tlo:.3}–{thi:.3}) | {im:.3} | {:.3} | {} | {} | {:.6} | {:?} | {kr:.1e} | {c4:.1e} | {kom:.1e} |\n",
            body.nq(),
            tm / eigen_s,
            text.lines().count(),
            text.len(),
            exact.mass,
            exact.second_order
        ));
        rows.push(json!({"n": n, "nq": body.nq(), "export_s": tm, "export_spread": [tlo, thi], "invariants_s": im,
            "export_over_eigensolve": tm / eigen_s, "sid_lines": text.lines().count(), "sid_bytes": text.len(), "mass": exact.mass,
            "second_order": exact.second_order, "lumped_vs_exact": {"kr": kr, "c4": c4, "komega": kom}}));
    }
    // the Exudyn export of the largest n with the outer surface: the shared model's deck
    // (mesh.inp) or the generator's mesh
    let cells = match super::shared_model_spec(true).filter(|_| !quick) {
        Some(spec) => femor_io::calculix::read_deck(&spec.k.with_file_name("mesh.inp"))?.cells,
        None => model.mesh.clone().expect("generated models carry their mesh"),
    };
    let xyz = model.all_node_coords(&comm);
    let t = Instant::now();
    let tris = cells.outer_surface(|id| xyz.get(&id).copied()).map_err(anyhow::Error::msg)?;
    let surface_s = util::secs(t);
    let mut on_surface: Vec<u64> = tris.iter().flatten().copied().collect();
    on_surface.sort_unstable();
    on_surface.dedup();
    let mut all: Vec<u64> = on_surface.iter().chain(&ids).copied().collect();
    all.sort_unstable();
    all.dedup();
    let v = modes.columns(0, nmax);
    let b = femor_distmat::DistMultiVec::zeros(&comm, v.map().clone(), 0);
    let p = project(&comm, &model.k, &model.m, &b, None, &v)?;
    let red = ReducedModel { method: "modal".into(), mr: p.mr, kr: p.kr, n_full: model.n() as u64, ..Default::default() };
    let t = Instant::now();
    let body = prepare_body(&comm, &model, &red, &v, &all, &ExportOptions::default())?;
    let bundle = femor_mor::exudyn::exudyn_bundle(&body, &tris, &[("interface".into(), ids.clone())])?;
    let exudyn_s = util::secs(t);
    let file = std::env::temp_dir().join(format!("femor-bench-exudyn-{}.h5", std::process::id()));
    femor_io::bundle::write_h5(&bundle, &file)?;
    let exudyn_bytes = std::fs::metadata(&file)?.len();
    std::fs::remove_file(&file)?;
    md.push_str(&format!(
        "
Exudyn export (`--format exudyn --surface`) of the {nmax} modes ({} elastic): outer surface of {} cells, {} triangles on {} nodes, in {surface_s:.3} s; body, invariants and Exudyn's terms at {} nodes in {exudyn_s:.3} s ({:.3} × the eigensolve); file {} bytes.\n",
        body.nq(),
        cells.len(),
        tris.len(),
        on_surface.len(),
        all.len(),
        exudyn_s / eigen_s,
        exudyn_bytes
    ));
    let exudyn = json!({"cells": cells.len(), "triangles": tris.len(), "nodes": all.len(), "surface_s": surface_s,
        "exudyn_s": exudyn_s, "exudyn_over_eigensolve": exudyn_s / eigen_s, "bytes": exudyn_bytes});
    // reference nodes: RBE3-like at both end journals (the patch: nodes within 30.5 mm of the axis point)
    let (lo, hi) = model.bounding_box(&comm).expect("coordinates");
    let nt = model.nodes.as_ref().expect("coordinates");
    let journal = |x: f64| -> Vec<u64> {
        nt.ids
            .iter()
            .zip(&nt.coords)
            .filter(|(_, c)| (c[0] - x).powi(2) + c[1] * c[1] + c[2] * c[2] <= 0.0305f64.powi(2))
            .map(|(&i, _)| i)
            .collect()
    };
    let (x0, x1) = if name.starts_with("crankshaft-s") { (0.016, 0.408) } else { (lo[0] + 0.016, hi[0] - 0.016) };
    let refs = [
        ReferenceNode { id: 900_001, position: [x0, 0.0, 0.0], patch_nodes: journal(x0), kind: CouplingKind::Averaging },
        ReferenceNode { id: 900_002, position: [x1, 0.0, 0.0], patch_nodes: journal(x1), kind: CouplingKind::Averaging },
    ];
    let t = Instant::now();
    let (coupled, reports) = couple(&comm, &model, &refs, "interface")?;
    let couple_s = util::secs(t);
    let cp = Problem::new(&comm, &coupled, None)?;
    let mut cs = Session::new(&comm, &cp);
    let f_orig: Vec<f64> = session.lowest_modes(nmax)?.solution.eigenvalues.iter().map(|&l| femor_mor::reduced::hz(l)).collect();
    let f_cpl: Vec<f64> = cs.lowest_modes(nmax)?.solution.eigenvalues.iter().map(|&l| femor_mor::reduced::hz(l)).collect();
    let dev = f_orig.iter().zip(&f_cpl).skip(6).map(|(a, b)| (a - b).abs() / a).fold(0.0, f64::max);
    md.push_str(&format!(
        "\nRBE3-like reference nodes at both end journals ({} and {} patch nodes, {} DOF eliminated, fit conditions {:.1e} / {:.1e}): coupling {couple_s:.3} s; the {} elastic frequencies of the coupled model differ from the original's by at most {dev:.1e} relative (averaging adds no stiffness).\n",
        reports[0].patch_nodes,
        reports[1].patch_nodes,
        reports[0].eliminated + reports[1].eliminated,
        reports[0].fit_condition,
        reports[1].fit_condition,
        nmax - 6
    ));
    Ok((
        json!({"model": name, "eigensolve_s": eigen_s, "rows": rows, "exudyn": exudyn, "couple_s": couple_s, "coupled_frequency_deviation": dev, "couple": reports}),
        md,
    ))
}
