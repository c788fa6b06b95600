//! `femor import` of the FE codes' matrix formats against the Matrix Market import of the
//! same model: the shared CalculiX crankshaft is written by writers that are not femor's
//! (pyNastran's OUTPUT4 writer, SciPy's Harwell–Boeing writer, and the published formats
//! in `fixtures/write_fe_formats.py`) and each file must import to the same K and M to the
//! last bit, the same DOF, nodes, sets and mass. Bad files stop with the file and the
//! line or record, and leave no output.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use femor_distmat::Comm;
use femor_io::FeModel;

mod common;
use common::*;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// The fixture files, written once per test run.
fn fixtures() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("femor-fe-formats-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let s = shared();
        let out = Command::new(python())
            .arg(root().join("apps/tests/fixtures/write_fe_formats.py"))
            .args([
                s.join("K.mtx.gz"),
                s.join("M.mtx.gz"),
                s.join("dofs.csv"),
                s.join("nodes.csv"),
                s.join("interface_nodes.txt"),
            ])
            .arg(&d)
            .output()
            .unwrap();
        assert!(out.status.success(), "fixture writer failed: {}", String::from_utf8_lossy(&out.stderr));
        d
    })
}

/// The tests that use the fixtures; the last one to pass removes them (hundreds of MB).
const USERS: usize = 3;
static PASSED: AtomicUsize = AtomicUsize::new(0);

fn passed() {
    if PASSED.fetch_add(1, Ordering::SeqCst) + 1 == USERS {
        let _ = std::fs::remove_dir_all(fixtures());
    }
}

/// `femor args…` in `dir`: exit status and stderr.
fn femor(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(FEMOR).current_dir(dir).args(args).env("FEMOR_MPI", "never").output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn import(dir: &Path, args: &[&str], out: &str) -> FeModel {
    let _ = std::fs::remove_file(dir.join(out));
    let mut a = vec!["import"];
    a.extend_from_slice(args);
    a.extend_from_slice(&["-o", out]);
    let (ok, err) = femor(dir, &a);
    assert!(ok, "{args:?}: {err}");
    femor_io::h5store::read_model(&Comm::single(), &dir.join(out)).unwrap()
}

fn rows(a: &femor_distmat::DistCsr) -> Vec<Vec<(usize, u64)>> {
    (0..a.local_nrows())
        .map(|i| {
            let mut r: Vec<(usize, u64)> = a.row(i).map(|(j, v)| (j, v.to_bits())).collect();
            r.sort_unstable();
            r
        })
        .collect()
}

/// Same K and M bit for bit, same DOF, nodes, sets and mass.
fn assert_same_model(a: &FeModel, b: &FeModel, what: &str) {
    assert_eq!(a.n(), b.n(), "{what}: DOF count");
    assert!(rows(&a.k) == rows(&b.k), "{what}: K differs");
    assert!(rows(&a.m) == rows(&b.m), "{what}: M differs");
    assert_eq!(a.dofs, b.dofs, "{what}: DOF table");
    assert_eq!(a.nodes, b.nodes, "{what}: nodes");
    assert_eq!(a.sets, b.sets, "{what}: sets");
    let comm = Comm::single();
    assert_eq!(a.total_mass(&comm).unwrap().to_bits(), b.total_mass(&comm).unwrap().to_bits(), "{what}: mass");
}

#[test]
fn every_writer_gives_the_matrix_market_model() {
    let d = fixtures();
    let s = shared();
    let p = |f: &str| s.join(f).display().to_string();
    let (k, m, nodes, dofs, iface) = (p("K.mtx.gz"), p("M.mtx.gz"), p("nodes.csv"), p("dofs.csv"), p("interface.txt"));
    let set = format!("interface={iface}");
    let reference = import(d, &["--k", &k, "--m", &m, "--nodes", &nodes, "--dofs", &dofs, "--set", &set], "ref.h5");
    let common = ["--nodes", nodes.as_str(), "--set", set.as_str()];
    let cases: Vec<(&str, Vec<&str>)> = vec![
        ("OP4 ASCII sparse, pyNastran, double", vec!["--op4", "sparse_double.op4", "--dof-map", "grids.csv"]),
        ("OP4 ASCII sparse, pyNastran, single type", vec!["--op4", "sparse_single.op4", "--dof-map", "grids.csv"]),
        (
            "OP4 ASCII BIGMAT, pyNastran, third matrix of three",
            vec!["--op4", "bigmat.op4", "--k-name", "kgg", "--m-name", "MGG", "--dof-map", &dofs],
        ),
        ("OP4 binary sparse, little-endian", vec!["--op4", "sparse_le.op4", "--dof-map", "grids.csv"]),
        ("OP4 binary BIGMAT, big-endian", vec!["--op4", "bigmat_be.op4", "--dof-map", "grids.csv"]),
        ("Harwell–Boeing RUA, SciPy", vec!["--hb-k", "k.rua", "--hb-m", "m.rua", "--dof-map", "grids.csv"]),
        ("Harwell–Boeing RSA with an ANSYS mapping", vec!["--hb-k", "k.rsa", "--hb-m", "m.rsa", "--mapping", "k.mapping"]),
    ];
    for (what, mut args) in cases {
        args.extend_from_slice(&common);
        assert_same_model(&import(d, &args, "x.h5"), &reference, what);
    }
    // Abaqus: nodes and the interface node set from the deck
    let deck = ["--inp", "job.inp", "--nset", "interface"];
    let mut a = vec!["--abaqus-k", "job_STIF1.mtx", "--abaqus-m", "job_MASS1.mtx"];
    a.extend_from_slice(&deck);
    assert_same_model(&import(d, &a, "x.h5"), &reference, "Abaqus MATRIX INPUT with its deck");
    let mut a = vec!["--abaqus-k", "coord_STIF1.mtx", "--abaqus-m", "coord_MASS1.mtx", "--dof-map", "grids.csv"];
    a.extend_from_slice(&deck);
    assert_same_model(&import(d, &a, "x.h5"), &reference, "Abaqus COORDINATE with a DOF map");
    // info names the source format and the command
    let out = Command::new(FEMOR).arg("info").arg(d.join("x.h5")).env("FEMOR_MPI", "never").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("Abaqus coordinate") && text.contains("femor import --abaqus-k coord_STIF1.mtx"), "{text}");
    passed();
}

#[test]
fn dense_columns_and_single_precision_give_their_twins() {
    let d = fixtures();
    let small = import(d, &["--k", "small_k.mtx", "--m", "small_m.mtx"], "small.h5");
    for f in ["small_dense.op4", "small_dense_le.op4"] {
        assert_same_model(&import(d, &["--op4", f], "s.h5"), &small, f);
    }
    let single = import(d, &["--k", "single_k.mtx", "--m", "single_m.mtx"], "single.h5");
    for f in ["single_be.op4", "single_bigmat_le.op4"] {
        assert_same_model(&import(d, &["--op4", f], "s.h5"), &single, f);
    }
    passed();
}

/// A copy of fixture `name` in `dir`, changed by `edit`.
fn edited(dir: &Path, name: &str, to: &str, edit: impl FnOnce(&mut Vec<u8>)) {
    let mut b = std::fs::read(fixtures().join(name)).unwrap();
    edit(&mut b);
    std::fs::write(dir.join(to), b).unwrap();
}

fn refused(dir: &Path, args: &[&str], expect: &[&str]) {
    let mut a = vec!["import"];
    a.extend_from_slice(args);
    a.extend_from_slice(&["-o", "bad.h5"]);
    let (ok, err) = femor(dir, &a);
    assert!(!ok, "{args:?} was accepted");
    for e in expect {
        assert!(err.contains(e), "{args:?}: expected {e:?} in {err}");
    }
    assert!(!dir.join("bad.h5").exists(), "{args:?} left its output");
    let left: Vec<_> =
        std::fs::read_dir(dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains(".tmp.")).collect();
    assert!(left.is_empty(), "{args:?} left {left:?}");
}

#[test]
fn bad_files_stop_with_the_file_and_the_place() {
    let d = std::env::temp_dir().join(format!("femor-fe-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    // OP4: a truncated ASCII file, a record length mismatch, an unknown name, a precision
    // that does not fit the data
    edited(&d, "small_dense.op4", "cut.op4", |b| {
        // drop the last column and the end record of MAAX, at a line boundary
        let lines = b.split(|&c| c == b'\n').count();
        let keep: Vec<&[u8]> = b.split(|&c| c == b'\n').take(lines - 3).collect();
        *b = keep.join(&b'\n');
    });
    refused(&d, &["--op4", "cut.op4"], &["cut.op4:", "ends before the end record of matrix MAAX"]);
    edited(&d, "small_dense.op4", "half.op4", |b| b.truncate(b.len() / 2));
    refused(&d, &["--op4", "half.op4"], &["half.op4:", "of matrix KAAX announces"]);
    edited(&d, "small_dense_le.op4", "len.op4", |b| {
        let first = 4 + 24 + 4; // the header record
        let len = u32::from_le_bytes(b[first..first + 4].try_into().unwrap()) as usize;
        b[first + 4 + len] ^= 1;
    });
    refused(&d, &["--op4", "len.op4"], &["len.op4", "record 2", "record length mismatch"]);
    edited(&d, "small_dense_le.op4", "names.op4", |_| {});
    refused(&d, &["--op4", "names.op4", "--k-name", "KXX"], &["names.op4", "no matrix named KXX; the file holds KAAX, MAAX"]);
    edited(&d, "small_dense_le.op4", "prec.op4", |b| b[16..20].copy_from_slice(&1i32.to_le_bytes()));
    refused(&d, &["--op4", "prec.op4"], &["prec.op4", "record 2", "outside 1..300"]);
    // Harwell–Boeing: a wrong type, a format femor does not read, a pattern file, a DOF
    // map that does not cover the matrix
    let hb = std::fs::read_to_string(fixtures().join("k.rsa")).unwrap();
    let mut lines: Vec<String> = hb.lines().map(str::to_string).collect();
    let with = |f: &dyn Fn(&mut Vec<String>), to: &str| {
        let mut l = lines.clone();
        f(&mut l);
        std::fs::write(d.join(to), l.join("\n") + "\n").unwrap();
    };
    with(&|l| l[2].replace_range(0..3, "XYZ"), "type.rsa");
    refused(&d, &["--hb-k", "type.rsa", "--hb-m", "type.rsa"], &["type.rsa:3:", "not a Harwell–Boeing matrix type"]);
    with(&|l| l[3] = l[3].replace("(3E25.16)", "(3A25)    "), "fmt.rsa");
    refused(&d, &["--hb-k", "fmt.rsa", "--hb-m", "fmt.rsa"], &["fmt.rsa:4:", "edit descriptor A"]);
    with(&|l| l[2].replace_range(0..3, "PSA"), "pat.rsa");
    refused(&d, &["--hb-k", "pat.rsa", "--hb-m", "pat.rsa"], &["pat.rsa:3:", "pattern without values"]);
    let map = std::fs::read_to_string(fixtures().join("k.mapping")).unwrap();
    let short: Vec<&str> = map.lines().collect();
    std::fs::write(d.join("short.mapping"), short[..short.len() - 1].join("\n")).unwrap();
    std::fs::copy(fixtures().join("k.rsa"), d.join("k.rsa")).unwrap();
    std::fs::copy(fixtures().join("m.rsa"), d.join("m.rsa")).unwrap();
    refused(
        &d,
        &["--hb-k", "k.rsa", "--hb-m", "m.rsa", "--mapping", "short.mapping"],
        &["short.mapping", "does not cover the matrix"],
    );
    lines.truncate(lines.len() - 5);
    std::fs::write(d.join("trunc.rsa"), lines.join("\n")).unwrap();
    refused(&d, &["--hb-k", "trunc.rsa", "--hb-m", "m.rsa"], &["trunc.rsa", "the file ends at line"]);
    // Abaqus: a DOF that is not a displacement or rotation
    std::fs::write(d.join("t_STIF1.mtx"), "** K\n1,1, 1,1, 2.0\n1,11, 1,1, 1.0\n").unwrap();
    refused(&d, &["--abaqus-k", "t_STIF1.mtx", "--abaqus-m", "t_STIF1.mtx"], &["t_STIF1.mtx:3:", "DOF 11"]);
    // a symmetric matrix stored whole must be symmetric
    std::fs::write(d.join("u_STIF1.mtx"), "1,1, 1,1, 2.0\n1,1, 1,2, 1.0\n1,2, 1,1, 3.0\n1,2, 1,2, 2.0\n").unwrap();
    std::fs::write(d.join("u_MASS1.mtx"), "1,1, 1,1, 1.0\n1,2, 1,2, 1.0\n").unwrap();
    refused(&d, &["--abaqus-k", "u_STIF1.mtx", "--abaqus-m", "u_MASS1.mtx"], &["u_STIF1.mtx", "not symmetric"]);
    std::fs::remove_dir_all(&d).unwrap();
    passed();
}

/// A Harwell–Boeing RSA file of `a`'s lower triangle (one rank's whole matrix).
fn write_rsa(path: &Path, a: &femor_distmat::DistCsr) {
    let n = a.local_nrows();
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for i in 0..n {
        for (j, v) in a.row(i) {
            if j <= i {
                cols[j].push((i, v));
            }
        }
    }
    let nnz: usize = cols.iter().map(Vec::len).sum();
    let mut ptr = vec![1usize];
    for c in &mut cols {
        c.sort_unstable_by_key(|e| e.0);
        ptr.push(ptr[ptr.len() - 1] + c.len());
    }
    let mut s = format!(
        "{:<72}{:<8}\n{:14}{:14}{:14}{:14}\nRSA{:11}{n:14}{n:14}{nnz:14}{:14}\n{:<16}{:<16}{:<20}\n",
        "mpi test",
        "K",
        n + 1 + 2 * nnz,
        n + 1,
        nnz,
        nnz,
        "",
        0,
        "(1I10)",
        "(1I10)",
        "(1E25.16)"
    );
    for p in &ptr {
        s.push_str(&format!("{p:10}\n"));
    }
    for c in &cols {
        for e in c {
            s.push_str(&format!("{:10}\n", e.0 + 1));
        }
    }
    for c in &cols {
        for e in c {
            s.push_str(&format!("{:25.16e}\n", e.1));
        }
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn ranks_import_the_same_model_and_report_an_error_once() {
    use femor_tests::{launch, Launched};
    let d = std::env::temp_dir().join(format!("femor-fe-mpi-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let (ok, err) = femor(&d, &["generate", "--shape", "bar", "--element", "hex20", "--dofs", "3000", "-o", "bar.h5"]);
    assert!(ok, "{err}");
    let bar = femor_io::h5store::read_model(&Comm::single(), &d.join("bar.h5")).unwrap();
    write_rsa(&d.join("k.rsa"), &bar.k);
    write_rsa(&d.join("m.rsa"), &bar.m);
    let one = import(&d, &["--hb-k", "k.rsa", "--hb-m", "m.rsa"], "one.h5");
    let run = |ranks: usize, args: &[&str]| {
        let Launched { status, stdout, stderr } = launch(FEMOR, ranks, args, std::time::Duration::from_secs(120)).unwrap();
        (status.map(|s| s.success()), stdout + &stderr)
    };
    for ranks in [2, 3] {
        let out = d.join(format!("r{ranks}.h5")).display().to_string();
        let (k, m) = (d.join("k.rsa").display().to_string(), d.join("m.rsa").display().to_string());
        let (status, text) = run(ranks, &["import", "--hb-k", &k, "--hb-m", &m, "-o", &out]);
        assert_eq!(status, Some(true), "{ranks} ranks: {text}");
        let many = femor_io::h5store::read_model(&Comm::single(), Path::new(&out)).unwrap();
        assert_same_model(&many, &one, &format!("{ranks} ranks"));
        // a bad file: the error once, with the file and line, and every rank stops
        let bad = d.join("bad.rsa");
        let text_k = std::fs::read_to_string(d.join("k.rsa")).unwrap().replacen("RSA", "RZZ", 1);
        std::fs::write(&bad, text_k).unwrap();
        let (status, text) = run(ranks, &["import", "--hb-k", &bad.display().to_string(), "--hb-m", &m, "-o", &out]);
        assert_eq!(status, Some(false), "{ranks} ranks: {text}");
        assert_eq!(text.matches("bad.rsa:3:").count(), 1, "{ranks} ranks: {text}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}
