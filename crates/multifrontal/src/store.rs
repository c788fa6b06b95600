//! Factor stores: where finished L panels go when they leave their front.
//!
//! ```
//! use femor_multifrontal::front_ldlt::Pivot;
//! use femor_multifrontal::store::{BlockDiagonal, FactorStore, InCoreStore, FrontFactor};
//! let store = InCoreStore::new(1);
//! store.put(0, FrontFactor { index: vec![0], ne: 1, l: vec![1.0], d: BlockDiagonal::from_pivots(&[Pivot::One(2.0)]) }).unwrap();
//! assert_eq!(store.get(0).unwrap().ne, 1);
//! ```
//!
//! The numeric factorization writes each front's panel through [`FactorStore::put`] and
//! the solves read them back in the order they need; an out-of-core store implements the
//! same trait.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::FileExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::FactorError;
use crate::front_ldlt::Pivot;
use crate::panel::{panel_len, PANEL_BLOCK};

/// The eliminated part of one front: `index` (final positions of its m rows in front
/// order), the m × ne panel [L₁₁; L₂₁] (unit diagonal implied, 2×2 blocks' sub-diagonal
/// entry zero) in the blocked trapezoid layout of [`panel_len`], and D.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontFactor {
    pub index: Vec<u32>,
    pub ne: usize,
    pub l: Vec<f64>,
    pub d: BlockDiagonal,
}

/// D of one front as the solves read it: the diagonal of its pivot columns, and each 2×2
/// block as (its first column q, d₍q₊₁,q₎) in ascending q — 8 bytes a column, where a list
/// of [`Pivot`]s takes 32 a block (a factor holds one D entry per row of the matrix).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BlockDiagonal {
    pub diag: Vec<f64>,
    pub two: Vec<(u32, f64)>,
}

impl BlockDiagonal {
    pub fn from_pivots(pivots: &[Pivot]) -> BlockDiagonal {
        let cols = pivots.iter().map(Pivot::order).sum();
        let mut d = BlockDiagonal { diag: Vec::with_capacity(cols), two: Vec::new() };
        for p in pivots {
            match *p {
                Pivot::One(v) => d.diag.push(v),
                Pivot::Two([a, b, c]) => {
                    d.two.push((d.diag.len() as u32, b));
                    d.diag.extend([a, c]);
                }
            }
        }
        d.two.shrink_to_fit();
        d
    }

    /// The blocks in column order.
    pub fn blocks(&self) -> impl Iterator<Item = Pivot> + '_ {
        let mut q = 0;
        let mut two = self.two.iter().peekable();
        std::iter::from_fn(move || {
            let &a = self.diag.get(q)?;
            match two.next_if(|t| t.0 as usize == q) {
                Some(&(_, b)) => {
                    q += 2;
                    Some(Pivot::Two([a, b, self.diag[q - 1]]))
                }
                None => {
                    q += 1;
                    Some(Pivot::One(a))
                }
            }
        })
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        8 * self.diag.len() + 16 * self.two.len()
    }
}

/// The column blocks of an m × ne panel: (j₀, w).
fn panel_blocks(ne: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..ne).step_by(PANEL_BLOCK).map(move |j0| (j0, PANEL_BLOCK.min(ne - j0)))
}

/// Appends to `l` the blocked panel of the first `ne` columns of the column-major m × ·
/// matrix `f` (leading dimension m).
pub fn pack_panel(l: &mut Vec<f64>, f: &[f64], m: usize, ne: usize) {
    for (j0, w) in panel_blocks(ne) {
        for c in j0..j0 + w {
            l.extend_from_slice(&f[c * m + j0 + w..(c + 1) * m]);
        }
        for c in j0..j0 + w {
            l.extend_from_slice(&f[c * m + c..c * m + j0 + w]);
        }
    }
}

/// [`pack_panel`] in place: the blocked panel of `f`'s first `ne` columns moves to the
/// front of `f`, which is then cut to it. A block's diagonal triangle waits in a small
/// buffer while its rectangle moves; every rectangle column moves to a lower offset than
/// any entry not read yet, and the triangle lands below the next block's columns.
pub fn pack_panel_in_place(f: &mut Vec<f64>, m: usize, ne: usize) {
    let mut at = 0;
    let mut tri = Vec::with_capacity(PANEL_BLOCK * (PANEL_BLOCK + 1) / 2);
    for (j0, w) in panel_blocks(ne) {
        tri.clear();
        for c in j0..j0 + w {
            tri.extend_from_slice(&f[c * m + c..c * m + j0 + w]);
        }
        for c in j0..j0 + w {
            f.copy_within(c * m + j0 + w..(c + 1) * m, at);
            at += m - j0 - w;
        }
        f[at..at + tri.len()].copy_from_slice(&tri);
        at += tri.len();
    }
    f.truncate(at);
    f.shrink_to_fit();
}

/// One stored column block of a panel (see [`panel_len`]).
#[derive(Clone, Copy)]
pub struct PanelBlock<'a> {
    /// first column
    pub j0: usize,
    /// number of columns
    pub w: usize,
    /// the rows below the diagonal block, (m − j₀ − w) × w
    pub below: faer::MatRef<'a, f64>,
    /// the diagonal block's lower triangle, packed by columns
    pub diag: &'a [f64],
}

impl PanelBlock<'_> {
    /// The diagonal block as a dense w × w column-major matrix in `buf` (its strict upper
    /// triangle zero), for the dense triangular kernels.
    pub fn unpack_diag<'b>(&self, buf: &'b mut Vec<f64>) -> faer::MatRef<'b, f64> {
        let w = self.w;
        buf.clear();
        buf.resize(w * w, 0.0);
        let mut at = 0;
        for c in 0..w {
            buf[c * w + c..(c + 1) * w].copy_from_slice(&self.diag[at..at + w - c]);
            at += w - c;
        }
        faer::MatRef::from_column_major_slice(&buf[..], w, w)
    }
}

/// A front's index list as the factor keeps it (positions fit in u32: the analysis
/// refuses larger matrices), half the bytes of `usize`.
pub(crate) fn narrow(index: &[usize]) -> Vec<u32> {
    index.iter().map(|&i| i as u32).collect()
}

impl FrontFactor {
    pub fn m(&self) -> usize {
        self.index.len()
    }

    /// The stored column blocks in order.
    pub fn blocks(&self) -> impl Iterator<Item = PanelBlock<'_>> + '_ {
        let m = self.m();
        let mut at = 0;
        panel_blocks(self.ne).map(move |(j0, w)| {
            let nb = (m - j0 - w) * w;
            let below = faer::MatRef::from_column_major_slice(&self.l[at..at + nb], m - j0 - w, w);
            let diag = &self.l[at + nb..at + nb + w * (w + 1) / 2];
            at += nb + w * (w + 1) / 2;
            PanelBlock { j0, w, below, diag }
        })
    }
    /// Bytes held by this panel.
    pub fn bytes(&self) -> u64 {
        (8 * self.l.len() + 4 * self.index.len() + self.d.bytes()) as u64
    }
}

/// Where finished panels live. Thread-safe: subtrees are factored in parallel.
pub trait FactorStore: Send + Sync {
    /// Takes the panel of `front`. When the panel went to disk, L's buffer comes back,
    /// free for the caller's next panel (fresh pages cost more than reused ones).
    fn put(&self, front: usize, panel: FrontFactor) -> Result<Option<Vec<f64>>, FactorError>;
    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError>;
    /// Bytes currently held in memory.
    fn bytes_in_core(&self) -> u64;
    /// Bytes written to disk.
    fn bytes_on_disk(&self) -> u64 {
        0
    }
    /// The panels of `order`, one after the other, as the solves consume them (an
    /// out-of-core store reads ahead on another thread).
    fn stream(&self, order: Vec<usize>) -> Box<dyn Iterator<Item = Result<Arc<FrontFactor>, FactorError>> + '_> {
        Box::new(order.into_iter().map(move |s| self.get(s)))
    }
    /// Whether the factorization should hand its panels over at all (an inertia count
    /// needs only the pivots).
    fn keeps_panels(&self) -> bool {
        true
    }
}

/// Where an out-of-core store writes and how many panel bytes it keeps in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct OocOptions {
    pub dir: PathBuf,
    pub budget_bytes: u64,
}

/// Panels beyond a memory budget go to a per-process file in `dir`, which is unlinked
/// right after it is created: it disappears when the store is dropped or the process
/// ends, also after an error or a crash. Reads for the solves stream in the order they
/// are needed, [`READ_AHEAD`] panels ahead on a separate thread.
pub struct OutOfCoreStore {
    file: Arc<File>,
    path: PathBuf,
    budget: u64,
    /// end of the reserved records (each write reserves its place under this lock)
    end: Mutex<u64>,
    slots: Mutex<Vec<Slot>>,
    in_core: AtomicU64,
    on_disk: AtomicU64,
}

#[derive(Clone)]
enum Slot {
    Empty,
    Core(Arc<FrontFactor>),
    Disk { offset: u64, len: u64 },
}

/// Panels the out-of-core stream reads ahead of the solve.
pub const READ_AHEAD: usize = 8;

impl OutOfCoreStore {
    /// Creates the (already unlinked) file in `opts.dir`; an unwritable directory is an
    /// error naming it.
    pub fn create(opts: &OocOptions, n_fronts: usize) -> Result<OutOfCoreStore, FactorError> {
        let mut k = 0u32;
        let (file, path) = loop {
            let path = opts.dir.join(format!("femor-ooc-{}-{k}.panels", std::process::id()));
            match OpenOptions::new().read(true).write(true).create_new(true).open(&path) {
                Ok(f) => break (f, path),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && k < 1000 => k += 1,
                Err(e) => {
                    return Err(FactorError::Store(format!(
                        "out-of-core directory {}: cannot create a panel file: {e}",
                        opts.dir.display()
                    )))
                }
            }
        };
        std::fs::remove_file(&path)
            .map_err(|e| FactorError::Store(format!("out-of-core file {}: cannot unlink it: {e}", path.display())))?;
        Ok(OutOfCoreStore {
            file: Arc::new(file),
            path,
            budget: opts.budget_bytes,
            end: Mutex::new(0),
            slots: Mutex::new(vec![Slot::Empty; n_fronts]),
            in_core: AtomicU64::new(0),
            on_disk: AtomicU64::new(0),
        })
    }

    /// Reads one panel's record; L goes into `spare` when it has room (its pages are
    /// mapped already: fresh pages cost the reader more than the read itself).
    fn read_panel(
        file: &File,
        path: &std::path::Path,
        front: usize,
        offset: u64,
        len: u64,
        spare: Option<Vec<f64>>,
    ) -> Result<FrontFactor, FactorError> {
        let io = |e: std::io::Error| {
            FactorError::Store(format!("out-of-core file {}: reading the panel of front {front}: {e}", path.display()))
        };
        let corrupt =
            || FactorError::Store(format!("out-of-core file {}: the panel of front {front} is corrupt", path.display()));
        let mut h = [0u64; 3];
        file.read_exact_at(bytemuck::cast_slice_mut(&mut h), offset).map_err(io)?;
        let (m, ne, nt) = (h[0] as usize, h[1] as usize, h[2] as usize);
        if ne > m || 2 * nt > ne || 8 * (3 + m + ne + 2 * nt + panel_len(m, ne)) as u64 != len {
            return Err(corrupt());
        }
        let mut w = vec![0u64; m + ne + 2 * nt];
        file.read_exact_at(bytemuck::cast_slice_mut(&mut w), offset + 24).map_err(io)?;
        let nl = panel_len(m, ne);
        let mut l = match spare {
            Some(mut v) if v.capacity() >= nl => {
                v.clear();
                v.resize(nl, 0.0);
                v
            }
            _ => vec![0.0f64; nl],
        };
        file.read_exact_at(bytemuck::cast_slice_mut(&mut l), offset + 24 + 8 * w.len() as u64).map_err(io)?;
        let index = w[..m].iter().map(|&i| i as u32).collect();
        let diag = w[m..m + ne].iter().map(|&v| f64::from_bits(v)).collect();
        let two: Vec<(u32, f64)> = w[m + ne..].chunks_exact(2).map(|c| (c[0] as u32, f64::from_bits(c[1]))).collect();
        // 2×2 blocks ascending, apart, and inside the pivot columns
        if two.windows(2).any(|t| t[1].0 < t[0].0 + 2) || two.last().is_some_and(|t| t.0 as usize + 2 > ne) {
            return Err(corrupt());
        }
        Ok(FrontFactor { index, ne, l, d: BlockDiagonal { diag, two } })
    }
}

/// The panel's record on disk: a head of u64 words (m, ne, number of 2×2 blocks, the
/// index, D's diagonal, the 2×2 blocks as column and off-diagonal entry) and then L's
/// values as they lie in memory, so that L is written from and read into its own buffer
/// without a copy.
fn encode_head(p: &FrontFactor) -> Vec<u8> {
    let mut w: Vec<u64> = Vec::with_capacity(3 + p.index.len() + p.d.diag.len() + 2 * p.d.two.len());
    w.extend([p.index.len() as u64, p.ne as u64, p.d.two.len() as u64]);
    w.extend(p.index.iter().map(|&i| i as u64));
    w.extend(p.d.diag.iter().map(|v| v.to_bits()));
    for &(q, b) in &p.d.two {
        w.extend([q as u64, b.to_bits()]);
    }
    bytemuck::cast_slice(&w).to_vec()
}

/// Bytes of a panel's record.
fn record_len(p: &FrontFactor) -> u64 {
    8 * (3 + p.index.len() + p.d.diag.len() + 2 * p.d.two.len() + p.l.len()) as u64
}

impl FactorStore for OutOfCoreStore {
    fn put(&self, front: usize, panel: FrontFactor) -> Result<Option<Vec<f64>>, FactorError> {
        let bytes = panel.bytes();
        let mut slots = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
        if front >= slots.len() {
            return Err(FactorError::Store(format!("front {front} out of range")));
        }
        if self.in_core.load(Ordering::Relaxed) + bytes <= self.budget {
            self.in_core.fetch_add(bytes, Ordering::Relaxed);
            slots[front] = Slot::Core(Arc::new(panel));
            return Ok(None);
        }
        drop(slots);
        let head = encode_head(&panel);
        let len = record_len(&panel);
        // reserve the record's place, then write without holding the lock
        let offset = {
            let mut end = self.end.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
            let offset = *end;
            *end += len;
            offset
        };
        let werr = |e: std::io::Error| {
            FactorError::Store(format!(
                "out-of-core file {}: writing the panel of front {front} ({len} bytes): {e}",
                self.path.display()
            ))
        };
        self.file.write_all_at(&head, offset).map_err(werr)?;
        self.file.write_all_at(bytemuck::cast_slice(&panel.l), offset + head.len() as u64).map_err(werr)?;
        self.on_disk.fetch_add(len, Ordering::Relaxed);
        let mut slots = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
        slots[front] = Slot::Disk { offset, len };
        Ok(Some(panel.l))
    }

    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError> {
        let slot = {
            let s = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
            s.get(front).cloned().unwrap_or(Slot::Empty)
        };
        match slot {
            Slot::Core(p) => Ok(p),
            Slot::Disk { offset, len } => Ok(Arc::new(Self::read_panel(&self.file, &self.path, front, offset, len, None)?)),
            Slot::Empty => Err(FactorError::Store(format!("front {front} has no panel"))),
        }
    }

    fn bytes_in_core(&self) -> u64 {
        self.in_core.load(Ordering::Relaxed)
    }

    fn bytes_on_disk(&self) -> u64 {
        self.on_disk.load(Ordering::Relaxed)
    }

    fn stream(&self, order: Vec<usize>) -> Box<dyn Iterator<Item = Result<Arc<FrontFactor>, FactorError>> + '_> {
        let slots: Vec<Slot> = match self.slots.lock() {
            Ok(s) => order.iter().map(|&f| s.get(f).cloned().unwrap_or(Slot::Empty)).collect(),
            Err(_) => return Box::new(std::iter::once(Err(FactorError::Store("poisoned lock".into())))),
        };
        let (tx, rx) = std::sync::mpsc::sync_channel(READ_AHEAD);
        let file = Arc::clone(&self.file);
        let path = self.path.clone();
        std::thread::spawn(move || {
            // the panels read and handed out lately: one the solve has let go of lends
            // its buffer to the next read
            let mut lent: std::collections::VecDeque<Arc<FrontFactor>> = Default::default();
            for (slot, front) in slots.into_iter().zip(order) {
                let item = match slot {
                    Slot::Core(p) => Ok(p),
                    Slot::Disk { offset, len } => {
                        let spare = take_spare(&mut lent, len as usize / 8);
                        let read = Self::read_panel(&file, &path, front, offset, len, spare).map(Arc::new);
                        if let Ok(p) = &read {
                            lent.push_back(Arc::clone(p));
                            if lent.len() > READ_AHEAD + SPARE_PANELS {
                                lent.pop_front();
                            }
                        }
                        read
                    }
                    Slot::Empty => Err(FactorError::Store(format!("front {front} has no panel"))),
                };
                let failed = item.is_err();
                // the solve stopped early (an error upstream): stop reading
                if tx.send(item).is_err() || failed {
                    break;
                }
            }
        });
        Box::new(rx.into_iter())
    }
}

/// Panels a stream keeps for reuse beyond those in flight.
const SPARE_PANELS: usize = 3;

/// The smallest buffer with room for `need` entries among the lent panels the solve has
/// dropped (only the stream still holds them), taken out of the list.
fn take_spare(lent: &mut std::collections::VecDeque<Arc<FrontFactor>>, need: usize) -> Option<Vec<f64>> {
    let best = lent
        .iter()
        .enumerate()
        .filter(|(_, p)| Arc::strong_count(p) == 1 && p.l.capacity() >= need)
        .min_by_key(|(_, p)| p.l.capacity())
        .map(|(i, _)| i)?;
    let p = lent.remove(best)?;
    Arc::try_unwrap(p).ok().map(|f| f.l)
}

/// No panel at all: the store of an inertia-only factorization
/// ([`crate::Factor::inertia_only`]), which keeps the pivots' counts and drops each front
/// once it is eliminated, so that its memory is the active fronts alone.
pub struct DiscardStore;

impl FactorStore for DiscardStore {
    fn put(&self, _front: usize, panel: FrontFactor) -> Result<Option<Vec<f64>>, FactorError> {
        Ok(Some(panel.l))
    }
    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError> {
        Err(FactorError::Store(format!("front {front}: an inertia-only factorization keeps no panels to solve with")))
    }
    fn bytes_in_core(&self) -> u64 {
        0
    }
    fn keeps_panels(&self) -> bool {
        false
    }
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
    fn put(&self, front: usize, panel: FrontFactor) -> Result<Option<Vec<f64>>, FactorError> {
        self.bytes.fetch_add(panel.bytes(), std::sync::atomic::Ordering::Relaxed);
        let mut s = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
        let slot = s.get_mut(front).ok_or_else(|| FactorError::Store(format!("front {front} out of range")))?;
        *slot = Some(Arc::new(panel));
        Ok(None)
    }
    fn get(&self, front: usize) -> Result<Arc<FrontFactor>, FactorError> {
        let s = self.slots.lock().map_err(|_| FactorError::Store("poisoned lock".into()))?;
        s.get(front).and_then(|x| x.clone()).ok_or_else(|| FactorError::Store(format!("front {front} has no panel")))
    }
    fn bytes_in_core(&self) -> u64 {
        self.bytes.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// Refuses to start when the directory cannot hold what the budget leaves for the disk
/// (the predicted factor bytes plus a quarter for delayed pivots and encoding).
pub(crate) fn check_disk_space(o: &OocOptions, factor_bytes: u64) -> Result<(), FactorError> {
    let need = (factor_bytes.saturating_sub(o.budget_bytes) as f64 * 1.25) as u64;
    let c = std::ffi::CString::new(o.dir.as_os_str().as_encoded_bytes())
        .map_err(|_| FactorError::Store(format!("out-of-core directory {}: invalid path", o.dir.display())))?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `st` a valid out-parameter
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(FactorError::Store(format!(
            "out-of-core directory {}: {}",
            o.dir.display(),
            std::io::Error::last_os_error()
        )));
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    if free < need {
        return Err(FactorError::Store(format!(
            "out-of-core directory {} has {free} bytes free; the factor needs about {need} bytes on disk beyond the {}-byte budget",
            o.dir.display(),
            o.budget_bytes
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A column-major m × m matrix with distinct entries.
    fn numbered(m: usize) -> Vec<f64> {
        (0..m * m).map(|i| i as f64 + 0.5).collect()
    }

    #[test]
    fn block_diagonal_gives_back_its_pivots_and_survives_the_disk() {
        let pivots = vec![
            Pivot::Two([1.0, 2.0, 3.0]),
            Pivot::One(4.0),
            Pivot::One(0.0),
            Pivot::Two([5.0, -6.0, 7.0]),
            Pivot::Two([8.0, 9.0, 10.0]),
            Pivot::One(-11.0),
        ];
        let d = BlockDiagonal::from_pivots(&pivots);
        assert_eq!(d.diag, [1.0, 3.0, 4.0, 0.0, 5.0, 7.0, 8.0, 10.0, -11.0]);
        assert_eq!(d.two, [(0, 2.0), (4, -6.0), (6, 9.0)]);
        assert_eq!(d.blocks().collect::<Vec<_>>(), pivots);
        assert_eq!(d.bytes(), 8 * 9 + 16 * 3);
        assert!(BlockDiagonal::from_pivots(&[]).blocks().next().is_none());
        let (m, ne) = (12, 9);
        let mut l = Vec::new();
        pack_panel(&mut l, &numbered(m), m, ne);
        let p = FrontFactor { index: (0..m as u32).rev().collect(), ne, l, d };
        let store = OutOfCoreStore::create(&OocOptions { dir: std::env::temp_dir(), budget_bytes: 0 }, 1).unwrap();
        store.put(0, p.clone()).unwrap();
        assert_eq!(*store.get(0).unwrap(), p);
    }

    #[test]
    fn panel_holds_the_lower_trapezoid_in_place_or_copied() {
        for (m, ne) in [(1, 1), (5, 3), (64, 64), (70, 70), (130, 64), (200, 130), (300, 1), (129, 129), (9, 0)] {
            let f = numbered(m);
            let mut copied = Vec::new();
            pack_panel(&mut copied, &f, m, ne);
            assert_eq!(copied.len(), panel_len(m, ne), "m {m} ne {ne}");
            let mut moved = f.clone();
            pack_panel_in_place(&mut moved, m, ne);
            assert_eq!(moved, copied, "m {m} ne {ne}");
            // every entry of the trapezoid read back through the blocks
            let p = FrontFactor {
                index: (0..m as u32).collect(),
                ne,
                l: copied,
                d: BlockDiagonal::from_pivots(&vec![Pivot::One(1.0); ne]),
            };
            let mut seen = 0;
            let mut scratch = Vec::new();
            for b in p.blocks() {
                let d = b.unpack_diag(&mut scratch);
                for c in 0..b.w {
                    for r in 0..b.w {
                        let want = if r >= c { f[(b.j0 + c) * m + b.j0 + r] } else { 0.0 };
                        assert_eq!(d[(r, c)], want);
                    }
                    for r in 0..b.below.nrows() {
                        assert_eq!(b.below[(r, c)], f[(b.j0 + c) * m + b.j0 + b.w + r]);
                    }
                }
                seen += b.w;
            }
            assert_eq!(seen, ne);
        }
    }
}
