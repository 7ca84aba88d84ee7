//! The pour's state machine: its phases and why it moves between them.
//!
//! ```text
//!  Ready ──sensors, window and arm ready──▶ Forward ──stop weight | max angle | time limit──▶ Back
//!    │                                        │                                                  │
//!    │ fault / not ready in time               │ fault                          back at the start │
//!    ▼                                        ▼                                                  ▼
//!  Aborted ◀── back at the start ── Aborting (rotating back)             Settling ──settle_s──▶ Done
//!    ▲                                                                        │
//!    └──────────── arm fault anywhere: set_state(4), stop where it is ◀───────┘ (fault)
//! ```

use crate::fault::Fault;
use std::fmt;

/// Where a pour is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for both jaws, a full window and the arm.
    Ready,
    /// Tilting forward while the estimate grows.
    Forward,
    /// Rotating back to the starting angle.
    Back,
    /// Back at the start, waiting for the last drops to land.
    Settling,
    /// Finished normally.
    Done,
    /// Rotating back after a fault.
    Aborting,
    /// Finished after a fault.
    Aborted,
}

impl Phase {
    /// Name as in the recorded trial's `phase` column.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Ready => "ready",
            Phase::Forward => "forward",
            Phase::Back => "back",
            Phase::Settling => "settling",
            Phase::Done => "done",
            Phase::Aborting => "aborting",
            Phase::Aborted => "aborted",
        }
    }

    /// Whether the pour is over.
    pub fn is_final(self) -> bool {
        matches!(self, Phase::Done | Phase::Aborted)
    }

    /// Whether the wrist is (or may be) tilted and moving under command.
    pub fn is_moving(self) -> bool {
        matches!(self, Phase::Forward | Phase::Back | Phase::Aborting)
    }
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a transition happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reason {
    /// Both jaws deliver, the window is full and the arm is ready.
    Ready,
    /// The estimate reached the stop weight (`extrapolated_g` of it added for a stalled
    /// delivery at the flow last seen; 0 normally).
    StopWeight {
        /// The estimate decided on, g (extrapolation included).
        estimate_g: f64,
        /// The stop weight reached, g: the plan's, or a flow-aware rule's at `flow_g_s`.
        stop_weight_g: f64,
        /// How much of the estimate was extrapolated, g.
        extrapolated_g: f64,
        /// The flow the controller saw at the decision, g/s ([`crate::StopQuery::flow_g_s`]).
        flow_g_s: f64,
    },
    /// The behaviour-cloning policy's probability of "rotate back" exceeded its threshold.
    PolicyBack {
        /// The policy's probability of "rotate back".
        probability: f32,
    },
    /// The wrist reached the largest tilt.
    MaxAngle {
        /// The tilt reached, deg.
        tilt_deg: f64,
    },
    /// The forward pour lasted `pour_time_limit_s`.
    TimeLimit {
        /// How long the forward pour lasted, s.
        seconds: f64,
    },
    /// The wrist is back within tolerance of its start.
    BackAtStart {
        /// The tilt when back, deg.
        tilt_deg: f64,
    },
    /// `settle_s` passed after rotate-back.
    Settled,
    /// Rotating back after a fault took longer than `abort_back_limit_s`.
    BackTooLong {
        /// How long rotating back took, s.
        seconds: f64,
    },
    /// A fault.
    Fault(Fault),
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reason::Ready => write!(f, "both jaws, the window and the arm are ready"),
            Reason::StopWeight {
                estimate_g,
                stop_weight_g,
                extrapolated_g,
                flow_g_s,
            } => {
                write!(
                    f,
                    "estimate {estimate_g:.1} g reached the stop weight {stop_weight_g:.1} g \
                     at a flow of {flow_g_s:.1} g/s"
                )?;
                if *extrapolated_g > 0.0 {
                    write!(
                        f,
                        " ({extrapolated_g:.1} g of it extrapolated over a stalled delivery)"
                    )?;
                }
                Ok(())
            }
            Reason::PolicyBack { probability } => write!(
                f,
                "the BC policy said rotate back (probability {probability:.3})"
            ),
            Reason::MaxAngle { tilt_deg } => {
                write!(f, "tilt {tilt_deg:.1} deg reached the maximum")
            }
            Reason::TimeLimit { seconds } => write!(f, "poured for {seconds:.1} s, the time limit"),
            Reason::BackAtStart { tilt_deg } => {
                write!(f, "back at the start (tilt {tilt_deg:.1} deg)")
            }
            Reason::Settled => write!(f, "settled"),
            Reason::BackTooLong { seconds } => {
                write!(
                    f,
                    "rotating back took {seconds:.1} s; stopped the arm where it is"
                )
            }
            Reason::Fault(fault) => write!(f, "fault: {fault}"),
        }
    }
}

/// One move of the state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Seconds since the controller's first tick.
    pub t_s: f64,
    /// The phase left.
    pub from: Phase,
    /// The phase entered.
    pub to: Phase,
    /// Why.
    pub reason: Reason,
}

impl fmt::Display for Transition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:7.2} s  {} -> {}: {}",
            self.t_s, self.from, self.to, self.reason
        )
    }
}
