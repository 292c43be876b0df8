//! The counting global allocator of the zero-allocation tests.
//!
//! A test binary installs it once:
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: roadfuse_testkit::alloc::CountingAllocator =
//!     roadfuse_testkit::alloc::CountingAllocator;
//! ```
//!
//! and measures a closure with [`allocations_in`]. Counting is per thread: only allocations
//! (`alloc`, `alloc_zeroed`, `realloc`) made on the thread that runs the closure, while it
//! runs, are counted. Tests run in parallel threads of one binary, and a shared count would let
//! one test's allocations leak into another's figure. Every call is forwarded unchanged to the
//! system allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// The global allocator that counts the allocations of an armed thread ([`allocations_in`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

fn note_allocation() {
    // `try_with`: the allocator may run while thread-locals are being torn down.
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator; the bookkeeping only
// touches const-initialised `Cell` thread-locals, which neither allocate nor register
// destructors.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Runs `f` and returns how many allocations it made on the current thread, with its result.
///
/// # Panics
/// If [`CountingAllocator`] is not the global allocator of the test binary (a counter that
/// never counts would let every zero-allocation assertion pass), or if called from inside
/// another `allocations_in` on the same thread.
pub fn allocations_in<R>(f: impl FnOnce() -> R) -> (u64, R) {
    assert!(
        !ARMED.with(Cell::get),
        "allocations_in: already counting on this thread"
    );
    ALLOCATIONS.with(|n| n.set(0));
    ARMED.with(|a| a.set(true));
    let probe = std::hint::black_box(Box::new(0_u8));
    let probed = ALLOCATIONS.with(Cell::get);
    drop(probe);
    ALLOCATIONS.with(|n| n.set(0));
    let r = f();
    ARMED.with(|a| a.set(false));
    assert!(
        probed == 1,
        "allocations_in: CountingAllocator is not the #[global_allocator] of this test binary"
    );
    (ALLOCATIONS.with(Cell::get), r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Barrier};

    #[test]
    fn counts_each_allocation_of_the_closure() {
        let (n, v) = allocations_in(|| {
            let a = std::hint::black_box(vec![1_u8; 100]);
            let b = std::hint::black_box(String::from("x"));
            (a, b)
        });
        assert_eq!(n, 2, "two allocations, each counted once");
        drop(v);
        let (n, ()) = allocations_in(|| {
            let mut v = std::hint::black_box(Vec::<u64>::with_capacity(1));
            v.push(1);
            v.push(2); // grows: one realloc
            drop(std::hint::black_box(v));
        });
        assert_eq!(n, 2, "an alloc and a realloc");
        let (n, ()) = allocations_in(|| {});
        assert_eq!(n, 0, "nothing allocated, nothing counted");
    }

    #[test]
    fn counts_only_the_current_thread() {
        // The other thread allocates while this one is armed, between two barrier waits (a
        // barrier wait allocates nothing).
        let start = Arc::new(Barrier::new(2));
        let done = Arc::new(Barrier::new(2));
        let other = {
            let (start, done) = (Arc::clone(&start), Arc::clone(&done));
            std::thread::spawn(move || {
                start.wait();
                let v: Vec<Vec<u8>> = (0..1_000).map(|i| vec![0_u8; i + 1]).collect();
                let n = v.len();
                drop(std::hint::black_box(v));
                done.wait();
                n
            })
        };
        let (n, ()) = allocations_in(|| {
            start.wait();
            done.wait();
        });
        assert_eq!(n, 0, "the other thread's allocations are not counted here");
        assert_eq!(other.join().expect("other thread"), 1_000);
        // Nor are this thread's allocations counted on another thread.
        let (n, counted_there) = allocations_in(|| {
            std::thread::scope(|s| {
                s.spawn(|| allocations_in(|| drop(std::hint::black_box(vec![0_u8; 8]))).0)
                    .join()
                    .expect("scoped thread")
            })
        });
        assert_eq!(
            counted_there, 1,
            "the scoped thread counts its own allocation"
        );
        assert!(n >= 1, "spawning a thread allocates on the spawning thread");
    }

    #[test]
    fn outside_the_closure_nothing_is_counted() {
        let (n, ()) = allocations_in(|| {});
        drop(std::hint::black_box(vec![0_u8; 8]));
        assert_eq!(n, 0);
        assert_eq!(ALLOCATIONS.with(Cell::get), 0, "disarmed after the closure");
    }
}
