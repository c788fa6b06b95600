//! The eigensolver on several ranks against one rank.

use femor_distmat::Comm;
use femor_eigen::{default_shift, nearest_eigenpairs, DriverOptions, KrylovSchurOptions, ShiftedMatrix};
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_multifrontal::{Analysis, AnalysisOptions, FactorOptions};

use crate::Check;

/// The 20 lowest eigenvalues of a generated free body (its 6 rigid-body modes included)
/// and whether the inertia count proved them complete, with block size `b`. Collective.
fn lowest(comm: &Comm, spec: &GeneratorSpec, b: usize) -> Result<(Vec<f64>, bool), String> {
    let e = |e: femor_eigen::EigenError| e.to_string();
    let model = generate(comm, spec).map_err(|e| e.to_string())?;
    let (k, m) = (&model.k, &model.m);
    let target = default_shift(comm, k, m);
    let mut shifted = ShiftedMatrix::new(comm, k, m, target).map_err(e)?;
    let an = Analysis::new(comm, &shifted.a, &AnalysisOptions::default()).map_err(|e| e.to_string())?;
    let fopts = FactorOptions::default();
    let (f, sigma) = shifted.factor_near(comm, k, m, &an, &fopts, target).map_err(e)?;
    let ks = KrylovSchurOptions { nev: 20, block_size: b, ..Default::default() };
    let o = DriverOptions { ks, factor: fopts, ..Default::default() };
    let r = nearest_eigenpairs(comm, k, m, &an, &mut shifted, &f, sigma, None, &o).map_err(e)?;
    Ok((r.solution.eigenvalues, r.completeness.is_some_and(|c| c.complete)))
}

/// 20 lowest free-free eigenpairs on several ranks, at block sizes 1 and 4: complete by
/// the inertia count, eigenvalues equal to one rank's to 1e-12 of the largest (the six
/// rigid-body ones, ≈ 0, to the same absolute bound).
pub(crate) fn check_eigen(comm: &Comm) -> Check {
    let spec = GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 3000);
    let single = Comm::single();
    for b in [1, 4] {
        let (lp, complete) = lowest(comm, &spec, b)?;
        let (l1, complete1) = lowest(&single, &spec, b)?;
        ensure!(
            complete && complete1,
            "n_BS = {b}: not proven complete ({complete} on {} ranks, {complete1} on one)",
            comm.size()
        );
        ensure!(lp.len() == l1.len(), "n_BS = {b}: {} eigenvalues against {} on one rank", lp.len(), l1.len());
        let scale = l1.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        let diff = lp.iter().zip(&l1).fold(0.0f64, |d, (a, c)| d.max((a - c).abs()));
        if comm.rank() == 0 {
            eprintln!("eigen n_BS = {b} on {} ranks: max |Δλ| / λ_max = {:.1e}", comm.size(), diff / scale);
        }
        ensure!(diff <= 1e-12 * scale, "n_BS = {b}: eigenvalues differ from one rank by {diff:e} (λ_max {scale:e})");
    }
    Ok(())
}
