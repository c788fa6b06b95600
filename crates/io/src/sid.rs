//! Wallrapp's Standard Input Data (SID) of a flexible body: the ASCII `.SID_FEM` file that
//! multibody codes (SIMPACK, Neweul-M², the Modelica EMBS library) load, and a reader for it.
//!
//! ```
//! use femor_io::sid::{read_sid, write_sid, M1Order, Sid, Taylor};
//! let mut sid = Sid::new(2, "example");
//! sid.mass = 7.5;
//! sid.mode_names = vec!["Eigen Mode 1 : 10.000 Hz".into(), "Eigen Mode 2 : 20.000 Hz".into()];
//! sid.me.m0[(0, 0)] = 1.0;
//! sid.me.m0[(1, 1)] = 1.0;
//! let p = std::env::temp_dir().join(format!("doc-{}.SID_FEM", std::process::id()));
//! write_sid(&sid, &p, M1Order::RowModeCol).unwrap();
//! let back = read_sid(&p, M1Order::RowModeCol).unwrap();
//! assert_eq!(back, sid);
//! assert_eq!(back.mode_frequencies_hz(), vec![Some(10.0), Some(20.0)]);
//! # std::fs::remove_file(&p).unwrap();
//! ```
//!
//! Layout: a count line `n_nodes n_q :comment`, then `part` → `new modal` → `refmod`
//! (`mass`, `nelastq`, `ielastq(i)`: mode names, which carry the frequency as `… : f Hz`),
//! `frame` (one `new node = id` per node with `rframe`, `origin`, `phi`, `psi`, `AP`), and the
//! body objects `md`, `I`, `Ct`, `Cr`, `Me`, `Gr`, `Ge`, `Oe`, `ksigma`, `Ke`, `De`. Every
//! object is a Taylor expansion A(q) = A₀ + Σ_k A₁,k q_k with the header `order`, `nrow`,
//! `ncol`, `nq`, `nqn`, `structure` (0 all zero, 1 diagonal, 2 symmetric — lower triangle
//! stored, 3 full) and sparse entries `m0(i,j) = v`, `m1(…) = v` in Fortran `D` notation;
//! entries not listed are zero.
//!
//! **The index order of first-order terms is not agreed on.** Files written by PY_SID and
//! read by the EMBS library's reader list `m1(row, k, col)` (the mode index second); the
//! welib writer lists `m1(row, col, k)`. femor writes and reads [`M1Order::RowModeCol`] by
//! default and takes the other on request (`femor export --sid-m1-order row-col-mode`).
//! The reader also accepts the names `mdCM` for `md` and `J` for `I`.

use std::fmt::Write as _;
use std::path::Path;

use faer::Mat;

use crate::IoError;

/// Order of the three indices of `m1(…)` entries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum M1Order {
    /// `m1(row, k, col)` (PY_SID, EMBS reader)
    #[default]
    RowModeCol,
    /// `m1(row, col, k)` (welib)
    RowColMode,
}

impl std::str::FromStr for M1Order {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "row-mode-col" => Ok(M1Order::RowModeCol),
            "row-col-mode" => Ok(M1Order::RowColMode),
            _ => Err(format!("unknown m1 index order {s:?} (row-mode-col or row-col-mode)")),
        }
    }
}

/// One Taylor-expanded matrix A(q) = m0 + Σ_k `m1[k]` q_k.
#[derive(Clone, Debug, PartialEq)]
pub struct Taylor {
    pub name: String,
    /// 0 or 1
    pub order: u8,
    pub nq: usize,
    /// 0 all zero, 1 diagonal, 2 symmetric, 3 full (written from the data; 4 = identity is read)
    pub structure: u8,
    pub m0: Mat<f64>,
    /// one nrow × ncol matrix per coordinate when `order` = 1
    pub m1: Vec<Mat<f64>>,
}

impl Taylor {
    /// A zero expansion of the given order and shape; `symmetric` selects structure 2.
    pub fn zeros(name: &str, order: u8, nrow: usize, ncol: usize, nq: usize, symmetric: bool) -> Taylor {
        Taylor {
            name: name.into(),
            order,
            nq,
            structure: if symmetric { 2 } else { 3 },
            m0: Mat::zeros(nrow, ncol),
            m1: if order == 1 { (0..nq).map(|_| Mat::zeros(nrow, ncol)).collect() } else { vec![] },
        }
    }

    pub fn nrow(&self) -> usize {
        self.m0.nrows()
    }

    pub fn ncol(&self) -> usize {
        self.m0.ncols()
    }

    fn is_zero(&self) -> bool {
        let z = |m: &Mat<f64>| (0..m.nrows()).all(|i| (0..m.ncols()).all(|j| m[(i, j)] == 0.0));
        z(&self.m0) && self.m1.iter().all(z)
    }
}

/// One node of the `frame` object.
#[derive(Clone, Debug, PartialEq)]
pub struct SidNode {
    /// node id (the FE code's number)
    pub id: u64,
    /// name of the reference frame its data are given in
    pub rframe: String,
    /// position: m0 the undeformed position (3 × 1), `m1[k]` the translation of mode k
    pub origin: Taylor,
    /// translational mode shapes (3 × n_q)
    pub phi: Taylor,
    /// rotational mode shapes (3 × n_q; zero where the node has no rotations)
    pub psi: Taylor,
    /// orientation of the node frame: m0 the initial one, `m1[k]` = skew(ψ_k)
    pub ap: Taylor,
}

/// A whole SID file.
#[derive(Clone, Debug, PartialEq)]
pub struct Sid {
    /// free text of the count line
    pub comment: String,
    /// total mass
    pub mass: f64,
    /// `ielastq`: one name per coordinate, `… : f Hz`
    pub mode_names: Vec<String>,
    pub nodes: Vec<SidNode>,
    /// m·c (3 × 1, order 1: `m1[k]` = C_t row k)
    pub md: Taylor,
    /// inertia tensor about the reference point (3 × 3, symmetric, order 1)
    pub inertia: Taylor,
    /// C_t (n_q × 3, order 1)
    pub ct: Taylor,
    /// C_r (n_q × 3, order 1: `m1[k](i, a)` = K_r,a(i, k))
    pub cr: Taylor,
    /// modal mass (n_q × n_q, symmetric)
    pub me: Taylor,
    /// gyroscopic matrix of the rotational coordinates (3 × 3 n_q)
    pub gr: Taylor,
    /// gyroscopic matrix of the elastic coordinates (n_q × 3 n_q)
    pub ge: Taylor,
    /// centrifugal matrix (n_q × 6, order 1)
    pub oe: Taylor,
    /// modal forces of reference stresses (n_q × 1)
    pub ksigma: Taylor,
    /// modal stiffness (n_q × n_q, symmetric)
    pub ke: Taylor,
    /// modal damping (n_q × n_q, symmetric)
    pub de: Taylor,
}

impl Sid {
    /// An empty body with `nq` coordinates and no nodes; every object zero.
    pub fn new(nq: usize, comment: &str) -> Sid {
        Sid {
            comment: comment.into(),
            mass: 0.0,
            mode_names: (1..=nq).map(|k| format!("Mode {k} : 0.000 Hz")).collect(),
            nodes: vec![],
            md: Taylor::zeros("md", 1, 3, 1, nq, false),
            inertia: Taylor::zeros("I", 1, 3, 3, nq, true),
            ct: Taylor::zeros("Ct", 1, nq, 3, nq, false),
            cr: Taylor::zeros("Cr", 1, nq, 3, nq, false),
            me: Taylor::zeros("Me", 0, nq, nq, nq, true),
            gr: Taylor::zeros("Gr", 0, 3, 3 * nq, nq, false),
            ge: Taylor::zeros("Ge", 0, nq, 3 * nq, nq, false),
            oe: Taylor::zeros("Oe", 1, nq, 6, nq, false),
            ksigma: Taylor::zeros("ksigma", 0, nq, 1, nq, false),
            ke: Taylor::zeros("Ke", 0, nq, nq, nq, true),
            de: Taylor::zeros("De", 0, nq, nq, nq, true),
        }
    }

    /// Number of elastic coordinates.
    pub fn nq(&self) -> usize {
        self.mode_names.len()
    }

    /// The frequency each mode name carries (`… : f Hz`), if it carries one.
    pub fn mode_frequencies_hz(&self) -> Vec<Option<f64>> {
        self.mode_names
            .iter()
            .map(|n| {
                let tail = n.rsplit_once(':')?.1.trim();
                tail.strip_suffix("Hz")?.trim().parse().ok()
            })
            .collect()
    }

    fn body_objects(&self) -> [&Taylor; 11] {
        [&self.md, &self.inertia, &self.ct, &self.cr, &self.me, &self.gr, &self.ge, &self.oe, &self.ksigma, &self.ke, &self.de]
    }
}

/// `x` in Fortran notation with 12 significant digits (`-1.23456789012D+03`).
fn fortran(x: f64) -> String {
    let s = format!("{:.11e}", x);
    let (mant, exp) = s.split_once('e').expect("exponent");
    let e: i32 = exp.parse().expect("integer exponent");
    let sign = if mant.starts_with('-') { "" } else { " " };
    format!("{sign}{mant}D{}{:02}", if e < 0 { '-' } else { '+' }, e.abs())
}

fn write_taylor(out: &mut String, t: &Taylor, indent: usize, m1: M1Order) -> Result<(), String> {
    let pad = " ".repeat(indent);
    let structure = if t.is_zero() { 0 } else { t.structure };
    let _ = writeln!(out, "{pad}{}", t.name);
    for (k, v) in [
        ("order", t.order as usize),
        ("nrow", t.nrow()),
        ("ncol", t.ncol()),
        ("nq", t.nq),
        ("nqn", 0),
        ("structure", structure as usize),
    ] {
        let _ = writeln!(out, "{pad}     {k:<18}= {v:>4}");
    }
    let entry = |v: f64, what: &str| -> Result<String, String> {
        if v.is_finite() {
            Ok(fortran(v))
        } else {
            Err(format!("{} {what} is {v}", t.name))
        }
    };
    for i in 0..t.nrow() {
        for j in 0..t.ncol() {
            if (structure == 2 && j > i) || (structure == 1 && i != j) {
                continue;
            }
            let v = t.m0[(i, j)];
            if v != 0.0 || !v.is_finite() {
                let _ = writeln!(
                    out,
                    "{pad}     m0({:>3},{:>3})          ={}",
                    i + 1,
                    j + 1,
                    entry(v, &format!("m0({},{})", i + 1, j + 1))?
                );
            }
        }
    }
    for (k, mk) in t.m1.iter().enumerate() {
        for i in 0..t.nrow() {
            for j in 0..t.ncol() {
                let v = mk[(i, j)];
                if v != 0.0 || !v.is_finite() {
                    let (a, b, c) = match m1 {
                        M1Order::RowModeCol => (i + 1, k + 1, j + 1),
                        M1Order::RowColMode => (i + 1, j + 1, k + 1),
                    };
                    let _ =
                        writeln!(out, "{pad}     m1({a:>3},{b:>3},{c:>3})      ={}", entry(v, &format!("m1 of mode {}", k + 1))?);
                }
            }
        }
    }
    let _ = writeln!(out, "{pad}end {}", t.name);
    Ok(())
}

/// The SID text of `sid`.
pub fn sid_text(sid: &Sid, m1: M1Order) -> Result<String, IoError> {
    let bad = |msg: String| IoError::Invalid(format!("SID export: {msg}"));
    let nq = sid.nq();
    for t in sid.body_objects() {
        if t.nq != nq || t.m1.len() != if t.order == 1 { nq } else { 0 } {
            return Err(bad(format!(
                "{} has nq = {} and {} first-order terms, the body {nq} coordinates",
                t.name,
                t.nq,
                t.m1.len()
            )));
        }
    }
    if !sid.mass.is_finite() {
        return Err(bad(format!("the mass is {}", sid.mass)));
    }
    let mut s = String::new();
    let comment = sid.comment.replace('\n', " ");
    let _ = writeln!(s, "{:>5} {:>4}    :No. nodes, No. modes:{comment}", sid.nodes.len(), nq);
    s.push_str(" part\n      new modal                                 =\n           refmod\n");
    let _ = writeln!(s, "                mass                            ={}", fortran(sid.mass));
    let _ = writeln!(s, "                nelastq                         = {nq:>4}");
    for (i, n) in sid.mode_names.iter().enumerate() {
        let _ = writeln!(s, "                ielastq ({:>4})                  = {}", i + 1, n.replace('\n', " "));
    }
    s.push_str("           end refmod\n           frame\n");
    for n in &sid.nodes {
        let _ = writeln!(s, "                new node                        = {:>6}", n.id);
        let _ = writeln!(s, "                     rframe                     = {}", n.rframe);
        for t in [&n.origin, &n.phi, &n.psi, &n.ap] {
            write_taylor(&mut s, t, 21, m1).map_err(|e| bad(format!("node {}: {e}", n.id)))?;
        }
        s.push_str("                end node\n");
    }
    s.push_str("           end frame\n");
    for t in sid.body_objects() {
        write_taylor(&mut s, t, 11, m1).map_err(bad)?;
    }
    s.push_str("      end modal\n end part\n");
    Ok(s)
}

/// Writes `sid` to `path` (a temporary name renamed when complete).
pub fn write_sid(sid: &Sid, path: &Path, m1: M1Order) -> Result<(), IoError> {
    let text = sid_text(sid, m1)?;
    crate::paths::write_atomic(path, text.as_bytes())
}

/// A line-numbered reader over the file.
struct Lines<'a> {
    path: &'a str,
    it: std::iter::Enumerate<std::str::Lines<'a>>,
    line: u64,
}

impl<'a> Lines<'a> {
    fn err(&self, msg: impl Into<String>) -> IoError {
        IoError::Parse { path: self.path.into(), line: self.line, msg: msg.into() }
    }

    /// The next non-empty line, trimmed.
    fn next(&mut self) -> Result<&'a str, IoError> {
        for (i, l) in self.it.by_ref() {
            self.line = i as u64 + 1;
            let t = l.trim();
            if !t.is_empty() {
                return Ok(t);
            }
        }
        Err(self.err("unexpected end of file"))
    }
}

/// `key = value` → (key, value), both trimmed.
fn key_value(l: &str) -> Option<(&str, &str)> {
    let (k, v) = l.split_once('=')?;
    Some((k.trim(), v.trim()))
}

fn parse_f(v: &str) -> Option<f64> {
    v.replace(['D', 'd'], "E").parse().ok()
}

fn parse_indices(k: &str) -> Option<Vec<usize>> {
    let inner = k.split_once('(')?.1.strip_suffix(')')?;
    inner.split(',').map(|x| x.trim().parse().ok()).collect()
}

/// The most elastic coordinates a SID file may declare (a bound on what its count line
/// makes the reader allocate: a body of n_q modes holds objects of n_q × 3 n_q entries).
pub const MAX_SID_MODES: usize = 2000;

fn read_taylor(r: &mut Lines<'_>, name: &str, m1: M1Order, nq: usize) -> Result<Taylor, IoError> {
    let mut head = [None::<usize>; 6];
    const KEYS: [&str; 6] = ["order", "nrow", "ncol", "nq", "nqn", "structure"];
    let mut t: Option<Taylor> = None;
    loop {
        let l = r.next()?;
        if let Some(rest) = l.strip_prefix("end") {
            if rest.trim() != name {
                return Err(r.err(format!("`{l}` inside {name}")));
            }
            break;
        }
        let (k, v) = key_value(l).ok_or_else(|| r.err(format!("expected `key = value` in {name}, got {l:?}")))?;
        if let Some(slot) = KEYS.iter().position(|&x| x == k) {
            head[slot] = Some(v.parse().map_err(|_| r.err(format!("{k} of {name} is not an integer: {v:?}")))?);
            if slot == 5 {
                let h = head.map(|x| x.unwrap_or(0));
                if head[..4].iter().any(|x| x.is_none()) {
                    return Err(r.err(format!("{name}: structure before order, nrow, ncol and nq")));
                }
                if h[0] > 1 || h[4] != 0 {
                    return Err(r.err(format!("{name}: order {} and nqn {} (only order 0/1 and nqn 0 are read)", h[0], h[4])));
                }
                if h[5] > 4 {
                    return Err(r.err(format!("{name}: unknown structure {}", h[5])));
                }
                if h[5] == 2 && h[1] != h[2] {
                    return Err(r.err(format!("{name}: structure 2 (symmetric) needs a square object, not {} × {}", h[1], h[2])));
                }
                if h[3] > nq || h[1] > 3 * nq + 6 || h[2] > 3 * nq + 6 {
                    return Err(r.err(format!(
                        "{name}: nrow {} × ncol {} with nq {} does not fit a body of {nq} modes (nq at most {nq}, at most 3 nq + 6 rows and columns)",
                        h[1], h[2], h[3]
                    )));
                }
                let mut tt = Taylor::zeros(name, h[0] as u8, h[1], h[2], h[3], h[5] == 2);
                tt.structure = h[5] as u8;
                if h[5] == 4 {
                    // structure 4 without entries: the identity (as in clamped-node AP objects)
                    for i in 0..h[1].min(h[2]) {
                        tt.m0[(i, i)] = 1.0;
                    }
                }
                t = Some(tt);
            }
            continue;
        }
        let tt = t.as_mut().ok_or_else(|| r.err(format!("{name}: entry before the header")))?;
        let idx = parse_indices(k).ok_or_else(|| r.err(format!("{name}: bad entry {k:?}")))?;
        let val = parse_f(v).ok_or_else(|| r.err(format!("{name}: bad number {v:?}")))?;
        let (nr, nc) = (tt.nrow(), tt.ncol());
        let in_range = |i: usize, n: usize| i >= 1 && i <= n;
        if k.starts_with("m0") && idx.len() == 2 {
            let (i, j) = (idx[0], idx[1]);
            if !in_range(i, nr) || !in_range(j, nc) {
                return Err(r.err(format!("{name}: m0({i},{j}) outside {nr} × {nc}")));
            }
            tt.m0[(i - 1, j - 1)] = val;
            if tt.structure == 2 {
                tt.m0[(j - 1, i - 1)] = val;
            }
        } else if k.starts_with("m1") && idx.len() == 3 {
            let (i, kk, j) = match m1 {
                M1Order::RowModeCol => (idx[0], idx[1], idx[2]),
                M1Order::RowColMode => (idx[0], idx[2], idx[1]),
            };
            if tt.order != 1 || !in_range(i, nr) || !in_range(j, nc) || !in_range(kk, tt.nq) {
                return Err(
                    r.err(format!("{name}: {k} outside order {} × {nr} × {nc} × nq {} (index order {m1:?})", tt.order, tt.nq))
                );
            }
            tt.m1[kk - 1][(i - 1, j - 1)] = val;
        } else {
            return Err(r.err(format!("{name}: unknown entry {k:?}")));
        }
    }
    t.ok_or_else(|| r.err(format!("{name} has no header")))
}

fn read_node(r: &mut Lines<'_>, id: u64, nq: usize, m1: M1Order) -> Result<SidNode, IoError> {
    let mut n = SidNode {
        id,
        rframe: String::new(),
        origin: Taylor::zeros("origin", 1, 3, 1, nq, false),
        phi: Taylor::zeros("phi", 0, 3, nq, nq, false),
        psi: Taylor::zeros("psi", 0, 3, nq, nq, false),
        ap: Taylor::zeros("AP", 1, 3, 3, nq, false),
    };
    loop {
        let l = r.next()?;
        if l == "end node" {
            return Ok(n);
        }
        if let Some((k, v)) = key_value(l) {
            if k == "rframe" {
                n.rframe = v.into();
                continue;
            }
            return Err(r.err(format!("node {id}: unknown field {k:?}")));
        }
        let t = read_taylor(r, l, m1, nq)?;
        match l {
            "origin" => n.origin = t,
            "phi" => n.phi = t,
            "psi" => n.psi = t,
            "AP" => n.ap = t,
            "sigma" => {}
            _ => return Err(r.err(format!("node {id}: unknown object {l:?}"))),
        }
    }
}

/// Reads a SID file written by [`write_sid`] or by another tool of the same dialect.
pub fn read_sid(path: &Path, m1: M1Order) -> Result<Sid, IoError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: p.clone(), cause: e })?;
    let mut r = Lines { path: &p, it: text.lines().enumerate(), line: 0 };
    let first = r.next()?;
    let mut words = first.split_whitespace();
    let n_nodes: usize =
        words.next().and_then(|w| w.parse().ok()).ok_or_else(|| r.err("expected `n_nodes n_q` on the first line"))?;
    let nq: usize = words.next().and_then(|w| w.parse().ok()).ok_or_else(|| r.err("expected `n_nodes n_q` on the first line"))?;
    if nq > MAX_SID_MODES {
        return Err(r.err(format!("the count line declares {nq} modes; femor reads at most {MAX_SID_MODES}")));
    }
    let comment = first.split_once(":No. nodes, No. modes:").map(|x| x.1.to_string()).unwrap_or_default();
    let mut sid = Sid::new(nq, &comment);
    if r.next()? != "part" {
        return Err(r.err("expected `part`"));
    }
    if !r.next()?.starts_with("new modal") {
        return Err(r.err("expected `new modal`"));
    }
    let mut names = vec![None; nq];
    loop {
        let l = r.next()?;
        match l {
            "end modal" => break,
            "refmod" => loop {
                let l = r.next()?;
                if l == "end refmod" {
                    break;
                }
                let (k, v) = key_value(l).ok_or_else(|| r.err(format!("refmod: expected `key = value`, got {l:?}")))?;
                if k == "mass" {
                    sid.mass = parse_f(v).ok_or_else(|| r.err(format!("bad mass {v:?}")))?;
                } else if k == "nelastq" {
                    if v.parse::<usize>().ok() != Some(nq) {
                        return Err(r.err(format!("nelastq = {v}, the count line says {nq}")));
                    }
                } else if k.starts_with("ielastq") {
                    let i = parse_indices(&k.replace(' ', "")).and_then(|x| x.first().copied());
                    match i {
                        Some(i) if i >= 1 && i <= nq => names[i - 1] = Some(v.to_string()),
                        _ => return Err(r.err(format!("bad {k:?} for {nq} modes"))),
                    }
                } else {
                    return Err(r.err(format!("refmod: unknown field {k:?}")));
                }
            },
            "frame" => loop {
                let l = r.next()?;
                if l == "end frame" {
                    break;
                }
                let (k, v) = key_value(l).ok_or_else(|| r.err(format!("frame: expected `new node = id`, got {l:?}")))?;
                if k != "new node" {
                    return Err(r.err(format!("frame: expected `new node = id`, got {l:?}")));
                }
                let id = v.parse().map_err(|_| r.err(format!("bad node id {v:?}")))?;
                let node = read_node(&mut r, id, nq, m1)?;
                sid.nodes.push(node);
            },
            name => {
                let canonical = match name {
                    "mdCM" => "md",
                    "J" => "I",
                    x => x,
                };
                let mut t = read_taylor(&mut r, name, m1, nq)?;
                t.name = canonical.into();
                let slot = match canonical {
                    "md" => &mut sid.md,
                    "I" => &mut sid.inertia,
                    "Ct" => &mut sid.ct,
                    "Cr" => &mut sid.cr,
                    "Me" => &mut sid.me,
                    "Gr" => &mut sid.gr,
                    "Ge" => &mut sid.ge,
                    "Oe" => &mut sid.oe,
                    "ksigma" => &mut sid.ksigma,
                    "Ke" => &mut sid.ke,
                    "De" => &mut sid.de,
                    _ => return Err(r.err(format!("unknown object {name:?}"))),
                };
                *slot = t;
            }
        }
    }
    if r.next()? != "end part" {
        return Err(r.err("expected `end part`"));
    }
    if sid.nodes.len() != n_nodes {
        return Err(IoError::Format { path: p, msg: format!("{} nodes, the count line says {n_nodes}", sid.nodes.len()) });
    }
    for (i, n) in names.into_iter().enumerate() {
        sid.mode_names[i] = n.ok_or_else(|| IoError::Format { path: p.clone(), msg: format!("ielastq({}) missing", i + 1) })?;
    }
    // a structure written as 0 (all zero) reads back as the full or symmetric default
    for t in [
        &mut sid.md,
        &mut sid.inertia,
        &mut sid.ct,
        &mut sid.cr,
        &mut sid.me,
        &mut sid.gr,
        &mut sid.ge,
        &mut sid.oe,
        &mut sid.ksigma,
        &mut sid.ke,
        &mut sid.de,
    ] {
        normalize_structure(t);
    }
    for n in &mut sid.nodes {
        for t in [&mut n.origin, &mut n.phi, &mut n.psi, &mut n.ap] {
            normalize_structure(t);
        }
    }
    Ok(sid)
}

fn normalize_structure(t: &mut Taylor) {
    if t.structure == 0 || t.structure == 4 || t.structure == 1 {
        let square_sym = matches!(t.name.as_str(), "I" | "Me" | "Ke" | "De");
        t.structure = if square_sym { 2 } else { 3 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Sid {
        let nq = 3;
        let mut s = Sid::new(nq, "test body");
        s.mass = 12.5;
        s.mode_names = (0..nq).map(|k| format!("Eigen Mode {} : {:.3} Hz", k + 1, 100.0 * (k + 1) as f64)).collect();
        let f = |i: usize, j: usize, k: usize| ((i * 7 + j * 3 + k * 11) % 13) as f64 - 6.0 + 0.123456789012;
        for t in [&mut s.md, &mut s.ct, &mut s.cr, &mut s.gr, &mut s.ge, &mut s.oe, &mut s.ksigma] {
            t.m0 = Mat::from_fn(t.nrow(), t.ncol(), |i, j| f(i, j, 0) * 1e-5);
            for (k, m) in t.m1.iter_mut().enumerate() {
                *m = Mat::from_fn(m.nrows(), m.ncols(), |i, j| f(i, j, k + 1) * 1e7);
            }
        }
        for t in [&mut s.inertia, &mut s.me, &mut s.ke, &mut s.de] {
            t.m0 = Mat::from_fn(t.nrow(), t.ncol(), |i, j| f(i.max(j), i.min(j), 2));
            for (k, m) in t.m1.iter_mut().enumerate() {
                *m = Mat::from_fn(m.nrows(), m.ncols(), |i, j| f(i, j, k));
            }
        }
        s.ke.m0[(0, 1)] = 0.0;
        s.ke.m0[(1, 0)] = 0.0;
        for id in [5u64, 1001] {
            let mut n = SidNode {
                id,
                rframe: "body ref".into(),
                origin: Taylor::zeros("origin", 1, 3, 1, nq, false),
                phi: Taylor::zeros("phi", 0, 3, nq, nq, false),
                psi: Taylor::zeros("psi", 0, 3, nq, nq, false),
                ap: Taylor::zeros("AP", 1, 3, 3, nq, false),
            };
            n.origin.m0 = Mat::from_fn(3, 1, |i, _| i as f64 * 0.5 - id as f64);
            n.phi.m0 = Mat::from_fn(3, nq, |i, j| f(i, j, id as usize));
            for k in 0..nq {
                n.origin.m1[k] = Mat::from_fn(3, 1, |i, _| n.phi.m0[(i, k)]);
                n.ap.m1[k] = Mat::from_fn(3, 3, |i, j| f(i, j, k) * 1e-3);
            }
            n.ap.m0 = Mat::identity(3, 3);
            s.nodes.push(n);
        }
        s
    }

    #[test]
    fn fortran_notation() {
        assert_eq!(fortran(12.5604), " 1.25604000000D+01");
        assert_eq!(fortran(-2.5e-18), "-2.50000000000D-18");
        assert_eq!(parse_f("-2.50000000000D-18"), Some(-2.5e-18));
    }

    #[test]
    fn round_trip_both_index_orders() {
        let s = sample();
        let dir = std::env::temp_dir().join(format!("femor-sid-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for order in [M1Order::RowModeCol, M1Order::RowColMode] {
            let p = dir.join("b.SID_FEM");
            write_sid(&s, &p, order).unwrap();
            let back = read_sid(&p, order).unwrap();
            // 12 significant digits
            let close = |a: &Mat<f64>, b: &Mat<f64>| {
                (0..a.nrows()).all(|i| (0..a.ncols()).all(|j| (a[(i, j)] - b[(i, j)]).abs() <= 1e-11 * a[(i, j)].abs()))
            };
            for (x, y) in s.body_objects().iter().zip(back.body_objects()) {
                assert_eq!(x.name, y.name);
                assert!(close(&x.m0, &y.m0), "{}", x.name);
                assert_eq!(x.m1.len(), y.m1.len());
                for (a, b) in x.m1.iter().zip(&y.m1) {
                    assert!(close(a, b), "{} m1", x.name);
                }
            }
            assert_eq!(back.nodes.len(), 2);
            assert_eq!(back.nodes[1].id, 1001);
            assert!(close(&back.nodes[1].origin.m1[2], &s.nodes[1].origin.m1[2]));
            assert_eq!(back.mode_frequencies_hz(), vec![Some(100.0), Some(200.0), Some(300.0)]);
            assert_eq!(back.comment, "test body");
            assert_eq!(back.mass, 12.5);
        }
        // the wrong index order is caught where an index leaves its range
        let mut wide = Sid::new(2, "");
        wide.oe.m1[1][(0, 5)] = 1.0;
        let p = dir.join("w.SID_FEM");
        write_sid(&wide, &p, M1Order::RowColMode).unwrap();
        let e = read_sid(&p, M1Order::RowModeCol).unwrap_err().to_string();
        assert!(e.contains("w.SID_FEM:") && e.contains("Oe"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_files_name_the_line() {
        let dir = std::env::temp_dir().join(format!("femor-sidbad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.SID_FEM");
        let mut text = sid_text(&sample(), M1Order::RowModeCol).unwrap();
        text = text.replacen("m0(  1,  1)", "m0( 9,  1)", 1);
        std::fs::write(&p, &text).unwrap();
        let e = read_sid(&p, M1Order::RowModeCol).unwrap_err();
        assert!(matches!(e, IoError::Parse { line, .. } if line > 5), "{e}");
        std::fs::write(&p, "2 3 :x\npart\n").unwrap();
        assert!(read_sid(&p, M1Order::RowModeCol).unwrap_err().to_string().contains("end of file"));
        // sizes a reader would allocate without bound: refused before any allocation
        std::fs::write(&p, "2 99999999 :x\npart\n").unwrap();
        assert!(read_sid(&p, M1Order::RowModeCol).unwrap_err().to_string().contains("at most 2000"));
        let text = sid_text(&sample(), M1Order::RowModeCol).unwrap();
        let big = text.replacen(&format!("{:<18}= {:>4}", "nrow", 3), &format!("{:<18}= {}", "nrow", 4_000_000), 1);
        assert_ne!(big, text);
        std::fs::write(&p, &big).unwrap();
        let e = read_sid(&p, M1Order::RowModeCol).unwrap_err().to_string();
        assert!(e.contains("x.SID_FEM:") && e.contains("does not fit a body of 3 modes"), "{e}");
        // a symmetric structure on a non-square object (a node's 3 × 1 origin)
        let at = text.find(" origin\n").expect("the sample has an origin object");
        let s_at = at + text[at..].find("structure").unwrap();
        let eq = s_at + text[s_at..].find('=').unwrap();
        let eol = s_at + text[s_at..].find('\n').unwrap();
        let tail = format!("={:>5}{}", 2, &text[eol..]);
        std::fs::write(&p, format!("{}{tail}", &text[..eq])).unwrap();
        let e = read_sid(&p, M1Order::RowModeCol).unwrap_err().to_string();
        assert!(e.contains("needs a square object"), "{e}");
        let mut s = sample();
        s.me.m0[(1, 1)] = f64::NAN;
        assert!(write_sid(&s, &p, M1Order::RowModeCol).unwrap_err().to_string().contains("Me"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
