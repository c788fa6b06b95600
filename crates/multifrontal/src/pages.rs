//! Work arrays in anonymous mappings of their own, for the numeric phase's frontal
//! matrices.
//!
//! Why not `Vec`: a frontal-matrix buffer is reused by front after front and grows
//! when a larger one comes. malloc grows a chunk of its heap by copying it into a new
//! chunk, which faults every page of the copy (on these VMs a fresh page costs more than
//! the arithmetic of most fronts), and `Vec::resize` then writes zeros the assembly writes
//! again. A mapping of our own grows with `mremap`, which moves the page tables and keeps
//! every page already touched, and its new pages are zero without a write (the
//! measurement: docs/performance-notes.md).

use std::ptr::NonNull;

/// Bytes of a transparent huge page.
pub(crate) const HUGE: usize = 2 << 20;
/// Bytes of a base page.
const PAGE: usize = 4096;

/// A buffer of `f64`s in its own anonymous mapping: zero when mapped, then whatever was
/// written (every entry is always a valid `f64`). Its length is the whole mapping, so it
/// may exceed the length asked for.
pub struct PageBuffer {
    ptr: NonNull<f64>,
    len: usize,
}

// SAFETY: the buffer owns its mapping outright, like a Vec<f64>.
unsafe impl Send for PageBuffer {}
// SAFETY: shared access only reads.
unsafe impl Sync for PageBuffer {}

/// The bytes of the mapping that holds `len` entries: whole base pages (the kernel puts
/// huge pages on the 2 MiB-aligned part inside; rounding up to whole huge pages would
/// leave up to 2 MiB resident and unused at the end of every buffer).
fn mapped_bytes(len: usize) -> usize {
    len.checked_mul(8).expect("buffer size overflows").div_ceil(PAGE) * PAGE
}

/// What a failed mapping does: what a failed `Vec` allocation does.
fn out_of_memory(bytes: usize) -> ! {
    std::alloc::handle_alloc_error(std::alloc::Layout::from_size_align(bytes.max(8), 8).expect("valid layout"))
}

/// Asks for huge pages over the `bytes` from `ptr` (page-aligned, inside memory the caller
/// owns), when they span one at least: a hint, where the kernel has none it maps base
/// pages. A [`PageBuffer`] advises its whole mapping (advising part of it would split the
/// mapping, and `mremap` grows only a whole one).
pub(crate) fn advise_huge(ptr: *mut libc::c_void, bytes: usize) {
    if bytes >= HUGE {
        // SAFETY: the range lies inside memory the caller owns; madvise only gives the
        // kernel a hint and never changes the memory's contents or validity.
        unsafe {
            libc::madvise(ptr, bytes, libc::MADV_HUGEPAGE);
        }
    }
}

/// An empty vector with room for `len` entries, with transparent huge pages asked for over
/// the whole 2 MiB pages of its allocation (from two on): first-touch page faults on base
/// pages cost more than copying a panel.
pub(crate) fn huge_vec(len: usize) -> Vec<f64> {
    let v: Vec<f64> = Vec::with_capacity(len);
    let bytes = v.capacity() * 8;
    if bytes >= 2 * HUGE {
        let start = v.as_ptr() as usize;
        let aligned = (start + HUGE - 1) & !(HUGE - 1);
        let end = (start + bytes) & !(HUGE - 1);
        advise_huge(aligned as *mut libc::c_void, end.saturating_sub(aligned));
    }
    v
}

impl PageBuffer {
    /// An empty buffer (no mapping).
    pub fn new() -> PageBuffer {
        PageBuffer { ptr: NonNull::dangling(), len: 0 }
    }

    /// A buffer of at least `len` zeros.
    pub fn zeroed(len: usize) -> PageBuffer {
        if len == 0 {
            return PageBuffer::new();
        }
        let bytes = mapped_bytes(len);
        // SAFETY: a fresh private anonymous mapping; the kernel checks every argument.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                bytes,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            out_of_memory(bytes);
        }
        advise_huge(p, bytes);
        PageBuffer { ptr: NonNull::new(p.cast()).expect("mmap returned null"), len: bytes / 8 }
    }

    /// Entries held (the whole mapping).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Bytes mapped.
    pub fn bytes(&self) -> usize {
        8 * self.len
    }

    /// Grows the buffer to at least `len` entries, keeping its contents; the new entries
    /// are zero. The mapping may move, its touched pages move with it.
    pub fn grow(&mut self, len: usize) {
        if len <= self.len {
            return;
        }
        if self.len == 0 {
            *self = PageBuffer::zeroed(len);
            return;
        }
        let (old, new) = (self.bytes(), mapped_bytes(len));
        // SAFETY: `ptr` and `old` describe this buffer's own mapping; MREMAP_MAYMOVE lets
        // the kernel move it, and on success the old address is no longer used.
        let p = unsafe { libc::mremap(self.ptr.as_ptr().cast(), old, new, libc::MREMAP_MAYMOVE) };
        if p == libc::MAP_FAILED {
            out_of_memory(new);
        }
        advise_huge(p, new);
        self.ptr = NonNull::new(p.cast()).expect("mremap returned null");
        self.len = new / 8;
    }
}

impl Default for PageBuffer {
    fn default() -> Self {
        PageBuffer::new()
    }
}

impl Drop for PageBuffer {
    fn drop(&mut self) {
        if self.len > 0 {
            // SAFETY: the mapping is this buffer's own and nothing refers to it any more.
            unsafe {
                libc::munmap(self.ptr.as_ptr().cast(), self.bytes());
            }
        }
    }
}

impl std::ops::Deref for PageBuffer {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        // SAFETY: `len` entries are mapped, readable and initialised (zero or written).
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl std::ops::DerefMut for PageBuffer {
    fn deref_mut(&mut self) -> &mut [f64] {
        // SAFETY: as for Deref, and `&mut self` makes the access exclusive.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl std::fmt::Debug for PageBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PageBuffer({} entries)", self.len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the module docs describe, run.
    #[test]
    fn the_module_example_runs() {
        let mut b = PageBuffer::zeroed(1000);
        assert!(b.len() >= 1000 && b.iter().all(|&v| v == 0.0));
        b[999] = 2.0;
        b.grow(1 << 20);
        assert_eq!(b[999], 2.0);
    }

    #[test]
    fn buffers_start_zero_and_keep_their_contents_as_they_grow() {
        assert_eq!(PageBuffer::new().len(), 0);
        assert_eq!(PageBuffer::zeroed(0).len(), 0);
        let mut b = PageBuffer::zeroed(3);
        assert_eq!(b.len(), PAGE / 8);
        for (i, v) in b.iter_mut().enumerate() {
            *v = i as f64;
        }
        // across the switch to huge pages and a move of the mapping
        for len in [PAGE / 8 + 1, HUGE / 8 + 5, 3 * HUGE / 8] {
            b.grow(len);
            assert!(b.len() >= len && b.bytes().is_multiple_of(PAGE));
            assert!((0..PAGE / 8).all(|i| b[i] == i as f64));
            assert!(b[PAGE / 8..].iter().all(|&v| v == 0.0));
        }
        let before = b.len();
        b.grow(10);
        assert_eq!(b.len(), before);
        let mut e = PageBuffer::new();
        e.grow(7);
        assert!(e.len() >= 7 && e.iter().all(|&v| v == 0.0));
    }
}
