//! The binaries' allocator: the system allocator for small blocks; blocks from the mapping
//! threshold up (see [`crate::startup::set_mmap_threshold`]) get their own anonymous
//! mapping, marked for transparent huge pages and returned to the system when freed.
//!
//! A fresh mapping costs a page fault per page on first touch. With 4 KiB pages that is
//! slower than the work on the block for the tall blocks of vectors the eigensolver makes
//! and drops every step (a 27 MiB block took 23 ms to touch on one thread, 54 ms on two;
//! with huge pages 5.7 ms), and it is what a factorization's first touch of its panels
//! pays. `madvise(MADV_HUGEPAGE)` asks for 2 MiB pages where the system's policy is
//! `madvise` (with `always` they are used anyway, with `never` not at all: then this is
//! glibc's own behaviour for such blocks).
//!
//! ```
//! use std::alloc::{GlobalAlloc, Layout};
//! let a = femor_cli::alloc::MappedLarge;
//! let l = Layout::from_size_align(64 << 20, 8).unwrap();
//! unsafe {
//!     let p = a.alloc_zeroed(l);
//!     assert!(!p.is_null() && *p.add(12345) == 0);
//!     let q = a.realloc(p, l, 96 << 20);
//!     assert!(!q.is_null());
//!     a.dealloc(q, Layout::from_size_align(96 << 20, 8).unwrap());
//! }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Blocks of this many bytes and more are mapped by [`MappedLarge`] (0: none).
static THRESHOLD: AtomicUsize = AtomicUsize::new(4 << 20);

/// Sets the size from which [`MappedLarge`] maps blocks itself (0: never). Call it before
/// any allocation of that size: a block is freed the way it was allocated only while the
/// threshold stays put.
pub fn set_threshold(bytes: usize) {
    THRESHOLD.store(bytes, Ordering::Relaxed);
}

const PAGE: usize = 4096;

/// The system allocator, with large blocks in their own huge-page mappings.
pub struct MappedLarge;

fn mapped(l: &Layout) -> bool {
    let t = THRESHOLD.load(Ordering::Relaxed);
    t > 0 && l.size() >= t && l.align() <= PAGE
}

fn mapped_len(size: usize) -> usize {
    size.div_ceil(PAGE) * PAGE
}

/// A fresh zeroed mapping of `size` bytes marked for huge pages, or null.
unsafe fn map(size: usize) -> *mut u8 {
    let len = mapped_len(size);
    let p =
        libc::mmap(std::ptr::null_mut(), len, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_PRIVATE | libc::MAP_ANONYMOUS, -1, 0);
    if p == libc::MAP_FAILED {
        return std::ptr::null_mut();
    }
    // advice only: without huge pages the mapping works with small ones
    libc::madvise(p, len, libc::MADV_HUGEPAGE);
    p as *mut u8
}

// SAFETY: every block is freed by the path that allocated it (decided by its layout, which
// Rust passes unchanged to dealloc and realloc); mappings are page-aligned, so any
// alignment up to a page holds.
unsafe impl GlobalAlloc for MappedLarge {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if mapped(&l) {
            map(l.size())
        } else {
            System.alloc(l)
        }
    }

    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if mapped(&l) {
            // anonymous mappings are zero-filled
            map(l.size())
        } else {
            System.alloc_zeroed(l)
        }
    }

    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        if mapped(&l) {
            libc::munmap(p as *mut libc::c_void, mapped_len(l.size()));
        } else {
            System.dealloc(p, l)
        }
    }

    unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
        let new_l = Layout::from_size_align_unchecked(new_size, l.align());
        match (mapped(&l), mapped(&new_l)) {
            (false, false) => System.realloc(p, l, new_size),
            (true, true) => {
                // the kernel moves the pages, nothing is copied
                let q = libc::mremap(p as *mut libc::c_void, mapped_len(l.size()), mapped_len(new_size), libc::MREMAP_MAYMOVE);
                if q == libc::MAP_FAILED {
                    return std::ptr::null_mut();
                }
                libc::madvise(q, mapped_len(new_size), libc::MADV_HUGEPAGE);
                q as *mut u8
            }
            _ => {
                let q = self.alloc(new_l);
                if !q.is_null() {
                    std::ptr::copy_nonoverlapping(p, q, l.size().min(new_size));
                    self.dealloc(p, l);
                }
                q
            }
        }
    }
}
