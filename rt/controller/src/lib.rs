//! robocap-controller: the pour controller, standing alone.
//!
//! Everything that decides a pour and nothing else: the tick ([`Controller::tick`], one
//! function of (state, inputs) -> (state, outputs)), its state machine ([`phase`]), the faults
//! that end a pour early ([`fault`]), the jaws' samples judged by their own stamps and joined
//! into frames ([`frames`]), the stop plan ([`plan`]) and the rule that decides rotate-back
//! ([`stop`]), and the messages the controller exchanges with the world ([`messages`]).
//!
//! It reads no clock, touches no device, file, thread or simulator, and depends on no other
//! robocap crate (Cargo enforces it: its `cargo tree` shows only heapless, serde, thiserror).
//! Whatever drives it implements [`Feed`] and calls [`run`] or [`step`]: the real-time thread
//! on the wall clock, the simulator in lockstep, the replay of a recording, the tests. Whatever
//! decides when to rotate back implements [`StopRule`]: the overpour rule on the PWP's
//! estimate, the behaviour-cloning policy.
//!
//! | module | job |
//! |---|---|
//! | [`tick`] | the controller: frames in, PWP estimate, faults, state machine, wrist command out |
//! | [`frames`] | each jaw's samples sequenced by stamp, judged, joined slot by slot; the window |
//! | [`flow`] | the estimate's rise over the last 0.2 s: the flow a stop rule sees |
//! | [`phase`] | ready -> forward -> back -> settling -> done, or aborting -> aborted |
//! | [`fault`] | what ends a pour early, and whether the arm must stop where it stands |
//! | [`stop`] | the stop-rule trait and what it reads and answers |
//! | [`plan`] | target and stop weight of one pour |
//! | [`messages`] | jaw samples, arm commands, arm events with typed states and acknowledgements |
//! | [`feed`] | the feed trait and the one runner loop |
//! | [`config`] | speeds, limits and fault thresholds (`[control]` in robocap.toml) |
//!
//! # Real-time contract
//! After [`Controller::new`], [`Controller::tick`] allocates nothing, takes no lock and makes
//! no system call (the main crate's `tests/control_loop_alloc.rs` proves it with a counting
//! allocator, 10,000 ticks through a real PWP).
#![forbid(unsafe_code)]

pub mod config;
pub mod fault;
pub mod feed;
pub mod flow;
pub mod frames;
pub mod messages;
pub mod phase;
pub mod plan;
pub mod stop;
pub mod tick;

pub use config::{ConfigError, ControlConfig};
pub use fault::Fault;
pub use feed::{run, step, Feed};
pub use flow::{EstimateFlow, FLOW_WINDOW_FRAMES};
pub use messages::{AckStatus, ArmCommand, ArmEvent, ArmState, CommandKind, JawSample, Refusal};
pub use phase::{Phase, Reason, Transition};
pub use plan::StopPlan;
pub use stop::{accumulate, Decision, PwpOutput, Reading, StopQuery, StopRule, Window};
pub use tick::{
    Controller, FrameBatch, FrameRecord, Outcome, TickInputs, TickOutputs, TickRecord,
    MAX_FRAMES_PER_TICK,
};

/// Electrodes per jaw: one Teensy LC reads five copper electrodes (pins 1, 15, 16, 18, 23).
pub const JAW_ELECTRODES: usize = 5;
/// Electrodes in a frame: both jaws, e0-e4 (jaw 0) then e5-e9 (jaw 1).
pub const ELECTRODES: usize = 2 * JAW_ELECTRODES;
/// Samples in the window the PWP reads: 0.1 s at 100 Hz.
pub const WINDOW_SAMPLES: usize = 10;
/// Values in one window: [`WINDOW_SAMPLES`] frames of [`ELECTRODES`] counts, frame-major.
pub const WINDOW_LEN: usize = WINDOW_SAMPLES * ELECTRODES;
/// The boards' sample period, ns (100 Hz).
pub const SAMPLE_PERIOD_NS: u64 = 10_000_000;
/// The tick period, ns: one sample of each jaw.
pub const TICK_NS: u64 = SAMPLE_PERIOD_NS;
