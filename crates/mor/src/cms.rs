//! Craig–Bampton component mode synthesis: V = [Ψ Φ] with constraint modes
//! Ψ = [−K_ii⁻¹K_ib; I] and fixed-interface normal modes Φ of (K_ii, M_ii), both from one
//! factorization of K_ii (symmetric positive definite when the interface holds the body:
//! no shift is needed, and shift-invert at σ = 0 uses the same factor).

use std::time::Instant;

use faer::linalg::solvers::DenseSolveCore;
use faer::Mat;
use femor_distmat::{Comm, DistMultiVec, IndexSet};
use femor_eigen::{nearest_eigenpairs, DriverOptions, InnerProduct, KrylovSchurOptions, Orthogonalizer, ShiftedMatrix};
use femor_multifrontal::{Analysis, FactorError};

use crate::session::Session;
use crate::MorError;

/// Parameters of a Craig–Bampton reduction.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CraigBamptonOptions {
    /// the interface set's name (for messages)
    pub interface: String,
    /// number of fixed-interface modes n_i
    pub n_modes: usize,
    /// replace V by an M-orthonormal basis of its span (the transformation is kept)
    pub orthonormalize: bool,
}

/// The basis with its parts and timings.
pub struct CraigBamptonBasis {
    pub v: DistMultiVec,
    /// eigenvalues of the fixed-interface modes
    pub fixed_interface_eigenvalues: Vec<f64>,
    /// V_orthonormal = V_cb · T (when orthonormalized)
    pub transformation: Option<Mat<f64>>,
    pub n_boundary: usize,
    pub time_factor_s: f64,
    pub time_constraint_modes_s: f64,
    pub time_eigen_s: f64,
}

/// Builds the Craig–Bampton basis for the interface at problem rows `interface`. Collective.
pub fn craig_bampton_basis(
    session: &mut Session<'_>,
    interface: &[usize],
    opts: &CraigBamptonOptions,
) -> Result<CraigBamptonBasis, MorError> {
    let comm: &Comm = session.comm;
    let p = session.problem;
    let n = p.n();
    if interface.is_empty() {
        return Err(MorError::EmptySet { name: opts.interface.clone() });
    }
    if interface.len() >= n {
        return Err(MorError::SetCoversAll { name: opts.interface.clone(), n });
    }
    let nb = interface.len();
    let ni = n - nb;
    if opts.n_modes >= ni {
        return Err(MorError::Invalid(format!(
            "Craig–Bampton: n_i = {} fixed-interface modes asked for, the inner part has {ni} DOF",
            opts.n_modes
        )));
    }
    let bset = IndexSet::from_global_list(comm, p.k.row_map().clone(), interface)?;
    let iset = bset.complement(comm);
    let kii = p.k.extract(comm, &iset, &iset, None)?.with_symmetric(true);
    let mii = p.m.extract(comm, &iset, &iset, None)?.with_symmetric(true);
    let kib = p.k.extract(comm, &iset, &bset, None)?;
    // one analysis and one factorization of K_ii for Ψ and Φ
    let t = Instant::now();
    let mut shifted = ShiftedMatrix::new(comm, &kii, &mii, 0.0)?;
    let analysis = Analysis::new(comm, &shifted.a, &session.analysis_opts)?;
    let factor = match femor_multifrontal::Factor::new(comm, &analysis, &shifted.a, &session.factor_opts) {
        Ok(f) => f,
        Err(FactorError::Singular { count, .. }) => {
            return Err(MorError::FloatingInner { name: opts.interface.clone(), null_pivots: count });
        }
        Err(e) => return Err(e.into()),
    };
    let time_factor_s = t.elapsed().as_secs_f64();
    session.timings.factor_s += time_factor_s;
    session.timings.factorizations += 1;
    // Ψ_i = −K_ii⁻¹ K_ib
    let t = Instant::now();
    let bmap = bset.natural_map(comm);
    let ident = DistMultiVec::from_fn(comm, bmap.clone(), nb, |i, c| if i == c { 1.0 } else { 0.0 });
    let mut kib_cols = DistMultiVec::zeros(comm, kii.row_map().clone(), nb);
    kib.spmm(comm, &ident, &mut kib_cols)?;
    let mut psi = factor.solve(comm, &kib_cols)?;
    psi.scale(-1.0);
    let time_constraint_modes_s = t.elapsed().as_secs_f64();
    // Φ: fixed-interface modes, shift-invert at σ = 0 with the same factor
    let t = Instant::now();
    let (phi, lam) = if opts.n_modes > 0 {
        let ks = KrylovSchurOptions { nev: opts.n_modes, ..session.ks.clone() };
        let dopts =
            DriverOptions { ks, check: session.check_completeness, factor: session.factor_opts.clone(), ..Default::default() };
        let before = shifted.factorizations.get();
        let r = nearest_eigenpairs(comm, &kii, &mii, &analysis, &mut shifted, &factor, 0.0, None, &dopts)?;
        session.timings.factorizations += shifted.factorizations.get() - before;
        let s = r.solution;
        (s.vectors.columns(0, opts.n_modes), s.eigenvalues[..opts.n_modes].to_vec())
    } else {
        (DistMultiVec::zeros(comm, kii.row_map().clone(), 0), vec![])
    };
    let time_eigen_s = t.elapsed().as_secs_f64();
    session.timings.eigen_s += time_eigen_s;
    // V on the problem rows: boundary rows [I 0], inner rows [Ψ Φ]
    let nm = phi.ncols();
    let ncols = nb + nm;
    let map = p.k.row_map().clone();
    let start = map.start(comm.rank());
    let nloc = map.local_len(comm.rank());
    let mut data = vec![0.0; nloc * ncols];
    for (q, &g) in bset.local().iter().enumerate() {
        let col = bset.offset() + q;
        data[(g - start) + col * nloc] = 1.0;
    }
    for (q, &g) in iset.local().iter().enumerate() {
        let r = g - start;
        for c in 0..nb {
            data[r + c * nloc] = psi.col(c)[q];
        }
        for c in 0..nm {
            data[r + (nb + c) * nloc] = phi.col(c)[q];
        }
    }
    let mut v = DistMultiVec::from_local(comm, map, ncols, data)?;
    let mut transformation = None;
    if opts.orthonormalize {
        let mut orth = Orthogonalizer::new(InnerProduct::Matrix(&p.m));
        let o = orth.orthonormalize(comm, &v, None)?;
        if o.q.ncols() < ncols {
            return Err(MorError::Invalid(format!(
                "Craig–Bampton: the basis is numerically rank deficient ({} of {ncols} columns independent): nearly dependent interface DOF",
                o.q.ncols()
            )));
        }
        // V = Q R  ⇒  Q = V R⁻¹
        let rinv = o.r.partial_piv_lu().inverse();
        transformation = Some(rinv);
        v = o.q;
    }
    Ok(CraigBamptonBasis {
        v,
        fixed_interface_eigenvalues: lam,
        transformation,
        n_boundary: nb,
        time_factor_s,
        time_constraint_modes_s,
        time_eigen_s,
    })
}
