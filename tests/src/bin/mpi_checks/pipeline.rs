//! Checks of the pipeline: HDF5 input and output, reductions, PCG and export.

use faer::Mat;
use femor_distmat::{Comm, DistMultiVec};

use crate::helpers::*;
use crate::Check;

/// Parallel Matrix Market parsing by byte ranges and the HDF5 store under MPI.
pub(crate) fn check_io(comm: &Comm) -> Check {
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    let model = generate(comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 2000)).map_err(|e| e.to_string())?;
    let mut pid = [std::process::id()];
    comm.broadcast(&mut pid, 0);
    let dir = std::env::temp_dir().join(format!("femor-mpi-io-{}", pid[0]));
    if comm.is_root() {
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    }
    comm.barrier();
    let mtx = dir.join("k.mtx");
    femor_io::mtx::write_matrix(comm, &model.k, &mtx, "mpi check").map_err(|e| e.to_string())?;
    let back = femor_io::mtx::read_matrix(comm, &mtx, femor_io::mtx::Triangle::Both).map_err(|e| e.to_string())?;
    ensure!(back.global_nnz(comm) == model.k.global_nnz(comm), "nnz after a parallel Matrix Market round trip");
    let x = DistMultiVec::from_fn(comm, model.k.row_map().clone(), 1, |i, _| (i % 13) as f64);
    let mut y1 = DistMultiVec::zeros(comm, model.k.row_map().clone(), 1);
    model.k.spmm(comm, &x, &mut y1).map_err(|e| e.to_string())?;
    let xb = x.redistribute(comm, back.row_map()).map_err(|e| e.to_string())?;
    let mut y2 = DistMultiVec::zeros(comm, back.row_map().clone(), 1);
    back.spmm(comm, &xb, &mut y2).map_err(|e| e.to_string())?;
    let y2 = y2.redistribute(comm, model.k.row_map()).map_err(|e| e.to_string())?;
    for (a, b) in y1.col(0).iter().zip(y2.col(0)) {
        ensure!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "K·x differs after the round trip: {a} vs {b}");
    }
    let h5 = dir.join("m.h5");
    femor_io::h5store::write_model(comm, &model, &h5).map_err(|e| e.to_string())?;
    let m2 = femor_io::h5store::read_model(comm, &h5).map_err(|e| e.to_string())?;
    ensure!(m2.n() == model.n() && m2.sets == model.sets, "model after the HDF5 round trip");
    let mass = m2.total_mass(comm).map_err(|e| e.to_string())?;
    ensure!((mass - 7850.0 * 0.1 * 0.1 * 1.0).abs() <= 1e-9 * mass, "mass {mass}");
    // a result file with V written by the ranks in turn, read back on every rank's rows
    let v = DistMultiVec::from_fn(comm, m2.k.row_map().clone(), 3, |i, c| (i * 3 + c) as f64 * 0.5);
    let r = femor_io::result::ReducedModel {
        method: "modal".into(),
        n_full: m2.n() as u64,
        frequencies_hz: vec![1.0, 2.0, 3.0],
        ..Default::default()
    };
    let rp = dir.join("r.h5");
    femor_io::result::write_result(comm, &r, Some(&v), None, &rp).map_err(|e| e.to_string())?;
    let back = femor_io::result::read_result(&rp).map_err(|e| e.to_string())?;
    ensure!(back.method == "modal" && back.frequencies_hz == r.frequencies_hz, "result metadata");
    let v2 = femor_io::result::read_v_columns(comm, &rp, v.map().clone(), 0, 3).map_err(|e| e.to_string())?;
    ensure!(v2 == v, "V after the result-file round trip");
    comm.barrier();
    if comm.is_root() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}

/// Eigen solve and every reduction on a distributed generated model equal the one-rank
/// run (computed on each rank with the one-process communicator) to 1e-10.
pub(crate) fn check_reduce(comm: &Comm) -> Check {
    use femor_io::config::RunConfig;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 900);
    let cfg = RunConfig::from_toml_str(
        r#"
model = "bar.h5"
[[methods]]
kind = "modal"
n = 14
static_correction = true
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 8
[[methods]]
kind = "moment-matching"
interface = "interface"
frequencies_hz = [200.0, 2000.0]
moments = [2, 1]
[tfc]
points = 25
reference_modes = 14
"#,
        "run.toml",
    )
    .map_err(|e| e.to_string())?;
    let single = Comm::single();
    let m1 = generate(&single, &spec).map_err(|e| e.to_string())?;
    let r1 = femor_mor::pipeline::run(&single, &m1, &cfg, |_| {}).map_err(|e| e.to_string())?;
    let mp = generate(comm, &spec).map_err(|e| e.to_string())?;
    let rp = femor_mor::pipeline::run(comm, &mp, &cfg, |_| {}).map_err(|e| e.to_string())?;
    ensure!(rp.reference_complete == Some(true), "reference modes not proven complete");
    let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-10 * scale.max(a.abs());
    // rigid-body modes: their λ ≈ 0 is round-off; compare λ = (2πf)² against λ₇
    let close_f = |j: usize, a: f64, b: f64, f7: f64| if j < 6 { close(a * a, b * b, f7 * f7) } else { close(a, b, 0.0) };
    let f7 = r1.reference_hz[6];
    for (j, (a, b)) in rp.reference_hz.iter().zip(&r1.reference_hz).enumerate() {
        ensure!(close_f(j, *a, *b, f7), "reference frequency {j}: {a} vs {b} on one rank");
    }
    // Inside the transfer function's band a reduced frequency approximates an eigenfrequency
    // and is as stable as the factorization. Above it, it is set by the basis vectors'
    // high-frequency content, which a solve with A = K − σM delivers only to a relative
    // ε·λ_max(A)/λ (the forward error of a backward-stable solve in the directions that
    // A⁻¹ damps): moment matching's frequencies there move by up to 2e-9 between one rank
    // and several with the same ordering, modal and Craig–Bampton ones by 1e-11.
    let band_hz = r1.full_tf.as_ref().unwrap().frequencies_hz.last().copied().unwrap_or(0.0);
    ensure!(band_hz > 0.0, "the transfer function has no frequency points");
    for (mp_, m1_) in rp.methods.iter().zip(&r1.methods) {
        ensure!(mp_.frequencies_hz.len() == m1_.frequencies_hz.len(), "{}: reduced sizes differ", mp_.label);
        let in_band = m1_.frequencies_hz.iter().filter(|f| **f <= band_hz).count();
        ensure!(in_band > 6, "{}: {in_band} reduced frequencies below {band_hz} Hz", mp_.label);
        for (j, (a, b)) in mp_.frequencies_hz.iter().zip(&m1_.frequencies_hz).enumerate() {
            let ok = if *b <= band_hz { close_f(j, *a, *b, f7) } else { (a - b).abs() <= 1e-8 * b };
            ensure!(ok, "{}: reduced frequency {j}: {a} vs {b} (band up to {band_hz} Hz)", mp_.label);
        }
        let (tp, t1) = (mp_.reduced_tf.as_ref().unwrap().norms(), m1_.reduced_tf.as_ref().unwrap().norms());
        for (a, b) in tp.iter().zip(&t1) {
            ensure!(close(*a, *b, 0.0), "{}: ‖G̃‖ {a} vs {b}", mp_.label);
        }
    }
    let (gp, g1) = (rp.full_tf.as_ref().unwrap().norms(), r1.full_tf.as_ref().unwrap().norms());
    for (a, b) in gp.iter().zip(&g1) {
        ensure!(close(*a, *b, 0.0), "full ‖G‖ {a} vs {b}");
    }
    // automatic: one rank per factorization here, so every rank is a group of its own
    ensure!(
        rp.full_tf.as_ref().unwrap().groups == comm.size(),
        "automatic grouping: {} groups",
        rp.full_tf.as_ref().unwrap().groups
    );
    // fixed group sizes: two ranks per point, and all ranks on every point
    use femor_mor::tfc::{full_transfer, RanksPerPoint};
    let problem = femor_mor::Problem::new(comm, &mp, None).map_err(|e| e.to_string())?;
    let mut session = femor_mor::session::Session::new(comm, &problem);
    let rows = problem.rows_of(&mp.sets["interface"], "interface").map_err(|e| e.to_string())?;
    let b = problem.unit_loads(comm, &rows);
    let full1 = r1.full_tf.as_ref().unwrap();
    let freqs = &full1.frequencies_hz[..7];
    for (per_point, groups) in [(2, (comm.size() / 2).max(1)), (comm.size(), 1)] {
        let tf = full_transfer(&mut session, &b, None, freqs, RanksPerPoint::Fixed(per_point)).map_err(|e| e.to_string())?;
        ensure!(tf.groups == groups, "{per_point} ranks per point: {} groups, expected {groups}", tf.groups);
        for (i, g) in tf.g.iter().enumerate() {
            let d = (g - &full1.g[i]).norm_l2();
            ensure!(d <= 1e-10 * full1.g[i].norm_l2(), "{per_point} ranks per point, f = {}: ‖G − G₁‖ = {d:e}", freqs[i]);
        }
    }
    Ok(())
}

/// Sparse products, and Craig–Bampton with the iterative constraint solver (block PCG with
/// smoothed-aggregation multigrid, aggregates per rank) on p ranks: the same basis as the
/// direct solver on one rank, to the CG tolerance.
pub(crate) fn check_pcg(comm: &Comm) -> Check {
    use femor_io::config::RunConfig;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    // C = A B with uneven row maps equals the dense product
    let (n, m, k) = (37, 29, 23);
    let (rm, mm, km) = (uneven_map(n, comm.size()), uneven_map(m, comm.size()), uneven_map(k, comm.size()));
    let ta = random_matrix(n, &mm, 0.2, 11, false);
    let tb = random_matrix(m, &km, 0.25, 12, false);
    let a = assemble(comm, &rm, &mm, &ta)?;
    let b = assemble(comm, &mm, &km, &tb)?;
    let c = a.matmul(comm, &b).map_err(|e| e.to_string())?;
    let want = dense(n, m, &ta) * dense(m, k, &tb);
    let start = rm.start(comm.rank());
    for i in 0..c.local_nrows() {
        let mut row = vec![0.0; k];
        for (j, v) in c.row(i) {
            row[j] += v;
        }
        for j in 0..k {
            ensure!(
                close(row[j], want[(start + i, j)], 1e-12),
                "A·B entry ({}, {j}): {} vs {}",
                start + i,
                row[j],
                want[(start + i, j)]
            );
        }
    }
    // Aᵀ x without forming Aᵀ (row-major, 3 columns) equals the explicit transpose's product
    let kc = 3;
    let xr: Vec<f64> = (0..a.local_nrows() * kc).map(|t| ((t * 7 + comm.rank() * 5) % 11) as f64 - 5.0).collect();
    let mut y1 = vec![0.0; mm.local_len(comm.rank()) * kc];
    a.spmm_transpose_rows(comm, &xr, kc, &mut y1).map_err(|e| e.to_string())?;
    let at = a.transpose(comm).map_err(|e| e.to_string())?;
    let (mut gh, mut sb) = (Vec::new(), Vec::new());
    let mut y2 = vec![0.0; y1.len()];
    at.spmm_rows(comm, &xr, kc, &mut y2, &mut gh, &mut sb).map_err(|e| e.to_string())?;
    for (p, q) in y1.iter().zip(&y2) {
        ensure!(close(*p, *q, 1e-12), "Aᵀx: {p} vs {q} through the explicit transpose");
    }
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 3000);
    let text = |solver: &str| {
        format!(
            r#"
model = "bar.h5"
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 4
constraint_solver = "{solver}"
[cms]
tol = 1e-10
eigen_solve_tol = 1e-10
max_coarse = 150
[tfc]
enabled = false
reference_modes = 0
"#
        )
    };
    let direct = RunConfig::from_toml_str(&text("direct"), "direct.toml").map_err(|e| e.to_string())?;
    let iterative = RunConfig::from_toml_str(&text("pcg-amg"), "pcg.toml").map_err(|e| e.to_string())?;
    let single = Comm::single();
    let m1 = generate(&single, &spec).map_err(|e| e.to_string())?;
    let r1 = femor_mor::pipeline::run(&single, &m1, &direct, |_| {}).map_err(|e| e.to_string())?;
    let mp = generate(comm, &spec).map_err(|e| e.to_string())?;
    let rp = femor_mor::pipeline::run(comm, &mp, &iterative, |_| {}).map_err(|e| e.to_string())?;
    let (fd, fi) = (&r1.methods[0].frequencies_hz, &rp.methods[0].frequencies_hz);
    ensure!(fd.len() == fi.len(), "reduced sizes {} vs {}", fi.len(), fd.len());
    let f7 = fd[6];
    for j in 6..fd.len() {
        ensure!(
            (fd[j] - fi[j]).abs() <= 1e-8 * f7.max(fd[j]),
            "reduced frequency {j}: {} (pcg-amg, {} ranks) vs {} (direct, 1 rank)",
            fi[j],
            comm.size(),
            fd[j]
        );
    }
    let it = &rp.methods[0].parameters["iterative"];
    let levels = it["levels"].as_array().map(|l| l.len()).unwrap_or(0);
    ensure!(levels >= 2, "the multigrid has {levels} level(s)");
    let worst = it["true_residual"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).fold(0.0, f64::max);
    ensure!(worst <= 1e-10, "constraint modes: true relative residual {worst:e}");
    Ok(())
}

/// Reference nodes (rigid and averaging) and the mass invariants of the coupled model on p
/// ranks equal one rank; the coupled row map cuts through nodes, so the node frames cross ranks.
pub(crate) fn check_export(comm: &Comm) -> Check {
    use femor_io::couple::{couple, CouplingKind, ReferenceNode};
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    use femor_mor::invariants::mass_invariants;
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 900);
    let build = |c: &Comm| -> Result<_, String> {
        let m = generate(c, &spec).map_err(|e| e.to_string())?;
        let nt = m.nodes.as_ref().unwrap();
        let face = |x: f64| -> Vec<u64> {
            let mine: Vec<u64> =
                nt.ids.iter().zip(&nt.coords).filter(|(_, p)| (p[0] - x).abs() < 1e-12).map(|(&id, _)| id).collect();
            let mut all: Vec<u64> = c.allgatherv(&mine).into_iter().flatten().collect();
            all.sort_unstable();
            all.dedup();
            all
        };
        let refs = [
            ReferenceNode { id: 800_001, position: [-0.01, 0.0, 0.0], patch_nodes: face(0.0), kind: CouplingKind::Rigid },
            ReferenceNode { id: 800_002, position: [1.0, 0.01, 0.0], patch_nodes: face(1.0), kind: CouplingKind::Averaging },
        ];
        let (cm, _) = couple(c, &m, &refs, "interface").map_err(|e| e.to_string())?;
        // deterministic fields of the coupled model's DOF
        let cn = cm.nodes.as_ref().unwrap();
        let phi = DistMultiVec::from_fn(c, cm.k.row_map().clone(), 3, |i, k| 0.0 * i as f64 + k as f64);
        let mut phi = phi;
        for i in 0..phi.local_len() {
            let x = cn.coord(cm.dofs.node[i]).unwrap();
            let d = cm.dofs.dir[i] as f64;
            for k in 0..3 {
                phi.col_mut(k)[i] = ((k + 1) as f64 * x[0] + d).sin() + x[1] * x[2] * (k as f64 - 1.0) + 0.1 * d * x[0];
            }
        }
        let inv = mass_invariants(c, &cm, &phi, [0.2, 0.0, 0.01]).map_err(|e| e.to_string())?;
        let shapes =
            femor_mor::export::node_shapes(c, &cm, &phi, &[800_001, 800_002], [0.2, 0.0, 0.01]).map_err(|e| e.to_string())?;
        Ok((cm.n(), inv, shapes))
    };
    let (n1, i1, s1) = build(&Comm::single())?;
    let (np, ip, sp) = build(comm)?;
    ensure!(n1 == np, "coupled sizes {np} vs {n1}");
    ensure!(ip.second_order == i1.second_order, "second order {:?} vs {:?}", ip.second_order, i1.second_order);
    let close = |a: f64, b: f64, s: f64| (a - b).abs() <= 1e-10 * s.max(a.abs()).max(f64::MIN_POSITIVE);
    let mats = |i: &femor_mor::invariants::MassInvariants| {
        let mut v = vec![i.ct.clone(), i.cr.clone(), i.me.clone(), i.ke.clone(), i.kom0.clone()];
        v.extend(i.kr.iter().cloned());
        v.extend(i.kom.iter().cloned());
        v.push(Mat::from_fn(3, 3, |a, b| i.inertia[a][b]));
        v.push(Mat::from_fn(i.c4.len(), 9, |k, e| i.c4[k][e / 3][e % 3]));
        v
    };
    ensure!(close(ip.mass, i1.mass, 0.0), "mass {} vs {}", ip.mass, i1.mass);
    for (k, (a, b)) in mats(&ip).iter().zip(&mats(&i1)).enumerate() {
        let s = b.norm_max();
        for r in 0..a.nrows() {
            for c in 0..a.ncols() {
                ensure!(close(a[(r, c)], b[(r, c)], s), "invariant {k} ({r},{c}): {} vs {}", a[(r, c)], b[(r, c)]);
            }
        }
    }
    for (a, b) in sp.iter().zip(&s1) {
        ensure!(a == b, "node {} shapes differ", b.id);
        ensure!(a.has_rotations, "reference node {} has no rotations", a.id);
    }
    Ok(())
}

/// Matrix Market files read alike on any number of ranks: a file whose rank boundaries
/// all fall on line starts (equal-width lines), with a comment line among the entries,
/// gives its entries once each; a bad value gives every rank the file, line and reason.
pub(crate) fn check_mtx_ranges(comm: &Comm) -> Check {
    let mut pid = [std::process::id()];
    comm.broadcast(&mut pid, 0);
    let dir = std::env::temp_dir().join(format!("femor-mpi-mtx-{}", pid[0]));
    let (even, bad) = (dir.join("even.mtx"), dir.join("bad.mtx"));
    // 24 lines of 16 bytes after the size line: every split of 2, 3 or 4 ranks lands on a
    // line start; line 10 of the entries is a comment
    let lines = |value: &dyn Fn(usize) -> String| -> String {
        let mut s = String::from("%%MatrixMarket matrix coordinate real general\n24 24 23\n");
        for k in 0..24 {
            let line =
                if k == 9 { format!("{:<15}\n", "% a comment") } else { format!("{:>3} {:>3} {:>7}\n", k + 1, k + 1, value(k)) };
            s.push_str(&line);
        }
        s
    };
    if comm.is_root() {
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        std::fs::write(&even, lines(&|k| format!("{}.5", k + 1))).map_err(|e| e.to_string())?;
        std::fs::write(&bad, lines(&|k| if k == 20 { "nan".into() } else { "1.0".into() })).map_err(|e| e.to_string())?;
    }
    comm.barrier();
    let a = femor_io::mtx::read_matrix(comm, &even, femor_io::mtx::Triangle::Both);
    let e = femor_io::mtx::read_matrix(comm, &bad, femor_io::mtx::Triangle::Both);
    comm.barrier();
    if comm.is_root() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let a = a.map_err(|e| format!("the equal-width file: {e}"))?;
    ensure!(a.global_nnz(comm) == 23, "{} entries read, the file holds 23", a.global_nnz(comm));
    let e = match e {
        Ok(_) => return Err("a NaN value was accepted".into()),
        Err(e) => e.to_string(),
    };
    // entry 21 is line 23 of the file (banner, size line, then the entries)
    ensure!(e.contains("bad.mtx:23:") && e.contains("not finite"), "rank {}: {e:?}", comm.rank());
    Ok(())
}
