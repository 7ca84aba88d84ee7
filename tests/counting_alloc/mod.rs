//! A global allocator that counts every allocation of every thread, for the tests that prove a
//! hot path allocates nothing. Each such test binary declares
//! `mod counting_alloc;` and installs it with
//! `#[global_allocator] static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;`.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};

/// `alloc` + `alloc_zeroed` + `realloc` calls, all threads.
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// Forwards to `System`, counting.
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to `System`, which upholds the contract.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: our caller meets `GlobalAlloc::alloc`'s contract for `layout`, which is
        // exactly what `System.alloc` requires.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: our caller meets `alloc_zeroed`'s contract for `layout`, which is exactly what
        // `System.alloc_zeroed` requires.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: `ptr` was allocated by us with `layout`, that is by `System` (every allocation
        // is forwarded there), and our caller meets `realloc`'s contract for `new_size`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by us with `layout`, that is by `System` (every allocation
        // is forwarded there), and is not used again.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations counted so far, all threads.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// Checks that the counter sees allocations on this thread, on another thread and through
/// `realloc`: what a zero in a test is worth. Every allocation test calls it first.
pub fn assert_it_counts() {
    let before = allocations();
    let v = black_box(vec![0u8; 10]);
    let after = allocations();
    drop(v);
    assert!(
        after > before,
        "counter missed vec![0u8; 10] ({before} -> {after})"
    );

    let seen_on_other_thread = std::thread::spawn(|| {
        let before = allocations();
        let v = black_box(vec![1u32; 100]);
        let after = allocations();
        drop(v);
        after - before
    })
    .join()
    .unwrap();
    assert!(
        seen_on_other_thread >= 1,
        "counter missed an allocation on another thread"
    );

    // A growing Vec goes through realloc.
    let before = allocations();
    let mut v: Vec<u64> = black_box(Vec::with_capacity(1));
    for i in 0..64 {
        v.push(black_box(i));
    }
    let after = allocations();
    assert!(
        after - before >= 2,
        "counter missed reallocs ({before} -> {after})"
    );
}
