//! Block Krylov–Schur (Zhou & Saad 2008) for the eigenvalues nearest σ of K φ = λ M φ.
//!
//! The loop over the layers: the spectral transformation ([`ShiftInvert`]) expands the
//! basis block by block, the [`Orthogonalizer`] keeps it M-orthonormal, the projected
//! problem ([`ritz_pairs`]) gives Ritz pairs. Convergence is tested after every block
//! (so the basis grows only as far as needed and a large enough basis never restarts);
//! when the basis is full, a Krylov–Schur restart keeps the wanted Ritz vectors and locks
//! the converged ones (their coupling to the residual block is set to zero and they stay
//! in the basis for orthogonalization only). Every reported pair is purified
//! (x ← x + θ⁻¹ V₊ b — one step of S applied for free, which removes components in the
//! null space of a singular M) and accepted only on its *true* residual.

use std::time::Instant;

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec};

use crate::basis::{random_block, InnerProduct, Orthogonalizer};
use crate::check::{rayleigh_and_residuals, rayleigh_ritz, true_residuals};
use crate::projected::{residual_estimates, ritz_pairs};
use crate::st::{Operator, ShiftInvert};
use crate::EigenError;

/// Parameters of block Krylov–Schur.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KrylovSchurOptions {
    /// number of wanted eigenpairs n_EV
    pub nev: usize,
    /// block size n_BS
    pub block_size: usize,
    /// basis size n_K = n_BS · n_B; `None`: 3·n_EV rounded up to whole blocks (as Anasazi)
    pub basis_size: Option<usize>,
    /// tolerance τ on the true relative residual
    pub tol: f64,
    pub max_restarts: usize,
    /// seed of the start block
    pub seed: u64,
}

impl Default for KrylovSchurOptions {
    fn default() -> Self {
        KrylovSchurOptions { nev: 10, block_size: 1, basis_size: None, tol: 1e-8, max_restarts: 100, seed: 1 }
    }
}

impl KrylovSchurOptions {
    /// Checks the options against a problem of n DOF (`n_deflated` known vectors) before
    /// any work: n_BS ≥ 1, 1 ≤ n_EV ≤ n, τ in (0, 1), a basis that holds n_EV plus a block.
    /// (A user request is held to more: [`KrylovSchurOptions::validate_request`].)
    pub fn validate(&self, n: usize, n_deflated: usize) -> Result<(), EigenError> {
        let (b, nev) = (self.block_size, self.nev);
        if b == 0 {
            return Err(EigenError::Invalid("the block size must be at least 1".into()));
        }
        if nev == 0 {
            return Err(EigenError::Invalid("at least one eigenpair must be asked for (n_EV = 0)".into()));
        }
        if !(self.tol > 0.0 && self.tol < 1.0) {
            return Err(EigenError::Invalid(format!("the tolerance must lie in (0, 1), got {}", self.tol)));
        }
        if nev > n {
            return Err(EigenError::Invalid(format!("{nev} eigenpairs asked for, the problem has {n} DOF")));
        }
        let nk = self.effective_basis_size(n, n_deflated);
        if nk < nev + b && nev < n {
            return Err(EigenError::Invalid(format!("the basis size {nk} must be at least n_EV + n_BS = {} (n = {n})", nev + b)));
        }
        Ok(())
    }

    /// [`KrylovSchurOptions::validate`] plus what a user's request must meet: n_EV < n
    /// (all eigenpairs are a dense problem) and n_BS ≤ n_EV.
    pub fn validate_request(&self, n: usize) -> Result<(), EigenError> {
        self.validate(n, 0)?;
        if self.nev >= n {
            return Err(EigenError::Invalid(format!(
                "{} eigenpairs asked for, the problem has {n} DOF: n_EV must be below n (all of them are a dense eigenproblem)",
                self.nev
            )));
        }
        if self.block_size > self.nev {
            return Err(EigenError::Invalid(format!(
                "the block size {} exceeds n_EV = {}: give a block size of at most n_EV",
                self.block_size, self.nev
            )));
        }
        Ok(())
    }

    /// The basis size used: given, or 3·n_EV (at least n_EV + 2 blocks), whole blocks.
    pub fn effective_basis_size(&self, n: usize, n_deflated: usize) -> usize {
        let b = self.block_size.max(1);
        let want = self.basis_size.unwrap_or((3 * self.nev).max(self.nev + 2 * b).max(2 * b));
        let nk = want.div_ceil(b) * b;
        nk.min((n.saturating_sub(n_deflated + b)) / b * b + n_deflated)
    }
}

/// Factor bytes (per rank) from which [`auto_block_size`] blocks the solves.
pub const BLOCKED_SOLVES_FROM_BYTES: u64 = 512 << 20;
/// The block size [`auto_block_size`] chooses for a large factor.
pub const AUTO_BLOCK_SIZE: usize = 8;

/// The block size n_BS for a factor of `factor_bytes` on each rank: a solve streams the
/// whole factor from memory, so once the factor is far larger than the caches a block of
/// n_BS vectors costs little more than one vector and n_BS = [`AUTO_BLOCK_SIZE`] (at most
/// n_EV) pays for the larger basis it builds; below [`BLOCKED_SOLVES_FROM_BYTES`] a
/// single-vector solve is cheap and n_BS = 1 needs the fewest solves and products.
/// From the block-size study in docs/eigen.md.
pub fn auto_block_size(factor_bytes: u64, nev: usize) -> usize {
    if factor_bytes >= BLOCKED_SOLVES_FROM_BYTES {
        AUTO_BLOCK_SIZE.min(nev).max(1)
    } else {
        1
    }
}

/// Figures of one eigensolver run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct EigenStats {
    /// columns solved with the factorization, n_sol
    pub n_solves: usize,
    /// Krylov–Schur restarts n_r
    pub n_restarts: usize,
    pub basis_size: usize,
    pub block_size: usize,
    /// number of blocks n_B = n_K / n_BS
    pub num_blocks: usize,
    /// block columns replaced by random vectors after deflation
    pub deflated_columns: usize,
    pub time_solve_s: f64,
    pub time_orthogonalization_s: f64,
    pub time_dense_s: f64,
    pub time_residual_s: f64,
    pub time_total_s: f64,
}

impl EigenStats {
    /// Adds the work of an earlier run (solves, restarts, times) to this one's figures.
    pub fn absorb(&mut self, earlier: &EigenStats) {
        self.n_solves += earlier.n_solves;
        self.n_restarts += earlier.n_restarts;
        self.deflated_columns += earlier.deflated_columns;
        self.time_solve_s += earlier.time_solve_s;
        self.time_orthogonalization_s += earlier.time_orthogonalization_s;
        self.time_dense_s += earlier.time_dense_s;
        self.time_residual_s += earlier.time_residual_s;
        self.time_total_s += earlier.time_total_s;
    }
}

/// The computed eigenpairs, by increasing eigenvalue.
pub struct EigenSolution {
    /// λ (rad²/s² for FE models), Rayleigh quotients of the purified vectors
    pub eigenvalues: Vec<f64>,
    /// M-normalized eigenvectors
    pub vectors: DistMultiVec,
    /// true relative residuals
    pub residuals: Vec<f64>,
    /// the nearest Ritz value not returned (an estimate of the next eigenvalue)
    pub next_estimate: Option<f64>,
    /// estimates of wanted eigenvalues that did not reach τ (the solver stalled on them:
    /// far from σ the solves' accuracy bounds the attainable residual); empty when all
    /// n_EV pairs were found
    pub unconverged: Vec<f64>,
    pub stats: EigenStats,
}

/// Eigenvalues nearest σ of (K, M) with S = (K − σM)⁻¹M. `deflate`: M-orthonormal vectors
/// already known to be eigenvectors (e.g. exact rigid-body modes) with their eigenvalues;
/// they are locked from the start and count towards n_EV. Collective.
pub fn krylov_schur(
    comm: &Comm,
    op: &mut ShiftInvert<'_>,
    k: &DistCsr,
    m: &DistCsr,
    opts: &KrylovSchurOptions,
    deflate: Option<(&DistMultiVec, &[f64])>,
) -> Result<EigenSolution, EigenError> {
    let t_total = Instant::now();
    let n = k.nrows();
    let b = opts.block_size;
    let nev = opts.nev;
    let ndefl = deflate.map(|d| d.0.ncols()).unwrap_or(0);
    opts.validate(n, ndefl)?;
    let nk = opts.effective_basis_size(n, ndefl);
    let sigma = op.sigma();
    let k_norm1 = k.norm_one(comm);
    let mut orth = Orthogonalizer::new(InnerProduct::Matrix(m));
    let mut stats = EigenStats { basis_size: nk, block_size: b, num_blocks: nk / b, ..Default::default() };
    let map = k.row_map().clone();

    // locked output: purified vectors and their θ
    let mut out_x = DistMultiVec::zeros(comm, map.clone(), 0);
    let mut out_theta: Vec<f64> = Vec::new();
    // the basis V and its image M·V, kept beside it (updated with every change of V, so
    // that the orthogonalization and the solves need M only for each new block)
    let mut v = DistMultiVec::zeros(comm, map.clone(), 0);
    let mut mv = DistMultiVec::zeros(comm, map.clone(), 0);
    if let Some((d, lam)) = deflate {
        v.append(d)?;
        mv.append(&orth.apply_b(comm, d)?)?;
        out_x.append(d)?;
        out_theta.extend(lam.iter().map(|&l| 1.0 / (l - sigma)));
    }
    let mut nlock = ndefl;
    let mut seed = opts.seed;

    // start block: S·random, so that it lies in the range of S (free of M's null space)
    let start = random_block(comm, &map, b, seed);
    let w = op.apply(comm, &start)?;
    let NewBlock { q, mq, .. } = new_block(comm, op, &mut orth, &v, &mv, w, b, &mut seed, &mut stats)?;
    v.append(&q)?;
    mv.append(&mq)?;
    let mut mcols = nlock; // columns of V in the Krylov relation (the residual block follows)
    let mut h = Mat::<f64>::zeros(nk + 2 * b, nk + b);
    let mut t_dense = 0.0;
    let mut t_res = 0.0;
    // blocks to wait before the next candidate check after one failed
    let mut recheck_in = 0usize;
    let mut stalled_restarts = 0usize;

    loop {
        // expansion, with a convergence test after every block
        while mcols + b <= nk {
            // the block to expand is always the newest one (also after a restart, which
            // keeps it as the residual block): S·q = (K − σM)⁻¹ (M·q) from the kept image
            let w = op.solve(comm, &mv.columns(mcols, mcols + b))?;
            let NewBlock { q, coeff, r, mq } = new_block(comm, op, &mut orth, &v, &mv, w, b, &mut seed, &mut stats)?;
            for i in 0..mcols + b {
                for j in 0..b {
                    h[(i, mcols + j)] = coeff[(i, j)];
                }
            }
            for i in 0..b {
                for j in 0..b {
                    h[(mcols + b + i, mcols + j)] = r[(i, j)];
                }
            }
            v.append(&q)?;
            mv.append(&mq)?;
            mcols += b;
            let td = Instant::now();
            let rp = ritz_pairs(h.as_ref().submatrix(nlock, nlock, mcols - nlock, mcols - nlock))?;
            let est = residual_estimates(h.as_ref().submatrix(mcols, nlock, b, mcols - nlock), rp.y.as_ref());
            t_dense += td.elapsed().as_secs_f64();
            let need = nev.saturating_sub(nlock);
            let nconv = (0..rp.theta.len()).take_while(|&j| est[j] <= opts.tol * rp.theta[j].abs()).count();
            let exhausted = mcols + b >= n;
            recheck_in = recheck_in.saturating_sub(1);
            if (nconv >= need && recheck_in == 0) || exhausted {
                // candidates: purified Ritz vectors, accepted on their true residuals
                let tr = Instant::now();
                let take = need.min(rp.theta.len());
                let x = purified(&v, &h, nlock, mcols, b, &rp.y, &rp.theta, take)?;
                let rr = rayleigh_and_residuals(comm, k, m, k_norm1, &x)?;
                t_res += tr.elapsed().as_secs_f64();
                if rr.residuals.iter().all(|&r| r <= opts.tol) || exhausted {
                    out_x.append(&x)?;
                    out_theta.extend_from_slice(&rp.theta[..take]);
                    stats.time_dense_s = t_dense;
                    stats.time_residual_s = t_res;
                    let next = rp.theta.get(take).map(|&t| op.back_transform(t));
                    drop((v, mv));
                    return finish(comm, k, m, k_norm1, out_x, opts.tol, next, vec![], &orth, op, stats, t_total);
                }
                // the estimates lie for some pairs: expand a few more blocks before asking again
                recheck_in = 4;
            }
        }
        // restart: keep the wanted half, lock the pairs whose true residual passes
        let td = Instant::now();
        let active = mcols - nlock;
        let rp = ritz_pairs(h.as_ref().submatrix(nlock, nlock, active, active))?;
        let hres = h.as_ref().submatrix(mcols, nlock, b, active).to_owned();
        let est = residual_estimates(hres.as_ref(), rp.y.as_ref());
        t_dense += td.elapsed().as_secs_f64();
        let need = nev - nlock;
        let max_keep = nk - b - nlock;
        let keep = need.max(active / 2).min(max_keep).max(need.min(max_keep)).min(active);
        let cand: Vec<usize> = (0..keep.min(need)).filter(|&j| est[j] <= opts.tol * rp.theta[j].abs()).collect();
        let mut passing = vec![false; keep];
        let mut locked_x = DistMultiVec::zeros(comm, map.clone(), 0);
        if !cand.is_empty() {
            let tr = Instant::now();
            let ysel = Mat::<f64>::from_fn(active, cand.len(), |i, j| rp.y[(i, cand[j])]);
            let tsel: Vec<f64> = cand.iter().map(|&j| rp.theta[j]).collect();
            let x = purified(&v, &h, nlock, mcols, b, &ysel, &tsel, cand.len())?;
            let (_, res) = true_residuals(comm, k, m, k_norm1, &x)?;
            t_res += tr.elapsed().as_secs_f64();
            let ok: Vec<usize> = (0..cand.len()).filter(|&c| res[c] <= opts.tol).collect();
            tracing::trace!(
                "restart candidates: residual estimates {:?}, true residuals {:?}",
                cand.iter().map(|&j| est[j] / rp.theta[j].abs()).collect::<Vec<_>>(),
                res
            );
            for &c in &ok {
                passing[cand[c]] = true;
            }
            locked_x = x.select_columns(&ok);
        }
        let nnew = locked_x.ncols();
        // the converged-by-estimate pairs that fail the true residual: the estimates have
        // reached the floor set by the solves' accuracy far from σ
        let stalled = nnew == 0 && cand.len() == need.min(keep);
        stalled_restarts = if stalled { stalled_restarts + 1 } else { 0 };
        tracing::debug!(
            "Krylov–Schur restart {}: {nlock} locked, {nnew} new, keep {keep}, stalled {stalled}",
            stats.n_restarts + 1
        );
        if stalled_restarts >= 2 || stats.n_restarts >= opts.max_restarts {
            if nlock + nnew == 0 {
                return Err(EigenError::NoConvergence {
                    converged: 0,
                    wanted: nev,
                    restarts: stats.n_restarts,
                    solves: op.stats().n_solves,
                });
            }
            // return what is verified; the rest is reported as estimates (the driver
            // moves the shift towards them)
            out_x.append(&locked_x)?;
            out_theta.extend((0..keep).filter(|&j| passing[j]).map(|j| rp.theta[j]));
            let rest: Vec<f64> = (0..need.min(active)).filter(|&j| !passing[j]).map(|j| op.back_transform(rp.theta[j])).collect();
            stats.time_dense_s = t_dense;
            stats.time_residual_s = t_res;
            let next = None;
            drop((v, mv));
            return finish(comm, k, m, k_norm1, out_x, opts.tol, next, rest, &orth, op, stats, t_total);
        }
        stats.n_restarts += 1;
        // order the kept columns: newly locked first
        let order: Vec<usize> = (0..keep).filter(|&j| passing[j]).chain((0..keep).filter(|&j| !passing[j])).collect();
        let y_keep = Mat::<f64>::from_fn(active, keep, |i, j| rp.y[(i, order[j])]);
        out_x.append(&locked_x)?;
        out_theta.extend(order[..nnew].iter().map(|&j| rp.theta[j]));
        restart_in_place(&mut v, nlock, mcols, b, &y_keep)?;
        restart_in_place(&mut mv, nlock, mcols, b, &y_keep)?;
        let spike = &hres * &y_keep;
        h.fill(0.0);
        for j in 0..keep {
            h[(nlock + j, nlock + j)] = rp.theta[order[j]];
            if j >= nnew {
                for i in 0..b {
                    h[(nlock + keep + i, nlock + j)] = spike[(i, j)];
                }
            }
        }
        mcols = nlock + keep;
        nlock += nnew;
        if nlock >= nev {
            stats.time_dense_s = t_dense;
            stats.time_residual_s = t_res;
            let next = (0..keep).find(|&j| !passing[j]).map(|j| op.back_transform(rp.theta[j]));
            drop((v, mv));
            return finish(comm, k, m, k_norm1, out_x, opts.tol, next, vec![], &orth, op, stats, t_total);
        }
    }
}

/// The basis after a restart, in place: the locked columns, the active ones times Y, the
/// residual block (applied alike to V and to M·V; the only new memory is the kept block).
fn restart_in_place(v: &mut DistMultiVec, nlock: usize, mcols: usize, b: usize, y: &Mat<f64>) -> Result<(), EigenError> {
    let keep = y.ncols();
    let kept = v.columns_mul_small(nlock..mcols, y.as_ref())?;
    v.move_columns(mcols..mcols + b, nlock + keep)?;
    v.set_columns(nlock, &kept)?;
    v.truncate_columns(nlock + keep + b);
    Ok(())
}

/// A new orthonormal block Q with the coefficients against the basis, its R, and M·Q.
struct NewBlock {
    q: DistMultiVec,
    coeff: Mat<f64>,
    r: Mat<f64>,
    mq: DistMultiVec,
}

/// Orthogonalizes W = S·Q against V (with its image M·V) and inside itself, with one
/// product with M for W (two when DGKS asks for a redo, three when the block is badly
/// conditioned); deflated columns are replaced by random vectors (orthogonalized, with
/// zero coupling) so that the block keeps b columns. Returns the new block, its
/// coefficients against V, R (b × b) and M·Q.
#[allow(clippy::too_many_arguments)]
fn new_block(
    comm: &Comm,
    op: &mut ShiftInvert<'_>,
    orth: &mut Orthogonalizer<'_>,
    v: &DistMultiVec,
    mv: &DistMultiVec,
    mut w: DistMultiVec,
    b: usize,
    seed: &mut u64,
    stats: &mut EigenStats,
) -> Result<NewBlock, EigenError> {
    let mut mw = orth.apply_b(comm, &w)?;
    let (coeff, before) = orth.project_out_imaged(comm, v, mv, &mut w, &mut mw)?;
    let o = orth.orthonormalize_imaged(comm, &w, mw, Some(&before))?;
    let mut q = o.q;
    let mut mq = o.bq.expect("an imaged orthonormalization returns B·Q");
    let mut r = Mat::<f64>::zeros(b, b);
    for i in 0..o.r.nrows() {
        for j in 0..b {
            r[(i, j)] = o.r[(i, j)];
        }
    }
    let mut tries = 0;
    while q.ncols() < b {
        tries += 1;
        if tries > 10 {
            return Err(EigenError::Invalid("could not extend the basis: the problem is smaller than the basis".into()));
        }
        *seed = seed.wrapping_add(0x9E37_79B9);
        let missing = b - q.ncols();
        let z = random_block(comm, v.map(), missing, *seed);
        let mut z = op.apply(comm, &z)?;
        stats.deflated_columns += missing;
        // twice against everything keeps the refill orthogonal to working accuracy (the
        // fresh products: a refill is rare, and follows a block that lost its rank)
        for _ in 0..2 {
            orth.project_out(comm, v, &mut z)?;
            orth.project_out(comm, &q, &mut z)?;
            z = orth.orthonormalize(comm, &z, None)?.q;
        }
        let mz = orth.apply_b(comm, &z)?;
        q.append(&z)?;
        mq.append(&mz)?;
    }
    Ok(NewBlock { q, coeff, r, mq })
}

/// x_j = V_act y_j + θ_j⁻¹ V₊ (H₊ y_j) for the first `take` Ritz pairs.
#[allow(clippy::too_many_arguments)]
fn purified(
    v: &DistMultiVec,
    h: &Mat<f64>,
    nlock: usize,
    mcols: usize,
    b: usize,
    y: &Mat<f64>,
    theta: &[f64],
    take: usize,
) -> Result<DistMultiVec, EigenError> {
    let active = mcols - nlock;
    let yk = y.as_ref().subcols(0, take);
    let mut x = v.columns_mul_small(nlock..mcols, yk)?;
    let hres = h.as_ref().submatrix(mcols, nlock, b, active);
    let mut corr = hres * yk;
    for j in 0..take {
        for i in 0..b {
            corr[(i, j)] /= theta[j];
        }
    }
    x.add_mul_small(1.0, &v.columns(mcols, mcols + b), corr.as_ref())?;
    Ok(x)
}

/// The Rayleigh–Ritz step on the accepted vectors (an M-orthonormal basis, see
/// [`rayleigh_ritz`]) or, where it would raise the worst residual, the vectors
/// M-normalized with their Rayleigh quotients; true residuals; sorted by eigenvalue.
#[allow(clippy::too_many_arguments)]
fn finish(
    comm: &Comm,
    k: &DistCsr,
    m: &DistCsr,
    k_norm1: f64,
    x: DistMultiVec,
    tol: f64,
    next: Option<f64>,
    unconverged: Vec<f64>,
    orth: &Orthogonalizer<'_>,
    op: &ShiftInvert<'_>,
    mut stats: EigenStats,
    t_total: Instant,
) -> Result<EigenSolution, EigenError> {
    let tr = Instant::now();
    // the basis is released: products of X's width kept whole cost less than its 2·n_K columns
    let keep_products = 5 * x.ncols() <= 2 * stats.basis_size;
    let (rr, polish) = rayleigh_ritz(comm, k, m, k_norm1, &x, keep_products)?;
    let (lambda, res, x) = match polish {
        Some(p) if crate::check::polish_keeps_residuals(&rr.residuals, &p.residuals, tol) => (p.lambda, p.residuals, p.vectors),
        _ => {
            let nrm: Vec<f64> = rr.xmx.iter().map(|&d| 1.0 / d.max(1e-300).sqrt()).collect();
            let mut x = x;
            x.scale_columns(&nrm);
            (rr.lambda, rr.residuals, x)
        }
    };
    let mut order: Vec<usize> = (0..lambda.len()).collect();
    order.sort_by(|&a, &b| lambda[a].total_cmp(&lambda[b]));
    let vectors = x.select_columns(&order);
    stats.time_residual_s += tr.elapsed().as_secs_f64();
    stats.n_solves = op.stats().n_solves;
    stats.time_solve_s = op.stats().time_solve_s;
    stats.time_orthogonalization_s = orth.time_s;
    tracing::debug!(
        "orthogonalization: {:.2} s, {} columns multiplied by M in {:.2} s",
        orth.time_s,
        orth.n_products,
        orth.time_products_s
    );
    stats.time_total_s = t_total.elapsed().as_secs_f64();
    Ok(EigenSolution {
        eigenvalues: order.iter().map(|&i| lambda[i]).collect(),
        residuals: order.iter().map(|&i| res[i]).collect(),
        vectors,
        next_estimate: next,
        unconverged,
        stats,
    })
}
