//! Bad input to `import_mtx` / `import_calculix`: every case a clear error naming the file,
//! line, DOF or node; no panic and no output.

use std::path::{Path, PathBuf};

use femor_distmat::Comm;
use femor_io::import::{import_calculix, import_mtx, CalculixImport, ImportOptions, MtxImport};

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("femor-badimp-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(d: &Path, name: &str, text: &str) -> PathBuf {
    let p = d.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const SYM: &str = "%%MatrixMarket matrix coordinate real symmetric\n";

fn k3(d: &Path) -> PathBuf {
    write(d, "k.mtx", &format!("{SYM}3 3 5\n1 1 2\n2 1 -1\n2 2 2\n3 2 -1\n3 3 2\n"))
}

fn err(spec: &MtxImport, opts: &ImportOptions) -> String {
    import_mtx(&Comm::single(), spec, opts).map(|_| ()).unwrap_err().to_string()
}

#[test]
fn k_and_m_of_different_sizes() {
    let d = dir("size");
    let m = write(&d, "m.mtx", &format!("{SYM}2 2 2\n1 1 1\n2 2 1\n"));
    let e = err(&MtxImport { k: k3(&d), m, ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("k.mtx") && e.contains("m.mtx") && e.contains("3 × 3") && e.contains("2 × 2"), "{e}");
}

#[test]
fn non_symmetric_k_is_refused_or_warned_with_the_measured_error() {
    let d = dir("sym");
    let kg = write(&d, "kg.mtx", "%%MatrixMarket matrix coordinate real general\n2 2 4\n1 1 2\n1 2 -1\n2 1 -1.5\n2 2 2\n");
    let m = write(&d, "m.mtx", &format!("{SYM}2 2 2\n1 1 1\n2 2 1\n"));
    let e = err(&MtxImport { k: kg, m: m.clone(), ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("kg.mtx") && e.contains("not symmetric") && e.contains("2.500e-1"), "{e}");
    // within the tolerance: accepted, symmetrized, and the measured error is reported
    let kn =
        write(&d, "kn.mtx", "%%MatrixMarket matrix coordinate real general\n2 2 4\n1 1 2\n1 2 -1\n2 1 -1.0000000002\n2 2 2\n");
    let (model, rep) =
        import_mtx(&Comm::single(), &MtxImport { k: kn, m, ..Default::default() }, &ImportOptions::default()).unwrap();
    assert!(rep.symmetry_error_k > 0.0 && rep.warnings.iter().any(|w| w.contains("not exactly symmetric")), "{rep:?}");
    assert!(model.k.is_symmetric());
}

#[test]
fn zero_rows_of_m_name_the_nodes() {
    let d = dir("mass");
    let m = write(&d, "m.mtx", &format!("{SYM}3 3 2\n1 1 1\n2 2 1\n"));
    let e = err(&MtxImport { k: k3(&d), m: m.clone(), ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("zero row in M") && e.contains("DOF 2 (node 1 dir 3)") && e.contains("--allow-massless"), "{e}");
    let ok = import_mtx(
        &Comm::single(),
        &MtxImport { k: k3(&d), m, ..Default::default() },
        &ImportOptions { allow_massless: true, ..Default::default() },
    );
    assert!(ok.is_ok());
    // zero in K and M: an orphan node
    let k = write(&d, "k2.mtx", &format!("{SYM}3 3 3\n1 1 2\n2 1 -1\n2 2 2\n"));
    let m = write(&d, "m2.mtx", &format!("{SYM}3 3 2\n1 1 1\n2 2 1\n"));
    let e = err(&MtxImport { k, m, ..Default::default() }, &ImportOptions { allow_massless: true, ..Default::default() });
    assert!(e.contains("orphan") && e.contains("DOF 2"), "{e}");
}

#[test]
fn sets_with_unknown_dof_or_nodes() {
    let d = dir("sets");
    let m = write(&d, "m.mtx", &format!("{SYM}3 3 3\n1 1 1\n2 2 1\n3 3 1\n"));
    let s = write(&d, "iface.txt", "# interface\n0\n7\n");
    let e = err(
        &MtxImport { k: k3(&d), m: m.clone(), sets: vec![("interface".into(), s)], ..Default::default() },
        &ImportOptions::default(),
    );
    assert!(e.contains("iface.txt:3:") && e.contains("DOF 7 is out of range"), "{e}");
    let s = write(&d, "dup.txt", "1\n1\n");
    let e =
        err(&MtxImport { k: k3(&d), m: m.clone(), sets: vec![("x".into(), s)], ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("dup.txt") && e.contains("twice"), "{e}");
    // a CalculiX deck set naming a node that has no DOF
    write(&d, "job.dof", "1.1\n1.2\n2.1\n");
    write(&d, "job.sti", "1 1 2.0\n1 2 -1.0\n2 2 2.0\n3 3 5\n");
    write(&d, "job.mas", "1 1 1.0\n2 2 1.0\n3 3 1.0\n");
    let inp = write(&d, "job.inp", "*NODE\n1, 0, 0, 0\n2, 1, 0, 0\n9, 2, 0, 0\n*NSET, NSET=IFACE\n1, 9\n");
    let spec = CalculixImport { job: d.join("job"), inp: Some(inp), sets: vec![], nsets: vec!["IFACE".into()] };
    let e = import_calculix(&Comm::single(), &spec, &ImportOptions::default()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("IFACE") && e.contains("node 9"), "{e}");
    let spec = CalculixImport { nsets: vec!["NOPE".into()], ..spec };
    let e = import_calculix(&Comm::single(), &spec, &ImportOptions::default()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("NOPE") && e.contains("IFACE"), "{e}");
}
