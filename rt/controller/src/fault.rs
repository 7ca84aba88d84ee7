//! Everything that ends a pour early, and what each demands of the arm.

use crate::messages::{ArmState, CommandKind, Refusal};
use core::fmt;

/// Why a pour was aborted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// No frame from a jaw for longer than `jaw_timeout_s`.
    JawSilent {
        /// Which jaw: 0 or 1.
        jaw: u8,
        /// How long it has been silent, ms.
        silent_ms: f64,
    },
    /// A jaw whose samples read outside `[counts_min, counts_max]` for longer than
    /// `max_gap_s` (one such sample is a gap, bridged).
    CountsOutOfRange {
        /// Electrode e0-e9.
        electrode: u8,
        /// The count read.
        count: u16,
    },
    /// A jaw whose samples jump implausibly (more than `max_step_counts` per frame) for longer
    /// than `max_gap_s`.
    CountsImplausible {
        /// Electrode e0-e9 (the first that jumped).
        electrode: u8,
        /// The count read.
        count: u16,
        /// Frames rejected in a row.
        frames: u64,
    },
    /// A hole in a jaw's stamps longer than `max_gap_s`: frames lost on the way.
    FramesLost {
        /// Which jaw: 0 or 1.
        jaw: u8,
        /// Frames missing in a row.
        frames: u64,
    },
    /// The wrist is not upright (within `start_tolerance_deg` of `upright_deg`) before the
    /// pour: refused before moving.
    NotUpright {
        /// The wrist's tilt from upright, deg.
        tilt_deg: f64,
        /// The tolerance, deg.
        tolerance_deg: f64,
    },
    /// An electrode repeating one count for longer than `stuck_s`.
    ElectrodeStuck {
        /// Electrode e0-e9.
        electrode: u8,
        /// The count it repeats.
        count: u16,
        /// For how long, s.
        seconds: f64,
    },
    /// The arm reports an error code.
    ArmError {
        /// The arm's error code.
        code: u8,
    },
    /// The arm is in a state it should not be in while pouring (stopped, paused).
    ArmState {
        /// The state it went to.
        state: ArmState,
    },
    /// No report from the arm for longer than `arm_timeout_s`.
    ArmSilent {
        /// How long since its last report, ms.
        silent_ms: f64,
    },
    /// No command issued in the last `arm_ack_timeout_s` was acknowledged.
    ArmStalled {
        /// How long no command was acknowledged, ms.
        unacknowledged_ms: f64,
    },
    /// A connection to the arm dropped.
    ArmDisconnected {
        /// The command connection (`true`) or the report stream (`false`).
        command_port: bool,
    },
    /// The arm refused a command.
    CommandRejected {
        /// Which command.
        command: CommandKind,
        /// Why the arm refused it.
        refusal: Refusal,
    },
    /// The PWP produced a non-finite output.
    ModelNotFinite,
    /// The operator asked to stop (Ctrl-C, SIGTERM).
    Interrupted,
    /// The sensors or the arm were not ready within `start_timeout_s`.
    NotReady {
        /// Whether each jaw delivered its frames on time.
        jaws_ready: [bool; 2],
        /// Whether the arm reported, ready, in velocity mode.
        arm_ready: bool,
    },
}

impl Fault {
    /// Whether the arm itself is unwell, so that the controller must stop it where it is
    /// (`set_state(4)`) instead of rotating back. An arm that only stopped reporting still
    /// acknowledges commands (or [`Fault::ArmStalled`] follows), so it is rotated back by dead
    /// reckoning; a lost report connection likewise.
    pub fn stops_the_arm(&self) -> bool {
        matches!(
            self,
            Fault::ArmError { .. }
                | Fault::ArmState { .. }
                | Fault::ArmStalled { .. }
                | Fault::ArmDisconnected { command_port: true }
                | Fault::CommandRejected { .. }
        )
    }

    /// Whether the pour was refused before the wrist moved (nothing was poured).
    pub fn is_refusal(&self) -> bool {
        matches!(self, Fault::NotUpright { .. } | Fault::NotReady { .. })
    }

    /// A short machine-friendly name, for logs and trial metadata.
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::JawSilent { .. } => "jaw_silent",
            Fault::CountsOutOfRange { .. } => "counts_out_of_range",
            Fault::CountsImplausible { .. } => "counts_implausible",
            Fault::FramesLost { .. } => "frames_lost",
            Fault::NotUpright { .. } => "not_upright",
            Fault::ElectrodeStuck { .. } => "electrode_stuck",
            Fault::ArmError { .. } => "arm_error",
            Fault::ArmState { .. } => "arm_state",
            Fault::ArmSilent { .. } => "arm_silent",
            Fault::ArmStalled { .. } => "arm_stalled",
            Fault::ArmDisconnected { .. } => "arm_disconnected",
            Fault::CommandRejected { .. } => "command_rejected",
            Fault::ModelNotFinite => "model_not_finite",
            Fault::Interrupted => "interrupted",
            Fault::NotReady { .. } => "not_ready",
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Fault::JawSilent { jaw, silent_ms } => {
                write!(
                    f,
                    "no frame from jaw {jaw} (Teensy {jaw}) for {silent_ms:.0} ms"
                )
            }
            Fault::CountsOutOfRange { electrode, count } => {
                write!(
                    f,
                    "electrode e{electrode} read {count}, outside the valid range"
                )
            }
            Fault::CountsImplausible {
                electrode,
                count,
                frames,
            } => write!(
                f,
                "electrode e{electrode} read {count}, implausibly far from its last believed \
                 count, for {frames} frames in a row"
            ),
            Fault::FramesLost { jaw, frames } => write!(
                f,
                "jaw {jaw} (Teensy {jaw}) lost {frames} frames in a row (its stamps skip them)"
            ),
            Fault::NotUpright {
                tilt_deg,
                tolerance_deg,
            } => write!(
                f,
                "the wrist is {tilt_deg:.1} deg from upright (tolerance {tolerance_deg:.1} deg); \
                 bring it back with `robocap home` (the same --config), then pour again"
            ),
            Fault::ElectrodeStuck {
                electrode,
                count,
                seconds,
            } => write!(
                f,
                "electrode e{electrode} stuck at {count} for {seconds:.1} s"
            ),
            Fault::ArmError { code } => write!(f, "the arm reports error code {code}"),
            Fault::ArmState { state } => write!(f, "the arm went to state {state} while pouring"),
            Fault::ArmSilent { silent_ms } => {
                write!(f, "no report from the arm for {silent_ms:.0} ms")
            }
            Fault::ArmStalled { unacknowledged_ms } => write!(
                f,
                "the arm acknowledged no command for {unacknowledged_ms:.0} ms (stalled)"
            ),
            Fault::ArmDisconnected { command_port } => write!(
                f,
                "the arm's {} connection dropped",
                if command_port { "command" } else { "report" }
            ),
            Fault::CommandRejected { command, refusal } => {
                write!(f, "the arm refused a {} command: {refusal}", command.name())
            }
            Fault::ModelNotFinite => write!(f, "the PWP produced a non-finite output"),
            Fault::Interrupted => write!(f, "interrupted by the operator"),
            Fault::NotReady {
                jaws_ready,
                arm_ready,
            } => {
                write!(f, "not ready to pour:")?;
                for (jaw, ready) in jaws_ready.iter().enumerate() {
                    if !ready {
                        write!(f, " jaw {jaw} is not delivering its frames on time;")?;
                    }
                }
                if !arm_ready {
                    write!(f, " no report from the arm;")?;
                }
                Ok(())
            }
        }
    }
}
