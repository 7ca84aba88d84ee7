//! robocap-rt: the real-time runtime of robocap.
//!
//! This crate will hold the periodic runner (absolute deadlines, core pinning, SCHED_FIFO,
//! mlockall) and the latency statistics of the control loop. It is a workspace member from the
//! start so that the real-time code lives apart from the offline tools that may allocate freely.
#![forbid(unsafe_op_in_unsafe_fn)]
