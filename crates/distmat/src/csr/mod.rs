//! Row-distributed sparse matrices in CSR form.
//!
//! ```
//! use femor_distmat::{Comm, RowMap, DistCsr, DistMultiVec};
//! let comm = Comm::single();
//! let map = RowMap::uniform(3, 1);
//! // the 1D Laplacian [2 -1 0; -1 2 -1; 0 -1 2] from triplets
//! let (r, c, v) = (vec![0, 0, 1, 1, 1, 2, 2], vec![0, 1, 0, 1, 2, 1, 2],
//!                  vec![2.0, -1.0, -1.0, 2.0, -1.0, -1.0, 2.0]);
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(), &r, &c, &v).unwrap();
//! let x = DistMultiVec::from_local(&comm, map.clone(), 1, vec![1.0, 1.0, 1.0]).unwrap();
//! let mut y = DistMultiVec::zeros(&comm, map, 1);
//! a.spmm(&comm, &x, &mut y).unwrap();
//! assert_eq!(y.col(0), &[1.0, 0.0, 1.0]);
//! ```
//!
//! Storage. Each rank keeps its rows of the matrix; within a row the entries are stored
//! with *local* column indices (`u32`): indices below the number of owned columns refer to
//! the rank's own block of the domain vector (global column = block start + index), the
//! others to the rank's ghost columns, whose global indices (`usize`) are kept once in
//! [`DistCsr::ghosts`]. Owned columns come first in every row, so that a product can work
//! on them while the ghost values are still in flight. Symmetric matrices are stored with
//! both triangles (SpMM needs no transposed contributions); [`DistCsr::is_symmetric`]
//! records the claim.

mod combine;
mod matrix;
mod ops;
mod spmm;
#[cfg(test)]
mod tests;

pub use combine::CombinationPlan;
pub use matrix::DistCsr;
pub use ops::IndexSet;
pub use spmm::SpmmWorkspace;
