//! Tests of the partial LDLᵀ.

use super::kernels::*;
use super::*;
use crate::isa::{levels, Level};

/// A front of order m with entries of mixed sign and size, a NaN at `nan` (if any).
fn mixed_front(m: usize, nan: Option<usize>) -> Vec<f64> {
    let mut f: Vec<f64> = (0..m * m).map(|k| (((k * 7919) % 2003) as f64 - 1001.0) * 10f64.powi((k % 7) as i32 - 3)).collect();
    if let Some(k) = nan {
        f[k] = f64::NAN;
    }
    f
}

#[test]
fn the_panel_loops_give_the_same_bits_on_every_level() {
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let pivots = [Pivot::One(1.5), Pivot::Two([2.0, -0.5, 3.0]), Pivot::One(-0.25)];
    // orders around the vector widths: tails of every length
    for m in [1usize, 7, 8, 9, 23, 64, 101] {
        for nan in [None, Some(m * m / 2 + m / 3)] {
            let f = mixed_front(m, nan);
            for q in 0..m {
                let skip = (q + 3) % m;
                let base = col_max_excl_at(Level::Base, &f, m, q, q / 2, skip);
                for l in levels() {
                    assert_eq!(col_max_excl_at(l, &f, m, q, q / 2, skip).to_bits(), base.to_bits(), "{l:?} m {m} q {q}");
                }
            }
            let mut w0 = Vec::new();
            let rows = m.saturating_sub(4);
            if m >= 4 {
                assert_eq!(times_d_at(Level::Base, &f, m, rows, &pivots, &mut w0), 4);
            }
            for l in levels() {
                if m >= 4 {
                    let mut w = vec![7.0; 3];
                    times_d_at(l, &f, m, rows, &pivots, &mut w);
                    assert_eq!(bits(&w), bits(&w0), "{l:?} m {m}");
                }
                for j in 0..m {
                    let (mut a, mut b) = (f.clone(), f.clone());
                    scale_column_at(Level::Base, &mut a, m, j);
                    scale_column_at(l, &mut b, m, j);
                    assert_eq!(bits(&a), bits(&b), "{l:?} m {m} j {j}");
                    if j >= 4 {
                        let (mut a, mut b) = (f.clone(), f.clone());
                        update_column_at(Level::Base, &mut a, m, j, j - 4, &pivots);
                        update_column_at(l, &mut b, m, j, j - 4, &pivots);
                        assert_eq!(bits(&a), bits(&b), "{l:?} m {m} j {j}");
                    }
                }
            }
        }
    }
}

#[test]
fn the_largest_magnitude_passes_over_nan_and_counts_every_lane() {
    for len in 0..40 {
        for at in 0..len {
            let mut x: Vec<f64> = (0..len).map(|i| -(i as f64) / 100.0).collect();
            x[at] = -5.0;
            assert_eq!(max_abs(&x), 5.0, "len {len} at {at}");
            x[(at + 1) % len] = f64::NAN;
            assert_eq!(max_abs(&x), if len == 1 { 0.0 } else { 5.0 }, "len {len} at {at}");
        }
    }
}

/// Reconstructs P A Pᵀ from a complete factorization and compares with A.
fn check_full(a: &[f64], n: usize, params: &PivotParams) -> PartialResult {
    let r = check_partial(a, n, n, params);
    assert_eq!(r.ne, n);
    r
}

/// Reconstructs P A Pᵀ from a partial factorization of an m × m front with `nfs` fully
/// summed columns: L D Lᵀ over the eliminated columns plus the updated trailing block
/// left in the front (the contribution block and the delayed columns).
fn check_partial(a: &[f64], m: usize, nfs: usize, params: &PivotParams) -> PartialResult {
    check_partial_on(a, m, nfs, params, Par::Seq)
}

/// [`check_partial`] with the dense kernels on `par`.
fn check_partial_on(a: &[f64], m: usize, nfs: usize, params: &PivotParams, par: Par) -> PartialResult {
    let mut f = a.to_vec();
    let mut perm: Vec<usize> = (0..m).collect();
    let r = factor_front(&mut f, m, nfs, &mut perm, params, par);
    let ne = r.ne;
    assert!(ne <= nfs);
    // L (m × ne, unit lower) and D (ne × ne)
    let mut l = vec![0.0; m * ne];
    let mut d = vec![0.0; ne * ne];
    for j in 0..ne {
        l[at(m, j, j)] = 1.0;
        for i in j + 1..m {
            l[at(m, i, j)] = f[at(m, i, j)];
        }
    }
    let mut k = 0;
    for p in &r.pivots {
        match *p {
            Pivot::One(x) => {
                d[at(ne, k, k)] = x;
                k += 1;
            }
            Pivot::Two([x, y, z]) => {
                d[at(ne, k, k)] = x;
                d[at(ne, k + 1, k)] = y;
                d[at(ne, k, k + 1)] = y;
                d[at(ne, k + 1, k + 1)] = z;
                l[at(m, k + 1, k)] = 0.0;
                k += 2;
            }
        }
    }
    assert_eq!(k, ne);
    // L D as a dense product (not through the factorization's own kernels)
    let mut ld = vec![0.0; m * ne];
    for q in 0..ne {
        for p in 0..ne {
            let dpq = d[at(ne, p, q)];
            if dpq != 0.0 {
                for i in 0..m {
                    ld[at(m, i, q)] += l[at(m, i, p)] * dpq;
                }
            }
        }
    }
    let scale = a.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for j in 0..m {
        for i in j..m {
            let mut s = if j >= ne { f[at(m, i, j)] } else { 0.0 };
            for p in 0..ne {
                s += ld[at(m, i, p)] * l[at(m, j, p)];
            }
            let (pi, pj) = (perm[i].max(perm[j]), perm[i].min(perm[j]));
            let want = a[at(m, pi, pj)];
            assert!((s - want).abs() <= 1e-12 * scale * m as f64, "({i},{j}): {s} vs {want}");
        }
    }
    r
}

fn sym(n: usize, f: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    let mut a = vec![0.0; n * n];
    for j in 0..n {
        for i in j..n {
            a[at(n, i, j)] = f(i, j);
        }
    }
    a
}

#[test]
fn spd_indefinite_and_zero_diagonal() {
    let spd = sym(7, |i, j| if i == j { 4.0 + i as f64 } else { 1.0 / (1.0 + (i + j) as f64) });
    let r = check_full(&spd, 7, &PivotParams::default());
    assert_eq!(r.n2x2, 0);
    let ind = sym(9, |i, j| {
        if i == j {
            if i % 2 == 0 {
                -1.0
            } else {
                2.0
            }
        } else {
            ((i * 3 + j * 5) % 7) as f64 * 0.1
        }
    });
    check_full(&ind, 9, &PivotParams { block: 2, ..Default::default() });
    // KKT: [[I, B], [Bᵀ, 0]] needs 2×2 pivots or delayed choices
    let kkt = sym(6, |i, j| match (i, j) {
        (i, j) if i == j && i < 3 => 1.0,
        (i, j) if i >= 3 && j < 3 && i - 3 == j => 1.0,
        (5, 0) => 0.5,
        _ => 0.0,
    });
    check_full(&kkt, 6, &PivotParams::default());
    let swap = sym(4, |i, j| if i == j + 1 { 1.0 } else { 0.0 });
    let r = check_full(&swap, 4, &PivotParams::default());
    assert_eq!(r.n2x2, 2);
}

#[test]
fn blocked_equals_unblocked_up_to_rounding() {
    let n = 150;
    let a = sym(n, |i, j| if i == j { ((i % 5) as f64) - 2.0 } else { (((i * 7 + j * 13) % 17) as f64 - 8.0) / 40.0 });
    for block in [1, 8, 64, 200] {
        check_full(&a, n, &PivotParams { block, ..Default::default() });
    }
}

#[test]
fn delayed_columns_inside_rank_one_sub_blocks_leave_a_consistent_front() {
    // candidates that fail after more than a sub-block of accepted pivots in a 64-wide
    // panel: the columns behind the sub-block must be brought up to date before they
    // are swapped, tested or handed to the parent
    // (special columns: zero inside the fully summed block, coupled to the other rows)
    let (m, nfs) = (130, 100);
    let special = |k: usize| k < nfs && (k % 23 == 19 || k % 37 == 30);
    let a = sym(m, |i, j| {
        if i == j {
            if special(i) {
                0.0
            } else {
                3.0 + (i % 4) as f64
            }
        } else if (special(i) || special(j)) && i < nfs {
            0.0
        } else {
            (((i * 7 + j * 13) % 17) as f64 - 8.0) / 30.0
        }
    });
    for block in [4, 16, 64, 200] {
        let r = check_partial(&a, m, nfs, &PivotParams { force: false, block, ..Default::default() });
        assert!(r.ne < nfs, "block {block}: the case needs delayed columns");
        // a root (all columns fully summed): 2×2 pivots with the coupled rows
        let r = check_full(&a, m, &PivotParams { block, ..Default::default() });
        assert!(r.n2x2 > 0, "block {block}: the root needs 2×2 pivots");
    }
}

#[test]
fn panel_factorization_equals_the_front_factorization() {
    // an indefinite front with a zero diagonal: 2×2 pivots and delayed columns
    let (m, nfs) = (40, 17);
    let a = sym(m, |i, j| {
        if i == j {
            if i % 3 == 0 {
                0.0
            } else {
                1.0 + i as f64 * 0.1
            }
        } else {
            ((i * 7 + j * 3) % 11) as f64 * 0.05 - 0.2
        }
    });
    let params = PivotParams { force: false, block: 4, ..Default::default() };
    let mut full = a.clone();
    let mut p1: Vec<usize> = (0..m).collect();
    let r1 = factor_front(&mut full, m, nfs, &mut p1, &params, Par::Seq);
    let mut panel = a[..m * nfs].to_vec();
    let mut p2: Vec<usize> = (0..m).collect();
    let r2 = factor_panel(&mut panel, m, nfs, &mut p2, &params, Par::Seq);
    assert_eq!((r1.ne, &r1.pivots, &p1), (r2.ne, &r2.pivots, &p2));
    for (x, y) in full[..m * nfs].iter().zip(&panel) {
        assert!((x - y).abs() <= 1e-13 * (1.0 + x.abs()), "{x} vs {y}");
    }
}

/// The contribution block's update in several GEMMs (2×2 pivots among them, chunk
/// boundaries next to them): the front left behind reconstructs P A Pᵀ.
#[test]
fn contribution_block_in_chunks() {
    let (m, nfs) = (330, 290);
    let a = sym(m, |i, j| {
        if i == j {
            if i % 5 == 0 {
                0.0
            } else {
                3.0 + (i % 7) as f64
            }
        } else {
            (((i * 13 + j * 5) % 17) as f64 - 8.0) * 0.02
        }
    });
    for cb_block in [1, 7, 64, 100] {
        let r = check_partial(&a, m, nfs, &PivotParams { force: false, cb_block, ..Default::default() });
        assert!(r.ne > 2 * cb_block && r.n2x2 > 0, "ne = {}, 2×2 = {}", r.ne, r.n2x2);
    }
}

/// The trailing updates split into column pieces on several threads (2×2 pivots and
/// delayed columns among the pivots): the same pivots as on one thread, the front left
/// behind reconstructs P A Pᵀ and equals the sequential one up to rounding.
#[test]
fn parallel_trailing_updates_equal_the_sequential_ones() {
    let (m, nfs) = (420, 300);
    let a = sym(m, |i, j| {
        if i == j {
            if i % 5 == 0 && i < nfs {
                0.0
            } else {
                3.0 + (i % 7) as f64
            }
        } else {
            (((i * 13 + j * 5) % 17) as f64 - 8.0) * 0.02
        }
    });
    let params = PivotParams { force: false, block: 32, cb_block: 64, ..Default::default() };
    let run = |par: Par| {
        let mut f = a.clone();
        let mut perm: Vec<usize> = (0..m).collect();
        let r = factor_front(&mut f, m, nfs, &mut perm, &params, par);
        (f, perm, r)
    };
    let (fs, ps, rs) = run(Par::Seq);
    assert!(rs.n2x2 > 0 && rs.ne > 200, "ne = {}, 2×2 = {}", rs.ne, rs.n2x2);
    for threads in [2, 3] {
        let (fp, pp, rp) = run(Par::rayon(threads));
        assert_eq!((rs.ne, &rs.pivots, &ps), (rp.ne, &rp.pivots, &pp), "{threads} threads");
        for j in 0..m {
            for i in j..m {
                let (x, y) = (fs[at(m, i, j)], fp[at(m, i, j)]);
                assert!((x - y).abs() <= 1e-12 * (1.0 + x.abs()), "({i}, {j}), {threads} threads: {x} vs {y}");
            }
        }
        check_partial_on(&a, m, nfs, &params, Par::rayon(threads));
    }
}

#[test]
fn panel_width_by_front_order_unless_set() {
    assert_eq!((panel_width(0, 1), panel_width(0, 2048), panel_width(0, 2049)), (32, 32, 48));
    assert_eq!((panel_width(64, 100), panel_width(1, 5000)), (64, 2));
    // 40 columns: a full panel of 32, then one of 8
    let a = sym(40, |i, j| if i == j { 4.0 + i as f64 } else { 1.0 / (1.0 + i as f64 + j as f64) });
    check_full(&a, 40, &PivotParams::default());
}

#[test]
fn column_search_equals_the_entry_by_entry_maximum() {
    let m = 23;
    // lower triangle of a symmetric matrix with distinct magnitudes and one NaN
    let mut a = vec![0.0; m * m];
    for j in 0..m {
        for i in j..m {
            a[at(m, i, j)] = (((i * 37 + j * 11) % 101) as f64 - 50.0) / 7.0;
        }
    }
    a[at(m, 19, 6)] = f64::NAN;
    let sym = |i: usize, j: usize| if i >= j { a[at(m, i, j)] } else { a[at(m, j, i)] };
    for q in 0..m {
        for from in 0..=q {
            for skip in [usize::MAX, from, q.saturating_sub(1), q + 1, q + 5, m - 1] {
                let want = (from..m).filter(|&i| i != q && i != skip).map(|i| sym(i, q).abs()).fold(0.0, f64::max);
                assert_eq!(col_max_excl(&a, m, q, from, skip), want, "q {q} from {from} skip {skip}");
            }
        }
    }
    assert_eq!(max_abs(&[]), 0.0);
    assert_eq!(max_abs(&[-3.0, 1.0, f64::NAN, 2.0, -0.5]), 3.0);
}

#[test]
fn column_pieces_cover_the_trapezoid_evenly() {
    for (r, c, parts) in [(1000, 1000, 4), (3000, 600, 6), (500, 100, 8), (40, 40, 4), (2000, 1, 4)] {
        let b = split_columns(r, c, parts);
        assert_eq!((b[0], *b.last().unwrap()), (0, c));
        assert!(b.windows(2).all(|w| w[0] < w[1]), "{b:?}");
        assert!(b.len() - 1 <= parts.min(c / 32).max(1), "{b:?}");
        let entries = |a: usize, e: usize| (a..e).map(|j| r - j).sum::<usize>() as f64;
        let mean = entries(0, c) / (b.len() - 1) as f64;
        for w in b.windows(2) {
            assert!(entries(w[0], w[1]) <= mean + (r as f64) + 1.0, "{r} × {c}: {b:?}");
        }
    }
}

#[test]
fn partial_factorization_delays_bad_pivots() {
    // fully summed block [[0, 0], [0, 0]] coupled to a non-fully-summed row: both
    // candidates fail the threshold test and stay uneliminated
    let a = sym(3, |i, j| {
        if i == 2 && j < 2 {
            1.0
        } else if i == 2 && j == 2 {
            5.0
        } else {
            0.0
        }
    });
    let mut f = a.clone();
    let mut perm = vec![0, 1, 2];
    let r = factor_front(&mut f, 3, 2, &mut perm, &PivotParams { force: false, ..Default::default() }, Par::Seq);
    assert_eq!(r.ne, 0);
    // a root must eliminate: zero columns become null pivots
    let z = sym(3, |i, j| if i == j && i == 0 { 2.0 } else { 0.0 });
    let mut f = z.clone();
    let mut perm = vec![0, 1, 2];
    let r = factor_front(&mut f, 3, 3, &mut perm, &PivotParams { null_tol: 1e-14, ..Default::default() }, Par::Seq);
    assert_eq!((r.ne, r.nulls.len()), (3, 2));
}
