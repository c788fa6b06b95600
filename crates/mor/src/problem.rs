//! The problem a reduction works on: K and M of the model, or of its clamped variant
//! (a named DOF set removed), with the maps between model DOF and problem rows.

use femor_distmat::{Comm, DistCsr, DistMultiVec, IndexSet};
use femor_io::model::FeModel;

use crate::MorError;

/// K, M (possibly with a set clamped) and where their rows come from.
pub struct Problem {
    pub k: DistCsr,
    pub m: DistCsr,
    /// model DOF of this rank's rows (global model numbering)
    pub model_dofs: Vec<usize>,
    /// the clamped set, if any
    pub fixed: Option<String>,
    /// problem row of every model DOF (None: clamped), replicated
    to_row: Option<Vec<Option<usize>>>,
    /// node and direction (0-based) of this rank's rows
    pub node: Vec<u64>,
    pub dir: Vec<u8>,
    /// coordinates of this rank's rows' nodes (None: the model has no node table)
    pub coords: Option<Vec<[f64; 3]>>,
}

/// The coordinates of the given nodes, if the model has every one of them.
fn coords_of(model: &FeModel, nodes: &[u64]) -> Option<Vec<[f64; 3]>> {
    let table = model.nodes.as_ref()?;
    nodes.iter().map(|&id| table.coord(id)).collect()
}

/// Looks a DOF set up by name, with the known names in the error.
pub fn named_set<'a>(model: &'a FeModel, name: &str) -> Result<&'a [usize], MorError> {
    model.sets.get(name).map(|v| v.as_slice()).ok_or_else(|| MorError::UnknownSet {
        name: name.to_string(),
        known: if model.sets.is_empty() { "no sets".into() } else { model.sets.keys().cloned().collect::<Vec<_>>().join(", ") },
    })
}

impl Problem {
    /// The model as it is (`fix = None`) or with the named set clamped. Collective.
    pub fn new(comm: &Comm, model: &FeModel, fix: Option<&str>) -> Result<Problem, MorError> {
        let start = model.k.row_map().start(comm.rank());
        let Some(name) = fix else {
            return Ok(Problem::whole(model, start, model.k.clone(), model.m.clone()));
        };
        let set = named_set(model, name)?;
        if set.is_empty() {
            return Err(MorError::EmptySet { name: name.into() });
        }
        if set.len() >= model.n() {
            return Err(MorError::SetCoversAll { name: name.into(), n: model.n() });
        }
        let fixed = IndexSet::from_global_list(comm, model.k.row_map().clone(), set)?;
        let free = fixed.complement(comm);
        let k = model.k.extract(comm, &free, &free, None)?.with_symmetric(true);
        let m = model.m.extract(comm, &free, &free, None)?.with_symmetric(true);
        let mut to_row = vec![None; model.n()];
        let mut is_fixed = vec![false; model.n()];
        for &g in set {
            is_fixed[g] = true;
        }
        let mut r = 0;
        for (g, slot) in to_row.iter_mut().enumerate() {
            if !is_fixed[g] {
                *slot = Some(r);
                r += 1;
            }
        }
        let local: Vec<usize> = free.local().to_vec();
        let node: Vec<u64> = local.iter().map(|&g| model.dofs.node[g - start]).collect();
        let dir = local.iter().map(|&g| model.dofs.dir[g - start].saturating_sub(1)).collect();
        let coords = coords_of(model, &node);
        Ok(Problem { k, m, model_dofs: local, fixed: Some(name.into()), to_row: Some(to_row), node, dir, coords })
    }

    /// [`Problem::new`] that leaves the model without its K and M (0 × 0 matrices in their
    /// place; its DOF table, nodes, sets and facts stay): the free problem takes them over
    /// instead of copying them, the clamped one drops them once extracted, so a command
    /// holds one copy of its matrices. Collective.
    pub fn take_from(comm: &Comm, model: &mut FeModel, fix: Option<&str>) -> Result<Problem, MorError> {
        let empty = || {
            let map = femor_distmat::RowMap::uniform(0, comm.size());
            DistCsr::from_local_rows(comm, map.clone(), map, vec![0], vec![], vec![])
        };
        let p = match fix {
            Some(_) => Problem::new(comm, model, fix)?,
            None => {
                let start = model.k.row_map().start(comm.rank());
                let k = std::mem::replace(&mut model.k, empty()?);
                let m = std::mem::replace(&mut model.m, empty()?);
                return Ok(Problem::whole(model, start, k, m));
            }
        };
        model.k = empty()?;
        model.m = empty()?;
        Ok(p)
    }

    /// The whole model as the problem, with its matrices K and M (this rank's rows from
    /// global row `start` on).
    fn whole(model: &FeModel, start: usize, k: DistCsr, m: DistCsr) -> Problem {
        let nloc = k.local_nrows();
        Problem {
            k,
            m,
            model_dofs: (start..start + nloc).collect(),
            fixed: None,
            to_row: None,
            node: model.dofs.node.clone(),
            dir: model.dofs.dir.iter().map(|d| d.saturating_sub(1)).collect(),
            coords: coords_of(model, &model.dofs.node),
        }
    }

    pub fn n(&self) -> usize {
        self.k.nrows()
    }

    /// Problem rows of model DOF (a clamped DOF is an error naming it).
    pub fn rows_of(&self, dofs: &[usize], what: &str) -> Result<Vec<usize>, MorError> {
        let Some(map) = &self.to_row else {
            if let Some(&d) = dofs.iter().find(|&&d| d >= self.n()) {
                return Err(MorError::Invalid(format!("{what}: DOF {d} is out of range (the model has {} DOF)", self.n())));
            }
            return Ok(dofs.to_vec());
        };
        dofs.iter()
            .map(|&d| match map.get(d) {
                Some(Some(r)) => Ok(*r),
                Some(None) => Err(MorError::Invalid(format!(
                    "{what}: DOF {d} belongs to the clamped set {:?}",
                    self.fixed.as_deref().unwrap_or("")
                ))),
                None => Err(MorError::Invalid(format!("{what}: DOF {d} is out of range"))),
            })
            .collect()
    }

    /// Unit loads at the given problem rows: B (n × p), column c = `e_{rows[c]}`.
    pub fn unit_loads(&self, comm: &Comm, rows: &[usize]) -> DistMultiVec {
        let map = self.k.row_map().clone();
        let start = map.start(comm.rank());
        let nloc = map.local_len(comm.rank());
        let mut b = DistMultiVec::zeros(comm, map, rows.len());
        for (c, &r) in rows.iter().enumerate() {
            if r >= start && r < start + nloc {
                b.col_mut(c)[r - start] = 1.0;
            }
        }
        b
    }

    /// A model input B (or output Cᵀ), N × p in model DOF, as a dense block on the
    /// problem's rows; rows of a clamped DOF are dropped (a load there acts on the support).
    /// Collective.
    pub fn load_vectors(&self, comm: &Comm, a: &DistCsr) -> Result<DistMultiVec, MorError> {
        if a.nrows() != self.model_n() {
            return Err(MorError::Invalid(format!(
                "an input or output matrix of {} rows for a model of {} DOF",
                a.nrows(),
                self.model_n()
            )));
        }
        let Some(map) = &self.to_row else {
            return Ok(femor_io::loads::to_multivec(comm, a));
        };
        let start = a.row_map().start(comm.rank());
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        for i in 0..a.local_nrows() {
            if let Some(row) = map[start + i] {
                for (j, x) in a.row(i) {
                    r.push(row);
                    c.push(j);
                    v.push(x);
                }
            }
        }
        let moved = DistCsr::from_triplets(comm, self.k.row_map().clone(), a.col_map().clone(), &r, &c, &v)?;
        Ok(femor_io::loads::to_multivec(comm, &moved))
    }

    /// DOF of the model the problem came from.
    fn model_n(&self) -> usize {
        self.to_row.as_ref().map_or(self.n(), |m| m.len())
    }

    /// Exact rigid-body modes from the node coordinates (M-orthonormal). Collective.
    pub fn rigid_body_modes(&self, comm: &Comm, model: &FeModel) -> Result<DistMultiVec, MorError> {
        let nodes = model
            .nodes
            .as_ref()
            .ok_or_else(|| MorError::Invalid("exact rigid-body modes need node coordinates; the model has none".into()))?;
        let coords: Vec<[f64; 3]> = self
            .node
            .iter()
            .map(|&id| nodes.coord(id).ok_or_else(|| MorError::Invalid(format!("node {id} has no coordinates"))))
            .collect::<Result<_, _>>()?;
        let (lo, hi) = model.bounding_box(comm).expect("nodes present");
        let center = std::array::from_fn(|d| 0.5 * (lo[d] + hi[d]));
        Ok(femor_eigen::rigid::rigid_body_modes(comm, self.k.row_map(), &coords, &self.dir, center, &self.m)?)
    }
}
