//! A counting global allocator for the replay's `allocations_after_start`: a forwarder to
//! [`System`] that, while armed, counts every allocation and reallocation made by any
//! thread. A test (or a binary) installs it with `#[global_allocator]`; the replay arms it
//! only while the perception's own code runs (scan intake, vehicle frames, the cycle and the
//! transmit path), so the harness's own buffers are not counted, but anything another thread
//! allocates meanwhile is (the count errs high, never low). Interim: the vehicle task's
//! `runtime::alloc` takes this place once it lands.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static ARMED: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// The counting allocator.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

// SAFETY: every call is forwarded unchanged to the system allocator with the caller's
// layout and pointer; the additions are relaxed atomic operations, which neither allocate
// nor touch the memory handed out.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        INSTALLED.store(true, Ordering::Relaxed);
        if ARMED.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        INSTALLED.store(true, Ordering::Relaxed);
        if ARMED.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: `ptr` came from `System` with `layout`; the caller upholds `realloc`'s
        // contract for `new_size`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Start counting.
pub fn arm() {
    ARMED.store(true, Ordering::SeqCst);
}

/// Stop counting.
pub fn disarm() {
    ARMED.store(false, Ordering::SeqCst);
}

/// Allocations counted so far; `None` when [`CountingAlloc`] is not the global allocator.
pub fn count() -> Option<u64> {
    drop(Box::new(0u8));
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| COUNT.load(Ordering::SeqCst))
}
