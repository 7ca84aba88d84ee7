//! What the controller exchanges with the world: jaw samples in, arm commands out, arm events
//! in. Every message is `Copy` and fixed-size, so that passing them through a ring allocates
//! nothing.
//!
//! The arm's events are typed here, never wire codes: the I/O edge (the arm thread, a
//! simulated arm) turns the xArm's state numbers and reply status bits into [`ArmState`] and
//! [`AckStatus`], so that the controller knows what "ready", "moving" and "refused" mean
//! without knowing a register number.

use crate::{ELECTRODES, JAW_ELECTRODES};
use core::fmt;

/// One Teensy sample, as a reader thread hands it to the control thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JawSample {
    /// Which jaw: 0 (electrodes e0-e4) or 1 (e5-e9).
    pub jaw: u8,
    /// touchRead counts of the jaw's five electrodes, pins 1, 15, 16, 18, 23.
    pub counts: [u16; JAW_ELECTRODES],
    /// The firmware's `micros()` (its own clock; wraps every 2^32 us).
    pub micros: u32,
    /// When the reader decoded it, ns on the loop's clock.
    pub received_ns: u64,
    /// Frames the decoder estimates were lost just before this one (0 normally).
    pub missed_before: u32,
}

impl JawSample {
    /// Both jaws' samples of one frame taken at `at_ns`, as boards whose clocks run in step
    /// with the loop's would send them (the simulator, a replayed recording, the tests): jaw 0
    /// gets e0-e4, jaw 1 e5-e9, each stamped `micros = at_ns / 1000` and received at `at_ns`.
    pub fn pair_at(counts: &[u16; ELECTRODES], at_ns: u64) -> [JawSample; 2] {
        core::array::from_fn(|jaw| JawSample {
            jaw: jaw as u8,
            counts: core::array::from_fn(|i| counts[jaw * JAW_ELECTRODES + i]),
            micros: (at_ns / 1000) as u32,
            received_ns: at_ns,
            missed_before: 0,
        })
    }
}

/// What the controller asks of the arm. The arm thread turns each into protocol frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmCommand {
    /// Joint-7 (wrist) velocity, all other joints 0, in force for `duration_s` only: if robocap
    /// stalls, the arm stops by itself.
    Wrist {
        /// rad/s; positive tilts the container towards pouring.
        velocity_rad_s: f32,
        /// Seconds the command stays in force (> 0).
        duration_s: f32,
        /// When the controller issued it, ns on the loop's clock.
        issued_ns: u64,
    },
    /// Emergency stop: the arm stops where it stands.
    Stop {
        /// When the controller issued it.
        issued_ns: u64,
    },
    /// Move the gripper to an opening, mm.
    Gripper {
        /// Target opening between the jaws, mm.
        opening_mm: f32,
        /// When the controller issued it.
        issued_ns: u64,
    },
}

impl ArmCommand {
    /// Which kind of command this is.
    pub fn kind(&self) -> CommandKind {
        match self {
            ArmCommand::Wrist { .. } => CommandKind::Wrist,
            ArmCommand::Stop { .. } => CommandKind::Stop,
            ArmCommand::Gripper { .. } => CommandKind::Gripper,
        }
    }

    /// When the controller issued it.
    pub fn issued_ns(&self) -> u64 {
        match *self {
            ArmCommand::Wrist { issued_ns, .. }
            | ArmCommand::Stop { issued_ns }
            | ArmCommand::Gripper { issued_ns, .. } => issued_ns,
        }
    }
}

/// The kinds of [`ArmCommand`], as an acknowledgement names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// [`ArmCommand::Wrist`].
    Wrist,
    /// [`ArmCommand::Stop`].
    Stop,
    /// [`ArmCommand::Gripper`].
    Gripper,
}

impl CommandKind {
    /// Lower-case name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            CommandKind::Wrist => "wrist",
            CommandKind::Stop => "stop",
            CommandKind::Gripper => "gripper",
        }
    }
}

/// The arm controller's state, as its report stream gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ArmState {
    /// Executing motion.
    Moving,
    /// Ready for motion, none queued (the xArm calls it "sleeping").
    #[default]
    Ready,
    /// Paused.
    Paused,
    /// Stopped: motion disabled until set up again.
    Stopped,
    /// Changing mode.
    ChangingMode,
    /// A state this version does not know, by its number.
    Other(u8),
}

impl ArmState {
    /// Whether the arm may be commanded to move: moving or ready.
    pub fn may_move(self) -> bool {
        matches!(self, ArmState::Moving | ArmState::Ready)
    }
}

impl fmt::Display for ArmState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ArmState::Moving => f.write_str("moving"),
            ArmState::Ready => f.write_str("ready"),
            ArmState::Paused => f.write_str("paused"),
            ArmState::Stopped => f.write_str("stopped"),
            ArmState::ChangingMode => f.write_str("mode changing"),
            ArmState::Other(n) => write!(f, "unknown state {n}"),
        }
    }
}

/// Why the arm refused a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The arm is in error.
    ArmError,
    /// The arm is not ready for the command (not enabled, wrong mode or state).
    NotReady,
    /// The command itself was invalid.
    Invalid,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Refusal::ArmError => "the arm is in error",
            Refusal::NotReady => "the arm was not ready",
            Refusal::Invalid => "the command was invalid",
        })
    }
}

/// What the arm answered to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckStatus {
    /// Taken (possibly with a warning pending: warnings do not refuse).
    Accepted,
    /// Refused.
    Refused(Refusal),
}

/// What the arm thread reports back to the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmEvent {
    /// A report from the arm's report stream.
    Report {
        /// When it was decoded, ns on the loop's clock.
        received_ns: u64,
        /// The arm's state.
        state: ArmState,
        /// Whether the arm is in joint-velocity mode (what the wrist commands need).
        velocity_mode: bool,
        /// Joint 7 (the wrist), rad.
        joint7_rad: f32,
    },
    /// The answer of an error/warning poll.
    ErrWarn {
        /// When it arrived.
        received_ns: u64,
        /// The arm's error code (0 = none), as its manual lists them.
        error: u8,
        /// The arm's warning code (0 = none).
        warn: u8,
    },
    /// A command was sent and answered.
    Ack {
        /// Which command.
        command: CommandKind,
        /// When the controller issued it.
        issued_ns: u64,
        /// When its request had been written to the socket.
        written_ns: u64,
        /// What the arm answered.
        status: AckStatus,
    },
    /// The command or report connection failed; the arm thread keeps trying to reconnect.
    Disconnected {
        /// When it was noticed.
        at_ns: u64,
        /// Which connection: the command port (`true`) or the report stream (`false`).
        command_port: bool,
    },
}

impl ArmEvent {
    /// A report of an arm in joint-velocity mode, in `state`, its wrist at `joint7_rad`.
    pub fn velocity_report(received_ns: u64, state: ArmState, joint7_rad: f32) -> ArmEvent {
        ArmEvent::Report {
            received_ns,
            state,
            velocity_mode: true,
            joint7_rad,
        }
    }

    /// The acknowledgement of a wrist command the arm took.
    pub fn wrist_accepted(issued_ns: u64, written_ns: u64) -> ArmEvent {
        ArmEvent::Ack {
            command: CommandKind::Wrist,
            issued_ns,
            written_ns,
            status: AckStatus::Accepted,
        }
    }
}
