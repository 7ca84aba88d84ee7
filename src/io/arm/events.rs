//! The I/O edge of the arm: the xArm's state numbers, mode numbers and reply status bits
//! turned into the controller's typed events, once, for the arm thread and every simulated
//! arm. Past this module no code knows a register number or a status bit.

use crate::proto::xarm::cmd::{mode, reg, state, Status};
use robocap_controller::{AckStatus, ArmState, CommandKind, Refusal};

/// The state number of a report or a `get_state` reply as the controller knows it.
pub fn arm_state(code: u8) -> ArmState {
    match code {
        state::MOVING => ArmState::Moving,
        state::SLEEPING => ArmState::Ready,
        state::PAUSE => ArmState::Paused,
        state::STOP => ArmState::Stopped,
        5 => ArmState::ChangingMode,
        // Stopping (decelerating to a stop).
        6 => ArmState::Stopped,
        other => ArmState::Other(other),
    }
}

/// Whether a report's mode number is joint-velocity mode (what wrist commands need).
pub fn is_velocity_mode(code: u8) -> bool {
    code == mode::JOINT_VELOCITY
}

/// A reply's status byte as an acknowledgement. Warnings (0x20) do not refuse; error,
/// not-ready and invalid do, in that order of precedence.
pub fn ack_status(status: u8) -> AckStatus {
    let s = Status(status);
    if s.error() {
        AckStatus::Refused(Refusal::ArmError)
    } else if s.not_ready() {
        AckStatus::Refused(Refusal::NotReady)
    } else if s.invalid() {
        AckStatus::Refused(Refusal::Invalid)
    } else {
        AckStatus::Accepted
    }
}

/// The command a reply answers, by its register; `None` for registers that answer no
/// controller command (polls, set-up).
pub fn acknowledged_command(register: u8) -> Option<CommandKind> {
    match register {
        reg::VC_SET_JOINTV => Some(CommandKind::Wrist),
        reg::SET_STATE => Some(CommandKind::Stop),
        reg::RS485_RTU => Some(CommandKind::Gripper),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warnings_are_accepted_and_refusals_say_why() {
        assert_eq!(ack_status(0), AckStatus::Accepted);
        assert_eq!(ack_status(Status::WARNING), AckStatus::Accepted);
        assert_eq!(
            ack_status(Status::ERROR | Status::WARNING),
            AckStatus::Refused(Refusal::ArmError)
        );
        assert_eq!(
            ack_status(Status::NOT_READY | Status::INVALID),
            AckStatus::Refused(Refusal::NotReady)
        );
        assert_eq!(
            ack_status(Status::INVALID),
            AckStatus::Refused(Refusal::Invalid)
        );
    }

    #[test]
    fn states_map_and_unknown_ones_are_kept_by_number() {
        assert_eq!(arm_state(1), ArmState::Moving);
        assert_eq!(arm_state(2), ArmState::Ready);
        assert_eq!(arm_state(4), ArmState::Stopped);
        assert_eq!(arm_state(6), ArmState::Stopped);
        assert_eq!(arm_state(9), ArmState::Other(9));
        assert!(arm_state(2).may_move() && !arm_state(3).may_move());
    }
}
