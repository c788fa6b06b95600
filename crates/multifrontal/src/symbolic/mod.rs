//! Symbolic analysis: from the pattern of A to the assembly tree of fronts.
//!
//! ```
//! use femor_multifrontal::symbolic::{analyze_pattern, Amalgamation, AnalysisOptions, LowerPattern};
//! use femor_multifrontal::ordering::Ordering;
//! // tridiagonal 4 × 4: lower triangle by columns
//! let p = LowerPattern { n: 4, colptr: vec![0, 2, 4, 6, 7], rowidx: vec![0, 1, 1, 2, 2, 3, 3] };
//! let none = Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] };
//! let opts = AnalysisOptions { ordering: Ordering::Natural, amalgamation: none, ..Default::default() };
//! let s = analyze_pattern(&p, &opts).unwrap();
//! assert_eq!(s.prediction.factor_entries, 7);
//! ```
//!
//! The steps, each a short function below, as a reader follows them:
//! 1. [`compress`](crate::ordering::compress) the graph to supervariables (DOF of a node);
//! 2. order the supervariables (METIS nested dissection by default);
//! 3. [`etree`] of the ordered compressed graph and its [`postorder`];
//! 4. [`column_counts`]: weighted row counts of every column of L, by row subtrees;
//! 5. [`fundamental_supernodes`]: chains with nested structure;
//! 6. [`supernode_structures`]: the row indices below each supernode;
//! 7. [`amalgamate`]: relaxed merging of small supernodes into their parents;
//! 8. the final permutation, fronts with their index maps, and the predictions.
//!
//! Everything is computed once per sparsity pattern and reused for every shift σ.

mod predict;
#[cfg(test)]
mod tests;
mod tree;
mod types;

use crate::error::FactorError;
use crate::ordering::{self, Graph, Ordering};

use predict::predict;
pub(crate) use predict::{active_peak, cb_bytes, front_bytes, subtree_first, subtree_flops, subtree_sums};
use tree::symmetric_graph;
pub use tree::{amalgamate, column_counts, etree, fundamental_supernodes, postorder, stack_postorder, supernode_structures};
pub use types::{front_flops, Amalgamation, AnalysisOptions, Front, LowerPattern, Prediction, Symbolic};

/// The whole analysis from a lower pattern.
pub fn analyze_pattern(p: &LowerPattern, opts: &AnalysisOptions) -> Result<Symbolic, FactorError> {
    analyze_pattern_with(p, opts, true)
}

/// [`analyze_pattern`], with the fronts' maps of A's entries (`Front::a_entries`) only when
/// `entry_maps`: a factorization that reads A's rows in place (one rank) needs none.
pub fn analyze_pattern_with(p: &LowerPattern, opts: &AnalysisOptions, entry_maps: bool) -> Result<Symbolic, FactorError> {
    let n = p.n;
    let g = symmetric_graph(p);
    // 1–2: supervariables and their order
    let (sv_ptr, cg) = match &opts.ordering {
        Ordering::User(_) => ((0..=n).collect::<Vec<_>>(), g.clone()),
        _ => {
            let c = ordering::compress(&g);
            (c.sv_ptr, c.graph)
        }
    };
    let ns = cg.n;
    let weight: Vec<usize> = (0..ns).map(|s| sv_ptr[s + 1] - sv_ptr[s]).collect();
    let order: Vec<usize> = match &opts.ordering {
        Ordering::Metis => ordering::metis_nd(&cg, &weight.iter().map(|&w| w as i32).collect::<Vec<_>>())?,
        Ordering::Amd => ordering::amd(&cg)?,
        Ordering::Natural => (0..ns).collect(),
        Ordering::User(perm) => {
            ordering::check_permutation(perm, n)?;
            perm.clone()
        }
    };
    // 3: etree, postorder, relabel the compressed graph in elimination order
    let parent0 = etree(&cg, &order);
    let post = postorder(&parent0);
    let order: Vec<usize> = post.iter().map(|&k| order[k]).collect();
    let mut label = vec![0usize; ns];
    for (k, &o) in order.iter().enumerate() {
        label[o] = k;
    }
    let lg = {
        let mut ptr = vec![0usize];
        let mut adj = Vec::with_capacity(cg.adj.len());
        for &o in &order {
            adj.extend(cg.adj[cg.ptr[o]..cg.ptr[o + 1]].iter().map(|&x| label[x]));
            ptr.push(adj.len());
        }
        Graph { n: ns, ptr, adj }
    };
    let lweight: Vec<usize> = order.iter().map(|&o| weight[o]).collect();
    let parent = etree(&lg, &(0..ns).collect::<Vec<_>>());
    // 4–6: counts, fundamental supernodes and their structures
    let (count, _wcount) = column_counts(&lg, &parent, &lweight);
    let starts = fundamental_supernodes(&parent, &count);
    let nsn = starts.len();
    let mut sn_of = vec![0usize; ns];
    for s in 0..nsn {
        let end = if s + 1 < nsn { starts[s + 1] } else { ns };
        for k in starts[s]..end {
            sn_of[k] = s;
        }
    }
    let sn_last = |s: usize| if s + 1 < nsn { starts[s + 1] - 1 } else { ns - 1 };
    let sn_parent: Vec<usize> =
        (0..nsn).map(|s| parent[sn_last(s)]).map(|p| if p == usize::MAX { p } else { sn_of[p] }).collect();
    let structs = supernode_structures(&lg, &starts, &sn_parent);
    debug_assert!((0..nsn).all(|s| structs[s].len() == count[sn_last(s)]));
    // 7: amalgamation in DOF weights
    let scol: Vec<usize> = (0..nsn).map(|s| (starts[s]..=sn_last(s)).map(|k| lweight[k]).sum()).collect();
    let srow: Vec<usize> = structs.iter().map(|r| r.iter().map(|&k| lweight[k]).sum()).collect();
    let into = amalgamate(&sn_parent, &scol, &srow, &opts.amalgamation);
    // 8: merged supernodes (groups), their tree, postorder, final permutation
    let groups: Vec<usize> = (0..nsn).filter(|&s| into[s] == s).collect();
    let mut gid = vec![usize::MAX; nsn];
    for (k, &s) in groups.iter().enumerate() {
        gid[s] = k;
    }
    let nf = groups.len();
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); nf];
    for s in 0..nsn {
        members[gid[into[s]]].push(s);
    }
    let gparent: Vec<usize> =
        groups.iter().map(|&s| sn_parent[s]).map(|p| if p == usize::MAX { p } else { gid[into[p]] }).collect();
    // front and contribution-block bytes of each group, as `active_peak` counts them
    let gcols: Vec<usize> = (0..nf).map(|g| members[g].iter().map(|&s| scol[s]).sum()).collect();
    let gfront: Vec<u64> = (0..nf).map(|g| front_bytes(gcols[g] + srow[groups[g]])).collect();
    let gcb: Vec<u64> = (0..nf).map(|g| cb_bytes(srow[groups[g]])).collect();
    let gpost = stack_postorder(&gparent, &gfront, &gcb);
    let mut fpos = vec![0usize; nf];
    for (k, &gq) in gpost.iter().enumerate() {
        fpos[gq] = k;
    }
    let mut perm = Vec::with_capacity(n);
    let mut sv_new_start = vec![0usize; ns];
    let mut col_ranges = vec![(0usize, 0usize); nf];
    for &gq in &gpost {
        let c0 = perm.len();
        for &s in &members[gq] {
            for k in starts[s]..=sn_last(s) {
                sv_new_start[k] = perm.len();
                let o = order[k];
                perm.extend(sv_ptr[o]..sv_ptr[o + 1]);
            }
        }
        col_ranges[fpos[gq]] = (c0, perm.len());
    }
    let mut iperm = vec![0usize; n];
    for (k, &o) in perm.iter().enumerate() {
        iperm[o] = k;
    }
    let mut fronts: Vec<Front> = Vec::with_capacity(nf);
    for k in 0..nf {
        let gq = gpost[k];
        let top = groups[gq];
        // positions fit in u32: the matrix's order was checked
        let mut rows: Vec<u32> =
            structs[top].iter().flat_map(|&sv| sv_new_start[sv]..sv_new_start[sv] + lweight[sv]).map(|r| r as u32).collect();
        rows.sort_unstable();
        rows.shrink_to_fit();
        let parent = if gparent[gq] == usize::MAX { None } else { Some(fpos[gparent[gq]]) };
        fronts.push(Front {
            col_start: col_ranges[k].0,
            col_end: col_ranges[k].1,
            rows,
            parent,
            children: vec![],
            parent_map: vec![],
            a_entries: vec![],
        });
    }
    for k in 0..nf {
        if let Some(p) = fronts[k].parent {
            fronts[p].children.push(k);
        }
    }
    // index maps: rows of each front in its parent's nominal front
    for k in 0..nf {
        if let Some(p) = fronts[k].parent {
            let (pc0, pc1, prow) = (fronts[p].col_start, fronts[p].col_end, fronts[p].rows.clone());
            let map: Vec<u32> = fronts[k]
                .rows
                .iter()
                .map(|&r| {
                    let r = r as usize;
                    if (pc0..pc1).contains(&r) {
                        (r - pc0) as u32
                    } else {
                        (pc1 - pc0 + prow.binary_search(&(r as u32)).expect("a child's rows lie in its parent's front")) as u32
                    }
                })
                .collect();
            fronts[k].parent_map = map;
        }
    }
    // A's lower entries, by the front owning their column
    if entry_maps {
        front_entry_maps(p, &iperm, &mut fronts)?;
    }
    let prediction = predict(&fronts, ns);
    Ok(Symbolic { n, perm, iperm, fronts, a_nnz: p.rowidx.len(), prediction })
}

/// Each front's list of A's lower entries it assembles (`Front::a_entries`).
fn front_entry_maps(p: &LowerPattern, iperm: &[usize], fronts: &mut [Front]) -> Result<(), FactorError> {
    let (n, nf) = (p.n, fronts.len());
    let mut front_of_col = vec![0usize; n];
    for (k, f) in fronts.iter().enumerate() {
        for c in f.col_start..f.col_end {
            front_of_col[c] = k;
        }
    }
    if p.rowidx.len() > u32::MAX as usize {
        return Err(FactorError::DimMismatch("more than 2^32 stored entries in the lower triangle".into()));
    }
    // exact capacities: these lists are the largest part of what the analysis keeps
    let mut count = vec![0usize; nf];
    for j in 0..n {
        for &i in &p.rowidx[p.colptr[j]..p.colptr[j + 1]] {
            count[front_of_col[iperm[i].min(iperm[j])]] += 1;
        }
    }
    for (f, &c) in fronts.iter_mut().zip(&count) {
        f.a_entries.reserve_exact(c);
    }
    let mut src = 0u32;
    for j in 0..n {
        for &i in &p.rowidx[p.colptr[j]..p.colptr[j + 1]] {
            let (a, b) = (iperm[i], iperm[j]);
            let (r, c) = if a >= b { (a, b) } else { (b, a) };
            let f = &mut fronts[front_of_col[c]];
            let lc = (c - f.col_start) as u32;
            let lr = if r < f.col_end {
                (r - f.col_start) as u32
            } else {
                (f.ncols() + f.rows.binary_search(&(r as u32)).expect("A's entries lie in the front of their column")) as u32
            };
            f.a_entries.push((lr, lc, src));
            src += 1;
        }
    }
    Ok(())
}
