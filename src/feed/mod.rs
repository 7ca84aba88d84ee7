//! What drives the controller, each a [`robocap_controller::Feed`] run by the one runner loop
//! ([`robocap_controller::run`]):
//!
//! - [`realtime`]: the control thread on the wall clock, pinned, on absolute deadlines, fed by
//!   the reader threads' rings and feeding the arm thread's;
//! - [`lockstep`]: the simulator in virtual time (the evaluations' hundreds of pours);
//! - [`replay`]: a recorded pour, one recorded frame per tick (the stop decision replayed on
//!   real capacitance).
//!
//! The tests drive the controller through feeds of their own, scripted tick by tick.

pub mod lockstep;
pub mod log;
pub mod realtime;
pub mod replay;
