//! Distributed linear algebra for femor: communicators, row maps, row-distributed CSR
//! matrices and distributed multivectors.
//!
//! ```
//! use femor_distmat::{Comm, RowMap, DistCsr, DistMultiVec};
//! let comm = Comm::single();                      // or Runtime::init()?.world() under MPI
//! let map = RowMap::uniform(2, comm.size());
//! let a = DistCsr::from_triplets(&comm, map.clone(), map.clone(),
//!                                &[0, 1], &[0, 1], &[2.0, 3.0]).unwrap();
//! let x = DistMultiVec::from_fn(&comm, map.clone(), 1, |_, _| 1.0);
//! let mut y = DistMultiVec::zeros(&comm, map, 1);
//! a.spmm(&comm, &x, &mut y).unwrap();
//! assert_eq!(y.col(0), &[2.0, 3.0]);
//! ```
//!
//! Layers above see matrices and vectors only through this crate. No operation holds a
//! global-sized array on one rank except the explicit gathers.

pub mod abort;
pub mod comm;
pub mod csr;
pub mod error;
pub mod groups;
pub mod halo;
pub mod kernels;
pub mod launcher;
pub mod multivec;
pub mod outbox;
pub mod product;
pub mod rowmap;

pub use comm::{Comm, ReduceOp, Runtime};
pub use csr::{CombinationPlan, DistCsr, IndexSet, SpmmWorkspace};
pub use error::{CommError, DistError};
pub use groups::RankGroups;
pub use multivec::{rigid_body_motions, DistMultiVec};
pub use outbox::Outbox;
pub use rowmap::RowMap;
