//! Inputs B and outputs C from files through `femor generate`/`import`, `reduce` and
//! `tfc`: the transfer-function file read back and plotted with the README's Python
//! example, the damped transfer function, every bad input refused with no output file left
//! behind, and the same result on 2 ranks.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use femor_distmat::Comm;

mod common;
use common::*;

const FEMOR: &str = env!("CARGO_BIN_EXE_femor");

/// `femor args…` in `dir`: exit status, stdout and stderr.
fn femor(dir: &Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(FEMOR).current_dir(dir).args(args).env("FEMOR_MPI", "never").output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let (s, out, err) = femor(dir, args);
    assert!(s, "femor {}: {err}", args.join(" "));
    out
}

/// Fails naming `want`, and leaves `out` unwritten.
fn refused(dir: &Path, args: &[&str], want: &str, out: &str) {
    let (s, _, err) = femor(dir, args);
    assert!(!s && err.contains(want), "femor {}: expected an error with {want:?}, got {err}", args.join(" "));
    assert!(!dir.join(out).exists(), "femor {} left {out} behind", args.join(" "));
    let stray: Vec<_> =
        std::fs::read_dir(dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains(".tmp")).collect();
    assert!(stray.is_empty(), "temporary files left: {stray:?}");
}

/// The first ```python block after `heading` in the README.
fn readme_python(heading: &str) -> String {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let at = readme.find(heading).unwrap_or_else(|| panic!("README has no {heading:?}"));
    let rest = &readme[at..];
    let start = rest.find("```python\n").expect("a python block") + "```python\n".len();
    rest[start..start + rest[start..].find("```").unwrap()].to_string()
}

struct Cleanup(PathBuf);
impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A bar with 4 force columns (CSV) and 3 sensors (Matrix Market), and a second input
/// of 2 columns.
fn setup(tag: &str) -> (Cleanup, PathBuf) {
    let dir = std::env::temp_dir().join(format!("femor-cli-tf-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    ok(&dir, &["generate", "--shape", "bar", "--element", "hex20", "--dofs", "3000", "-o", "plain.h5"]);
    let model = femor_io::h5store::read_model(&Comm::single(), &dir.join("plain.h5")).unwrap();
    let n = model.n();
    let at = |g: usize| (model.dofs.node[g], model.dofs.dir[g]);
    let mut b = String::from("node,direction,value,column\n");
    for (c, g) in [(1, 100), (1, n / 2), (2, n / 3), (3, 2 * n / 3), (3, 50), (4, n - 1)] {
        let (node, dir) = at(g);
        b.push_str(&format!("{node},{dir},{}.5,{c}\n", c));
    }
    std::fs::write(dir.join("b.csv"), b).unwrap();
    let (node, d) = at(7);
    std::fs::write(
        dir.join("b2.csv"),
        format!("node,direction,value,column\n{node},{d},1.0,1\n{node},{d},1.0,2\n").replace("1.0,2", "2.0,2"),
    )
    .unwrap();
    std::fs::write(
        dir.join("c.mtx"),
        format!(
            "%%MatrixMarket matrix coordinate real general\n3 {n} 4\n1 11 1.0\n2 {} -2.0\n3 {} 1.0\n3 {n} 0.5\n",
            n / 4,
            n / 2
        ),
    )
    .unwrap();
    ok(
        &dir,
        &[
            "generate",
            "--shape",
            "bar",
            "--element",
            "hex20",
            "--dofs",
            "3000",
            "--input",
            "forces=b.csv",
            "--input",
            "pair=b2.csv",
            "--output",
            "sensors=c.mtx",
            "-o",
            "bar.h5",
        ],
    );
    std::fs::write(
        dir.join("run.toml"),
        "model = \"bar.h5\"\n[[methods]]\nkind = \"moment-matching\"\nfrequencies_hz = [200.0]\nmoments = [2]\n[[methods]]\nkind = \"craig-bampton\"\ninterface = \"interface\"\nn = 8\n[tfc]\ninputs = \"forces\"\noutputs = \"sensors\"\nf_min_hz = 20.0\nf_max_hz = 2000.0\nspacing = \"log\"\npoints = 12\nreference_modes = 0\n[output]\nfile = \"red.h5\"\n",
    )
    .unwrap();
    ok(&dir, &["reduce", "run.toml"]);
    let guard = Cleanup(dir.clone());
    (guard, dir)
}

#[test]
fn tf_file_is_written_read_back_and_plotted_by_the_readme_example() {
    let (_g, dir) = setup("file");
    let info = ok(&dir, &["info", "bar.h5"]);
    assert!(
        info.contains("input      forces: B with 4 column(s)") && info.contains("output     sensors: C with 3 row(s)"),
        "{info}"
    );
    let red = ["red-0-moment-matching-1x2.h5", "red-1-craig-bampton-8.h5"];
    let out = ok(
        &dir,
        &[
            "tfc",
            "bar.h5",
            red[0],
            red[1],
            "--f-min",
            "50",
            "--f-max",
            "400",
            "--points",
            "8",
            "--out",
            "tf.h5",
            "--plot",
            "G[2,3]",
            "--plot-dir",
            "plots",
            "--json",
        ],
    );
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((v["p"].as_u64(), v["q"].as_u64(), v["points"].as_u64()), (Some(4), Some(3), Some(8)), "{v}");
    assert_eq!(v["inputs"], "input:forces");
    assert!(dir.join("plots/G_2_3.svg").is_file());
    // at the expansion point the reduced model is exact
    let at = ok(&dir, &["tfc", "bar.h5", red[0], "--frequencies", "200", "--json"]);
    let at: serde_json::Value = serde_json::from_str(&at).unwrap();
    assert!(at["max"].as_f64().unwrap() < 1e-10, "{at}");
    // the README's example reads the file and plots it
    let script = readme_python("### Transfer functions on file");
    let py = Command::new(python()).current_dir(&dir).env("MPLBACKEND", "Agg").arg("-c").arg(&script).output().unwrap();
    assert!(py.status.success(), "README example: {}\n{script}", String::from_utf8_lossy(&py.stderr));
    assert!(dir.join("G_1_1.png").is_file(), "the README example writes G_1_1.png");
    // the layout as docs/hdf5-layout.md states it
    let check = "import h5py, numpy as np\nf = h5py.File('tf.h5')\nG = f['full/G'][()]\nassert G.shape == (8, 3, 4) and G.dtype == np.float64, G.shape\n\
assert len(f['frequencies_hz']) == 8 and list(f['reduced']) == ['red-0-moment-matching-1x2', 'red-1-craig-bampton-8']\n\
r = f['reduced/red-1-craig-bampton-8']\nassert r['G'].shape == G.shape and r['relative_error'].shape == (8,) and r.attrs['n'] > 0\n\
e = np.linalg.norm((G - r['G'][()]).reshape(8, -1), axis=1) / np.linalg.norm(G.reshape(8, -1), axis=1)\nassert np.allclose(e, r['relative_error'][()], rtol=1e-10)\n\
assert f.attrs['inputs'] == 'input:forces' and f.attrs['outputs'] == 'output:sensors' and list(f['input_labels'].asstr()) == ['forces[1]', 'forces[2]', 'forces[3]', 'forces[4]']\n";
    let py = Command::new(python()).current_dir(&dir).arg("-c").arg(check).output().unwrap();
    assert!(py.status.success(), "layout: {}", String::from_utf8_lossy(&py.stderr));
    // damped: complex G in the file
    ok(
        &dir,
        &[
            "tfc",
            "bar.h5",
            red[0],
            "--frequencies",
            "100,200",
            "--rayleigh",
            "2.0,1e-6",
            "--out",
            "tfd.h5",
            "--plot",
            "G[1,1]",
            "--plot-dir",
            "plots",
        ],
    );
    assert!(dir.join("plots/G_1_1_phase.svg").is_file());
    let check = "import h5py, numpy as np\nf = h5py.File('tfd.h5')\nG = f['full/G'][()]\nassert G.dtype == np.complex128 and G.shape == (2, 3, 4)\nassert abs(G.imag).max() > 0\nassert f.attrs['damping'] == '{\"rayleigh\":[2.0,1e-6]}', f.attrs['damping']\n";
    let py = Command::new(python()).current_dir(&dir).arg("-c").arg(check).output().unwrap();
    assert!(py.status.success(), "damped file: {}", String::from_utf8_lossy(&py.stderr));
}

#[test]
fn bad_inputs_outputs_and_bands_are_refused_leaving_no_file() {
    let (_g, dir) = setup("bad");
    let red = "red-0-moment-matching-1x2.h5";
    std::fs::write(dir.join("bad.csv"), "node,direction,value,column\n99999999,1,1.0,1\n").unwrap();
    refused(
        &dir,
        &["generate", "--shape", "bar", "--dofs", "3000", "--input", "f=bad.csv", "-o", "x.h5"],
        "bad.csv:2: node 99999999 is not in the model",
        "x.h5",
    );
    std::fs::write(dir.join("nan.mtx"), "%%MatrixMarket matrix coordinate real general\n3075 1 1\n1 1 nan\n").unwrap();
    refused(&dir, &["generate", "--shape", "bar", "--dofs", "3000", "--input", "f=nan.mtx", "-o", "x.h5"], "not finite", "x.h5");
    refused(
        &dir,
        &["generate", "--shape", "bar", "--dofs", "3000", "--input", "f=b.csv", "--input", "f=b2.csv", "-o", "x.h5"],
        "given twice",
        "x.h5",
    );
    let tfc = |extra: &[&str]| -> Vec<String> {
        ["tfc", "bar.h5", red, "--out", "t.h5"].iter().chain(extra).map(|s| s.to_string()).collect()
    };
    for (extra, want) in [
        (&["--f-min", "10", "--f-max", "5"][..], "--f-min = 10 must lie below --f-max = 5"),
        (&["--spacing", "log", "--f-max", "100"][..], "needs --f-min > 0"),
        (&["--frequencies", "10,-1"][..], "-1 is not a finite frequency"),
        (&["--frequencies", "10,10"][..], "listed twice"),
        (&["--rayleigh=-1,0", "--f-max", "100"][..], "must be finite and ≥ 0"),
        (&["--inputs", "nosuch", "--f-max", "100"][..], "the model's inputs are: forces, pair"),
        (&["--outputs", "nosuch", "--f-max", "100"][..], "the model's outputs are: sensors"),
        (&["--inputs", "pair", "--outputs", "sensors", "--f-max", "100"][..], "reduced for other inputs or outputs"),
        (&["--plot", "G[4,1]", "--f-max", "100"][..], "G is 3 × 4"),
    ] {
        let args = tfc(extra);
        refused(&dir, &args.iter().map(|s| s.as_str()).collect::<Vec<_>>(), want, "t.h5");
    }
}

#[test]
fn two_ranks_reduce_and_tfc_match_at_the_expansion_point() {
    let (_g, dir) = setup("mpi");
    let d = |f: &str| dir.join(f).display().to_string();
    let cfg = std::fs::read_to_string(dir.join("run.toml"))
        .unwrap()
        .replace("\"bar.h5\"", &format!("{:?}", d("bar.h5")))
        .replace("\"red.h5\"", &format!("{:?}", d("red2.h5")));
    std::fs::write(dir.join("run2.toml"), cfg).unwrap();
    let run = |args: &[&str]| {
        let l = femor_tests::launch(FEMOR, 2, args, Duration::from_secs(180)).unwrap();
        assert!(l.status.is_some_and(|s| s.success()), "femor {} on 2 ranks: {}", args.join(" "), l.stderr);
        l.stdout
    };
    run(&["reduce", &d("run2.toml")]);
    let v: serde_json::Value = serde_json::from_str(&run(&[
        "tfc",
        &d("bar.h5"),
        &d("red2-0-moment-matching-1x2.h5"),
        "--frequencies",
        "200,300",
        "--json",
    ]))
    .unwrap();
    let e = v["reduced"][0]["max"].as_f64().unwrap();
    let one: serde_json::Value =
        serde_json::from_str(&ok(&dir, &["tfc", "bar.h5", "red-0-moment-matching-1x2.h5", "--frequencies", "200,300", "--json"]))
            .unwrap();
    let e1 = one["reduced"][0]["max"].as_f64().unwrap();
    assert!(e1 > 1e-8 && (e - e1).abs() <= 1e-6 * e1, "2 ranks {e:e} against 1 rank {e1:e} (the 300 Hz point)");
    let v: serde_json::Value =
        serde_json::from_str(&run(&["tfc", &d("bar.h5"), &d("red2-0-moment-matching-1x2.h5"), "--frequencies", "200", "--json"]))
            .unwrap();
    assert!(v["max"].as_f64().unwrap() < 1e-10, "{v}");
}
