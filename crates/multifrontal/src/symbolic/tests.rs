//! Tests of the symbolic analysis.

use super::*;

fn lower_of_dense(a: &[Vec<bool>]) -> LowerPattern {
    let n = a.len();
    let mut colptr = vec![0];
    let mut rowidx = vec![];
    for j in 0..n {
        for i in j..n {
            if a[i][j] || i == j {
                rowidx.push(i);
            }
        }
        colptr.push(rowidx.len());
    }
    LowerPattern { n, colptr, rowidx }
}

/// Dense symbolic Cholesky: the exact count of L's entries for a given order.
fn dense_fill(a: &[Vec<bool>], perm: &[usize]) -> u64 {
    let n = a.len();
    let mut m = vec![vec![false; n]; n];
    for i in 0..n {
        for j in 0..n {
            m[i][j] = a[perm[i]][perm[j]] || a[perm[j]][perm[i]] || i == j;
        }
    }
    for k in 0..n {
        for i in k + 1..n {
            if m[i][k] {
                for j in k + 1..=i {
                    if m[j][k] {
                        m[i][j] = true;
                    }
                }
            }
        }
    }
    (0..n).map(|j| (j..n).filter(|&i| m[i][j]).count() as u64).sum()
}

#[test]
fn etree_postorder_and_counts_of_an_arrow() {
    // arrow matrix: every row couples to the last
    let n = 5;
    let a: Vec<Vec<bool>> = (0..n).map(|i| (0..n).map(|j| i == n - 1 || j == n - 1 || i == j).collect()).collect();
    let p = lower_of_dense(&a);
    let g = symmetric_graph(&p);
    let parent = etree(&g, &(0..n).collect::<Vec<_>>());
    assert_eq!(parent, vec![4, 4, 4, 4, usize::MAX]);
    assert_eq!(postorder(&parent), vec![0, 1, 2, 3, 4]);
    let (count, w) = column_counts(&g, &parent, &[1; 5]);
    assert_eq!(count, vec![1, 1, 1, 1, 0]);
    assert_eq!(w, count);
}

#[test]
fn predicted_entries_match_a_dense_symbolic_factorization() {
    // random sparse patterns, no amalgamation: prediction = exact fill
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 33) as f64 / (1u64 << 31) as f64
    };
    for n in [1usize, 2, 3, 7, 20, 40] {
        let mut a = vec![vec![false; n]; n];
        for i in 0..n {
            for j in 0..i {
                if rnd() < 0.15 {
                    a[i][j] = true;
                    a[j][i] = true;
                }
            }
        }
        let p = lower_of_dense(&a);
        for ord in [Ordering::Natural, Ordering::Amd, Ordering::Metis] {
            let opts = AnalysisOptions {
                ordering: ord.clone(),
                amalgamation: Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] },
                ..Default::default()
            };
            let s = analyze_pattern(&p, &opts).unwrap();
            assert_eq!(s.prediction.factor_entries, dense_fill(&a, &s.perm), "n = {n}, {ord:?}");
            // every front's columns are contiguous and cover 0..n in order
            let mut next = 0;
            for f in &s.fronts {
                assert_eq!(f.col_start, next);
                next = f.col_end;
                assert!(f.rows.iter().all(|&r| r as usize >= f.col_end));
            }
            assert_eq!(next, n);
            assert_eq!(s.fronts.iter().map(|f| f.a_entries.len()).sum::<usize>(), p.rowidx.len());
        }
    }
}

#[test]
fn amalgamation_reduces_fronts_without_losing_entries() {
    let n: usize = 60;
    let a: Vec<Vec<bool>> = (0..n).map(|i| (0..n).map(|j| i.abs_diff(j) <= 2 || (i + j) % 17 == 0).collect()).collect();
    let p = lower_of_dense(&a);
    let none = AnalysisOptions {
        ordering: Ordering::Amd,
        amalgamation: Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] },
        ..Default::default()
    };
    let s0 = analyze_pattern(&p, &none).unwrap();
    let s1 = analyze_pattern(&p, &AnalysisOptions { ordering: Ordering::Amd, ..Default::default() }).unwrap();
    assert!(s1.fronts.len() < s0.fronts.len());
    assert!(s1.prediction.factor_entries >= s0.prediction.factor_entries);
}

/// Stack peak of visiting the forest `parent` in the order `post` (fronts allocated on
/// top of their children's blocks, as [`active_peak`] counts).
fn stack_peak(parent: &[usize], front: &[u64], cb: &[u64], post: &[usize]) -> u64 {
    let (mut on_stack, mut peak) = (0u64, 0u64);
    for &j in post {
        peak = peak.max(on_stack + front[j]);
        on_stack -= (0..parent.len()).filter(|&c| parent[c] == j).map(|c| cb[c]).sum::<u64>();
        if parent[j] != usize::MAX {
            on_stack += cb[j];
        }
    }
    peak
}

/// Every postorder of the forest (every order of every node's children).
fn all_postorders(parent: &[usize]) -> Vec<Vec<usize>> {
    fn perms(v: &[usize]) -> Vec<Vec<usize>> {
        if v.len() <= 1 {
            return vec![v.to_vec()];
        }
        let mut out = Vec::new();
        for i in 0..v.len() {
            let mut rest = v.to_vec();
            let x = rest.remove(i);
            for mut p in perms(&rest) {
                p.insert(0, x);
                out.push(p);
            }
        }
        out
    }
    fn visits(j: usize, parent: &[usize]) -> Vec<Vec<usize>> {
        let kids: Vec<usize> = (0..parent.len()).filter(|&c| parent[c] == j).collect();
        let mut out = Vec::new();
        for order in perms(&kids) {
            let mut partial = vec![Vec::new()];
            for c in order {
                let sub = visits(c, parent);
                partial = partial.iter().flat_map(|p| sub.iter().map(move |s| [p.clone(), s.clone()].concat())).collect();
            }
            out.extend(partial.into_iter().map(|mut p| {
                p.push(j);
                p
            }));
        }
        out
    }
    let roots: Vec<usize> = (0..parent.len()).filter(|&j| parent[j] == usize::MAX).collect();
    let mut all = vec![Vec::new()];
    for r in roots {
        let sub = visits(r, parent);
        all = all.iter().flat_map(|p| sub.iter().map(move |s| [p.clone(), s.clone()].concat())).collect();
    }
    all
}

#[test]
fn stack_postorder_is_a_postorder_with_the_least_stack_peak() {
    // the order matters: a child leaving a big block goes last
    let parent = [2, 2, usize::MAX];
    let (front, cb) = ([10, 10, 5], [9, 1, 0]);
    assert_eq!(stack_postorder(&parent, &front, &cb), vec![1, 0, 2]);
    // 1 first: 1's block (1) under 0's front (10), then both blocks under the root (5)
    assert_eq!(stack_peak(&parent, &front, &cb, &[1, 0, 2]), 15);
    assert_eq!(stack_peak(&parent, &front, &cb, &[0, 1, 2]), 19);
    // random small forests against every postorder
    let mut seed = 99u64;
    let mut rnd = |m: u64| {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 33) % m
    };
    for _ in 0..200 {
        let n = 1 + rnd(7) as usize;
        // node j's parent lies above it, or it is a root
        let parent: Vec<usize> = (0..n)
            .map(|j| if j + 1 == n || rnd(5) == 0 { usize::MAX } else { j + 1 + rnd((n - j - 1) as u64) as usize })
            .collect();
        let cb: Vec<u64> = (0..n).map(|j| if parent[j] == usize::MAX { 0 } else { 1 + rnd(20) }).collect();
        let front: Vec<u64> = (0..n).map(|j| cb[j] + rnd(30)).collect();
        let post = stack_postorder(&parent, &front, &cb);
        let mut seen = vec![false; n];
        for &j in &post {
            assert!((0..n).filter(|&c| parent[c] == j).all(|c| seen[c]), "{parent:?}: {post:?} visits {j} before a child");
            seen[j] = true;
        }
        assert!(seen.iter().all(|&x| x));
        let best = all_postorders(&parent).iter().map(|p| stack_peak(&parent, &front, &cb, p)).min().unwrap();
        assert_eq!(stack_peak(&parent, &front, &cb, &post), best, "{parent:?} {front:?} {cb:?}");
    }
}
