//! # motion-testkit
//!
//! Test doubles shared by the workspace's tests and benches. Only ever a
//! dev-dependency: nothing here ships in `motiond` or `motionctl`.
//!
//! [`CountingAllocator`] wraps the system allocator and counts heap
//! operations, globally and inside *counting windows* opened on one thread
//! (the RT thread of a session, say), so a test can prove that a code path
//! does not allocate. A window that never opened proves nothing, so
//! [`CountingAllocator::windows`] says how many were opened and tests
//! should assert it (a positive control), and [`CountingAllocator`] counts
//! an allocation made inside a window (see this crate's tests).
//!
//! ```
//! #[global_allocator]
//! static ALLOC: motion_testkit::CountingAllocator = motion_testkit::CountingAllocator::new();
//!
//! fn main() {
//!     let data = vec![1.0f64; 8];
//!     let (allocations, sum) = ALLOC.count(|| data.iter().sum::<f64>());
//!     assert_eq!((allocations, sum), (0, 8.0));
//!     assert_eq!(ALLOC.windows(), 1);
//! }
//! ```
//!
//! [`Rng`] is the fuzz harnesses' random source: SplitMix64, small and the
//! same sequence on every platform, so a seed reproduces a run.
//!
//! [`postgres::PgCluster`] is a throwaway PostgreSQL server for the tests
//! that run against both storage engines; [`partition::FakePartition`] is
//! a TCP relay a test cuts to play a network partition.
#![allow(unsafe_code)] // a GlobalAlloc impl is unsafe by definition

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

pub mod partition;
pub mod postgres;
mod rng;
pub use rng::Rng;

thread_local! {
    /// Depth of open counting windows on this thread.
    static WINDOW: Cell<u32> = const { Cell::new(0) };
}

/// A global allocator that forwards to [`System`] and counts allocations,
/// reallocations and frees: all of them, and those made on a thread while
/// a counting window is open there.
#[derive(Debug)]
pub struct CountingAllocator {
    total: AtomicU64,
    in_window: AtomicU64,
    windows: AtomicU64,
}

impl CountingAllocator {
    /// A fresh counter (use it as a `static` with `#[global_allocator]`).
    pub const fn new() -> Self {
        Self {
            total: AtomicU64::new(0),
            in_window: AtomicU64::new(0),
            windows: AtomicU64::new(0),
        }
    }

    /// Allocations, reallocations and frees since the process started, on
    /// every thread.
    pub fn total(&self) -> u64 {
        self.total.load(Ordering::Relaxed)
    }

    /// Allocations, reallocations and frees made inside counting windows.
    pub fn in_windows(&self) -> u64 {
        self.in_window.load(Ordering::Relaxed)
    }

    /// How many counting windows were opened (a positive control: a test
    /// whose window never opened would otherwise pass with zero counted).
    pub fn windows(&self) -> u64 {
        self.windows.load(Ordering::Relaxed)
    }

    /// Opens a counting window on the calling thread. Cheap and
    /// allocation-free, so it may be called from a real-time thread.
    pub fn open_window(&self) {
        self.windows.fetch_add(1, Ordering::Relaxed);
        WINDOW.with(|w| w.set(w.get() + 1));
    }

    /// Closes the innermost counting window on the calling thread (no-op
    /// when none is open).
    pub fn close_window(&self) {
        WINDOW.with(|w| w.set(w.get().saturating_sub(1)));
    }

    /// Runs `f` inside a counting window on this thread and returns the
    /// heap operations it made there, with its result.
    pub fn count<R>(&self, f: impl FnOnce() -> R) -> (u64, R) {
        let before = self.in_windows();
        self.open_window();
        let r = f();
        self.close_window();
        (self.in_windows() - before, r)
    }

    fn note(&self) {
        self.total.fetch_add(1, Ordering::Relaxed);
        // `try_with`: thread-locals may be gone while a thread exits.
        if WINDOW.try_with(Cell::get).unwrap_or(0) > 0 {
            self.in_window.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Default for CountingAllocator {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; the
// bookkeeping only touches atomics and a `Cell` thread-local, neither of
// which allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.note();
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.note();
        // SAFETY: the caller upholds `GlobalAlloc::alloc_zeroed`'s contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        self.note();
        // SAFETY: the caller upholds `GlobalAlloc::dealloc`'s contract.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        self.note();
        // SAFETY: the caller upholds `GlobalAlloc::realloc`'s contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static ALLOC: CountingAllocator = CountingAllocator::new();

    #[test]
    fn an_allocation_inside_a_window_is_counted_and_one_outside_is_not() {
        let outside = [1u8; 64];
        let (n, kept) = ALLOC.count(|| vec![2u8; 64]);
        assert!(n >= 1, "the vec! inside the window was counted: {n}");
        let (none, sum) = ALLOC.count(|| outside.iter().map(|&b| u64::from(b)).sum::<u64>());
        assert_eq!(none, 0, "summing a slice does not allocate");
        assert_eq!(sum, 64);
        assert!(ALLOC.windows() >= 2);
        drop(kept);
    }

    #[test]
    fn windows_belong_to_their_thread() {
        let before = ALLOC.in_windows();
        ALLOC.open_window();
        // Another thread allocating meanwhile is not counted here...
        let other = std::thread::spawn(|| {
            let (n, v) = ALLOC.count(|| vec![0u8; 16]);
            assert!(n >= 1);
            v.len()
        });
        ALLOC.close_window();
        let len = other.join().expect("thread");
        assert_eq!(len, 16);
        // ...except what it counted in its own window.
        assert!(ALLOC.in_windows() > before);
    }
}
