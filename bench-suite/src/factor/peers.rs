//! The peers' side: input files for MUMPS, PARDISO and CHOLMOD, their drivers and runs.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result};
use femor_distmat::DistCsr;
use serde_json::{json, Value};

use crate::util::median_spread;
use crate::Layout;

/// The peers' input format (`../shared/peers/prep.py`): magic, n, nnz, colptr (i64),
/// row indices (i32), values (f64) of the lower triangle by columns, little endian.
pub(crate) fn write_lcsc(path: &Path, a: &DistCsr) -> Result<()> {
    let (colptr, rows, vals) = lower_csc(a);
    let mut buf: Vec<u8> = Vec::with_capacity(24 + 8 * colptr.len() + 12 * rows.len());
    buf.extend_from_slice(b"LCSC0001");
    buf.extend_from_slice(&(a.nrows() as i64).to_le_bytes());
    buf.extend_from_slice(&(rows.len() as i64).to_le_bytes());
    colptr.iter().for_each(|&p| buf.extend_from_slice(&(p as i64).to_le_bytes()));
    rows.iter().for_each(|&r| buf.extend_from_slice(&(r as i32).to_le_bytes()));
    vals.iter().for_each(|&v| buf.extend_from_slice(&v.to_le_bytes()));
    crate::util::write_atomic(path, &buf).with_context(|| format!("writing {}", path.display()))
}

/// The benchmarks' 24 right-hand sides (the ones [`time_solve24`](super::time_solve24) solves), entry (i, c).
pub(super) fn rhs24(i: usize, c: usize) -> f64 {
    (((i * 31 + c * 17) % 97) as f64) / 97.0 - 0.5
}

/// A_pd, A_ind, the right-hand sides (n × 24 column-major) and the shifts in `dir/bench/`,
/// as the peer scripts read them.
pub(crate) fn write_peer_inputs(dir: &Path, apd: &DistCsr, aind: &DistCsr, sigma_pd: f64, sigma_ind: f64) -> Result<()> {
    let b = dir.join("bench");
    std::fs::create_dir_all(&b).with_context(|| format!("creating {}", b.display()))?;
    write_lcsc(&b.join("A_pd.csc"), apd)?;
    write_lcsc(&b.join("A_ind.csc"), aind)?;
    let n = apd.nrows();
    let mut rhs = Vec::with_capacity(8 * 24 * n);
    for c in 0..24 {
        (0..n).for_each(|i| rhs.extend_from_slice(&rhs24(i, c).to_le_bytes()));
    }
    crate::util::write_atomic(&b.join("rhs24.bin"), &rhs)?;
    let info = json!({"n": n, "sigma_pd": sigma_pd, "sigma_ind": sigma_ind, "written_by": "femor bench factor"});
    crate::util::write_atomic(&b.join("sigma.json"), info.to_string().as_bytes())?;
    Ok(())
}

/// Builds the MUMPS driver of `../shared/peers/` (sequential Debian MUMPS 5.5.1, METIS)
/// once into `dir`.
pub(crate) fn mumps_driver(dir: &Path) -> Result<PathBuf> {
    let exe = dir.join("mumps_bench");
    if exe.is_file() {
        return Ok(exe);
    }
    std::fs::create_dir_all(dir)?;
    let src = Path::new("../shared/peers/mumps/mumps_bench.c");
    anyhow::ensure!(src.is_file(), "{} is missing", src.display());
    let out = Command::new("gcc")
        .args(["-O2", "-I/usr/include/mumps_seq", "-o"])
        .arg(&exe)
        .arg(src)
        .args(["-ldmumps_seq", "-lmumps_common_seq", "-lmpiseq_seq", "-lpord_seq", "-lmetis", "-lm"])
        .output()
        .context("running gcc")?;
    anyhow::ensure!(
        out.status.success(),
        "building mumps_bench: {}",
        String::from_utf8_lossy(&out.stderr).lines().next().unwrap_or("")
    );
    Ok(exe)
}

/// Each peer `reps` times on one model's inputs: MUMPS LDLᵀ of A_ind (SYM = 2) and of A_pd
/// (SYM = 1), CHOLMOD's supernodal LLᵀ of A_pd, MKL PARDISO's LDLᵀ of A_ind (Bunch–Kaufman,
/// pypardiso), all with METIS, 2 threads.
pub(super) fn run_peers(dir: &Path, reps: usize) -> Value {
    let b = dir.join("bench");
    let (ind, pd, rhs) = (b.join("A_ind.csc"), b.join("A_pd.csc"), b.join("rhs24.bin"));
    let s = |p: &Path| p.display().to_string();
    let mumps = mumps_driver(&std::env::temp_dir().join("femor-peers"));
    let runs = |cmd: &str, args: &[String]| -> Value {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        Value::Array((0..reps).map(|_| crate::eigen::peer(cmd, &a)).collect())
    };
    let mut v = json!({});
    match &mumps {
        Ok(exe) => {
            let exe = s(exe);
            v["mumps_indefinite"] = runs(&exe, &[s(&ind), s(&rhs), "metisu".into(), "2".into()]);
            v["mumps_spd"] = runs(&exe, &[s(&pd), s(&rhs), "metisu".into(), "1".into()]);
        }
        Err(e) => v["mumps_error"] = json!(e.to_string()),
    }
    v["cholmod_spd"] = runs("python3", &["../shared/peers/py_peers.py".into(), "cholmod".into(), s(dir), "metis".into()]);
    v["pardiso_indefinite"] = runs("python3", &["../shared/peers/py_peers.py".into(), "pardiso".into(), s(dir)]);
    v
}

/// `femor factor` in its own process on the model of `dir` at shift λ, like a peer: read,
/// analyse, factor, solve the 24 right-hand sides and refine; its JSON (peak RSS and the
/// times of every phase), or the error.
pub(super) fn femor_alone(dir: &Path, lambda: f64) -> Value {
    let run = || -> Result<Value> {
        let mut cmd = crate::femor_command(Layout { ranks: 1, threads: 2 })?;
        cmd.arg("factor").arg(dir.join("model.h5")).arg(format!("--shift={lambda:e}")).args(["--nrhs", "24", "--json"]);
        let out = cmd.output().context("starting femor factor")?;
        anyhow::ensure!(out.status.success(), "femor factor failed: {}", String::from_utf8_lossy(&out.stderr));
        Ok(serde_json::from_slice(&out.stdout)?)
    };
    run().unwrap_or_else(|e| json!({"error": format!("{e:#}")}))
}

/// Median of a peer's runs of `key` (None when every run failed).
pub(super) fn peer_median(runs: &Value, key: &str) -> Option<(f64, f64, f64)> {
    let x: Vec<f64> = runs.as_array()?.iter().filter_map(|r| r[key].as_f64()).collect();
    (!x.is_empty()).then(|| median_spread(&x))
}

/// The lower triangle of A by columns in the original numbering.
pub(crate) fn lower_csc(a: &DistCsr) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let n = a.nrows();
    let mut colptr = vec![0usize];
    let mut rows = Vec::new();
    let mut vals = Vec::new();
    for j in 0..n {
        let mut col: Vec<(usize, f64)> = a.row(j).filter(|&(i, _)| i >= j).collect();
        col.sort_unstable_by_key(|e| e.0);
        for (i, v) in col {
            rows.push(i);
            vals.push(v);
        }
        colptr.push(rows.len());
    }
    (colptr, rows, vals)
}
