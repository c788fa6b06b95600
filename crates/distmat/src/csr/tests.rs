//! Tests of the distributed CSR matrix.

use super::*;
use crate::comm::Comm;
use crate::error::DistError;
use crate::multivec::DistMultiVec;
use crate::rowmap::RowMap;

fn lap(n: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
    for i in 0..n {
        r.push(i);
        c.push(i);
        v.push(2.0);
        if i > 0 {
            r.push(i);
            c.push(i - 1);
            v.push(-1.0);
            r.push(i - 1);
            c.push(i);
            v.push(-1.0);
        }
    }
    (r, c, v)
}

#[test]
fn duplicates_are_summed_and_errors_typed() {
    let comm = Comm::single();
    let m = RowMap::uniform(2, 1);
    let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0, 0, 1], &[1, 1, 0], &[1.0, 2.0, 4.0]).unwrap();
    assert_eq!(a.row(0).collect::<Vec<_>>(), vec![(1, 3.0)]);
    let e = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[2], &[0], &[1.0]).unwrap_err();
    assert_eq!(e, DistError::RowOutOfRange { row: 2, nrows: 2 });
    let e = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0], &[5], &[1.0]).unwrap_err();
    assert_eq!(e, DistError::ColOutOfRange { col: 5, ncols: 2 });
    let e = DistCsr::from_triplets(&comm, m.clone(), m, &[0], &[0], &[f64::NAN]).unwrap_err();
    assert!(matches!(e, DistError::NotFinite { .. }));
}

#[test]
fn product_with_a_column_range_equals_the_copied_columns() {
    let comm = Comm::single();
    let m = RowMap::uniform(7, 1);
    let (r, c, v) = lap(7);
    let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
    let x = DistMultiVec::from_fn(&comm, m.clone(), 5, |i, c| (i * 3 + c * 11) as f64 % 7.0 - 3.0);
    let mut ws = SpmmWorkspace::default();
    let mut y = DistMultiVec::zeros(&comm, m.clone(), 3);
    a.spmm_columns(&comm, &x, 1..4, &mut y, &mut ws).unwrap();
    let mut want = DistMultiVec::zeros(&comm, m.clone(), 3);
    a.spmm(&comm, &x.columns(1, 4), &mut want).unwrap();
    assert_eq!(y.local_data(), want.local_data());
    assert!(a.spmm_columns(&comm, &x, 3..6, &mut y, &mut ws).is_err());
}

#[test]
fn upper_ranges_hold_the_entries_on_and_right_of_the_diagonal() {
    let comm = Comm::single();
    let m = RowMap::uniform(6, 1);
    // rows given out of order, one row without a diagonal, one empty
    let (r, c) = (vec![0, 0, 1, 1, 1, 3, 3, 4, 4, 2], vec![5, 0, 4, 0, 2, 1, 3, 4, 0, 1]);
    let v: Vec<f64> = (0..r.len()).map(|k| k as f64 + 1.0).collect();
    let a = DistCsr::from_triplets(&comm, m.clone(), m, &r, &c, &v).unwrap();
    for i in 0..6 {
        let (own, ghost) = a.upper_ranges(i);
        assert!(ghost.is_empty());
        let got: Vec<usize> = own.map(|k| a.global_col(a.local_cols()[k])).collect();
        let want: Vec<usize> = {
            let mut w: Vec<usize> = a.row(i).map(|e| e.0).filter(|&j| j >= i).collect();
            w.sort_unstable();
            w
        };
        assert_eq!(got, want, "row {i}");
    }
}

#[test]
fn from_lower_rows_mirrors() {
    let comm = Comm::single();
    let m = RowMap::uniform(3, 1);
    // lower triangle of [[2, -1, 0], [-1, 2, -1], [0, -1, 2]]
    let a = DistCsr::from_lower_rows(&comm, m.clone(), &[0, 1, 3, 5], &[0, 0, 1, 1, 2], &[2.0, -1.0, 2.0, -1.0, 2.0]).unwrap();
    let (r, c, v) = lap(3);
    let b = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
    for i in 0..3 {
        let mut x: Vec<_> = a.row(i).collect();
        let mut y: Vec<_> = b.row(i).collect();
        x.sort_by_key(|e| e.0);
        y.sort_by_key(|e| e.0);
        assert_eq!(x, y);
    }
    assert!(DistCsr::from_lower_rows(&comm, m, &[0, 1, 1, 1], &[2], &[1.0]).is_err());
}

#[test]
fn norms_symmetry_diagonal() {
    let comm = Comm::single();
    let (r, c, v) = lap(5);
    let m = RowMap::uniform(5, 1);
    let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
    assert_eq!(a.norm_inf(&comm), 4.0);
    assert_eq!(a.norm_one(&comm), 4.0);
    assert!((a.norm_fro(&comm) - (5.0 * 4.0 + 8.0f64).sqrt()).abs() < 1e-14);
    assert_eq!(a.symmetry_error(&comm).unwrap(), 0.0);
    assert_eq!(a.diagonal(), vec![2.0; 5]);
    let b = DistCsr::from_triplets(&comm, m.clone(), m, &[0, 1], &[1, 0], &[1.0, 0.5]).unwrap();
    assert!((b.symmetry_error(&comm).unwrap() - 0.5).abs() < 1e-15);
}

#[test]
fn combination_refills_for_new_shift() {
    let comm = Comm::single();
    let (r, c, v) = lap(4);
    let m = RowMap::uniform(4, 1);
    let k = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
    let mm = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0, 1, 2, 3], &[0, 1, 2, 3], &[1.0; 4]).unwrap();
    let (mut a, plan) = DistCsr::linear_combination(&comm, 1.0, &k, -0.5, &mm).unwrap();
    assert_eq!(a.diagonal(), vec![1.5; 4]);
    plan.refill(1.0, &k, -2.0, &mm, &mut a).unwrap();
    assert_eq!(a.diagonal(), vec![0.0; 4]);
    assert_eq!(a.row(1).filter(|e| e.0 != 1).map(|e| e.1).collect::<Vec<_>>(), vec![-1.0, -1.0]);
}

#[test]
fn combination_of_one_pattern_keeps_it_and_refills() {
    // K and M of one mesh: C takes their pattern, without position maps
    let comm = Comm::single();
    let (r, c, v) = lap(6);
    let m = RowMap::uniform(6, 1);
    let k = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
    let w: Vec<f64> = (0..v.len()).map(|i| 0.25 + i as f64).collect();
    let mm = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &w).unwrap();
    let dense = |x: &DistCsr| -> Vec<f64> {
        let mut d = vec![0.0; 36];
        for i in 0..6 {
            for (j, y) in x.row(i) {
                d[i * 6 + j] += y;
            }
        }
        d
    };
    let want = |beta: f64| -> Vec<f64> { dense(&k).iter().zip(dense(&mm)).map(|(x, y)| 2.0 * x + beta * y).collect() };
    let (mut a, plan) = DistCsr::linear_combination(&comm, 2.0, &k, -0.5, &mm).unwrap();
    assert!(plan.a_pos.is_none() && plan.b_pos.is_none());
    assert_eq!(a.local_nnz(), k.local_nnz());
    assert_eq!(dense(&a), want(-0.5));
    plan.refill(2.0, &k, 3.0, &mm, &mut a).unwrap();
    assert_eq!(dense(&a), want(3.0));
    // M's pattern inside K's (a lumped mass): K's pattern, a map of M's places alone
    let d = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &[0, 1, 2, 3, 4, 5], &[0, 1, 2, 3, 4, 5], &[1.5; 6]).unwrap();
    let (mut g, plan) = DistCsr::linear_combination(&comm, 1.0, &k, -1.0, &d).unwrap();
    assert!(plan.a_pos.is_none() && plan.b_pos.as_ref().is_some_and(|p| p.len() == k.local_nnz()));
    assert_eq!(g.local_nnz(), k.local_nnz());
    assert_eq!(g.diagonal(), vec![0.5; 6]);
    plan.refill(2.0, &k, 1.0, &d, &mut g).unwrap();
    assert_eq!(g.diagonal(), vec![5.5; 6]);
    assert!(plan.refill(1.0, &k, 1.0, &mm, &mut a).is_err());
    // K's pattern inside M's: the union, both maps
    let (u, plan) = DistCsr::linear_combination(&comm, 1.0, &d, 1.0, &k).unwrap();
    assert!(plan.a_pos.is_some() && plan.b_pos.is_some());
    assert_eq!(u.local_nnz(), k.local_nnz());
    assert_eq!(u.diagonal(), vec![3.5; 6]);
}

#[test]
fn extraction_and_index_sets() {
    let comm = Comm::single();
    let (r, c, v) = lap(5);
    let m = RowMap::uniform(5, 1);
    let a = DistCsr::from_triplets(&comm, m.clone(), m.clone(), &r, &c, &v).unwrap();
    let b = IndexSet::from_global_list(&comm, m.clone(), &[4, 0]).unwrap();
    let i = b.complement(&comm);
    assert_eq!(i.local(), &[1, 2, 3]);
    let kii = a.extract(&comm, &i, &i, None).unwrap();
    assert_eq!(kii.nrows(), 3);
    assert_eq!(kii.diagonal(), vec![2.0; 3]);
    let kib = a.extract(&comm, &i, &b, None).unwrap();
    assert_eq!((kib.nrows(), kib.ncols()), (3, 2));
    assert_eq!(kib.row(0).collect::<Vec<_>>(), vec![(0, -1.0)]);
    assert_eq!(kib.row(2).collect::<Vec<_>>(), vec![(1, -1.0)]);
    assert!(matches!(IndexSet::from_global_list(&comm, m.clone(), &[1, 1]), Err(DistError::DuplicateIndex { index: 1 })));
    assert!(matches!(IndexSet::from_global_list(&comm, m, &[9]), Err(DistError::RowOutOfRange { .. })));
}
