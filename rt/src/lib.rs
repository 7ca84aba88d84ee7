//! robocap-rt: the real-time runtime of robocap.
//!
//! The periodic runner (absolute deadlines, core pinning, SCHED_FIFO, mlockall) and the latency
//! statistics of the control loop live here, apart from the offline tools that may allocate
//! freely.
#![forbid(unsafe_op_in_unsafe_fn)]

pub mod clock;

pub use clock::{now_ns, sleep_until_ns};
