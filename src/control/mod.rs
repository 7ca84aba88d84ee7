//! The pour controller: the tick, its state machine, the overpour stop rule, and the runners
//! that drive the tick on the wall clock or in virtual time.
//!
//! - [`tick`]: [`Controller::tick`], one function of (state, inputs) -> (state, outputs).
//! - [`frames`]: the jaws aligned into frames, the 0.1 s window, electrode plausibility.
//! - [`phase`]: ready -> forward -> back -> settling -> done, or aborting -> aborted.
//! - [`fault`]: what ends a pour early and whether the arm must be stopped where it is.
//! - [`owe`]: the overpour polynomial and the stop weight it gives for a target.
//! - [`config`]: speeds, limits and fault thresholds.
//! - [`lockstep`]: the tick driven by the simulator in virtual time.

pub mod config;
pub mod deploy;
pub mod fault;
pub mod frames;
pub mod grasp;
pub mod home;
pub mod lockstep;
pub mod owe;
pub mod phase;
pub mod realtime;
pub mod record;
pub mod refusal;
pub mod session;
pub mod tick;

pub use config::ControlConfig;
pub use fault::Fault;
pub use owe::{OweCalibration, StopPlan};
pub use phase::{Phase, Reason, Transition};
pub use tick::{Controller, Outcome, StopRule, TickInputs, TickOutputs, TickRecord, TICK_NS};
