//! Node blocks and the near-null space that smoothed aggregation preserves.
//!
//! For elasticity the near-null space is the six rigid-body motions: a multigrid whose
//! coarse spaces reproduce them exactly keeps its convergence rate independent of the mesh
//! size. They are built from the node coordinates about one global centre, scaled by one
//! global length so that rotations and translations have similar magnitudes.

use femor_distmat::{Comm, DistMultiVec, ReduceOp, RowMap};

use crate::IterError;

/// Groups of consecutive local rows that belong to one node (aggregation works on nodes).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeBlocks {
    /// `ptr[v]..ptr[v + 1]` are the local rows of node v
    pub ptr: Vec<usize>,
}

impl NodeBlocks {
    /// Runs of consecutive rows with the same node id form one node (a node whose DOF a row
    /// map cuts in two becomes one node on each side).
    pub fn from_node_ids(ids: &[u64]) -> NodeBlocks {
        let mut ptr = vec![0];
        for i in 1..ids.len() {
            if ids[i] != ids[i - 1] {
                ptr.push(i);
            }
        }
        if !ids.is_empty() {
            ptr.push(ids.len());
        }
        NodeBlocks { ptr }
    }

    /// Every `size` consecutive rows form a node (the last one may be shorter).
    pub fn uniform(nrows: usize, size: usize) -> NodeBlocks {
        let size = size.max(1);
        let mut ptr: Vec<usize> = (0..nrows).step_by(size).collect();
        ptr.push(nrows);
        if nrows == 0 {
            ptr = vec![0];
        }
        NodeBlocks { ptr }
    }

    pub fn count(&self) -> usize {
        self.ptr.len() - 1
    }

    pub fn nrows(&self) -> usize {
        *self.ptr.last().unwrap()
    }

    /// The node of every local row.
    pub fn node_of_rows(&self) -> Vec<u32> {
        let mut out = vec![0u32; self.nrows()];
        for v in 0..self.count() {
            out[self.ptr[v]..self.ptr[v + 1]].fill(v as u32);
        }
        out
    }
}

/// The six rigid-body motions at this rank's rows (not orthonormalized): `coords[i]` is the
/// position of row i's node, `dirs[i]` its direction (0–2 translations x, y, z; 3–5
/// rotations). Rotations are about the centre of the global bounding box, divided by its
/// half diagonal. Collective.
pub fn rigid_body_near_null_space(
    comm: &Comm,
    map: &RowMap,
    coords: &[[f64; 3]],
    dirs: &[u8],
) -> Result<DistMultiVec, IterError> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for c in coords {
        for d in 0..3 {
            lo[d] = lo[d].min(c[d]);
            hi[d] = hi[d].max(c[d]);
        }
    }
    for d in 0..3 {
        lo[d] = comm.allreduce(lo[d], ReduceOp::Min);
        hi[d] = comm.allreduce(hi[d], ReduceOp::Max);
    }
    let center: [f64; 3] = std::array::from_fn(|d| if lo[d].is_finite() { 0.5 * (lo[d] + hi[d]) } else { 0.0 });
    let half_diag = (0..3).map(|d| if lo[d].is_finite() { (hi[d] - lo[d]).powi(2) } else { 0.0 }).sum::<f64>().sqrt() / 2.0;
    let scale = if half_diag > 0.0 { 1.0 / half_diag } else { 1.0 };
    Ok(femor_distmat::rigid_body_motions(comm, map, coords, dirs, center, scale)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_blocks_follow_the_ids() {
        let b = NodeBlocks::from_node_ids(&[7, 7, 7, 3, 3, 9]);
        assert_eq!(b.ptr, vec![0, 3, 5, 6]);
        assert_eq!(b.node_of_rows(), vec![0, 0, 0, 1, 1, 2]);
        assert_eq!(NodeBlocks::uniform(7, 3).ptr, vec![0, 3, 6, 7]);
        assert_eq!(NodeBlocks::from_node_ids(&[]).count(), 0);
    }

    #[test]
    fn rotations_are_cross_products() {
        let comm = Comm::single();
        let map = RowMap::uniform(3, 1);
        // one node at (1, 0, 0) relative to a centre: box from (-1,0,0) to (1,0,0)
        let coords = [[1.0, 0.0, 0.0]; 3];
        let mut all = coords.to_vec();
        all.extend([[-1.0, 0.0, 0.0]; 3]);
        let map2 = RowMap::uniform(6, 1);
        let b = rigid_body_near_null_space(&comm, &map2, &all, &[0, 1, 2, 0, 1, 2]).unwrap();
        // rotation about z (mode 5) of p = (1,0,0): e_z × p = (0, 1, 0)
        assert_eq!(&b.col(5)[0..3], &[0.0, 1.0, 0.0]);
        // rotation about y (mode 4): e_y × p = (0, 0, -1)
        assert_eq!(&b.col(4)[0..3], &[0.0, 0.0, -1.0]);
        assert_eq!(&b.col(0)[0..3], &[1.0, 0.0, 0.0]);
        assert!(rigid_body_near_null_space(&comm, &map, &coords, &[0, 1]).is_err());
    }
}
