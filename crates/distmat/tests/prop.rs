//! Property tests on random sparse patterns (one-process communicator): assembly and SpMM
//! against a dense reference.

use faer::Mat;
use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};
use proptest::prelude::*;

fn triplets(n: usize) -> impl Strategy<Value = Vec<(usize, usize, f64)>> {
    prop::collection::vec((0..n, 0..n, -10.0f64..10.0), 0..(4 * n))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn assembly_and_spmm_match_dense(n in 1usize..40, k in 1usize..10, seed in 0u64..1000, t in triplets(40)) {
        let t: Vec<_> = t.into_iter().filter(|e| e.0 < n && e.1 < n).collect();
        let comm = Comm::single();
        let map = RowMap::uniform(n, 1);
        let r: Vec<usize> = t.iter().map(|e| e.0).collect();
        let c: Vec<usize> = t.iter().map(|e| e.1).collect();
        let v: Vec<f64> = t.iter().map(|e| e.2).collect();
        let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &r, &c, &v).unwrap();
        let mut d = Mat::<f64>::zeros(n, n);
        for e in &t { d[(e.0, e.1)] += e.2; }
        // every stored entry equals the dense sum of its duplicates
        for i in 0..n {
            for (j, val) in a.row(i) {
                prop_assert!((val - d[(i, j)]).abs() <= 1e-12);
            }
        }
        let f = move |i: usize, j: usize| (((i as u64 * 31 + j as u64 * 17 + seed) % 23) as f64) - 11.0;
        let x = DistMultiVec::from_fn(&comm, map.clone(), k, f);
        let mut y = DistMultiVec::zeros(&comm, map, k);
        a.spmm(&comm, &x, &mut y).unwrap();
        let yd = &d * Mat::from_fn(n, k, f);
        for cc in 0..k {
            for i in 0..n {
                prop_assert!((y.col(cc)[i] - yd[(i, cc)]).abs() <= 1e-10 * (1.0 + yd[(i, cc)].abs()));
            }
        }
    }
}
