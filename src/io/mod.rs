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

/// Electrodes per jaw (one Teensy each).
pub const JAW_ELECTRODES: usize = crate::proto::teensy::ELECTRODES;

/// One Teensy sample, as a reader thread hands it to the control thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JawSample {
    /// Which jaw: 0 (electrodes e0-e4) or 1 (e5-e9).
    pub jaw: u8,
    /// touchRead counts of the jaw's five electrodes, pins 1, 15, 16, 18, 23.
    pub counts: [u16; JAW_ELECTRODES],
    /// The firmware's `micros()` (its own clock; wraps every 2^32 us).
    pub micros: u32,
    /// When the reader decoded it, [`robocap_rt::now_ns`].
    pub received_ns: u64,
    /// Frames the decoder estimates were lost just before this one (0 normally).
    pub missed_before: u32,
}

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

/// What the control thread asks of the arm. The arm thread turns each into protocol frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmCommand {
    /// Joint-7 (wrist) velocity, all other joints 0, in force for `duration_s` only: if robocap
    /// stalls, the arm stops by itself.
    Wrist {
        /// rad/s; positive tilts the container towards pouring.
        velocity_rad_s: f32,
        /// Seconds the command stays in force (> 0).
        duration_s: f32,
        /// When the control thread issued it, [`robocap_rt::now_ns`].
        issued_ns: u64,
    },
    /// Emergency stop: `set_state(4)`.
    Stop {
        /// When the control thread issued it.
        issued_ns: u64,
    },
    /// Move the gripper to an opening, mm.
    Gripper {
        /// Target opening between the jaws, mm.
        opening_mm: f32,
        /// When the control thread issued it.
        issued_ns: u64,
    },
}

/// What the arm thread reports back to the control thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmEvent {
    /// A report from the 30003 stream.
    Report {
        /// When it was decoded, [`robocap_rt::now_ns`].
        received_ns: u64,
        /// Controller state (`proto::xarm::cmd::state`).
        state: u8,
        /// Controller mode (`proto::xarm::cmd::mode`).
        mode: u8,
        /// Joint 7 (the wrist), rad.
        joint7_rad: f32,
    },
    /// The answer of an error/warning poll (register 15).
    ErrWarn {
        /// When it arrived.
        received_ns: u64,
        /// Controller error code (0 = none).
        error: u8,
        /// Controller warning code (0 = none).
        warn: u8,
    },
    /// A command was sent and acknowledged.
    Sent {
        /// The command's register.
        register: u8,
        /// When the control thread issued it.
        issued_ns: u64,
        /// When its request frame had been written to the socket.
        written_ns: u64,
        /// The reply's status byte.
        status: u8,
    },
    /// The command or report connection failed; the arm thread keeps trying to reconnect.
    Disconnected {
        /// When it was noticed.
        at_ns: u64,
        /// Which connection: the command port (`true`) or the report stream (`false`).
        command_port: bool,
    },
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
