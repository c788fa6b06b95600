//! Fuzz targets of the FE codes' matrix formats: Nastran OP4 (ASCII and binary),
//! Harwell–Boeing, Abaqus matrix output and ANSYS's `.mapping`, and the force patterns of
//! `--input`, each from valid seeds written from the format.

use std::path::Path;

use femor_io::fe_formats::{abaqus, dofmap, hb, op4};

use super::helpers::{dict, outcome, slot};
use super::Target;

const OP4_DENSE: &str = "       2       2       6       2KAAX    1P,3E23.16\n       1       1       2\n 2.0000000000000000E+00-1.0000000000000000E+00\n       2       1       2\n-1.0000000000000000E+00 2.0000000000000000E+00\n       3       1       1\n 1.0000000000000000E+00\n";
const OP4_SPARSE: &str = "       2       2       6       2KAAX    1P,3E23.16\n       1       0       5\n  196609\n 2.0000000000000000E+00\n       2       0       5\n  196610\n 2.0000000000000000E+00\n       3       1       1\n 1.0000000000000000E+00\n";
const OP4_BIGMAT: &str = "       2      -2       6       1KAAX    1P,5E16.9\n       1       0       3\n       2       1\n 2.000000000E+00\n       2       0       3\n       2       2\n 3.000000000E+00\n       3       1       1\n 1.000000000E+00\n";

/// A binary OP4 (little-endian, double, sparse) of a 2 × 2 diagonal.
fn op4_binary_seed() -> Vec<u8> {
    let mut out = Vec::new();
    let rec = |out: &mut Vec<u8>, w: &[u8]| {
        out.extend_from_slice(&(w.len() as u32).to_le_bytes());
        out.extend_from_slice(w);
        out.extend_from_slice(&(w.len() as u32).to_le_bytes());
    };
    let ints = |v: &[i32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let mut h = ints(&[2, 2, 6, 2]);
    h.extend_from_slice(b"KAAX    ");
    rec(&mut out, &h);
    for (j, v) in [(1, 2.0f64), (2, 3.0)] {
        let mut c = ints(&[j, 0, 3, j + 65536 * 3]);
        c.extend_from_slice(&v.to_le_bytes());
        rec(&mut out, &c);
    }
    let mut e = ints(&[3, 1, 2]);
    e.extend_from_slice(&1.0f64.to_le_bytes());
    rec(&mut out, &e);
    out
}

pub(super) fn op4_target(dir: &Path, binary: bool) -> Target {
    let p = slot(dir, if binary { "fuzz-bin.op4" } else { "fuzz.op4" });
    let name = p.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    Target {
        name: if binary { "op4-binary" } else { "op4-ascii" },
        seeds: if binary {
            vec![op4_binary_seed()]
        } else {
            [OP4_DENSE, OP4_SPARSE, OP4_BIGMAT].iter().map(|s| s.as_bytes().to_vec()).collect()
        },
        dict: if binary {
            [0u32, 24, 48, 65536, u32::MAX, 0x8000_0000].iter().map(|w| w.to_le_bytes().to_vec()).collect()
        } else {
            dict(&["       0", "      -2", "KAAX    ", "1P,3E23.16", "1P,5D16.9", "E+00", "D+00", "  196609\n"])
        },
        names: Some(name),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(op4::read(&p, &["KAAX"]))
        }),
    }
}

const HB_RSA: &str = "femor fuzz seed                                                         KEY     \n             3             1             1             1             0\nRSA                        2             2             3             0\n(3I8)           (3I8)           (3E25.16)                               \n       1       3       4\n       1       2       2\n   2.0000000000000000E+00  -1.0000000000000000E+00   3.0000000000000000E+00\n";

pub(super) fn hb_target(dir: &Path) -> Target {
    let p = slot(dir, "fuzz.rsa");
    Target {
        name: "harwell-boeing",
        seeds: vec![HB_RSA.as_bytes().to_vec()],
        dict: dict(&["RSA", "RUA", "PSA", "CSA", "RSE", "(10I8)", "(1P,4D20.12)", "(3A25)", "(", ")"]),
        names: Some("fuzz.rsa".into()),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(hb::read(&p))
        }),
    }
}

const ABQ_LAB: &str = "** K\n1,1, 1,1, 2.0\n1,2, 1,1, -1.0\n1,2, 1,2, 2.0\n2,6, 1,2, 0.5\n2,6, 2,6, 1.0\n";
const ABQ_COO: &str = "1 1 2.0\n1 2 -1.0\n2 2 2.0\n";

pub(super) fn abaqus_target(dir: &Path) -> Target {
    let p = slot(dir, "fuzz_STIF1.mtx");
    Target {
        name: "abaqus-matrix",
        seeds: vec![ABQ_LAB.as_bytes().to_vec(), ABQ_COO.as_bytes().to_vec()],
        dict: dict(&["**", "*MATRIX", "7", "11", "1.0D+03"]),
        names: Some("fuzz_STIF1.mtx".into()),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(abaqus::read(&p))
        }),
    }
}

const MAPPING: &str = "Matrix Eqn   Node   DOF\n   1   7   UX\n   2   7   ROTZ\n   3   9   UY\n";

pub(super) fn mapping_target(dir: &Path) -> Target {
    let p = slot(dir, "fuzz.mapping");
    Target {
        name: "ansys-mapping",
        seeds: vec![MAPPING.as_bytes().to_vec()],
        dict: dict(&["UX", "UY", "UZ", "ROTX", "TEMP", "Matrix Eqn"]),
        names: Some("fuzz.mapping".into()),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(dofmap::read_ansys_mapping(&p, 3))
        }),
    }
}

/// The force-pattern CSV of `--input` (`node,direction,value,column`) against a small
/// generated bar: nodes and directions through its DOF table.
pub(super) fn load_pattern_target(dir: &Path) -> Target {
    use femor_distmat::Comm;
    use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
    use femor_io::loads::{read_load, Role};
    let p = slot(dir, "fuzz-loads.csv");
    let name = p.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let model = generate(&Comm::single(), &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 200)).expect("a small bar");
    let (a, b) = (model.dofs.node[0], model.dofs.node[model.n() - 1]);
    let seed = format!("node,direction,value,column\n{a},1,1.5,1\n{a},2,-2.0,2\n# sensor\n{b},3,1e3,2\n");
    Target {
        name: "load-pattern",
        seeds: vec![seed.into_bytes()],
        dict: dict(&[",", "\n", "#", "0", "7", "100000", &a.to_string(), &b.to_string()]),
        names: Some(name),
        parse: Box::new(move |bytes| {
            std::fs::write(&p, bytes).expect("scratch file");
            outcome(read_load(&Comm::single(), &p, Role::Input, &model))
        }),
    }
}
