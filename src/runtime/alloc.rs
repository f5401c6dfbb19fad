//! A counting global allocator: forwards to the system allocator and, once armed, counts
//! every allocation and reallocation. The binary installs it (`src/main.rs`); the task arms
//! it when start-up is over, so `allocations_after_start` in the summary is the number of
//! heap allocations made by any thread of the running task. The replay arms it only around
//! the perception's own code; the no-allocation tests install the same type with
//! `#[global_allocator]` (one counting allocator for the whole tree).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static ARMED: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

std::thread_local! {
    // Const-initialised, no destructor: reading it never allocates.
    static THREAD_ALLOCATIONS: core::cell::Cell<u64> = const { core::cell::Cell::new(0) };
}

fn count() {
    INSTALLED.store(true, Ordering::Relaxed);
    if ARMED.load(Ordering::Relaxed) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    }
}

/// The counting allocator (a zero-sized forwarder to [`System`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

// SAFETY: every call is forwarded unchanged to the system allocator with the caller's
// layout and pointer; the only addition is a relaxed atomic increment, which neither
// allocates nor touches the memory handed out.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded with the caller's layout (the caller upholds `alloc`'s contract).
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: `ptr` came from `System` with `layout`; the caller upholds `realloc`'s
        // contract for `new_size`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Starts counting (the end of start-up).
pub fn arm() {
    ARMED.store(true, Ordering::SeqCst);
}

/// Stops counting (shutdown begins: joining threads and printing may allocate).
pub fn disarm() {
    ARMED.store(false, Ordering::SeqCst);
}

/// Allocations counted while armed. Only meaningful where [`CountingAlloc`] is the global
/// allocator (the binary); elsewhere it stays 0.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// Allocations counted on the calling thread while armed (to tell which thread allocates).
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.try_with(|c| c.get()).unwrap_or(0)
}

/// True when [`CountingAlloc`] is the global allocator of this process (probed with one
/// allocation, made before looking, which is counted only when armed).
pub fn installed() -> bool {
    drop(std::hint::black_box(Box::new(0u8)));
    INSTALLED.load(Ordering::Relaxed)
}

/// True once armed (and not disarmed).
pub fn is_armed() -> bool {
    ARMED.load(Ordering::Relaxed)
}
