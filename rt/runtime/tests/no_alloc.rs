//! Proof that the hot path allocates nothing: `Periodic::wait` (sleeping and spinning) and every
//! `record*` of `LatencyHistogram` and `LoopStats`, over a few hundred calls after a warm-up,
//! add no `alloc`, `alloc_zeroed` or `realloc` on any thread of this test binary.
//!
//! One `#[test]` only: the counter is global, and a second test's thread start-up or the
//! harness reporting its result would land in the measured window. With a single test the
//! harness' main thread just waits on a channel. The counter itself is proven first, on this
//! thread and on a spawned one.

use std::hint::black_box;

use robocap_rt::{now_ns, LatencyHistogram, LoopStats, Periodic};

#[path = "../../../tests/counting_alloc/mod.rs"]
mod counting_alloc;

use counting_alloc::allocations;

#[global_allocator]
static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;

const MS: u64 = 1_000_000;

#[test]
fn wait_and_record_allocate_nothing_and_the_counter_works() {
    counting_alloc::assert_it_counts();

    // Everything built before measuring.
    let mut stats = LoopStats::new();
    let mut extra = LatencyHistogram::new();
    let mut sleeping = Periodic::new(MS, 0);
    let mut spinning = Periodic::new(MS, 100_000);
    // Warm-up: first calls of each path (lazy vDSO set-up and the like, if any).
    stats.record_wake(&sleeping.wait());
    stats.record_wake(&spinning.wait());

    let before = allocations();
    for k in 0..150u64 {
        let wake = sleeping.wait();
        let t = now_ns();
        stats.record_wake(black_box(&wake));
        stats.record_compute(black_box(t - wake.woke_ns));
        stats.record_sample_to_command(black_box(k * 1_000));
        stats.record_lateness(black_box(wake.lateness_ns));
        stats.record_overrun(black_box(k % 3));
        extra.record(black_box(k));
    }
    for _ in 0..30 {
        let wake = spinning.wait();
        stats.record_wake(black_box(&wake));
    }
    // The clamping paths: zero and far beyond the 1 s top.
    extra.record(black_box(0));
    extra.record(black_box(u64::MAX / 2));
    let during = allocations() - before;

    assert_eq!(
        during, 0,
        "180 waits and ~1000 records made {during} allocations (all threads)"
    );
    assert_eq!(stats.ticks(), 2 + 150 * 2 + 30);
    assert_eq!(extra.count(), 152);
    assert_eq!(extra.max_ns(), u64::MAX / 2);
}
