//! The fuzz targets: one per parser of femor's inputs, each with valid seeds written from
//! the format, working in its own scratch directory.

use std::path::Path;

use femor_distmat::Comm;
use femor_io::generate::{generate, ElementKind, GeneratorSpec, Shape};
use femor_io::import::{import_mtx, ImportOptions, MtxImport};
use femor_io::mtx::{read_matrix, Triangle};

use super::helpers::{dict, outcome, slot};
use super::{Outcome, Rng, Target};

const MTX_SYM: &str =
    "%%MatrixMarket matrix coordinate real symmetric\n% comment\n4 4 6\n1 1 4.0\n2 1 -1.0\n2 2 4.0\n3 3 2.5e0\n4 3 -1\n4 4 3\n";
const MTX_GEN: &str = "%%MatrixMarket matrix coordinate real general\n3 3 5\n1 1 2\n1 2 -1\n2 1 -1\n2 2 2\n3 3 1\n";
const MTX_PAT: &str = "%%MatrixMarket matrix coordinate pattern symmetric\n3 3 3\n1 1\n2 2\n3 3\n";
const MTX_INT: &str = "%%MatrixMarket matrix coordinate integer general\n2 2 2\n1 1 3\n2 2 -4\n";

fn mtx(dir: &Path) -> Target {
    let p = slot(dir, "fuzz.mtx");
    Target {
        name: "matrix-market",
        seeds: [MTX_SYM, MTX_GEN, MTX_PAT, MTX_INT].iter().map(|s| s.as_bytes().to_vec()).collect(),
        dict: dict(&[
            "%%MatrixMarket",
            "matrix",
            "coordinate",
            "array",
            "real",
            "pattern",
            "complex",
            "symmetric",
            "general",
            "% x\n",
        ]),
        names: Some("fuzz.mtx".into()),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(read_matrix(&Comm::single(), &p, Triangle::Both))
        }),
    }
}

const STI: &str = "1 1 4.0\n1 2 -1.0\n2 2 4.0\n2 3 -1.0\n3 3 4.0\n";
const MAS: &str = "1 1 1.0\n2 2 1.0\n3 3 1.0\n";
const DOF: &str = "1.1\n1.2\n2.1\n";

/// `which` of the job's `.sti`, `.mas`, `.dof` is fuzzed; the others stay valid.
fn calculix(dir: &Path, which: &'static str) -> Target {
    let d = dir.join(format!("ccx-{which}"));
    std::fs::create_dir_all(&d).expect("scratch directory");
    let job = d.join("job");
    for (ext, text) in [("sti", STI), ("mas", MAS), ("dof", DOF)] {
        std::fs::write(d.join(format!("job.{ext}")), text).expect("scratch file");
    }
    let seed = match which {
        "sti" => STI,
        "mas" => MAS,
        _ => DOF,
    };
    let p = d.join(format!("job.{which}"));
    Target {
        name: match which {
            "sti" => "calculix-sti",
            "mas" => "calculix-mas",
            _ => "calculix-dof",
        },
        seeds: vec![seed.as_bytes().to_vec()],
        dict: dict(&["1 1 ", ".1", ".4", ".7", "0.0"]),
        // a fuzzed .dof may be refused through the .sti it no longer fits: any job file
        names: Some("/job.".into()),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(femor_io::calculix::read_matrices(&Comm::single(), &job))
        }),
    }
}

const DECK: &str = "** a deck\n*NODE, NSET=NALL\n1, 0., 0., 0.\n2, 1.0, 0, 0\n3, 1, 1, 0\n*NSET, NSET=A\n1, 3,\n\
*NSET,NSET=B, GENERATE\n1, 3, 2\n*nset, nset=C\nA, 2\n*INCLUDE, INPUT=inc.inp\n*ELEMENT, TYPE=C3D4\n1, 1, 2, 3, 1\n\
*ELEMENT, TYPE=C3D10, ELSET=E\n2, 1, 2, 3, 10,\n1, 2, 3, 1, 2, 3\n*ELEMENT, TYPE=B31\n3, 1, 2\n*ELEMENT, TYPE=S8R\n4, 1, 2, 3, 10, 1, 2, 3, 10\n";

fn deck(dir: &Path) -> Target {
    let d = dir.join("deck");
    std::fs::create_dir_all(&d).expect("scratch directory");
    std::fs::write(d.join("inc.inp"), "*NODE\n10, 0, 0, 1\n*NSET, NSET=I\n10\n").expect("scratch file");
    let p = d.join("fuzz.inp");
    Target {
        name: "deck-node-nset",
        seeds: vec![DECK.as_bytes().to_vec()],
        dict: dict(&[
            "*NODE",
            "*NSET, NSET=",
            "*NSET, NSET=G, GENERATE\n",
            "*INCLUDE, INPUT=",
            "inc.inp",
            "fuzz.inp",
            "NSET=",
            "**",
            "\n*",
            "GENERATE",
            "*ELEMENT, TYPE=C3D20R\n",
            "*ELEMENT, TYPE=",
            "C3D6",
            ", ",
        ]),
        names: None,
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(femor_io::calculix::read_deck(&p))
        }),
    }
}

/// The CSV tables of a Matrix Market import: `which` is "dofs", "nodes" or "set".
fn csv(dir: &Path, which: &'static str) -> Target {
    let d = dir.join(format!("csv-{which}"));
    std::fs::create_dir_all(&d).expect("scratch directory");
    let (k, m) = (d.join("k.mtx"), d.join("m.mtx"));
    std::fs::write(&k, "%%MatrixMarket matrix coordinate real symmetric\n3 3 5\n1 1 2\n2 1 -1\n2 2 2\n3 2 -1\n3 3 2\n")
        .expect("scratch file");
    std::fs::write(&m, "%%MatrixMarket matrix coordinate real symmetric\n3 3 3\n1 1 1\n2 2 1\n3 3 1\n").expect("scratch file");
    let dofs = d.join("dofs.csv");
    let nodes = d.join("nodes.csv");
    let set = d.join("set.txt");
    std::fs::write(&dofs, "dof,node,dir\n0,1,1\n1,1,2\n2,1,3\n").expect("scratch file");
    std::fs::write(&nodes, "id,x,y,z\n1,0,0,0\n").expect("scratch file");
    std::fs::write(&set, "# set\n0\n2\n").expect("scratch file");
    let (seed, p, name) = match which {
        "dofs" => ("dof,node,dir\n0,1,1\n1,1,2\n2,1,3\n", dofs.clone(), "csv-dof-table"),
        "nodes" => ("id,x,y,z\n1,0,0,0\n2,1.5,-2e-3,1e3\n", nodes.clone(), "csv-node-table"),
        _ => ("# interface\n0\n2 # last\n", set.clone(), "set-file"),
    };
    Target {
        name,
        seeds: vec![seed.as_bytes().to_vec()],
        dict: dict(&["#", "\n1,1,1", ",1,", "id,x,y,z\n", "dof,node,dir\n"]),
        names: None,
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            let spec = MtxImport {
                k: k.clone(),
                m: m.clone(),
                nodes: Some(nodes.clone()),
                dofs: Some(dofs.clone()),
                sets: vec![("s".into(), set.clone())],
            };
            outcome(import_mtx(&Comm::single(), &spec, &ImportOptions::default()))
        }),
    }
}

const TOML: &str = "model = \"crank.h5\"\n[solver]\nordering = \"amd\"\nthreshold = 0.1\n[eigen]\nshift = -1e4\nblock_size = 4\n\
[[methods]]\nkind = \"modal\"\nn = 20\nstatic_correction = true\ninterface = \"interface\"\n[[methods]]\nkind = \"craig-bampton\"\n\
interface = \"interface\"\nn = 10\n[[methods]]\nkind = \"moment-matching\"\ninterface = \"interface\"\nfrequencies_hz = [100.0, 2000.0]\n\
moments = [2]\n[tfc]\npoints = 150\nf_max_hz = 3000.0\n[output]\nfile = \"out.h5\"\n";
const XML: &str = "<femor><model>crank.h5</model><methods><kind>modal</kind><n>20</n></methods>\
<tfc><points>40</points></tfc><output><file>out.h5</file><write_v>true</write_v></output></femor>";

fn config(xml: bool) -> Target {
    Target {
        name: if xml { "config-xml" } else { "config-toml" },
        seeds: vec![if xml { XML } else { TOML }.as_bytes().to_vec()],
        dict: dict(&[
            "[[methods]]\n",
            "[tfc]\n",
            "kind = ",
            "\"modal\"",
            "n = ",
            "= [",
            "]",
            "\"",
            "<methods>",
            "</methods>",
            "<n>",
            "</n>",
            "<femor>",
            "</femor>",
            "&amp;",
            "<!--",
            "-->",
        ]),
        names: Some("run.cfg".into()),
        parse: Box::new(move |b| {
            let text = String::from_utf8_lossy(b);
            outcome(if xml {
                femor_io::config::RunConfig::from_xml_str(&text, "run.cfg")
            } else {
                femor_io::config::RunConfig::from_toml_str(&text, "run.cfg")
            })
        }),
    }
}

fn sid(dir: &Path) -> Target {
    use femor_io::sid::{read_sid, sid_text, M1Order, Sid, SidNode, Taylor};
    let nq = 2;
    let mut s = Sid::new(nq, "fuzz body");
    s.mass = 2.5;
    let mut n = SidNode {
        id: 7,
        rframe: "body ref".into(),
        origin: Taylor::zeros("origin", 1, 3, 1, nq, false),
        phi: Taylor::zeros("phi", 0, 3, nq, nq, false),
        psi: Taylor::zeros("psi", 0, 3, nq, nq, false),
        ap: Taylor::zeros("AP", 1, 3, 3, nq, false),
    };
    n.ap.m0 = faer::Mat::identity(3, 3);
    n.phi.m0 = faer::Mat::from_fn(3, nq, |i, j| (i + j) as f64 * 0.25);
    s.nodes.push(n);
    s.ke.m0 = faer::Mat::from_fn(nq, nq, |i, j| if i == j { 1e4 } else { 0.0 });
    let text = sid_text(&s, M1Order::RowModeCol).expect("a valid SID");
    let p = slot(dir, "fuzz.SID_FEM");
    Target {
        name: "sid",
        seeds: vec![text.into_bytes()],
        dict: dict(&["part", "end part", "order", "nrow", "ncol", "nq", "new node", "end node", "D+00", "D-03", "m0", "m1"]),
        names: Some("fuzz.SID_FEM".into()),
        parse: Box::new(move |b| {
            std::fs::write(&p, b).expect("scratch file");
            outcome(read_sid(&p, M1Order::RowModeCol))
        }),
    }
}

/// Model files: a valid one with one dataset element, attribute or length changed, a
/// dataset removed, or the file cut short. The input bytes only drive the choice (the
/// HDF5 container itself is the HDF5 library's to parse).
fn hdf5_model(dir: &Path) -> Result<Target, String> {
    let comm = Comm::single();
    let model = generate(&comm, &GeneratorSpec::new(Shape::Bar, ElementKind::Hex20, 300)).map_err(|e| e.to_string())?;
    let base = dir.join("valid.h5");
    femor_io::h5store::write_model(&comm, &model, &base).map_err(|e| e.to_string())?;
    let bytes = std::fs::read(&base).map_err(|e| e.to_string())?;
    let p = slot(dir, "fuzz-model.h5");
    Ok(Target {
        name: "hdf5-model",
        seeds: vec![vec![0u8; 8]],
        dict: vec![],
        names: Some("fuzz-model.h5".into()),
        parse: Box::new(move |b| {
            let seed = b.iter().fold(0x1234_5678u64, |h, &c| h.wrapping_mul(257).wrapping_add(c as u64));
            if let Err(e) = corrupt_model(&bytes, &p, &mut Rng::new(seed)) {
                return Outcome::Rejected(format!("fuzz-model.h5: (could not corrupt: {e})"));
            }
            outcome(femor_io::h5store::read_model(&Comm::single(), &p))
        }),
    })
}

/// Writes `valid` to `p`, then changes one thing in it.
fn corrupt_model(valid: &[u8], p: &Path, rng: &mut Rng) -> Result<(), String> {
    const DATASETS: &[&str] = &[
        "K/indptr",
        "K/indices",
        "K/data",
        "M/indptr",
        "M/indices",
        "M/data",
        "dofs/node",
        "dofs/direction",
        "nodes/id",
        "nodes/coords",
    ];
    const VALUES: &[f64] = &[0.0, -1.0, 1.0, 1e300, f64::NAN, f64::INFINITY, 3.0, 4294967296.0, 1.8e19];
    std::fs::write(p, valid).map_err(|e| e.to_string())?;
    let op = rng.below(10);
    if op == 0 {
        let cut = rng.below(valid.len());
        return std::fs::write(p, &valid[..cut]).map_err(|e| e.to_string());
    }
    let f = hdf5::File::open_rw(p).map_err(|e| e.to_string())?;
    let name = DATASETS[rng.below(DATASETS.len())];
    let value = VALUES[rng.below(VALUES.len())];
    match op {
        1 => {
            let n = [0u64, 1, 5, u64::MAX, 1 << 40][rng.below(5)];
            f.attr("n").and_then(|a| a.write_scalar(&n)).map_err(|e| e.to_string())
        }
        2 => f.unlink(name).map_err(|e| e.to_string()),
        3 => {
            // the dataset replaced by a shorter or longer one
            let ds = f.dataset(name).map_err(|e| e.to_string())?;
            let len = ds.size();
            drop(ds);
            f.unlink(name).map_err(|e| e.to_string())?;
            let new_len = [0, len.saturating_sub(1), len + 1, len / 2][rng.below(4)];
            f.new_dataset::<u64>().shape(new_len).create(name).map(|_| ()).map_err(|e| e.to_string())
        }
        _ => {
            let ds = f.dataset(name).map_err(|e| e.to_string())?;
            let len = ds.size();
            if len == 0 {
                return Ok(());
            }
            let at = rng.below(len);
            if name.ends_with("data") || name.ends_with("coords") {
                ds.write_slice(&[value], at..at + 1).map_err(|e| e.to_string())
            } else if name.ends_with("direction") {
                ds.write_slice(&[[0u8, 7, 255][rng.below(3)]], at..at + 1).map_err(|e| e.to_string())
            } else {
                let v = [0u64, 1, u64::MAX, len as u64, len as u64 + 1, rng.next_u64() % 1000][rng.below(6)];
                ds.write_slice(&[v], at..at + 1).map_err(|e| e.to_string())
            }
        }
    }
}

/// Every target, with its scratch files under `dir`.
pub fn all(dir: &Path) -> Result<Vec<Target>, String> {
    std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
    Ok(vec![
        mtx(dir),
        calculix(dir, "sti"),
        calculix(dir, "mas"),
        calculix(dir, "dof"),
        deck(dir),
        csv(dir, "dofs"),
        csv(dir, "nodes"),
        csv(dir, "set"),
        config(false),
        config(true),
        sid(dir),
        hdf5_model(dir)?,
        super::fe_targets::op4_target(dir, false),
        super::fe_targets::op4_target(dir, true),
        super::fe_targets::hb_target(dir),
        super::fe_targets::abaqus_target(dir),
        super::fe_targets::mapping_target(dir),
        super::fe_targets::load_pattern_target(dir),
    ])
}
