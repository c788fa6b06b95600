//! Fill-reducing orderings of the compressed graph: METIS nested dissection (default),
//! approximate minimum degree (faer's AMD), or a permutation given by the user.
//!
//! ```
//! use femor_multifrontal::ordering::{compress, Graph};
//! // two DOF with identical patterns form one supervariable
//! let g = Graph { n: 3, ptr: vec![0, 2, 4, 6], adj: vec![0, 1, 0, 1, 1, 2] };
//! let c = compress(&g);
//! assert!(c.sv_ptr.len() >= 2);
//! ```

use crate::error::FactorError;

/// A symmetric adjacency structure in CSR form (`adj[ptr[i]..ptr[i+1]]`, may include i).
#[derive(Clone, Debug, PartialEq)]
pub struct Graph {
    pub n: usize,
    pub ptr: Vec<usize>,
    pub adj: Vec<usize>,
}

/// Which ordering to use.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum Ordering {
    #[default]
    Metis,
    Amd,
    /// `perm[new] = old`, a permutation of 0..n of the DOF
    User(Vec<usize>),
    /// the natural order (for tests)
    Natural,
}

impl std::str::FromStr for Ordering {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "metis" => Ok(Ordering::Metis),
            "amd" => Ok(Ordering::Amd),
            "natural" => Ok(Ordering::Natural),
            _ => Err(format!("unknown ordering {s:?} (metis, amd, natural)")),
        }
    }
}

/// Supervariables: consecutive variables with identical adjacency (the DOF of a node).
#[derive(Clone, Debug, PartialEq)]
pub struct Compressed {
    /// supervariable s holds variables `sv_ptr[s]..sv_ptr[s+1]`
    pub sv_ptr: Vec<usize>,
    /// the graph between supervariables, without self loops
    pub graph: Graph,
}

/// Groups consecutive variables whose sorted patterns (self included) are equal.
pub fn compress(g: &Graph) -> Compressed {
    let pattern = |i: usize| {
        let mut p: Vec<usize> = g.adj[g.ptr[i]..g.ptr[i + 1]].to_vec();
        p.push(i);
        p.sort_unstable();
        p.dedup();
        p
    };
    let mut sv_ptr = vec![0];
    let mut prev: Option<Vec<usize>> = None;
    for i in 0..g.n {
        let p = pattern(i);
        if prev.as_ref() != Some(&p) && i > 0 {
            sv_ptr.push(i);
        }
        prev = Some(p);
    }
    if g.n > 0 {
        sv_ptr.push(g.n);
    }
    let ns = sv_ptr.len().saturating_sub(1);
    let mut sv_of = vec![0usize; g.n];
    for s in 0..ns {
        for v in sv_ptr[s]..sv_ptr[s + 1] {
            sv_of[v] = s;
        }
    }
    let mut ptr = vec![0usize];
    let mut adj = Vec::new();
    for s in 0..ns {
        let i = sv_ptr[s];
        let start = adj.len();
        adj.extend(g.adj[g.ptr[i]..g.ptr[i + 1]].iter().map(|&j| sv_of[j]).filter(|&t| t != s));
        adj[start..].sort_unstable();
        let mut w = start;
        for r in start..adj.len() {
            if r == start || adj[r] != adj[w - 1] {
                adj[w] = adj[r];
                w += 1;
            }
        }
        adj.truncate(w);
        ptr.push(adj.len());
    }
    Compressed { sv_ptr, graph: Graph { n: ns, ptr, adj } }
}

/// Serializes the calls into METIS (see [`metis_nd`]).
static METIS_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// METIS nested dissection of `g` (no self loops) with vertex weights; returns
/// `perm[new] = old`. The one place femor calls METIS.
pub fn metis_nd(g: &Graph, weights: &[i32]) -> Result<Vec<usize>, FactorError> {
    let n = g.n;
    if n == 0 {
        return Ok(vec![]);
    }
    if n > i32::MAX as usize || g.adj.len() > i32::MAX as usize {
        return Err(FactorError::TooLargeForMetis(g.adj.len().max(n)));
    }
    let mut nv = n as i32;
    let mut xadj: Vec<i32> = g.ptr.iter().map(|&p| p as i32).collect();
    let mut adjncy: Vec<i32> = g.adj.iter().map(|&a| a as i32).collect();
    let mut vwgt: Vec<i32> = weights.to_vec();
    assert_eq!(vwgt.len(), n);
    let mut options = vec![0i32; metis_sys::METIS_NOPTIONS as usize];
    let mut perm = vec![0i32; n];
    let mut iperm = vec![0i32; n];
    // METIS seeds and draws from one process-wide random state (GKlib's): two orderings at
    // once in one process (threads of a test harness, of an application) would race on it
    // and order the same graph differently from run to run
    let _one_at_a_time = METIS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    // SAFETY: all arrays have the lengths METIS expects (n + 1, nnz, n, NOPTIONS, n, n)
    // and live across the call; METIS does not keep pointers.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        options[metis_sys::moptions_et_METIS_OPTION_NUMBERING as usize] = 0;
        if adjncy.is_empty() {
            // METIS cannot handle a graph without edges: any order is optimal
            return Ok((0..n).collect());
        }
        metis_sys::METIS_NodeND(
            &mut nv,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            vwgt.as_mut_ptr(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK {
        return Err(FactorError::Metis(status));
    }
    Ok(perm.into_iter().map(|p| p as usize).collect())
}

/// Approximate minimum degree (faer's AMD, an ordering only); returns `perm[new] = old`.
pub fn amd(g: &Graph) -> Result<Vec<usize>, FactorError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::SymbolicSparseColMatRef;
    let n = g.n;
    if n == 0 {
        return Ok(vec![]);
    }
    // faer wants the upper triangle by columns: column j holds rows i < j
    let mut colptr = vec![0usize; n + 1];
    let mut rows = Vec::with_capacity(g.adj.len() / 2);
    for j in 0..n {
        let mut c: Vec<usize> = g.adj[g.ptr[j]..g.ptr[j + 1]].iter().copied().filter(|&i| i < j).collect();
        c.sort_unstable();
        rows.extend(c);
        colptr[j + 1] = rows.len();
    }
    let a = SymbolicSparseColMatRef::new_checked(n, n, &colptr, None, &rows);
    let mut perm = vec![0usize; n];
    let mut iperm = vec![0usize; n];
    let mut buf = MemBuffer::new(faer::sparse::linalg::amd::order_scratch::<usize>(n, rows.len()));
    faer::sparse::linalg::amd::order(&mut perm, &mut iperm, a, Default::default(), MemStack::new(&mut buf))
        .map_err(|e| FactorError::DimMismatch(format!("AMD failed: {e:?}")))?;
    Ok(perm)
}

/// Checks that `perm` is a permutation of 0..n.
pub fn check_permutation(perm: &[usize], n: usize) -> Result<(), FactorError> {
    if perm.len() != n {
        return Err(FactorError::BadPermutation { n, why: format!("length {}", perm.len()) });
    }
    let mut seen = vec![false; n];
    for &p in perm {
        if p >= n || seen[p] {
            return Err(FactorError::BadPermutation { n, why: format!("entry {p} is out of range or repeated") });
        }
        seen[p] = true;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(nx: usize) -> Graph {
        // 2D 5-point grid with 3 DOF per point (each DOF couples to all DOF of neighbours)
        let np = nx * nx;
        let n = 3 * np;
        let mut ptr = vec![0];
        let mut adj = vec![];
        for v in 0..n {
            let p = v / 3;
            let (x, y) = (p % nx, p / nx);
            let mut nb = vec![p];
            if x > 0 {
                nb.push(p - 1);
            }
            if x + 1 < nx {
                nb.push(p + 1);
            }
            if y > 0 {
                nb.push(p - nx);
            }
            if y + 1 < nx {
                nb.push(p + nx);
            }
            for q in nb {
                for d in 0..3 {
                    adj.push(3 * q + d);
                }
            }
            ptr.push(adj.len());
        }
        Graph { n, ptr, adj }
    }

    #[test]
    fn compression_finds_nodes() {
        let g = grid(4);
        let c = compress(&g);
        assert_eq!(c.graph.n, 16);
        assert!(c.sv_ptr.windows(2).all(|w| w[1] - w[0] == 3));
        assert!(c.graph.adj.len() == 2 * (2 * 4 * 3));
    }

    #[test]
    fn orderings_are_permutations() {
        let c = compress(&grid(10));
        let p = metis_nd(&c.graph, &vec![3; c.graph.n]).unwrap();
        check_permutation(&p, c.graph.n).unwrap();
        let q = amd(&c.graph).unwrap();
        check_permutation(&q, c.graph.n).unwrap();
        assert!(check_permutation(&[0, 0], 2).is_err());
    }
}
