//! The tree algorithms of the analysis, one per function: elimination tree, postorders,
//! column counts, fundamental supernodes, their structures and the relaxed amalgamation.

use super::types::{Amalgamation, LowerPattern};
use crate::ordering::Graph;

/// Full symmetric adjacency (no self loops) from the lower pattern.
pub(super) fn symmetric_graph(p: &LowerPattern) -> Graph {
    let n = p.n;
    let mut deg = vec![0usize; n];
    for j in 0..n {
        for &i in &p.rowidx[p.colptr[j]..p.colptr[j + 1]] {
            if i != j {
                deg[i] += 1;
                deg[j] += 1;
            }
        }
    }
    let mut ptr = vec![0usize; n + 1];
    for i in 0..n {
        ptr[i + 1] = ptr[i] + deg[i];
    }
    let mut fill = ptr[..n].to_vec();
    let mut adj = vec![0usize; ptr[n]];
    for j in 0..n {
        for &i in &p.rowidx[p.colptr[j]..p.colptr[j + 1]] {
            if i != j {
                adj[fill[i]] = j;
                fill[i] += 1;
                adj[fill[j]] = i;
                fill[j] += 1;
            }
        }
    }
    Graph { n, ptr, adj }
}

/// Elimination tree of the graph `g` taken in the order `order` (new → old): parent of
/// each new index, `usize::MAX` for roots (Liu's algorithm with path compression).
pub fn etree(g: &Graph, order: &[usize]) -> Vec<usize> {
    let n = g.n;
    let mut inv = vec![0usize; n];
    for (k, &o) in order.iter().enumerate() {
        inv[o] = k;
    }
    let mut parent = vec![usize::MAX; n];
    let mut ancestor = vec![usize::MAX; n];
    for k in 0..n {
        for &o in &g.adj[g.ptr[order[k]]..g.ptr[order[k] + 1]] {
            let mut i = inv[o];
            if i >= k {
                continue;
            }
            // climb from i to the root of its current subtree, compressing the path to k
            while i != usize::MAX && i < k {
                let next = ancestor[i];
                ancestor[i] = k;
                if next == usize::MAX {
                    parent[i] = k;
                }
                i = next;
            }
        }
    }
    parent
}

/// A postorder of a forest given by parents: `post[k]` = the node visited k-th.
pub fn postorder(parent: &[usize]) -> Vec<usize> {
    let n = parent.len();
    let mut head = vec![usize::MAX; n];
    let mut next = vec![usize::MAX; n];
    // children lists in increasing order
    for j in (0..n).rev() {
        if parent[j] != usize::MAX {
            next[j] = head[parent[j]];
            head[parent[j]] = j;
        }
    }
    let mut post = Vec::with_capacity(n);
    let mut stack = Vec::new();
    for root in 0..n {
        if parent[root] != usize::MAX {
            continue;
        }
        stack.push(root);
        while let Some(&top) = stack.last() {
            let c = head[top];
            if c == usize::MAX {
                stack.pop();
                post.push(top);
            } else {
                head[top] = next[c];
                stack.push(c);
            }
        }
    }
    post
}

/// A postorder of the assembly tree that visits each node's children in decreasing order
/// of (subtree stack peak − contribution block): the order that minimizes the peak of the
/// contribution-block stack of a sequential traversal (Liu, 1986). `front[j]` and `cb[j]`
/// are the bytes of node j's frontal matrix and of the contribution block it leaves.
pub fn stack_postorder(parent: &[usize], front: &[u64], cb: &[u64]) -> Vec<usize> {
    let n = parent.len();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    for j in 0..n {
        if parent[j] != usize::MAX {
            children[parent[j]].push(j);
        }
    }
    // subtree peaks bottom-up, children sorted as they will be visited
    let mut peak = vec![0u64; n];
    for j in postorder(parent) {
        let kids = &mut children[j];
        kids.sort_by_key(|&c| std::cmp::Reverse(peak[c].saturating_sub(cb[c])));
        let (mut below, mut p) = (0u64, 0u64);
        for &c in kids.iter() {
            p = p.max(below + peak[c]);
            below += cb[c];
        }
        peak[j] = p.max(below + front[j]);
    }
    let mut post = Vec::with_capacity(n);
    let mut stack: Vec<(usize, usize)> = Vec::new();
    for root in (0..n).filter(|&j| parent[j] == usize::MAX) {
        stack.push((root, 0));
        while let Some(top) = stack.last_mut() {
            let (j, k) = *top;
            if k < children[j].len() {
                top.1 += 1;
                stack.push((children[j][k], 0));
            } else {
                stack.pop();
                post.push(j);
            }
        }
    }
    post
}

/// Column counts of L by row subtrees: for each column k, the number of (super)rows below
/// the diagonal and their total weight. `g` is labelled in elimination order.
pub fn column_counts(g: &Graph, parent: &[usize], weight: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let n = g.n;
    let mut count = vec![0usize; n];
    let mut wcount = vec![0usize; n];
    let mut mark = vec![usize::MAX; n];
    for i in 0..n {
        mark[i] = i;
        for &j0 in &g.adj[g.ptr[i]..g.ptr[i + 1]] {
            let mut j = j0;
            // L(i, j) ≠ 0 for every j on the path from a neighbour j0 < i up to i
            while j < i && mark[j] != i {
                mark[j] = i;
                count[j] += 1;
                wcount[j] += weight[i];
                j = parent[j];
            }
        }
    }
    (count, wcount)
}

/// Fundamental supernodes: maximal chains k, k+1, … where k+1 is k's parent and only
/// child and struct(k) = {k+1} ∪ struct(k+1). Returns the first node of each supernode.
pub fn fundamental_supernodes(parent: &[usize], count: &[usize]) -> Vec<usize> {
    let n = parent.len();
    let mut nchild = vec![0usize; n];
    for &p in parent {
        if p != usize::MAX {
            nchild[p] += 1;
        }
    }
    let mut starts = Vec::new();
    for k in 0..n {
        let joins = k > 0 && parent[k - 1] == k && nchild[k] == 1 && count[k - 1] == count[k] + 1;
        if !joins {
            starts.push(k);
        }
    }
    starts
}

/// Rows below each supernode (labels > its last member), from the members' adjacency and
/// the children's structures.
pub fn supernode_structures(g: &Graph, starts: &[usize], sn_parent: &[usize]) -> Vec<Vec<usize>> {
    let ns = starts.len();
    let n = g.n;
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); ns];
    for s in 0..ns {
        if sn_parent[s] != usize::MAX {
            children[sn_parent[s]].push(s);
        }
    }
    let mut mark = vec![usize::MAX; n];
    let mut out: Vec<Vec<usize>> = vec![Vec::new(); ns];
    for s in 0..ns {
        let last = if s + 1 < ns { starts[s + 1] - 1 } else { n - 1 };
        let mut rows = Vec::new();
        for k in starts[s]..=last {
            for &i in &g.adj[g.ptr[k]..g.ptr[k + 1]] {
                if i > last && mark[i] != s {
                    mark[i] = s;
                    rows.push(i);
                }
            }
        }
        for &c in &children[s] {
            for &i in &out[c] {
                if i > last && mark[i] != s {
                    mark[i] = s;
                    rows.push(i);
                }
            }
        }
        rows.sort_unstable();
        out[s] = rows;
    }
    out
}

/// Relaxed amalgamation over the supernodal tree: returns for each supernode the
/// supernode it was merged into (itself if kept). `cols[s]`, `rows[s]`: weights.
pub fn amalgamate(sn_parent: &[usize], cols: &[usize], rows: &[usize], rule: &Amalgamation) -> Vec<usize> {
    let ns = sn_parent.len();
    let entries = |c: usize, r: usize| (c * (c + 1) / 2 + c * r) as f64;
    let mut c = cols.to_vec();
    let mut zeros = vec![0.0f64; ns];
    let mut into: Vec<usize> = (0..ns).collect();
    // supernodes are numbered in postorder: children before parents
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); ns];
    for s in 0..ns {
        if sn_parent[s] != usize::MAX {
            children[sn_parent[s]].push(s);
        }
    }
    for p in 0..ns {
        for &ch in &children[p].clone() {
            let cn = c[ch] + c[p];
            let e_new = entries(cn, rows[p]);
            let nz = (entries(c[ch], rows[ch]) - zeros[ch]) + (entries(c[p], rows[p]) - zeros[p]);
            let z_new = e_new - nz;
            let frac = z_new / e_new;
            let ok =
                cn <= rule.always || (0..3).any(|q| cn <= rule.ncols[q] && frac <= rule.zeros[q]) || frac <= rule.zeros[2] * 0.2;
            if ok {
                into[ch] = p;
                c[p] = cn;
                zeros[p] = z_new;
            }
        }
    }
    // resolve chains: a supernode merged into one that was merged further
    for s in (0..ns).rev() {
        let mut t = into[s];
        while into[t] != t {
            t = into[t];
        }
        into[s] = t;
    }
    into
}
