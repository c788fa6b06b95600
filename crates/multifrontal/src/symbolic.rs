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

use crate::error::FactorError;
use crate::ordering::{self, Graph, Ordering};
use crate::panel::trapezoid_entries;

/// The pattern of the lower triangle of a symmetric matrix by columns (row ≥ column),
/// in the original numbering; entries of column j are `rowidx[colptr[j]..colptr[j+1]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LowerPattern {
    pub n: usize,
    pub colptr: Vec<usize>,
    pub rowidx: Vec<usize>,
}

/// Relaxed amalgamation: merge a child into its parent when the merged supernode has at
/// most `ncols[q]` columns and a fraction of explicit zeros at most `zeros[q]`, for the
/// first q that applies (always when it has at most `always` columns).
#[derive(Clone, Debug, PartialEq)]
pub struct Amalgamation {
    pub always: usize,
    pub ncols: [usize; 3],
    pub zeros: [f64; 3],
}

impl Default for Amalgamation {
    fn default() -> Self {
        // the fastest of the amalgamation sweep of `femor bench factor` on both benchmark
        // models, within MUMPS's factor entries (see bench/RESULTS.md and the README)
        Amalgamation { always: 16, ncols: [32, 64, 128], zeros: [0.5, 0.15, 0.05] }
    }
}

/// Options of the analysis.
#[derive(Clone, Debug, PartialEq)]
pub struct AnalysisOptions {
    pub ordering: Ordering,
    pub amalgamation: Amalgamation,
    /// several ranks: subtrees with fewer flops stay on one rank instead of being shared
    /// (sharing a small front costs more in messages than it saves)
    pub min_shared_flops: f64,
    /// several ranks: shared fronts with more fully summed columns are split into a chain
    /// of pieces factored by different masters
    pub split_cols: usize,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        AnalysisOptions {
            ordering: Ordering::default(),
            amalgamation: Amalgamation::default(),
            min_shared_flops: 5e7,
            split_cols: 512,
        }
    }
}

/// One front of the assembly tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Front {
    /// fully summed columns: final positions `col_start..col_end`
    pub col_start: usize,
    pub col_end: usize,
    /// rows below the fully summed block (final positions, ascending)
    pub rows: Vec<u32>,
    pub parent: Option<usize>,
    pub children: Vec<usize>,
    /// nominal position in the parent's front ([parent cols | parent rows]) of each row
    pub parent_map: Vec<u32>,
    /// A's lower entries assembled here: (nominal row, column, index into A's lower values)
    pub a_entries: Vec<(u32, u32, u32)>,
}

impl Front {
    pub fn ncols(&self) -> usize {
        self.col_end - self.col_start
    }
    pub fn nrows_below(&self) -> usize {
        self.rows.len()
    }
}

/// What the analysis predicts the numeric phase does (without delayed pivots).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prediction {
    /// entries of L (unit diagonal excluded) plus D, counted over the lower trapezoids
    pub factor_entries: u64,
    /// floating-point operations of the numeric factorization
    pub flops: f64,
    /// bytes of the stored factor: panels, index lists and pivots ([`crate::panel::panel_bytes`])
    pub factor_bytes: u64,
    /// peak bytes of fronts plus contribution blocks in a sequential postorder traversal
    /// (exact without delayed pivots: `FactorOptions::parallel` off)
    pub peak_active_bytes: u64,
    pub n_fronts: usize,
    pub max_front: usize,
    pub n_supervariables: usize,
}

/// The result of the analysis: permutation, assembly tree, index maps and predictions.
#[derive(Clone, Debug)]
pub struct Symbolic {
    pub n: usize,
    /// `perm[new] = old`
    pub perm: Vec<usize>,
    /// `iperm[old] = new`
    pub iperm: Vec<usize>,
    /// fronts in postorder (children before parents)
    pub fronts: Vec<Front>,
    /// number of stored lower entries of A the analysis saw
    pub a_nnz: usize,
    pub prediction: Prediction,
}

/// Floating-point operations to eliminate `ne` pivots from a front of order m (LDLᵀ, lower
/// triangle updated): Σₖ (m−k−1) divisions + (m−k−1)(m−k) for the rank-1 updates.
pub fn front_flops(m: usize, ne: usize) -> f64 {
    (0..ne).map(|k| (m - k - 1) as f64 * (1.0 + (m - k) as f64)).sum()
}

/// Full symmetric adjacency (no self loops) from the lower pattern.
fn symmetric_graph(p: &LowerPattern) -> Graph {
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

/// Factor size, flops and the active memory of a sequential postorder traversal.
fn predict(fronts: &[Front], nsv: usize) -> Prediction {
    let mut p = Prediction { n_fronts: fronts.len(), n_supervariables: nsv, ..Default::default() };
    for f in fronts {
        let (c, r) = (f.ncols(), f.nrows_below());
        let m = c + r;
        p.factor_entries += trapezoid_entries(m, c);
        p.flops += front_flops(m, c);
        p.factor_bytes += crate::panel::panel_bytes(m, c);
        p.max_front = p.max_front.max(m);
    }
    p.peak_active_bytes = active_peak(fronts);
    p
}

/// Bytes of the dense frontal matrix of a front of order m, as the numeric phase holds it.
pub(crate) fn front_bytes(m: usize) -> u64 {
    (8 * m * m) as u64
}

/// Bytes of the contribution block of r rows a front leaves (packed lower triangle).
pub(crate) fn cb_bytes(r: usize) -> u64 {
    (4 * r * (r + 1)) as u64
}

/// The first front of each front's subtree: in postorder a subtree is `first[s]..=s`.
pub(crate) fn subtree_first(fronts: &[Front]) -> Vec<usize> {
    let mut first: Vec<usize> = (0..fronts.len()).collect();
    for s in 0..fronts.len() {
        if let Some(p) = fronts[s].parent {
            first[p] = first[p].min(first[s]);
        }
    }
    first
}

/// The peak bytes of frontal matrices plus contribution blocks in a sequential traversal of
/// postordered fronts (a whole forest, or one subtree: its descendants precede it
/// contiguously), as the numeric phase holds them: a front beside its children's blocks,
/// then beside its own block while that is copied out.
pub(crate) fn active_peak(fronts: &[Front]) -> u64 {
    let mut stack: Vec<u64> = Vec::new(); // CB bytes on the stack
    let (mut on_stack, mut peak) = (0u64, 0u64);
    for f in fronts {
        let (c, r) = (f.ncols(), f.nrows_below());
        let front = front_bytes(c + r);
        peak = peak.max(on_stack + front);
        for _ in &f.children {
            on_stack -= stack.pop().unwrap_or(0);
        }
        let cb = if f.parent.is_some() { cb_bytes(r) } else { 0 };
        peak = peak.max(on_stack + front + cb);
        if f.parent.is_some() {
            stack.push(cb);
            on_stack += cb;
        }
    }
    peak
}

/// Sums of a per-front quantity over each front's subtree (the front and all its
/// descendants; fronts are in postorder).
pub(crate) fn subtree_sums(sym: &Symbolic, own: impl Fn(&Front) -> f64) -> Vec<f64> {
    let mut w = vec![0.0; sym.fronts.len()];
    for (s, f) in sym.fronts.iter().enumerate() {
        w[s] += own(f);
        if let Some(p) = f.parent {
            let v = w[s];
            w[p] += v;
        }
    }
    w
}

/// Subtree flops: the front's own elimination plus all its descendants'.
pub(crate) fn subtree_flops(sym: &Symbolic) -> Vec<f64> {
    subtree_sums(sym, |f| front_flops(f.ncols() + f.rows.len(), f.ncols()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lower_of_dense(a: &[Vec<bool>]) -> LowerPattern {
        let n = a.len();
        let mut colptr = vec![0];
        let mut rowidx = vec![];
        for j in 0..n {
            for i in j..n {
                if a[i][j] || i == j {
                    rowidx.push(i);
                }
            }
            colptr.push(rowidx.len());
        }
        LowerPattern { n, colptr, rowidx }
    }

    /// Dense symbolic Cholesky: the exact count of L's entries for a given order.
    fn dense_fill(a: &[Vec<bool>], perm: &[usize]) -> u64 {
        let n = a.len();
        let mut m = vec![vec![false; n]; n];
        for i in 0..n {
            for j in 0..n {
                m[i][j] = a[perm[i]][perm[j]] || a[perm[j]][perm[i]] || i == j;
            }
        }
        for k in 0..n {
            for i in k + 1..n {
                if m[i][k] {
                    for j in k + 1..=i {
                        if m[j][k] {
                            m[i][j] = true;
                        }
                    }
                }
            }
        }
        (0..n).map(|j| (j..n).filter(|&i| m[i][j]).count() as u64).sum()
    }

    #[test]
    fn etree_postorder_and_counts_of_an_arrow() {
        // arrow matrix: every row couples to the last
        let n = 5;
        let a: Vec<Vec<bool>> = (0..n).map(|i| (0..n).map(|j| i == n - 1 || j == n - 1 || i == j).collect()).collect();
        let p = lower_of_dense(&a);
        let g = symmetric_graph(&p);
        let parent = etree(&g, &(0..n).collect::<Vec<_>>());
        assert_eq!(parent, vec![4, 4, 4, 4, usize::MAX]);
        assert_eq!(postorder(&parent), vec![0, 1, 2, 3, 4]);
        let (count, w) = column_counts(&g, &parent, &[1; 5]);
        assert_eq!(count, vec![1, 1, 1, 1, 0]);
        assert_eq!(w, count);
    }

    #[test]
    fn predicted_entries_match_a_dense_symbolic_factorization() {
        // random sparse patterns, no amalgamation: prediction = exact fill
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as f64 / (1u64 << 31) as f64
        };
        for n in [1usize, 2, 3, 7, 20, 40] {
            let mut a = vec![vec![false; n]; n];
            for i in 0..n {
                for j in 0..i {
                    if rnd() < 0.15 {
                        a[i][j] = true;
                        a[j][i] = true;
                    }
                }
            }
            let p = lower_of_dense(&a);
            for ord in [Ordering::Natural, Ordering::Amd, Ordering::Metis] {
                let opts = AnalysisOptions {
                    ordering: ord.clone(),
                    amalgamation: Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] },
                    ..Default::default()
                };
                let s = analyze_pattern(&p, &opts).unwrap();
                assert_eq!(s.prediction.factor_entries, dense_fill(&a, &s.perm), "n = {n}, {ord:?}");
                // every front's columns are contiguous and cover 0..n in order
                let mut next = 0;
                for f in &s.fronts {
                    assert_eq!(f.col_start, next);
                    next = f.col_end;
                    assert!(f.rows.iter().all(|&r| r as usize >= f.col_end));
                }
                assert_eq!(next, n);
                assert_eq!(s.fronts.iter().map(|f| f.a_entries.len()).sum::<usize>(), p.rowidx.len());
            }
        }
    }

    #[test]
    fn amalgamation_reduces_fronts_without_losing_entries() {
        let n: usize = 60;
        let a: Vec<Vec<bool>> = (0..n).map(|i| (0..n).map(|j| i.abs_diff(j) <= 2 || (i + j) % 17 == 0).collect()).collect();
        let p = lower_of_dense(&a);
        let none = AnalysisOptions {
            ordering: Ordering::Amd,
            amalgamation: Amalgamation { always: 0, ncols: [0; 3], zeros: [0.0; 3] },
            ..Default::default()
        };
        let s0 = analyze_pattern(&p, &none).unwrap();
        let s1 = analyze_pattern(&p, &AnalysisOptions { ordering: Ordering::Amd, ..Default::default() }).unwrap();
        assert!(s1.fronts.len() < s0.fronts.len());
        assert!(s1.prediction.factor_entries >= s0.prediction.factor_entries);
    }

    /// Stack peak of visiting the forest `parent` in the order `post` (fronts allocated on
    /// top of their children's blocks, as [`active_peak`] counts).
    fn stack_peak(parent: &[usize], front: &[u64], cb: &[u64], post: &[usize]) -> u64 {
        let (mut on_stack, mut peak) = (0u64, 0u64);
        for &j in post {
            peak = peak.max(on_stack + front[j]);
            on_stack -= (0..parent.len()).filter(|&c| parent[c] == j).map(|c| cb[c]).sum::<u64>();
            if parent[j] != usize::MAX {
                on_stack += cb[j];
            }
        }
        peak
    }

    /// Every postorder of the forest (every order of every node's children).
    fn all_postorders(parent: &[usize]) -> Vec<Vec<usize>> {
        fn perms(v: &[usize]) -> Vec<Vec<usize>> {
            if v.len() <= 1 {
                return vec![v.to_vec()];
            }
            let mut out = Vec::new();
            for i in 0..v.len() {
                let mut rest = v.to_vec();
                let x = rest.remove(i);
                for mut p in perms(&rest) {
                    p.insert(0, x);
                    out.push(p);
                }
            }
            out
        }
        fn visits(j: usize, parent: &[usize]) -> Vec<Vec<usize>> {
            let kids: Vec<usize> = (0..parent.len()).filter(|&c| parent[c] == j).collect();
            let mut out = Vec::new();
            for order in perms(&kids) {
                let mut partial = vec![Vec::new()];
                for c in order {
                    let sub = visits(c, parent);
                    partial = partial.iter().flat_map(|p| sub.iter().map(move |s| [p.clone(), s.clone()].concat())).collect();
                }
                out.extend(partial.into_iter().map(|mut p| {
                    p.push(j);
                    p
                }));
            }
            out
        }
        let roots: Vec<usize> = (0..parent.len()).filter(|&j| parent[j] == usize::MAX).collect();
        let mut all = vec![Vec::new()];
        for r in roots {
            let sub = visits(r, parent);
            all = all.iter().flat_map(|p| sub.iter().map(move |s| [p.clone(), s.clone()].concat())).collect();
        }
        all
    }

    #[test]
    fn stack_postorder_is_a_postorder_with_the_least_stack_peak() {
        // the order matters: a child leaving a big block goes last
        let parent = [2, 2, usize::MAX];
        let (front, cb) = ([10, 10, 5], [9, 1, 0]);
        assert_eq!(stack_postorder(&parent, &front, &cb), vec![1, 0, 2]);
        // 1 first: 1's block (1) under 0's front (10), then both blocks under the root (5)
        assert_eq!(stack_peak(&parent, &front, &cb, &[1, 0, 2]), 15);
        assert_eq!(stack_peak(&parent, &front, &cb, &[0, 1, 2]), 19);
        // random small forests against every postorder
        let mut seed = 99u64;
        let mut rnd = |m: u64| {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) % m
        };
        for _ in 0..200 {
            let n = 1 + rnd(7) as usize;
            // node j's parent lies above it, or it is a root
            let parent: Vec<usize> = (0..n)
                .map(|j| if j + 1 == n || rnd(5) == 0 { usize::MAX } else { j + 1 + rnd((n - j - 1) as u64) as usize })
                .collect();
            let cb: Vec<u64> = (0..n).map(|j| if parent[j] == usize::MAX { 0 } else { 1 + rnd(20) }).collect();
            let front: Vec<u64> = (0..n).map(|j| cb[j] + rnd(30)).collect();
            let post = stack_postorder(&parent, &front, &cb);
            let mut seen = vec![false; n];
            for &j in &post {
                assert!((0..n).filter(|&c| parent[c] == j).all(|c| seen[c]), "{parent:?}: {post:?} visits {j} before a child");
                seen[j] = true;
            }
            assert!(seen.iter().all(|&x| x));
            let best = all_postorders(&parent).iter().map(|p| stack_peak(&parent, &front, &cb, p)).min().unwrap();
            assert_eq!(stack_peak(&parent, &front, &cb, &post), best, "{parent:?} {front:?} {cb:?}");
        }
    }
}
