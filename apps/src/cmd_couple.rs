//! `femor couple`: interface reference nodes (6 DOF each) tied to surface patches of a solid model.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use femor_distmat::Comm;
use femor_io::couple::{couple, CouplingKind, ReferenceNode};
use serde_json::json;

use crate::util;

#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  femor couple crank.h5 --out crank-ref.h5 \\\n    --ref 900001,0,0,0,rbe3,ball:0.035 --ref 900002,0.404,0,0,rbe2,set:end\n\n\
Each --ref is ID,X,Y,Z,KIND,PATCH: a new node ID at (X, Y, Z) with six DOF, coupled to the\n\
patch by KIND = rbe2 (rigid: the patch follows the node) or rbe3 (averaging: the node\n\
follows the least-squares rigid fit of the patch; nothing is stiffened). PATCH is\n\
ball:R (the nodes within R of the point), set:NAME (the nodes of a DOF set) or\n\
nodes:FILE (a node id per line, first column). The reference DOF form the DOF set --set\n\
(default interface, replacing one of that name); reduce with `interface = \"interface\"`."
)]
pub struct Args {
    /// Model file
    model: PathBuf,
    /// Output model file
    #[arg(long)]
    out: PathBuf,
    /// Reference node: ID,X,Y,Z,KIND,PATCH (repeatable)
    #[arg(long = "ref", required = true)]
    refs: Vec<String>,
    /// Name of the DOF set of the reference nodes' DOF
    #[arg(long, default_value = "interface")]
    set: String,
    #[arg(long)]
    json: bool,
}

enum Patch {
    Ball(f64),
    Set(String),
    File(PathBuf),
}

fn parse_ref(s: &str) -> Result<(u64, [f64; 3], CouplingKind, Patch)> {
    let f: Vec<&str> = s.splitn(6, ',').collect();
    if f.len() != 6 {
        bail!("--ref {s:?}: expected ID,X,Y,Z,KIND,PATCH");
    }
    let id = f[0].trim().parse().with_context(|| format!("--ref {s:?}: bad node id {:?}", f[0]))?;
    let x = [1, 2, 3].map(|k| f[k].trim().parse::<f64>());
    let x = match x {
        [Ok(a), Ok(b), Ok(c)] if a.is_finite() && b.is_finite() && c.is_finite() => [a, b, c],
        _ => bail!("--ref {s:?}: bad coordinates"),
    };
    let kind: CouplingKind = f[4].trim().parse().map_err(|e: String| anyhow::anyhow!("--ref {s:?}: {e}"))?;
    let p = f[5].trim();
    let patch = if let Some(r) = p.strip_prefix("ball:") {
        match r.parse::<f64>() {
            Ok(r) if r > 0.0 => Patch::Ball(r),
            _ => bail!("--ref {s:?}: ball radius must be a positive number, got {r:?}"),
        }
    } else if let Some(n) = p.strip_prefix("set:") {
        Patch::Set(n.to_string())
    } else if let Some(n) = p.strip_prefix("nodes:") {
        Patch::File(n.into())
    } else {
        bail!("--ref {s:?}: PATCH must be ball:R, set:NAME or nodes:FILE");
    };
    Ok((id, x, kind, patch))
}

fn patch_nodes(comm: &Comm, model: &femor_io::FeModel, x: [f64; 3], p: &Patch) -> Result<Vec<u64>> {
    let mut ids: Vec<u64> = match p {
        Patch::Ball(r) => {
            let nt = model.nodes.as_ref().context("the model has no node coordinates")?;
            let mine: Vec<u64> = nt
                .ids
                .iter()
                .zip(&nt.coords)
                .filter(|(_, c)| (0..3).map(|d| (c[d] - x[d]).powi(2)).sum::<f64>() <= r * r)
                .map(|(&id, _)| id)
                .collect();
            comm.allgatherv(&mine).into_iter().flatten().collect()
        }
        Patch::Set(name) => model.nodes_of_set(comm, name).with_context(|| format!("the model has no DOF set {name:?}"))?,
        Patch::File(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            let mut v = vec![];
            for (k, line) in text.lines().enumerate() {
                let w = line.split([',', ' ', '\t']).find(|w| !w.is_empty());
                match w {
                    None => continue,
                    Some(w) if w.starts_with('#') => continue,
                    Some(w) => v.push(w.parse().with_context(|| format!("{}:{}: bad node id {w:?}", path.display(), k + 1))?),
                }
            }
            v
        }
    };
    ids.sort_unstable();
    ids.dedup();
    Ok(ids)
}

pub fn run(comm: &Comm, a: Args) -> Result<()> {
    let mut inputs = femor_io::paths::Inputs::new([a.model.as_path()]);
    for s in &a.refs {
        if let Ok((_, _, _, Patch::File(p))) = parse_ref(s) {
            inputs.add(&p);
        }
    }
    inputs.check_output_all(comm, &a.out)?;
    let model = femor_io::h5store::read_model(comm, &a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let mut refs = vec![];
    for s in &a.refs {
        let (id, position, kind, patch) = parse_ref(s)?;
        let patch_nodes = patch_nodes(comm, &model, position, &patch).with_context(|| format!("--ref {s:?}"))?;
        if patch_nodes.is_empty() {
            bail!("--ref {s:?}: the patch has no nodes");
        }
        refs.push(ReferenceNode { id, position, patch_nodes, kind });
    }
    let (mut coupled, reports) = couple(comm, &model, &refs, &a.set)?;
    util::add_mass_facts(comm, &mut coupled)?;
    // the mesh goes along, less the cells of eliminated (RBE2 patch) nodes
    if let Some(cells) = femor_io::mesh::read_h5(&a.model)? {
        let mine: Vec<u64> = coupled.dofs.node.clone();
        let with_dof: std::collections::BTreeSet<u64> = comm.allgatherv(&mine).into_iter().flatten().collect();
        coupled.mesh = comm.is_root().then(|| cells.keep(|id| with_dof.contains(&id))).filter(|c| !c.is_empty());
    }
    femor_io::h5store::write_model(comm, &coupled, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    let v =
        json!({"out": a.out.display().to_string(), "n": coupled.n(), "n_before": model.n(), "set": a.set, "references": reports});
    if a.json {
        util::print_json(comm, &v);
    } else if comm.is_root() {
        println!(
            "wrote {}: {} DOF (was {}), set {:?} = {} reference DOF",
            a.out.display(),
            coupled.n(),
            model.n(),
            a.set,
            6 * refs.len()
        );
        for (r, rep) in refs.iter().zip(&reports) {
            println!(
                "  node {} {:?}: {} patch nodes ({} DOF), {} DOF eliminated, fit condition {:.1e}",
                rep.id, r.kind, rep.patch_nodes, rep.patch_dofs, rep.eliminated, rep.fit_condition
            );
        }
    }
    Ok(())
}
