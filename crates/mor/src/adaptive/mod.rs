//! Reduction to a requested accuracy: the user names the relative transfer-function error
//! ε and the band [f₁, f₂]; the basis grows greedily by multi-point moment matching until
//! the error is certified below ε, or a size cap is reached.
//!
//! The steps:
//! 1. **Check points.** The full model is solved at M points spread over the band,
//!    X_c = (K − ω_c²M)⁻¹B (one factorization each, one alive at a time). G(f_c) is kept: it
//!    gives the true error of every later reduced model there, at no further cost.
//! 2. **Static part.** On a clamped body, moments at 0 Hz (K⁻¹B first), so G(0) is matched
//!    exactly. On a free body (K singular), the rigid-body modes (exact ones from the node
//!    coordinates where there are six) and the static correction of the inertia-relieved
//!    loads ([`crate::modal::static_correction`]): the rigid term and the elastic static
//!    response are then matched exactly.
//! 3. **Estimate.** The reference model W = V ⊕ X_c (the check solutions, kept M-orthogonal
//!    to V: [`enrich`]) is a larger model that interpolates G at every check point. The
//!    estimate of V's error at a candidate f is ‖G̃_W − G̃_V‖_F / ‖G̃_W‖_F ([`estimate`]):
//!    at the check points it is the true error, and between them it follows V's distance
//!    from a better model. Both models are dense, so the 400 candidates cost dense work
//!    only (an LU solve each: the pole–residue form would lose the low frequencies to
//!    the stiffest direction's ε‖Kr‖).
//! 4. **Greedy step.** The next place is the candidate (or check point) of largest error
//!    off resonance.
//!    If it lies in the cell of the current expansion point (nearer to it than to any other),
//!    that point's factorization is kept and one more block moment is added, provided the
//!    last moment at least halved the cell's largest error and the point has fewer than
//!    [`MAX_MOMENTS`]; otherwise a new expansion point is factored there. New blocks are
//!    M-orthogonalized against V with deflation, which keeps V M-orthonormal.
//! 5. **Stop.** Certified when every check point off resonance has true error ≤ ε and the
//!    estimate at every candidate off resonance is ≤ [`ESTIMATE_MARGIN`]·ε (a margin for
//!    what W itself misses); else at the size cap, or when no new direction is left.
//!
//! Points within 0.5 % of an eigenfrequency of W (which approximate the full model's) are
//! counted apart, as the reduce suite does, and reported in the certificate.

pub mod enrich;
pub mod estimate;

use std::time::Instant;

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec};
use femor_eigen::{EigenError, InnerProduct, Orthogonalizer};
use femor_io::certificate::Certificate;
use femor_io::model::FeModel;
use femor_multifrontal::{Factor, FactorError};

use crate::modal::{static_correction, RIGID_FRACTION};
use crate::reduced::hz;
use crate::session::Session;
use crate::tfc::factor_near;
use crate::MorError;
use enrich::Enrichment;
use estimate::{check_grid, linear_grid, near_resonance, nearest, omega2, rel, DenseModel};

/// The estimate must be this far below ε for a certificate.
pub const ESTIMATE_MARGIN: f64 = 0.5;
/// Block moments per expansion point at most.
pub const MAX_MOMENTS: usize = 6;
/// The static solve of a free body factors K − σM at σ = −(this × f₂ · 2π)².
const STATIC_SHIFT_FRACTION: f64 = 0.01;
/// Check points and candidates when not configured.
pub const DEFAULT_CHECK_POINTS: usize = 6;
pub const DEFAULT_CANDIDATES: usize = 400;

/// What an adaptive reduction is asked for.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdaptiveOptions {
    pub target_error: f64,
    pub band_hz: [f64; 2],
    pub max_size: usize,
    pub check_points: usize,
    pub candidates: usize,
}

impl AdaptiveOptions {
    /// The default size cap for p inputs on N DOF: 40 columns per input (at least 200),
    /// at most N/2.
    pub fn default_max_size(p: usize, n: usize) -> usize {
        (40 * p).max(200).min(n / 2)
    }
}

/// The basis and its certificate.
pub struct AdaptiveBasis {
    pub v: DistMultiVec,
    pub certificate: Certificate,
    /// columns solved with a factorization
    pub n_solves: usize,
}

/// V with Kr = VᵀKV, Br = VᵀB, Cr = CV, grown block by block, and the reference model's
/// enrichment kept M-orthogonal to it.
struct Growing<'a> {
    comm: &'a Comm,
    k: &'a DistCsr,
    m: &'a DistCsr,
    b: &'a DistMultiVec,
    ct: Option<&'a DistMultiVec>,
    v: DistMultiVec,
    kr: Mat<f64>,
    br: Mat<f64>,
    cr: Mat<f64>,
    enrich: Option<Enrichment>,
    /// the first `rigid` columns of V are rigid-body modes
    rigid: usize,
}

impl Growing<'_> {
    /// The part of X M-orthogonal to V, M-orthonormalized, without the directions below
    /// `tol` of X's largest column (their part of the solution V already holds to that
    /// accuracy): the singular directions of the projected block are kept or dropped, so
    /// the choice does not depend on how B's columns are ordered or scaled. Collective.
    fn new_directions(&self, x: DistMultiVec, tol: f64) -> Result<DistMultiVec, MorError> {
        let comm = self.comm;
        let mut x = x;
        let mut orth = Orthogonalizer::new(InnerProduct::Matrix(self.m));
        // the size that counts is the elastic part's: near 0 Hz a free body's solution is
        // nearly all rigid motion
        let r = self.rigid.min(self.v.ncols());
        orth.project_out(comm, &self.v.columns(0, r), &mut x)?;
        let (_, before) = orth.project_out(comm, &self.v.columns(r, self.v.ncols()), &mut x)?;
        let top = before.iter().cloned().fold(0.0, f64::max);
        if top == 0.0 {
            return Ok(x.columns(0, 0));
        }
        let gram = orth.gram(comm, &x, &x)?;
        let k = gram.nrows();
        let sym = Mat::from_fn(k, k, |i, j| 0.5 * (gram[(i, j)] + gram[(j, i)]));
        let evd = sym.self_adjoint_eigen(faer::Side::Lower).map_err(|e| MorError::Invalid(format!("adaptive: {e:?}")))?;
        let keep: Vec<usize> = (0..k).filter(|&i| evd.S().column_vector()[i] > (tol * top).powi(2)).collect();
        let u = Mat::from_fn(k, keep.len(), |i, c| evd.U()[(i, keep[c])]);
        // the kept directions may be 1e-10 of the block: projected once more, so that
        // they are M-orthogonal to V to their own size, not to the block's
        let mut xk = x.mul_small(u.as_ref())?;
        let (_, kept) = orth.project_out(comm, &self.v, &mut xk)?;
        Ok(orth.orthonormalize(comm, &xk, Some(&kept))?.q)
    }

    /// Appends ΔV (M-orthonormal, M-orthogonal to V). Collective.
    fn append(&mut self, dv: &DistMultiVec) -> Result<(), MorError> {
        let comm = self.comm;
        let mut kdv = DistMultiVec::zeros(comm, dv.map().clone(), dv.ncols());
        self.k.spmm(comm, dv, &mut kdv)?;
        let mut mdv = DistMultiVec::zeros(comm, dv.map().clone(), dv.ncols());
        self.m.spmm(comm, dv, &mut mdv)?;
        let (n0, d) = (self.v.ncols(), dv.ncols());
        let top = DistMultiVec::gram(comm, &self.v, &kdv)?;
        let corner = DistMultiVec::gram(comm, dv, &kdv)?;
        let old = std::mem::replace(&mut self.kr, Mat::zeros(0, 0));
        self.kr = Mat::from_fn(n0 + d, n0 + d, |i, j| match (i < n0, j < n0) {
            (true, true) => old[(i, j)],
            (true, false) => top[(i, j - n0)],
            (false, true) => top[(j, i - n0)],
            (false, false) => 0.5 * (corner[(i - n0, j - n0)] + corner[(j - n0, i - n0)]),
        });
        let bnew = DistMultiVec::gram(comm, dv, self.b)?;
        let p = self.b.ncols();
        let oldb = std::mem::replace(&mut self.br, Mat::zeros(0, 0));
        self.br = Mat::from_fn(n0 + d, p, |i, j| if i < n0 { oldb[(i, j)] } else { bnew[(i - n0, j)] });
        let cnew = DistMultiVec::gram(comm, self.ct.unwrap_or(self.b), dv)?;
        let oldc = std::mem::replace(&mut self.cr, Mat::zeros(0, 0));
        self.cr = Mat::from_fn(cnew.nrows(), n0 + d, |i, j| if j < n0 { oldc[(i, j)] } else { cnew[(i, j - n0)] });
        if let Some(e) = &mut self.enrich {
            e.project(comm, dv, &mdv, &kdv)?;
            e.reanchor(comm, self.k, self.m)?;
        }
        self.v.append(dv)?;
        Ok(())
    }
}

/// An expansion point whose factorization is alive.
struct Point {
    index: usize,
    factor: Factor,
    /// the last block added here (the next moment is (K − σM)⁻¹M times it)
    last: Option<DistMultiVec>,
    /// the largest error in this point's cell before its last moment
    cell_before: f64,
    exhausted: bool,
}

/// The relative size below which a new direction is not kept: the TF error of a missing
/// direction of relative size δ is of order δ² for collocated outputs (C = Bᵀ, the
/// symmetric Galerkin error is quadratic) and δ otherwise; a tenth of what ε allows.
fn direction_tol(eps: f64, collocated: bool) -> f64 {
    let d = if collocated { 0.1 * eps.sqrt() } else { 0.1 * eps };
    d.max(MIN_TOL)
}

/// The smallest relative size of a kept direction (the default deflation of a basis).
const MIN_TOL: f64 = 1e-10;

/// The rigid-body modes of a free body whose K has `count` null pivots: the exact ones
/// from the node coordinates when they are in K's null space (a null-pivot count can miss
/// one of a cluster), else the computed lowest modes at 0 Hz. Collective.
fn rigid_modes(session: &mut Session<'_>, model: Option<&FeModel>, count: usize) -> Result<DistMultiVec, MorError> {
    let (comm, problem) = (session.comm, session.problem);
    if let Some(model) = model.filter(|m| m.nodes.is_some() && problem.fixed.is_none()) {
        let r = problem.rigid_body_modes(comm, model)?;
        let mut kr = DistMultiVec::zeros(comm, r.map().clone(), r.ncols());
        problem.k.spmm(comm, &r, &mut kr)?;
        let knorm = problem.k.norm_one(comm);
        let (rn, kn) = (r.column_norms(comm), kr.column_norms(comm));
        let null: Vec<usize> = (0..r.ncols()).filter(|&j| kn[j] <= 1e-8 * knorm * rn[j]).collect();
        if null.len() >= count {
            return Ok(r.select_columns(&null));
        }
    }
    // one more than the count, then those at 0 Hz: a cut cluster would be an arbitrary pick
    let scale = problem.k.norm_one(comm) / problem.m.norm_one(comm).max(f64::MIN_POSITIVE);
    let modes = session.lowest_modes(count + 1)?;
    let zero = modes.solution.eigenvalues.iter().filter(|&&l| l.abs() < RIGID_FRACTION * scale).count();
    Ok(modes.solution.vectors.columns(0, zero.max(count)))
}

/// The factorization at a frequency (nudged off an exact eigenfrequency).
fn factor_point(session: &mut Session<'_>, f: f64) -> Result<(f64, Factor), MorError> {
    let (f, factor, _) = factor_near(f, |s| session.factor_at(s))?;
    Ok((f, factor))
}

/// Builds the adaptive basis for inputs `b` and outputs `ct` (Cᵀ; `None`: C = Bᵀ).
/// Collective.
pub fn adaptive_basis(
    session: &mut Session<'_>,
    model: Option<&FeModel>,
    b: &DistMultiVec,
    ct: Option<&DistMultiVec>,
    opts: &AdaptiveOptions,
) -> Result<AdaptiveBasis, MorError> {
    let t0 = Instant::now();
    let comm = session.comm;
    let problem = session.problem;
    let p = b.ncols();
    if p == 0 {
        return Err(MorError::Invalid("adaptive: the input set is empty".into()));
    }
    if opts.max_size < p {
        return Err(MorError::Invalid(format!("adaptive: max_size = {} is below the {p} inputs", opts.max_size)));
    }
    let factorizations0 = session.timings.factorizations;
    let mut tol = direction_tol(opts.target_error, ct.is_none());
    let mut n_solves = 0;
    let [f1, f2] = opts.band_hz;
    let map = problem.k.row_map().clone();
    let empty = || DistMultiVec::zeros(comm, map.clone(), 0);
    let mut g = Growing {
        comm,
        k: &problem.k,
        m: &problem.m,
        b,
        ct,
        v: empty(),
        kr: Mat::zeros(0, 0),
        br: Mat::zeros(0, p),
        cr: Mat::zeros(ct.map_or(p, |c| c.ncols()), 0),
        enrich: None,
        rigid: 0,
    };
    // 1. check points: G there, and the solutions for the reference model
    let mut checks: Vec<(f64, Mat<f64>)> = Vec::new();
    let mut xc = empty();
    for f in check_grid(f1, f2, opts.check_points) {
        let (f, factor) = factor_point(session, f)?;
        let x = factor.solve(comm, b)?;
        n_solves += p;
        checks.push((f, DistMultiVec::gram(comm, ct.unwrap_or(b), &x)?));
        xc.append(&x)?;
    }
    tracing::debug!("adaptive: {} check points in {:.3} s", checks.len(), t0.elapsed().as_secs_f64());
    g.enrich = Some(Enrichment::new(comm, &problem.k, &problem.m, xc, &g.v, &empty(), &empty())?);
    // 2. the static part
    let mut points: Vec<f64> = vec![0.0];
    let mut moments: Vec<u64> = vec![0];
    let mut columns: Vec<u64> = vec![0];
    let mut current: Option<Point> = None;
    let basis_parts;
    let free = match session.factor_at(0.0) {
        Ok(factor) => {
            let x = factor.solve(comm, b)?;
            n_solves += p;
            let dv = g.new_directions(x, tol)?;
            g.append(&dv)?;
            (moments[0], columns[0]) = (1, dv.ncols() as u64);
            current = Some(Point { index: 0, factor, last: Some(dv), cell_before: f64::INFINITY, exhausted: false });
            basis_parts = "moments at 0 Hz (K⁻¹B first: the static response)".to_string();
            false
        }
        Err(FactorError::Singular { count, .. }) => {
            let rigid = rigid_modes(session, model, count)?;
            let dv = g.new_directions(rigid, 1e-10)?;
            let r = dv.ncols();
            g.append(&dv)?;
            g.rigid = r;
            // the static solve at a shift far below the band's eigenvalues (the base shift
            // sits near the top of the spectrum's scale, where the steps contract slowly
            // with only the rigid-body modes projected out)
            let sigma = -omega2(STATIC_SHIFT_FRACTION * f2.max(f64::MIN_POSITIVE));
            let factor = session.factor_at(sigma).map_err(|e| MorError::Eigen(EigenError::factor(sigma, e)))?;
            let (sc, _) = static_correction(comm, problem, (sigma, &factor), &g.v, r, b)?;
            drop(factor);
            n_solves += p;
            g.append(&sc)?;
            columns[0] = (r + sc.ncols()) as u64;
            basis_parts =
                format!("{r} rigid-body modes and {} static correction columns (inertia relief), then moments", sc.ncols());
            true
        }
        Err(e) => return Err(MorError::Eigen(EigenError::factor(0.0, e))),
    };
    tracing::debug!("adaptive: static part ({} columns) done at {:.3} s", g.v.ncols(), t0.elapsed().as_secs_f64());
    // G is infinite at 0 Hz on a free body: that candidate is left out
    let candidates: Vec<f64> = linear_grid(f1, f2, opts.candidates).into_iter().filter(|&f| !(free && f == 0.0)).collect();
    let scale = problem.k.norm_one(comm) / problem.m.norm_one(comm).max(f64::MIN_POSITIVE);
    let rigid_hz = hz(RIGID_FRACTION * scale);
    let eps = opts.target_error;
    let mut history = (vec![], vec![], vec![]);
    // candidates where the full solution showed the estimate wrong (their truth is a check point)
    let mut verified: Vec<f64> = vec![];
    let (status, est, check_err, near_check) = loop {
        // 3. the estimate on the candidates and the true error at the check points
        let t_eval = Instant::now();
        let small = DenseModel::new(g.kr.as_ref(), g.br.as_ref(), g.cr.as_ref())?;
        let r = g.enrich.as_ref().unwrap().reference(comm, &g.v, (&g.kr, &g.br, &g.cr), b, ct)?;
        let t_ref = t_eval.elapsed().as_secs_f64();
        let large = DenseModel::new(r.kr.as_ref(), r.br.as_ref(), r.cr.as_ref())?;
        let resonances = large.frequencies_above(rigid_hz)?;
        let est = estimate::estimate(&small, &large, &candidates);
        let check_err: Vec<f64> = checks.iter().map(|(f, gc)| rel(gc, &small.at(omega2(*f)))).collect();
        let near_check: Vec<bool> = checks.iter().map(|(f, _)| near_resonance(*f, &resonances)).collect();
        tracing::debug!("adaptive: reference model {t_ref:.3} s, estimate {:.3} s", t_eval.elapsed().as_secs_f64() - t_ref);
        let off_max = |v: &[f64], f: &dyn Fn(usize) -> f64| {
            (0..v.len()).filter(|&i| !near_resonance(f(i), &resonances)).map(|i| v[i]).fold(0.0, f64::max)
        };
        let est: Vec<f64> = est.into_iter().zip(&candidates).map(|(e, f)| if verified.contains(f) { 0.0 } else { e }).collect();
        let max_est = off_max(&est, &|i| candidates[i]);
        let max_check = off_max(&check_err, &|i| checks[i].0);
        if let Some((i, e)) = est.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) {
            tracing::debug!(
                "adaptive: largest estimate {e:.3e} at {} Hz; reference model of {} columns",
                candidates[i],
                r.kr.nrows()
            );
        }
        history.0.push(g.v.ncols() as u64);
        history.1.push(max_est);
        history.2.push(max_check);
        tracing::info!("adaptive: n = {}, estimate {max_est:.3e}, check points {max_check:.3e} (target {eps:.1e})", g.v.ncols());
        // a reference model with nothing V lacks says nothing between the check points:
        // a further check point where they are farthest apart
        let blind = r.kr.nrows() == g.v.ncols();
        if blind && max_check <= eps && checks.len() < 2 * opts.check_points {
            let known: Vec<f64> = checks.iter().map(|c| c.0).chain(points.iter().copied()).collect();
            let gap = |f: f64| known.iter().map(|&k| (k - f).abs()).fold(f64::INFINITY, f64::min);
            let f = candidates.iter().copied().max_by(|a, b| gap(*a).total_cmp(&gap(*b))).unwrap();
            drop(current.take());
            let (f, factor) = factor_point(session, f)?;
            let x = factor.solve(comm, b)?;
            n_solves += p;
            checks.push((f, DistMultiVec::gram(comm, ct.unwrap_or(b), &x)?));
            g.enrich.as_mut().unwrap().add(comm, &problem.k, &problem.m, x, &g.v)?;
            continue;
        }
        if max_check <= eps && max_est <= ESTIMATE_MARGIN * eps {
            break ("certified", est, check_err, near_check);
        }
        if g.v.ncols() + p > opts.max_size {
            break ("size-cap", est, check_err, near_check);
        }
        // 4. the next place: the largest error on the candidates and at the check points
        let places: Vec<(f64, f64)> = candidates
            .iter()
            .copied()
            .zip(est.iter().copied())
            .chain(checks.iter().map(|c| c.0).zip(check_err.iter().copied()))
            .filter(|(f, _)| !verified.contains(f) && !near_resonance(*f, &resonances))
            .collect();
        let Some(&(f_star, worst)) = places.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            break ("exhausted", est, check_err, near_check);
        };
        let cell_max = |j: usize| places.iter().filter(|(f, _)| nearest(&points, *f) == Some(j)).map(|x| x.1).fold(0.0, f64::max);
        let more = current.as_ref().is_some_and(|c| {
            !c.exhausted
                && (moments[c.index] as usize) < MAX_MOMENTS
                && nearest(&points, f_star) == Some(c.index)
                && 2.0 * cell_max(c.index) <= c.cell_before
        });
        let x = if more {
            let c = current.as_mut().unwrap();
            c.cell_before = cell_max(c.index);
            let mut mx = DistMultiVec::zeros(comm, map.clone(), c.last.as_ref().unwrap().ncols());
            problem.m.spmm(comm, c.last.as_ref().unwrap(), &mut mx)?;
            c.factor.solve(comm, &mx)?
        } else {
            drop(current.take()); // one factorization alive at a time
            let (f, factor) = factor_point(session, f_star)?;
            points.push(f);
            moments.push(0);
            columns.push(0);
            let x = factor.solve(comm, b)?;
            current = Some(Point { index: points.len() - 1, factor, last: None, cell_before: worst, exhausted: false });
            x
        };
        n_solves += x.ncols();
        let c = current.as_mut().unwrap();
        let mut dv = g.new_directions(x.clone(), tol)?;
        // at a new point, nothing above tol means the error there is larger than the
        // dropped directions' size suggested (near a resonance the error is amplified):
        // smaller directions are kept from now on
        while dv.ncols() == 0 && moments[c.index] == 0 && tol > MIN_TOL {
            tol = (0.01 * tol).max(MIN_TOL);
            dv = g.new_directions(x.clone(), tol)?;
        }
        if dv.ncols() == 0 {
            c.exhausted = true;
            if moments[c.index] == 0 {
                // the solution at the worst place is already in V: the estimate was W's own
                // error there. The truth is kept as a check point and the candidate is
                // left out from now on; a run that keeps finding such places stops.
                let f = points.pop().unwrap();
                moments.pop();
                columns.pop();
                current = None;
                checks.push((f, DistMultiVec::gram(comm, ct.unwrap_or(b), &x)?));
                verified.push(f_star);
                if verified.len() > 2 * opts.check_points {
                    break ("exhausted", est, check_err, near_check);
                }
            }
            continue;
        }
        moments[c.index] += 1;
        columns[c.index] += dv.ncols() as u64;
        g.append(&dv)?;
        c.last = Some(dv);
    };
    drop(current);
    let n = g.v.ncols();
    let worst_check = check_err.iter().cloned().fold(0.0, f64::max);
    let message = match status {
        "certified" => format!(
            "certified: n = {n}, true error ≤ {:.2e} at the {} check points off resonance and estimate ≤ {:.2e} at {} candidates, target {eps:.1e}",
            history.2.last().unwrap(),
            checks.len(),
            history.1.last().unwrap(),
            candidates.len()
        ),
        "size-cap" => format!(
            "target {eps:.1e} NOT met: the size cap {} was reached with estimate {:.2e} and true error up to {worst_check:.2e} at the check points",
            opts.max_size,
            history.1.last().unwrap()
        ),
        _ => format!(
            "target {eps:.1e} NOT met: no new direction at the point of largest estimate (n = {n}, estimate {:.2e}, true error up to {worst_check:.2e} at the check points)",
            history.1.last().unwrap()
        ),
    };
    // moments at 0 Hz of a free body are its static part, counted as one block
    if free {
        moments[0] = 1;
    }
    let certificate = Certificate {
        target_error: eps,
        band_hz: opts.band_hz,
        status: status.into(),
        message,
        basis_parts: format!("{basis_parts} at {} point(s) in the band", points.len() - 1),
        factorizations: (session.timings.factorizations - factorizations0) as u64,
        time_s: t0.elapsed().as_secs_f64(),
        check_hz: checks.iter().map(|c| c.0).collect(),
        check_error: check_err,
        check_near_resonance: near_check,
        candidate_hz: candidates,
        estimate: est,
        expansion_hz: points,
        moments,
        columns,
        history_size: history.0,
        history_estimate: history.1,
        history_check_error: history.2,
    };
    Ok(AdaptiveBasis { v: g.v, certificate, n_solves })
}
