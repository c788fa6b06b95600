//! Factor stores: where finished L panels go when they leave their front.
//!
//! ```
//! use femor_multifrontal::store::{FactorStore, InCoreStore, FrontFactor};
//! let store = InCoreStore::new(1);
//! store.put(0, FrontFactor { index: vec![0], ne: 1, l: vec![1.0], pivots: vec![] }).unwrap();
//! assert_eq!(store.get(0).unwrap().ne, 1);
//! ```
//!
//! The numeric factorization writes each front's panel through [`FactorStore::put`] and
//! the solves read them back in the order they need; an out-of-core store implements the
//! same trait.

use std::sync::{Arc, Mutex};

use crate::dense::Pivot;
use crate::error::FactorError;

/// The eliminated part of one front: `index` (final positions of its m rows in front
/// order), the m × ne panel [L₁₁; L₂₁] column-major (unit diagonal implied, 2×2 blocks'
/// sub-diagonal entry zero), and D.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontFactor {
    pub index: Vec<usize>,
    pub ne: usize,
    pub l: Vec<f64>,
    pub pivots: Vec<Pivot>,
}

impl FrontFactor {
    pub fn m(&self) -> usize {
        self.index.len()
    }
    /// Bytes held by this panel.
    pub fn bytes(&self) -> u64 {
        (8 * self.l.len() + 8 * self.index.len() + 32 * self.pivots.len()) as u64
    }
}

/// Where finished panels live. Thread-safe: subtrees are factored in parallel.
pub trait FactorStore: Send + Sync {
    fn put(&self, front: usize, panel: FrontFactor) -> Result<(), FactorError>;
    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError>;
    /// Bytes currently held in memory.
    fn bytes_in_core(&self) -> u64;
}

/// Every panel in memory.
pub struct InCoreStore {
    slots: Mutex<Vec<Option<Arc<FrontFactor>>>>,
    bytes: std::sync::atomic::AtomicU64,
}

impl InCoreStore {
    pub fn new(n_fronts: usize) -> InCoreStore {
        InCoreStore { slots: Mutex::new(vec![None; n_fronts]), bytes: Default::default() }
    }
}

impl FactorStore for InCoreStore {
    fn put(&self, front: usize, panel: FrontFactor) -> Result<(), FactorError> {
        self.bytes.fetch_add(panel.bytes(), std::sync::atomic::Ordering::Relaxed);
        let mut s = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
        let slot = s.get_mut(front).ok_or_else(|| FactorError::Store(format!("front {front} out of range")))?;
        *slot = Some(Arc::new(panel));
        Ok(())
    }
    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError> {
        let s = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
        s.get(front).and_then(|x| x.clone()).ok_or_else(|| FactorError::Store(format!("front {front} has no panel")))
    }
    fn bytes_in_core(&self) -> u64 {
        self.bytes.load(std::sync::atomic::Ordering::Relaxed)
    }
}
