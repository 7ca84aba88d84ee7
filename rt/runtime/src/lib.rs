//! robocap-rt: the real-time runtime of robocap.
//!
//! The periodic runner (absolute deadlines, core pinning, SCHED_FIFO, mlockall) and the latency
//! statistics of the control loop live here, apart from the offline tools that may allocate
//! freely.
//!
//! | module | job |
//! |---|---|
//! | [`clock`] | the one monotonic clock (`CLOCK_MONOTONIC` ns) and absolute sleep |
//! | [`setup`] | pin, `SCHED_FIFO`, `mlockall` for the calling thread; report what was granted |
//! | [`periodic`] | wake on `origin + k * period`, skip whole missed periods, count overruns |
//! | [`stats`] | preallocated latency histograms, percentiles, a table and JSON |
//! | [`baseline`] | a cyclictest-style empty loop and a busy load, to measure against |
//!
//! # Real-time contract
//! - Allocate only at construction: [`setup::apply`], [`Periodic::new`],
//!   [`LatencyHistogram::new`], [`LoopStats::new`], and in the reports
//!   ([`LoopStats::summary`], [`LatencyHistogram::buckets`], Display).
//! - Allocation-free, lock-free, infallible on the hot path: [`Periodic::wait`] (system calls:
//!   `clock_gettime`, `clock_nanosleep`), every `record*` of [`LatencyHistogram`] and
//!   [`LoopStats`] (no system call). `tests/no_alloc.rs` proves it with a counting allocator.
//! - An OS that refuses real-time privileges is not an error: [`RtGrant`] says what was refused
//!   and how to grant it.
#![forbid(unsafe_op_in_unsafe_fn)]

pub mod baseline;
pub mod clock;
pub mod denormal;
pub mod periodic;
pub mod setup;
pub mod stats;

pub use baseline::{spawn_baseline, spawn_busy_load, BaselineResult, BusyLoad};
pub use clock::{now_ns, sleep_until_ns};
pub use denormal::flush_denormals;
pub use periodic::{Periodic, Wake};
pub use setup::{
    apply, keep_off_core, prefault_stack, request_priority, GrantStatus, RtGrant, RtRequest,
    RtThrottle, SetupError, IO_PRIORITY,
};
pub use stats::{write_table, LatencyHistogram, LoopStats, Percentiles, StatsSummary};
