//! Tests of the Matrix Market reader and writer.

use super::*;

fn tmpdir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("femor-mtx-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn err_of(content: &[u8]) -> String {
    let d = tmpdir("err");
    let p = d.join(format!("x{}.mtx", content.len()));
    std::fs::write(&p, content).unwrap();
    let e = read_matrix(&Comm::single(), &p, Triangle::Both).unwrap_err().to_string();
    std::fs::remove_file(&p).unwrap();
    e
}

#[test]
fn bad_inputs_have_clear_errors() {
    let h = "%%MatrixMarket matrix coordinate real general\n";
    assert!(err_of(b"").contains(":1: empty file"));
    assert!(err_of(b"1 2 3\n").contains("banner"));
    assert!(err_of(b"%%MatrixMarket matrix array real general\n2 2\n").contains("coordinate"));
    assert!(err_of(format!("{h}% c\n").as_bytes()).contains("before the size line"));
    let e = err_of(format!("{h}2 2 3\n1 1 1.0\n2 2 2.0\n").as_bytes());
    assert!(e.contains("announces 3 entries, the file holds 2 (truncated?)"), "{e}");
    let e = err_of(format!("{h}2 2 1\n1 1 1.0\n2 2 2.0\n").as_bytes());
    assert!(e.contains("announces 1 entries, the file holds 2"), "{e}");
    let e = err_of(format!("{h}2 2 2\n1 1 1.0\n3 1 2.0\n").as_bytes());
    assert!(e.contains(":4:") && e.contains("outside the 2 × 2"), "{e}");
    let e = err_of(format!("{h}2 2 2\n1 1 1.0\n0 1 2.0\n").as_bytes());
    assert!(e.contains(":4:") && e.contains("1-based"), "{e}");
    let e = err_of(format!("{h}2 2 2\n1 1 nan\n2 1 2.0\n").as_bytes());
    assert!(e.contains(":3:") && e.contains("not finite"), "{e}");
    let e = err_of(format!("{h}2 2 2\n1 1 inf\n2 1 2.0\n").as_bytes());
    assert!(e.contains("not finite"), "{e}");
    let e = err_of(b"%%MatrixMarket matrix coordinate real symmetric\n2 2 2\n1 1 1.0\n1 2 2.0\n");
    assert!(e.contains(":4:") && e.contains("above the diagonal"), "{e}");
    let e = err_of(format!("{h}2 2 1\n1 1 1.0 7\n").as_bytes());
    assert!(e.contains("unexpected text"), "{e}");
    let e = err_of(format!("{h}2 2 1\n1 1\n").as_bytes());
    assert!(e.contains("expected a value"), "{e}");
    let d = tmpdir("dir");
    let e = read_matrix(&Comm::single(), &d, Triangle::Both).unwrap_err().to_string();
    assert!(e.contains("is a directory"), "{e}");
}

#[test]
fn truncated_gzip_is_an_error() {
    let d = tmpdir("gz");
    let mut body = String::from("%%MatrixMarket matrix coordinate real general\n300 300 300\n");
    for i in 1..=300 {
        body.push_str(&format!("{i} {i} {}.5\n", i));
    }
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(body.as_bytes()).unwrap();
    let gz = enc.finish().unwrap();
    let p = d.join("a.mtx.gz");
    std::fs::write(&p, &gz).unwrap();
    let a = read_matrix(&Comm::single(), &p, Triangle::Both).unwrap();
    assert_eq!(a.diagonal()[299], 300.5);
    std::fs::write(&p, &gz[..gz.len() / 2]).unwrap();
    let e = read_matrix(&Comm::single(), &p, Triangle::Both).unwrap_err().to_string();
    assert!(e.contains("truncated or corrupt") || e.contains("truncated?"), "{e}");
}

#[test]
fn round_trip_symmetric_pattern_integer() {
    let d = tmpdir("rt");
    let p = d.join("s.mtx");
    std::fs::write(&p, "%%MatrixMarket matrix coordinate real symmetric\n% c\n3 3 4\n1 1 2\n2 1 -1e0\n3 3 4.25\n3 2 1.5D-1\n")
        .unwrap();
    let comm = Comm::single();
    let a = read_matrix(&comm, &p, Triangle::Both).unwrap();
    assert_eq!(a.global_nnz(&comm), 6);
    let lower = read_matrix(&comm, &p, Triangle::Lower).unwrap();
    assert_eq!(lower.global_nnz(&comm), 4);
    let q = d.join("out.mtx");
    write_matrix(&comm, &a, &q, "round trip").unwrap();
    let b = read_matrix(&comm, &q, Triangle::Both).unwrap();
    for i in 0..3 {
        let mut x: Vec<_> = a.row(i).collect();
        let mut y: Vec<_> = b.row(i).collect();
        x.sort_by_key(|e| e.0);
        y.sort_by_key(|e| e.0);
        assert_eq!(x, y);
    }
    std::fs::write(&p, "%%MatrixMarket matrix coordinate pattern general\n2 3 2\n1 3\n2 1\n").unwrap();
    let pa = read_matrix(&comm, &p, Triangle::Both).unwrap();
    assert_eq!((pa.nrows(), pa.ncols(), pa.row(0).collect::<Vec<_>>()), (2, 3, vec![(2, 1.0)]));
    std::fs::write(&p, "%%MatrixMarket matrix coordinate integer general\n1 1 1\n1 1 -7\n").unwrap();
    assert_eq!(read_matrix(&comm, &p, Triangle::Both).unwrap().diagonal(), vec![-7.0]);
}
