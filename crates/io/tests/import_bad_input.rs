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

fn m3(d: &Path) -> PathBuf {
    write(d, "m.mtx", &format!("{SYM}3 3 3\n1 1 1\n2 2 1\n3 3 1\n"))
}

#[test]
fn dof_and_node_tables_that_contradict_themselves_are_refused_with_the_line() {
    let d = dir("tables");
    let go = |dofs: &str, nodes: Option<&str>| {
        let dp = write(&d, "dofs.csv", dofs);
        let np = nodes.map(|t| write(&d, "nodes.csv", t));
        err(&MtxImport { k: k3(&d), m: m3(&d), dofs: Some(dp), nodes: np, ..Default::default() }, &ImportOptions::default())
    };
    // two DOF mapped to one (node, direction), with a blank line before it
    let e = go("dof,node,dir\n0,1,1\n\n1,1,2\n2,1,1\n", None);
    assert!(e.contains("dofs.csv:5:") && e.contains("DOF 2 and DOF 0 (line 2)") && e.contains("node 1 direction 1"), "{e}");
    let e = go("dof,node,dir\n0,1,1\n1,1,2\n0,1,3\n", None);
    assert!(e.contains("dofs.csv:4:") && e.contains("DOF 0 is listed again (first on line 2)"), "{e}");
    // ids are integers, not floats
    let e = go("dof,node,dir\n0,1,1\n1,1,2\n2.5,1,3\n", None);
    assert!(e.contains("dofs.csv:4:") && e.contains("field 1") && e.contains("\"2.5\""), "{e}");
    let e = go("dof,node,dir\n0,1,1\n1,1,2\n2,1,7\n", None);
    assert!(e.contains("dofs.csv:4:") && e.contains("direction 7"), "{e}");
    // a node twice with other coordinates; the same coordinates twice are accepted
    let dofs = "dof,node,dir\n0,1,1\n1,1,2\n2,1,3\n";
    let e = go(dofs, Some("id,x,y,z\n1,0,0,0\n1,0,0,1e-3\n"));
    assert!(e.contains("nodes.csv:3:") && e.contains("node 1 is listed again with other coordinates"), "{e}");
    let dp = write(&d, "dofs.csv", dofs);
    let np = write(&d, "nodes.csv", "id,x,y,z\n1,0,0,0\n1,0,0,0\n");
    let spec = MtxImport { k: k3(&d), m: m3(&d), dofs: Some(dp), nodes: Some(np), ..Default::default() };
    assert!(import_mtx(&Comm::single(), &spec, &ImportOptions::default()).is_ok());
}

#[test]
fn set_names_twice_or_unstorable_and_negative_mass_are_refused() {
    let d = dir("names");
    let s = write(&d, "s.txt", "0\n");
    let sets = vec![("iface".to_string(), s.clone()), ("iface".to_string(), s.clone())];
    let e = err(&MtxImport { k: k3(&d), m: m3(&d), sets, ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("\"iface\" is given twice"), "{e}");
    let sets = vec![("a/b".to_string(), s)];
    let e = err(&MtxImport { k: k3(&d), m: m3(&d), sets, ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("\"a/b\"") && e.contains("'/'"), "{e}");
    let m = write(&d, "mneg.mtx", &format!("{SYM}3 3 3\n1 1 1\n2 2 -78.5\n3 3 1\n"));
    let e = err(&MtxImport { k: k3(&d), m, ..Default::default() }, &ImportOptions::default());
    assert!(e.contains("mneg.mtx") && e.contains("negative diagonal") && e.contains("DOF 1 (node 1 dir 2)"), "{e}");
}

#[test]
fn duplicate_entries_are_summed_and_noted_in_the_model() {
    let d = dir("dups");
    let k = write(&d, "kd.mtx", &format!("{SYM}3 3 6\n1 1 1\n1 1 1\n2 1 -1\n2 2 2\n3 2 -1\n3 3 2\n"));
    let (model, rep) =
        import_mtx(&Comm::single(), &MtxImport { k, m: m3(&d), ..Default::default() }, &ImportOptions::default()).unwrap();
    let note = "kd.mtx: 1 entries repeat an earlier (row, column) and were summed into it";
    assert!(rep.warnings.iter().any(|w| w.contains(note)), "{rep:?}");
    assert!(model.provenance.notes.iter().any(|w| w.contains(note)), "{:?}", model.provenance);
    assert_eq!(model.k.row(0).find(|e| e.0 == 0).unwrap().1, 2.0);
}
