//! The transfer-function calculator: G(f) = C(K − (2πf)²M)⁻¹B of the full model (one
//! numeric factorization per frequency, the analysis reused, the p columns of B solved as
//! one block) and of a reduced model (dense), and the relative error ‖G − G̃‖_F / ‖G‖_F
//! per frequency. C = Bᵀ (collocated) unless outputs are given. With more ranks than one
//! factorization needs, the frequency points are spread over groups of ranks. Damped
//! transfer functions are in [`crate::damped`].

use std::time::Instant;

use faer::Mat;
use femor_distmat::{Comm, DistMultiVec, RankGroups, ReduceOp};
use femor_eigen::ShiftedMatrix;
use femor_multifrontal::{Analysis, Factor, FactorError};

use crate::reduced::{reduced_transfer, relative_error};
use crate::session::Session;
use crate::MorError;

/// G (q × p) at each frequency of a list.
#[derive(Clone, Debug)]
pub struct TransferFunction {
    pub frequencies_hz: Vec<f64>,
    /// G, or its real part when damped
    pub g: Vec<Mat<f64>>,
    /// the imaginary part of G (empty: undamped, G real)
    pub g_im: Vec<Mat<f64>>,
    pub time_s: f64,
    /// rank groups that shared the frequency points (1: all ranks factor every point)
    pub groups: usize,
    /// numeric factorizations over all groups (a nudged point counts each try)
    pub factorizations: usize,
}

impl TransferFunction {
    /// ‖G(f)‖_F per frequency.
    pub fn norms(&self) -> Vec<f64> {
        (0..self.g.len()).map(|i| self.norm_at(i)).collect()
    }

    /// ‖G‖_F at point i (real and imaginary parts together).
    fn norm_at(&self, i: usize) -> f64 {
        let re = self.g[i].as_ref().norm_l2();
        let im = self.g_im.get(i).map_or(0.0, |m| m.as_ref().norm_l2());
        re.hypot(im)
    }

    /// Whether G is complex (a damped transfer function).
    pub fn is_complex(&self) -> bool {
        !self.g_im.is_empty()
    }
}

/// `points` frequencies evenly spaced in (0, f_max].
pub fn frequency_grid(f_max_hz: f64, points: usize) -> Vec<f64> {
    (1..=points).map(|i| f_max_hz * i as f64 / points as f64).collect()
}

/// The points of a band: the explicit list (sorted) when given; else `points` frequencies
/// from `f_min` to `f_max` (both included, `points` ≥ 2; one point: `f_max`), evenly
/// spaced or in geometric progression; without `f_min`, the grid (0, f_max] of
/// [`frequency_grid`].
pub fn band_points(
    f_min_hz: Option<f64>,
    f_max_hz: f64,
    points: usize,
    spacing: femor_io::config::Spacing,
    list: &[f64],
) -> Result<Vec<f64>, MorError> {
    femor_io::config::check_band(f_min_hz, Some(f_max_hz), spacing, list).map_err(MorError::Invalid)?;
    if !list.is_empty() {
        let mut l = list.to_vec();
        l.sort_by(f64::total_cmp);
        return Ok(l);
    }
    if points == 0 {
        return Err(MorError::Invalid("the band needs at least one point".into()));
    }
    let log = spacing == femor_io::config::Spacing::Log;
    let Some(f0) = f_min_hz else {
        if log {
            return Err(MorError::Invalid("log spacing needs f_min > 0".into()));
        }
        return Ok(frequency_grid(f_max_hz, points));
    };
    if points == 1 {
        return Ok(vec![f_max_hz]);
    }
    let t = |i: usize| i as f64 / (points - 1) as f64;
    Ok((0..points)
        .map(|i| match (log, i) {
            (_, i) if i == points - 1 => f_max_hz,
            (true, i) => f0 * (f_max_hz / f0).powf(t(i)),
            (false, i) => f0 + (f_max_hz - f0) * t(i),
        })
        .collect())
}

/// How many ranks each full-model factorization gets; the frequency points are spread
/// over the resulting groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RanksPerPoint {
    /// the fewest ranks for which the factorizations running at once on one node fit in
    /// 70 % of its available memory (by the analysis' prediction)
    Auto,
    /// this many ranks (all ranks when it exceeds the communicator)
    Fixed(usize),
}

impl RanksPerPoint {
    /// From the configuration's number: 0 = automatic.
    pub fn from_config(n: usize) -> RanksPerPoint {
        if n == 0 {
            RanksPerPoint::Auto
        } else {
            RanksPerPoint::Fixed(n)
        }
    }
}

/// (ranks of this node, bytes available on the node with the least) over `comm`: host
/// names from the kernel, `MemAvailable` from `/proc/meminfo`. Collective.
fn node_memory(comm: &Comm) -> (usize, u64) {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let host = host.trim().as_bytes().to_vec();
    let hosts = comm.allgatherv(&host);
    let per_node = hosts.iter().filter(|h| **h == host).count();
    let per_node = comm.allreduce(per_node as u64, ReduceOp::Max) as usize;
    let avail = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("MemAvailable:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map(|kib| kib * 1024)
        .unwrap_or(u64::MAX / 4);
    (per_node, comm.allreduce(avail, ReduceOp::Min))
}

/// Ranks per factorization for [`RanksPerPoint::Auto`]: the smallest g with
/// ⌈L/g⌉ · need ≤ 0.7 · available, where L ranks share a node and `need` is the predicted
/// bytes of one factorization (factor, active fronts and the gathered matrix). Collective.
pub fn auto_ranks_per_point(comm: &Comm, need_bytes: u64) -> usize {
    let p = comm.size();
    if p == 1 {
        return 1;
    }
    let (per_node, avail) = node_memory(comm);
    (1..=p).find(|&g| (per_node.div_ceil(g) as f64) * need_bytes as f64 <= 0.7 * avail as f64).unwrap_or(p)
}

/// Factors K − (2πf)²M at f, or a little above it when that lands on an eigenfrequency:
/// nudges of 1e-7, 1e-6, 1e-5, 1e-4 relative (within round-off of ‖A‖ of an eigenvalue is
/// wider than 1e-7 for the low modes of a soft part in a stiff body), then the singularity
/// is the caller's error. The frequency actually used is returned.
pub(crate) fn factor_near(
    f0: f64,
    mut factor: impl FnMut(f64) -> Result<Factor, FactorError>,
) -> Result<(f64, Factor, usize), MorError> {
    let mut f = f0;
    let mut tries = 0;
    loop {
        let s = (2.0 * std::f64::consts::PI * f).powi(2);
        match factor(s) {
            Ok(fac) => return Ok((f, fac, tries + 1)),
            Err(FactorError::Singular { count, .. }) if tries >= 4 => {
                return Err(MorError::AtEigenfrequency {
                    f_hz: f,
                    sigma: s,
                    null_pivots: count,
                    hint: "; leave this frequency out of the transfer-function grid".into(),
                })
            }
            Err(FactorError::Singular { .. }) => {
                f = f0 * (1.0 + 1e-7 * 10f64.powi(tries as i32));
                tries += 1;
            }
            Err(e) => return Err(MorError::Factor(e)),
        }
    }
}

/// The full model's transfer function at `freqs` for inputs `b` and outputs `ct` (Cᵀ,
/// N × q; `None`: C = Bᵀ). A frequency that lands exactly on an eigenfrequency (K − ω²M singular) is moved up by
/// 1e-7 relative and the moved value is what the result lists.
///
/// With more ranks than one factorization needs (`ranks`), the communicator is split into
/// groups that each hold a copy of K, M and B and factor every group-count-th point with
/// their own analysis; the values are the same as with all ranks together. Collective.
pub fn full_transfer(
    session: &mut Session<'_>,
    b: &DistMultiVec,
    ct: Option<&DistMultiVec>,
    freqs: &[f64],
    ranks: RanksPerPoint,
) -> Result<TransferFunction, MorError> {
    let comm = session.comm;
    let t = Instant::now();
    let per_point = match ranks {
        RanksPerPoint::Fixed(g) => g.max(1),
        RanksPerPoint::Auto if comm.size() == 1 => 1,
        RanksPerPoint::Auto => {
            let p = session.analysis()?.prediction().clone();
            let matrix = 2 * 12 * session.problem.k.global_nnz(comm);
            auto_ranks_per_point(comm, p.factor_bytes + p.peak_active_bytes + matrix)
        }
    };
    let groups = (comm.size() / per_point).clamp(1, freqs.len().max(1));
    if groups > 1 {
        return grouped_transfer(session, b, ct, freqs, groups, t);
    }
    let mut g = Vec::with_capacity(freqs.len());
    let mut used = Vec::with_capacity(freqs.len());
    let mut factorizations = 0;
    for &f0 in freqs {
        let (f, factor, tries) = factor_near(f0, |s| session.factor_at(s))?;
        factorizations += tries;
        let x = factor.solve(comm, b)?;
        g.push(DistMultiVec::gram(comm, ct.unwrap_or(b), &x)?);
        used.push(f);
    }
    Ok(TransferFunction { frequencies_hz: used, g, g_im: vec![], time_s: t.elapsed().as_secs_f64(), groups: 1, factorizations })
}

/// [`full_transfer`] over `groups` rank groups: group j takes the points j, j + groups, …
fn grouped_transfer(
    session: &mut Session<'_>,
    b: &DistMultiVec,
    ct: Option<&DistMultiVec>,
    freqs: &[f64],
    groups: usize,
    t: Instant,
) -> Result<TransferFunction, MorError> {
    let comm = session.comm;
    let problem = session.problem;
    let rg = RankGroups::new(comm, groups);
    let sub = rg.sub();
    let k = rg.replicate_csr(comm, &problem.k)?;
    let m = rg.replicate_csr(comm, &problem.m)?;
    let bb = rg.replicate_multivec(comm, b)?;
    let cc = ct.map(|c| rg.replicate_multivec(comm, c)).transpose()?;
    let p = b.ncols();
    let q = ct.map_or(p, |c| c.ncols());
    tracing::info!("transfer function: {} frequency points over {} groups of ranks", freqs.len(), rg.count());
    // per point: index, frequency used, factorizations, G column-major
    let mut results: Vec<f64> = Vec::new();
    let mine: Vec<usize> = (rg.index()..freqs.len()).step_by(rg.count()).collect();
    let local = (|| -> Result<(), MorError> {
        let Some(&first) = mine.first() else { return Ok(()) };
        let mut sh = ShiftedMatrix::new(sub, &k, &m, (2.0 * std::f64::consts::PI * freqs[first]).powi(2))?;
        let analysis = Analysis::new(sub, &sh.a, &session.analysis_opts)?;
        for &i in &mine {
            let (f, factor, tries) = factor_near(freqs[i], |s| {
                sh.set_shift(&k, &m, s).map_err(|e| FactorError::Store(e.to_string()))?;
                Factor::new(sub, &analysis, &sh.a, &session.factor_opts)
            })?;
            let x = factor.solve(sub, &bb)?;
            let g = DistMultiVec::gram(sub, cc.as_ref().unwrap_or(&bb), &x)?;
            results.extend([i as f64, f, tries as f64]);
            results.extend((0..p).flat_map(|c| (0..q).map(move |r| (r, c))).map(|(r, c)| g[(r, c)]));
        }
        Ok(())
    })();
    // one report per group (from its first rank): the values, or what went wrong
    let lead = sub.rank() == 0;
    let (err_f, err_msg): (Vec<f64>, Vec<u8>) = match &local {
        Ok(()) => (vec![], vec![]),
        Err(MorError::AtEigenfrequency { f_hz, sigma, null_pivots, .. }) => (vec![*f_hz, *sigma, *null_pivots as f64], vec![]),
        Err(e) => (vec![], e.to_string().into_bytes()),
    };
    let all_err_f = comm.allgatherv(if lead { &err_f[..] } else { &[] });
    let all_err_msg = comm.allgatherv(if lead { &err_msg[..] } else { &[] });
    let all = comm.allgatherv(if lead { &results[..] } else { &[] });
    if let Some(e) = all_err_f.iter().find(|e| e.len() == 3) {
        return Err(MorError::AtEigenfrequency {
            f_hz: e[0],
            sigma: e[1],
            null_pivots: e[2] as usize,
            hint: "; leave this frequency out of the transfer-function grid".into(),
        });
    }
    if let Some((j, e)) = all_err_msg.iter().enumerate().find(|(_, e)| !e.is_empty()) {
        return Err(MorError::Invalid(format!(
            "transfer function, in the group of ranks led by rank {j}: {}",
            String::from_utf8_lossy(e)
        )));
    }
    let mut used = freqs.to_vec();
    let mut g = vec![Mat::<f64>::zeros(q, p); freqs.len()];
    let mut factorizations = 0;
    for chunk in all.iter().flat_map(|r| r.chunks_exact(3 + q * p)) {
        let i = chunk[0] as usize;
        used[i] = chunk[1];
        factorizations += chunk[2] as usize;
        g[i] = Mat::from_fn(q, p, |r, c| chunk[3 + c * q + r]);
    }
    session.timings.factorizations += factorizations;
    Ok(TransferFunction {
        frequencies_hz: used,
        g,
        g_im: vec![],
        time_s: t.elapsed().as_secs_f64(),
        groups: rg.count(),
        factorizations,
    })
}

/// The reduced model's transfer function G̃ = Cr(Kr − ω²Mr)⁻¹Br at the same frequencies.
pub fn reduced_transfer_function(kr: &Mat<f64>, mr: &Mat<f64>, br: &Mat<f64>, cr: &Mat<f64>, freqs: &[f64]) -> TransferFunction {
    let t = Instant::now();
    let g = freqs
        .iter()
        .map(|&f| reduced_transfer(kr.as_ref(), mr.as_ref(), br.as_ref(), cr.as_ref(), (2.0 * std::f64::consts::PI * f).powi(2)))
        .collect();
    TransferFunction {
        frequencies_hz: freqs.to_vec(),
        g,
        g_im: vec![],
        time_s: t.elapsed().as_secs_f64(),
        groups: 1,
        factorizations: 0,
    }
}

/// Relative error per frequency, and its summary over the band.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ErrorCurve {
    pub relative_error: Vec<f64>,
    /// median over all points
    pub median: f64,
    /// maximum over the points farther than `resonance_band` (relative) from every known
    /// eigenfrequency of the full model
    pub max_off_resonance: f64,
    /// maximum over all points
    pub max: f64,
    /// points within the resonance band (left out of `max_off_resonance`)
    pub near_resonance_points: usize,
}

/// ‖G − G̃‖_F / ‖G‖_F at point i, over real and imaginary parts.
fn point_error(full: &TransferFunction, reduced: &TransferFunction, i: usize) -> f64 {
    if !full.is_complex() && !reduced.is_complex() {
        return relative_error(full.g[i].as_ref(), reduced.g[i].as_ref());
    }
    let zero = Mat::<f64>::zeros(full.g[i].nrows(), full.g[i].ncols());
    let im = |t: &TransferFunction| if t.is_complex() { t.g_im[i].clone() } else { zero.clone() };
    let (d_re, d_im) = (&full.g[i] - &reduced.g[i], im(full) - im(reduced));
    let d = d_re.as_ref().norm_l2().hypot(d_im.as_ref().norm_l2());
    let n = full.norm_at(i);
    if n > 0.0 {
        d / n
    } else {
        d
    }
}

/// Compares full and reduced transfer functions; `full_eigenfrequencies_hz` marks the
/// resonances (points within 0.5 % of one are counted apart).
pub fn error_curve(full: &TransferFunction, reduced: &TransferFunction, full_eigenfrequencies_hz: &[f64]) -> ErrorCurve {
    let e: Vec<f64> = (0..full.g.len()).map(|i| point_error(full, reduced, i)).collect();
    let near: Vec<bool> = full
        .frequencies_hz
        .iter()
        .map(|&f| full_eigenfrequencies_hz.iter().any(|&fe| fe > 0.0 && (f - fe).abs() <= 0.005 * fe))
        .collect();
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let median = if sorted.is_empty() { 0.0 } else { sorted[sorted.len() / 2] };
    let max_off = e.iter().zip(&near).filter(|(_, &n)| !n).map(|(x, _)| *x).fold(0.0, f64::max);
    ErrorCurve {
        max: e.iter().cloned().fold(0.0, f64::max),
        relative_error: e,
        median,
        max_off_resonance: max_off,
        near_resonance_points: near.iter().filter(|&&n| n).count(),
    }
}
