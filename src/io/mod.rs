//! The I/O threads around the control loop, and the messages they exchange with it.
//!
//! ```text
//!  Teensy 0 ─ serial ─▶ teensy reader ─ rtrb<JawSample> ─┐
//!  Teensy 1 ─ serial ─▶ teensy reader ─ rtrb<JawSample> ─┼─▶ control thread ─ rtrb<ArmCommand> ─▶ arm thread ─ TCP ─▶ xArm
//!  scale    ─ serial ─▶ scale reader  ─ rtrb<ScaleSample> ┘        ▲                                   │
//!                                                                  └──────── rtrb<ArmEvent> ───────────┘
//! ```
//!
//! Every message is `Copy` and fixed-size, so pushing and popping them allocates nothing; every
//! timestamp is [`robocap_rt::now_ns`] (one monotonic time base for all threads). Readers block
//! on their port; the control thread never blocks on any of these rings (a full ring is counted
//! by whoever pushes, never waited on).

pub mod arm;
pub mod reader;
pub mod reconnect;
pub mod scale_reader;
pub mod serial;
mod stats;
pub mod teensy_reader;

use std::sync::atomic::{AtomicU64, Ordering};

/// One scale reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScaleSample {
    /// Grams on the scale.
    pub grams: f64,
    /// When the reader decoded it, [`robocap_rt::now_ns`]: strictly increasing from one
    /// reading to the next (see [`scale_reader`] for how lines completed by one read are
    /// placed).
    pub received_ns: u64,
    /// 0: `received_ns` is the time the read that completed this line returned. n > 0: n more
    /// lines were completed by the same read, and the stamp was placed back from the read's
    /// time by their bytes' time on the wire (at most 255; more are counted as 255).
    pub lines_after_in_read: u8,
}

/// A counter shared between an I/O thread (which adds) and whoever reports (which reads).
#[derive(Debug, Default)]
pub struct Counter(AtomicU64);

impl Counter {
    /// Adds `n`.
    #[inline]
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }

    /// The count so far.
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}
