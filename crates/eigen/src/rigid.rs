//! Exact rigid-body modes of a free body from its node coordinates.

use femor_distmat::{Comm, DistCsr, DistMultiVec, RowMap};

use crate::basis::{InnerProduct, Orthogonalizer};
use crate::EigenError;

/// The six rigid-body motions (three translations, three rotations about the centroid
/// `center`) evaluated at this rank's rows: `coords[i]` is the position of the node of
/// local row i and `dirs[i]` its direction (0–2 translations x, y, z; 3–5 rotations),
/// then M-orthonormalized (a body that cannot rotate, e.g. a line of nodes, keeps fewer
/// than six). Collective.
pub fn rigid_body_modes(
    comm: &Comm,
    map: &RowMap,
    coords: &[[f64; 3]],
    dirs: &[u8],
    center: [f64; 3],
    m: &DistCsr,
) -> Result<DistMultiVec, EigenError> {
    let raw = femor_distmat::rigid_body_motions(comm, map, coords, dirs, center, 1.0)?;
    let mut orth = Orthogonalizer::new(InnerProduct::Matrix(m));
    orth.deflation_tol = 1e-8;
    Ok(orth.orthonormalize(comm, &raw, None)?.q)
}
