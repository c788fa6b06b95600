//! The eigenvalues nearest a target σ on both sides (SLEPc's `EPS_TARGET_MAGNITUDE`), a
//! cluster cut by n_EV kept whole, and the window (σ − r, σ + r) whose inertia counts prove
//! that none in it was missed.
//!
//! ```
//! use femor_eigen::target::select_nearest;
//! // σ = 5.6 inside the spectrum: the 2 nearest are 7 and one copy of 4, which sits in a
//! // cluster with 4 + 1e-12: all three come back, the window reaching a quarter of the way
//! // to the next (0, at distance 5.6)
//! let lambda = [0.0, 4.0, 4.0 + 1e-12, 7.0, 20.0];
//! let s = select_nearest(&lambda, None, 5.6, 2, 1.0);
//! assert_eq!(s.keep, vec![1, 2, 3]);
//! assert_eq!(s.widened, 1);
//! assert!((s.radius - 2.6).abs() < 1e-9);
//! ```

/// Eigenvalues closer than [`CLUSTER_RELATIVE`]·|λ| plus [`CLUSTER_FLOOR`]·‖K‖₁/‖M‖₁ are
/// one cluster (a subset of it is an arbitrary choice of vectors).
pub const CLUSTER_RELATIVE: f64 = 1e-8;
/// The absolute part of the cluster test relative to ‖K‖₁/‖M‖₁: above the round-off level
/// of the rigid-body modes' λ ≈ 0 (≈ 3e-17 of it on a generated crankshaft), below the
/// softest genuine modes of a body whose parts differ in stiffness by 1e9.
pub const CLUSTER_FLOOR: f64 = 1e-14;

/// Whether a and b are one cluster; `scale` = ‖K‖₁/‖M‖₁.
pub fn same_cluster(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= CLUSTER_RELATIVE * a.abs().max(b.abs()) + CLUSTER_FLOOR * scale
}

/// The pairs to return and the window that must hold exactly them.
#[derive(Clone, Debug, PartialEq)]
pub struct Nearest {
    /// indices into the eigenvalues given, ascending λ
    pub keep: Vec<usize>,
    /// r of the window (σ − r, σ + r): every kept λ inside, every other known one outside
    pub radius: f64,
    /// pairs kept beyond n_EV to keep a cluster whole
    pub widened: usize,
}

/// The n_EV eigenvalues nearest σ by |λ − σ|, widened while the next nearest is in one
/// cluster with the lowest or highest kept one. The radius lies a quarter of the way from
/// the farthest kept to the nearest other known value (`next`: an estimate not among
/// `lambda`); where that gap is within the cluster test, the window reaches past the
/// estimate so that the inertia count asks for the missing member.
pub fn select_nearest(lambda: &[f64], next: Option<f64>, sigma: f64, nev: usize, scale: f64) -> Nearest {
    let scale = effective_scale(lambda, next, scale);
    let dist = |l: f64| (l - sigma).abs();
    let mut order: Vec<usize> = (0..lambda.len()).collect();
    order.sort_by(|&a, &b| dist(lambda[a]).total_cmp(&dist(lambda[b])));
    let base = nev.min(order.len());
    let mut take = base;
    if take > 0 {
        let lows = order[..take].iter().map(|&j| lambda[j]);
        let (mut lo, mut hi) = lows.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), l| (a.min(l), b.max(l)));
        while let Some(&j) = order.get(take) {
            let c = lambda[j];
            if !(same_cluster(c, lo, scale) || same_cluster(c, hi, scale)) {
                break;
            }
            lo = lo.min(c);
            hi = hi.max(c);
            take += 1;
        }
    }
    let r0 = order[..take].iter().map(|&j| dist(lambda[j])).fold(0.0, f64::max);
    let d_next = order.get(take).map(|&j| dist(lambda[j])).into_iter().chain(next.map(dist)).filter(|&d| d > r0).reduce(f64::min);
    let gap = CLUSTER_RELATIVE * (sigma.abs() + r0) + CLUSTER_FLOOR * scale;
    let radius = match d_next {
        Some(d) if d - r0 > gap => r0 + 0.25 * (d - r0),
        Some(d) => d + gap,
        None => r0 + gap,
    };
    let mut keep: Vec<usize> = order[..take].to_vec();
    keep.sort_by(|&a, &b| lambda[a].total_cmp(&lambda[b]));
    Nearest { keep, radius, widened: take - base }
}

/// More rigid-body modes than a body has.
pub const MAX_RIGID: usize = 6;

/// ‖K‖₁/‖M‖₁, unless more than [`MAX_RIGID`] known values lie within the cluster floor of
/// 0: then a stiff part (a penalty) dominates the norms and the largest known |λ| is the
/// scale the floors are taken from.
pub fn effective_scale(lambda: &[f64], next: Option<f64>, scale: f64) -> f64 {
    let near_zero = lambda.iter().filter(|&&l| l.abs() <= CLUSTER_FLOOR * scale).count();
    if near_zero <= MAX_RIGID {
        return scale;
    }
    let seen = lambda.iter().chain(next.as_ref()).map(|l| l.abs()).fold(0.0, f64::max);
    if seen > 0.0 {
        seen.min(scale)
    } else {
        scale
    }
}

/// Why n_EV cut a cluster, for the user: where it lies and what to ask for instead.
pub fn widened_note(lambda_kept: &[f64], nev: usize, widened: usize, scale: f64) -> Option<String> {
    if widened == 0 {
        return None;
    }
    let rigid = lambda_kept.iter().filter(|&&l| l.abs() <= CLUSTER_FLOOR * scale).count();
    let total = lambda_kept.len();
    let which = if rigid > 1 && rigid <= MAX_RIGID && nev < total {
        format!("the {rigid} rigid-body modes at λ ≈ 0")
    } else {
        "eigenvalues equal to round-off".to_string()
    };
    Some(format!(
        "n_EV = {nev} cuts a cluster ({which}): a subset of it would be an arbitrary choice of vectors, so the whole cluster is returned, {total} pairs; ask for {total} to get exactly these"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn below_the_spectrum_is_the_lowest() {
        let l = [1.0, 2.0, 3.0, 10.0];
        let s = select_nearest(&l, None, -1.0, 2, 1.0);
        assert_eq!(s.keep, vec![0, 1]);
        assert_eq!(s.widened, 0);
        // a quarter of the way from 2 (distance 3) to 3 (distance 4)
        assert!((s.radius - 3.25).abs() < 1e-12);
    }

    #[test]
    fn both_sides_of_a_shift_inside() {
        // σ = 5: nearest are 6 (1), 3 (2), 8.5 (3.5); 0 and 12 farther
        let l = [0.0, 3.0, 6.0, 8.5, 12.0];
        let s = select_nearest(&l, None, 5.0, 3, 1e-3);
        assert_eq!(s.keep, vec![1, 2, 3]);
        let (lo, hi) = (5.0 - s.radius, 5.0 + s.radius);
        assert!(lo < 3.0 && lo > 0.0 && hi > 8.5 && hi < 12.0);
    }

    #[test]
    fn a_rigid_cluster_is_kept_whole() {
        // six rigid-body modes at round-off around 0 (scale 1e12: floor 0.01), elastic at 1e6
        let l = [-7e-5, -6e-5, -5e-5, 1e-5, 4e-5, 5e-5, 1e6, 2e6];
        let s = select_nearest(&l, None, -1e6, 3, 1e12);
        assert_eq!(s.keep.len(), 6);
        assert_eq!(s.widened, 3);
        let note = widened_note(&l[..6], 3, 3, 1e12).unwrap();
        assert!(note.contains("6 rigid-body") && note.contains("6 pairs"), "{note}");
        assert!(-1e6 + s.radius > 5e-5 && -1e6 + s.radius < 1e6);
    }

    #[test]
    fn an_estimate_in_the_cluster_widens_the_window_past_it() {
        let l = [1.0, 2.0];
        let s = select_nearest(&l, Some(2.0 + 1e-12), 0.0, 2, 1.0);
        assert!(s.radius > 2.0 + 1e-12);
        let far = select_nearest(&l, Some(4.0), 0.0, 2, 1.0);
        assert!((far.radius - 2.5).abs() < 1e-12);
    }

    #[test]
    fn a_penalty_that_swamps_the_norms_does_not_make_one_cluster() {
        // ‖K‖/‖M‖ = 1e24 (penalty ties): 10 genuine low eigenvalues all below 1e-14 of it
        let l: Vec<f64> = (1..=10).map(|j| j as f64 * 1e7).collect();
        let s = select_nearest(&l, Some(1.1e8), -1.0, 4, 1e24);
        assert_eq!(s.keep, vec![0, 1, 2, 3]);
        assert!(s.radius < 5e7 + 1.0);
    }

    #[test]
    fn fewer_known_than_wanted_keeps_all() {
        let s = select_nearest(&[1.0], None, 0.0, 3, 1.0);
        assert_eq!(s.keep, vec![0]);
        assert!(s.radius > 1.0);
    }
}
