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
    let nloc = map.local_len(comm.rank());
    if coords.len() != nloc || dirs.len() != nloc {
        return Err(EigenError::Invalid(format!(
            "rigid-body modes need one coordinate and direction per local row ({nloc}), got {} and {}",
            coords.len(),
            dirs.len()
        )));
    }
    let mut data = vec![0.0; nloc * 6];
    for i in 0..nloc {
        let p = [coords[i][0] - center[0], coords[i][1] - center[1], coords[i][2] - center[2]];
        let d = dirs[i] as usize;
        for mode in 0..6 {
            let val = if mode < 3 {
                if d == mode {
                    1.0
                } else {
                    0.0
                }
            } else {
                let axis = mode - 3;
                if d < 3 {
                    // (e_axis × p)_d
                    let e = [(axis == 0) as u8 as f64, (axis == 1) as u8 as f64, (axis == 2) as u8 as f64];
                    let cross = [e[1] * p[2] - e[2] * p[1], e[2] * p[0] - e[0] * p[2], e[0] * p[1] - e[1] * p[0]];
                    cross[d]
                } else if d - 3 == axis {
                    1.0
                } else {
                    0.0
                }
            };
            data[i + mode * nloc] = val;
        }
    }
    let raw = DistMultiVec::from_local(comm, map.clone(), 6, data)?;
    let mut orth = Orthogonalizer::new(InnerProduct::Matrix(m));
    orth.deflation_tol = 1e-8;
    Ok(orth.orthonormalize(comm, &raw, None)?.q)
}
