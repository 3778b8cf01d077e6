//! A counting global allocator for the no-allocation tests.
//!
//! A test binary installs it once, in its `tests/main.rs`:
//!
//! ```no_run
//! #[global_allocator]
//! static ALLOC: reflex_test_kit::alloc::CountingAlloc = reflex_test_kit::alloc::CountingAlloc;
//! # fn main() {}
//! ```
//!
//! Every count is per thread. The tests of one binary run on threads of
//! their own, so "this code, on this thread, allocated nothing" stays a
//! sound assertion while other tests of the same binary allocate on theirs.
//! Work that runs on another thread (a service's harness thread, say) must be
//! counted on that thread: arm the window there.
//!
//! Two ways to count:
//! - [`allocations`]: every allocation this thread ever made; measure the
//!   difference around the code under test;
//! - a window: [`start_counting`] … [`stop_counting`] (or [`set_counting`]
//!   and [`counted`] to sum several stretches), which also keeps the
//!   largest request, to name the culprit.
//!
//! Allocations, zeroed allocations and reallocations count; frees do not.
//! Counting a binary that does not install the allocator would measure
//! nothing and pass: [`allocations`] and [`start_counting`] panic instead.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

/// The counting allocator: the system allocator plus per-thread counts.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

/// Allocations of one counting window on one thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counted {
    /// Heap allocations (including reallocations) in the window.
    pub allocs: u64,
    /// The largest of them, bytes (names the culprit when there is one).
    pub bytes_max: usize,
}

struct ThreadCounts {
    /// Every allocation of this thread.
    total: Cell<usize>,
    /// Whether the window is counting.
    armed: Cell<bool>,
    window: Cell<u64>,
    bytes_max: Cell<usize>,
}

thread_local! {
    // `const` and without a destructor: reading it never allocates and
    // never fails, not even while the thread is torn down.
    static COUNTS: ThreadCounts = const {
        ThreadCounts {
            total: Cell::new(0),
            armed: Cell::new(false),
            window: Cell::new(0),
            bytes_max: Cell::new(0),
        }
    };
}

/// Set by the first allocation through [`CountingAlloc`]: the runtime and
/// the test harness allocate long before a test runs, so by then it tells
/// whether this binary installed the allocator at all.
static INSTALLED: AtomicBool = AtomicBool::new(false);

fn note(size: usize) {
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
    let _ = COUNTS.try_with(|c| {
        c.total.set(c.total.get().wrapping_add(1));
        if c.armed.get() {
            c.window.set(c.window.get() + 1);
            c.bytes_max.set(c.bytes_max.get().max(size));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator; the
// only addition is a thread-local counter update, which does not allocate.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller upholds `GlobalAlloc::dealloc`'s contract.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller upholds `GlobalAlloc::alloc_zeroed`'s contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: the caller upholds `GlobalAlloc::realloc`'s contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn assert_installed() {
    assert!(
        INSTALLED.load(Ordering::Relaxed),
        "reflex_test_kit::alloc::CountingAlloc is not this test binary's \
         #[global_allocator] (declare it in tests/main.rs): every count would be 0"
    );
}

/// Every heap allocation this thread has made so far.
///
/// # Panics
/// If [`CountingAlloc`] is not the binary's global allocator.
pub fn allocations() -> usize {
    assert_installed();
    COUNTS.with(|c| c.total.get())
}

/// Shows that this thread's allocations are being counted: one boxed
/// allocation counts one. A no-allocation test calls it first, since a count
/// of 0 proves nothing unless the thread is counted.
///
/// # Panics
/// If the allocation was not counted (or [`CountingAlloc`] is not installed).
pub fn assert_counting_this_thread() {
    let before = allocations();
    drop(std::hint::black_box(vec![1u8; 16]));
    assert_eq!(allocations() - before, 1, "counting allocator not active");
}

/// Opens this thread's counting window: zero counts, counting on.
/// Windows do not nest; a second start restarts the window.
///
/// # Panics
/// If [`CountingAlloc`] is not the binary's global allocator.
pub fn start_counting() {
    assert_installed();
    COUNTS.with(|c| {
        c.window.set(0);
        c.bytes_max.set(0);
        c.armed.set(true);
    });
}

/// Closes this thread's window and returns what it counted.
pub fn stop_counting() -> Counted {
    set_counting(false);
    counted()
}

/// Turns this thread's window on or off without zeroing it, to sum several
/// stretches of one thread's work.
pub fn set_counting(on: bool) {
    COUNTS.with(|c| c.armed.set(on));
}

/// What this thread's window has counted so far.
pub fn counted() -> Counted {
    COUNTS.with(|c| Counted {
        allocs: c.window.get(),
        bytes_max: c.bytes_max.get(),
    })
}

/// Runs `f` on this thread in a counting window and panics, naming `what`,
/// if it allocated; returns `f`'s result otherwise.
///
/// # Panics
/// If `f` allocated, or [`CountingAlloc`] is not the global allocator.
pub fn assert_no_alloc<R>(what: &str, f: impl FnOnce() -> R) -> R {
    start_counting();
    let r = f();
    let n = stop_counting();
    assert_eq!(n.allocs, 0, "{what} allocated: {n:?}");
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;
    use std::sync::Arc;

    #[global_allocator]
    static ALLOC: CountingAlloc = CountingAlloc;

    #[test]
    fn a_deliberate_allocation_is_counted_exactly() {
        let before = allocations();
        let b = black_box(Box::new([7u8; 24]));
        assert_eq!(allocations() - before, 1);
        drop(b);
        assert_eq!(allocations() - before, 1, "a free is not an allocation");

        start_counting();
        let v = black_box(vec![0u64; 100]);
        let n = stop_counting();
        assert_eq!(
            n,
            Counted {
                allocs: 1,
                bytes_max: 800
            }
        );
        drop(v);
        assert_eq!(counted().allocs, 1, "nothing counts once stopped");
    }

    #[test]
    fn reallocations_and_zeroed_allocations_count() {
        start_counting();
        let mut v: Vec<u8> = black_box(Vec::with_capacity(4));
        v.extend_from_slice(&[1; 64]);
        let z = black_box(vec![0u32; 16]);
        let n = stop_counting();
        assert!(n.allocs >= 3, "{n:?}");
        assert!(n.bytes_max >= 64, "{n:?}");
        drop((v, z));
    }

    #[test]
    fn windows_sum_only_their_stretches() {
        start_counting();
        let a = black_box(Box::new(1u32));
        set_counting(false);
        let b = black_box(Box::new(2u32));
        set_counting(true);
        let c = black_box(Box::new(3u32));
        assert_eq!(stop_counting().allocs, 2);
        drop((a, b, c));
    }

    /// The assertion the no-allocation tests make does fail on allocating
    /// code, so those tests cannot pass by measuring nothing.
    #[test]
    #[should_panic(expected = "the measured code allocated")]
    fn a_no_alloc_check_fails_when_the_measured_code_allocates() {
        assert_no_alloc("the measured code", || black_box(String::from("x")).len());
    }

    /// Another thread allocating flat out meanwhile (another test of the
    /// same binary) leaves this thread's counts alone, and counting on that
    /// thread sees its own work.
    #[test]
    fn other_threads_do_not_disturb_the_count() {
        let stop = Arc::new(AtomicBool::new(false));
        let noisy = {
            let stop = Arc::clone(&stop);
            std::thread::spawn(move || {
                start_counting();
                let mut n = 0u64;
                while !stop.load(Ordering::Relaxed) || n < 1000 {
                    drop(black_box(vec![n; 8]));
                    n += 1;
                }
                (stop_counting(), n)
            })
        };
        let before = allocations();
        let sum = assert_no_alloc("a pure loop", || {
            let mut s = 0u64;
            for i in 0..1_000_000u64 {
                s = s.wrapping_add(black_box(i));
            }
            s
        });
        assert_eq!(allocations() - before, 0);
        stop.store(true, Ordering::Relaxed);
        let (theirs, n) = noisy.join().unwrap();
        assert!(sum > 0);
        assert_eq!(theirs.allocs, n, "the other thread counted its own");
    }
}
