//! Aggregation: nodes grouped into small connected sets, each of which becomes one coarse
//! node.
//!
//! Uncoupled aggregation (as MueLu's default): each rank aggregates its own nodes, on the
//! graph of its owned block of A, so no aggregate crosses a rank boundary and the setup
//! needs no communication. Two nodes are connected when their block of A is not weak:
//! ‖A_IJ‖²_F > θ² ‖A_II‖_F ‖A_JJ‖_F (θ = 0 keeps every structural connection).

use femor_distmat::DistCsr;

use crate::nullspace::NodeBlocks;

/// Which aggregate each node belongs to.
#[derive(Clone, Debug)]
pub struct Aggregates {
    pub of_node: Vec<u32>,
    pub count: usize,
}

/// The strong node graph of the owned block: `ptr[v]..ptr[v+1]` index `adj` (neighbour,
/// squared block norm), the node itself excluded.
pub struct NodeGraph {
    pub ptr: Vec<usize>,
    pub adj: Vec<(u32, f64)>,
}

/// The node graph of A's owned block with connections weaker than θ dropped.
pub fn strong_node_graph(a: &DistCsr, blocks: &NodeBlocks, theta: f64) -> NodeGraph {
    let node_of = blocks.node_of_rows();
    let nn = blocks.count();
    let n_own = a.n_owned_cols();
    let mut sq = vec![0.0f64; nn];
    let mut mark = vec![u32::MAX; nn];
    let mut touched: Vec<u32> = Vec::new();
    let mut diag_sq = vec![0.0; nn];
    let mut rows: Vec<Vec<(u32, f64)>> = Vec::with_capacity(nn);
    for v in 0..nn {
        touched.clear();
        for i in blocks.ptr[v]..blocks.ptr[v + 1] {
            for k in a.indptr()[i]..a.indptr()[i + 1] {
                let l = a.local_cols()[k] as usize;
                if l >= n_own {
                    continue;
                }
                let w = node_of[l];
                if mark[w as usize] != v as u32 {
                    mark[w as usize] = v as u32;
                    sq[w as usize] = 0.0;
                    touched.push(w);
                }
                sq[w as usize] += a.values()[k] * a.values()[k];
            }
        }
        let mut r: Vec<(u32, f64)> = Vec::with_capacity(touched.len());
        for &w in &touched {
            if w as usize == v {
                diag_sq[v] = sq[v];
            } else {
                r.push((w, sq[w as usize]));
            }
        }
        rows.push(r);
    }
    let mut ptr = vec![0usize];
    let mut adj = Vec::new();
    let t2 = theta * theta;
    for (v, r) in rows.into_iter().enumerate() {
        for (w, s) in r {
            if theta == 0.0 || s > t2 * (diag_sq[v] * diag_sq[w as usize]).sqrt() {
                adj.push((w, s));
            }
        }
        ptr.push(adj.len());
    }
    NodeGraph { ptr, adj }
}

const NONE: u32 = u32::MAX;

/// Groups the nodes into aggregates: (1) a node whose strong neighbours are all free
/// starts an aggregate with them; (2) each left-over node joins the aggregate of its
/// strongest aggregated neighbour; (3) the rest form aggregates with their free
/// neighbours, isolated nodes become their own aggregate.
pub fn aggregate(graph: &NodeGraph) -> Aggregates {
    let nn = graph.ptr.len() - 1;
    let mut of_node = vec![NONE; nn];
    let mut count = 0u32;
    let nbrs = |v: usize| &graph.adj[graph.ptr[v]..graph.ptr[v + 1]];
    // phase 1: root nodes with free neighbourhoods
    for v in 0..nn {
        if of_node[v] != NONE || nbrs(v).is_empty() {
            continue;
        }
        if nbrs(v).iter().all(|&(w, _)| of_node[w as usize] == NONE) {
            of_node[v] = count;
            for &(w, _) in nbrs(v) {
                of_node[w as usize] = count;
            }
            count += 1;
        }
    }
    // phase 2: join the strongest phase-1 neighbour (a snapshot, so joins do not chain)
    let phase1 = of_node.clone();
    for v in 0..nn {
        if of_node[v] != NONE {
            continue;
        }
        let best = nbrs(v)
            .iter()
            .filter(|&&(w, _)| phase1[w as usize] != NONE)
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .map(|&(w, _)| phase1[w as usize]);
        if let Some(agg) = best {
            of_node[v] = agg;
        }
    }
    // phase 3: what is left
    for v in 0..nn {
        if of_node[v] != NONE {
            continue;
        }
        of_node[v] = count;
        for &(w, _) in nbrs(v) {
            if of_node[w as usize] == NONE {
                of_node[w as usize] = count;
            }
        }
        count += 1;
    }
    Aggregates { of_node, count: count as usize }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path of n nodes.
    fn path(n: usize) -> NodeGraph {
        let mut ptr = vec![0];
        let mut adj = vec![];
        for v in 0..n {
            if v > 0 {
                adj.push(((v - 1) as u32, 1.0));
            }
            if v + 1 < n {
                adj.push(((v + 1) as u32, 1.0));
            }
            ptr.push(adj.len());
        }
        NodeGraph { ptr, adj }
    }

    #[test]
    fn every_node_gets_a_connected_aggregate() {
        for n in [1, 2, 3, 4, 7, 10, 31] {
            let g = path(n);
            let a = aggregate(&g);
            assert!(a.of_node.iter().all(|&x| (x as usize) < a.count), "n = {n}");
            // aggregates of a path are runs of consecutive nodes (connected)
            for agg in 0..a.count as u32 {
                let members: Vec<usize> = (0..n).filter(|&v| a.of_node[v] == agg).collect();
                assert!(!members.is_empty());
                assert_eq!(members.last().unwrap() - members[0] + 1, members.len(), "n = {n}: {members:?}");
            }
            if n >= 3 {
                // a path coarsens by about three
                assert!(a.count <= n.div_ceil(2), "n = {n}: {} aggregates", a.count);
            }
        }
    }
}
