//! What goes wrong between robocap and the arm: [`ArmError`], and the names it speaks in
//! ([`Site`], [`StatusBits`], [`register_name`]). Every message names the arm's address and,
//! where there is one, the register, so that a log line alone says where to look.

use std::fmt;
use std::io;
use std::net::SocketAddr;
use std::time::Duration;

use crate::proto::xarm::cmd::{reg, CmdError, Status};
use crate::proto::xarm::frame::Header;

/// The name of a register, for messages.
pub fn register_name(register: u8) -> &'static str {
    match register {
        reg::GET_VERSION => "get_version",
        reg::MOTION_EN => "motion_enable",
        reg::SET_STATE => "set_state",
        reg::GET_STATE => "get_state",
        reg::GET_CMDNUM => "get_cmdnum",
        reg::GET_ERROR => "get_err_warn",
        reg::CLEAN_ERR => "clean_error",
        reg::CLEAN_WAR => "clean_warn",
        reg::SET_MODE => "set_mode",
        reg::GET_JOINT_POS => "get_joint_pos",
        reg::VC_SET_JOINTV => "vc_set_joint_velocity",
        reg::RS485_RTU => "RS485 RTU tunnel (gripper)",
        reg::TGPIO_W16B => "tool register write",
        reg::TGPIO_R16B => "tool register read",
        _ => "unknown register",
    }
}

/// Where on the arm's links something happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Site {
    /// A request to this register on the command port.
    Register(u8),
    /// The report stream (port 30003).
    ReportStream,
}

impl fmt::Display for Site {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Site::Register(r) => write!(f, "register {r} ({})", register_name(*r)),
            Site::ReportStream => f.write_str("report stream"),
        }
    }
}

/// The meaning of a reply's status bits, for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusBits(pub u8);

impl fmt::Display for StatusBits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = Status(self.0);
        write!(f, "0x{:02X}", self.0)?;
        let mut sep = " (";
        for (on, what) in [
            (s.invalid(), "invalid or failed command"),
            (s.not_ready(), "arm not ready to move"),
            (s.warning(), "warning pending"),
            (s.error(), "error pending"),
        ] {
            if on {
                write!(f, "{sep}{what}")?;
                sep = ", ";
            }
        }
        if sep == ", " {
            f.write_str(")")?;
        }
        Ok(())
    }
}

/// What went wrong between robocap and the arm. Every variant names the arm's address and,
/// where there is one, the register.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// No TCP connection could be made.
    #[error("xArm at {addr}: cannot connect within {timeout:?}: {source}")]
    Connect {
        /// The arm's address.
        addr: SocketAddr,
        /// The connect timeout.
        timeout: Duration,
        /// The system's reason.
        source: io::Error,
    },
    /// The socket options could not be set.
    #[error("xArm at {addr}: cannot set up the socket: {source}")]
    Socket {
        /// The arm's address.
        addr: SocketAddr,
        /// The system's reason.
        source: io::Error,
    },
    /// No (whole) reply or report within the timeout.
    #[error("xArm at {addr}, {at}: no reply within {timeout:?}")]
    Timeout {
        /// The arm's address.
        addr: SocketAddr,
        /// What was waited for.
        at: Site,
        /// The timeout.
        timeout: Duration,
    },
    /// The arm closed the connection.
    #[error("xArm at {addr}, {at}: connection closed by the arm")]
    Closed {
        /// The arm's address.
        addr: SocketAddr,
        /// What was being done.
        at: Site,
    },
    /// Reading or writing the socket failed.
    #[error("xArm at {addr}, {at}: {op} failed: {source}")]
    Io {
        /// The arm's address.
        addr: SocketAddr,
        /// What was being done.
        at: Site,
        /// `"write"` or `"read"`.
        op: &'static str,
        /// The system's reason.
        source: io::Error,
    },
    /// The byte stream lost its framing (a size prefix out of range); only a new connection
    /// recovers.
    #[error("xArm at {addr}, {at}: stream out of step: {detail}")]
    Desync {
        /// The arm's address.
        addr: SocketAddr,
        /// Where.
        at: Site,
        /// The splitter's complaint.
        detail: crate::proto::xarm::frame::SplitError,
    },
    /// The reply's status bits say the command was not carried out.
    #[error("xArm at {addr}, {}: refused, status {}", Site::Register(*register), StatusBits(*status))]
    Rejected {
        /// The arm's address.
        addr: SocketAddr,
        /// The register.
        register: u8,
        /// The status byte.
        status: u8,
    },
    /// A reply with the request's transaction id but another protocol id or register.
    #[error(
        "xArm at {addr}, {}: reply echoes trans id {}, protocol {}, register {got_register}; \
         sent trans id {}, protocol {}",
        Site::Register(*register), got.trans_id, got.protocol, sent.trans_id, sent.protocol
    )]
    WrongEcho {
        /// The arm's address.
        addr: SocketAddr,
        /// The request's register.
        register: u8,
        /// The request's ids.
        sent: Header,
        /// The reply's ids.
        got: Header,
        /// The reply's register.
        got_register: u8,
    },
    /// The reply could not be parsed (or the request could not be encoded).
    #[error("xArm at {addr}, {}: malformed frame: {error}", Site::Register(*register))]
    BadFrame {
        /// The arm's address.
        addr: SocketAddr,
        /// The register.
        register: u8,
        /// What is wrong.
        error: CmdError,
    },
    /// The reply parsed but is not what the register answers (another body, a value out of
    /// range).
    #[error("xArm at {addr}, {}: unexpected reply: {what}", Site::Register(*register))]
    Unexpected {
        /// The arm's address.
        addr: SocketAddr,
        /// The register.
        register: u8,
        /// What was wrong.
        what: &'static str,
    },
    /// The client refused to send a request (a parameter outside what robocap allows).
    #[error("xArm at {addr}, {}: not sent: {why}", Site::Register(*register))]
    Refused {
        /// The arm's address.
        addr: SocketAddr,
        /// The register.
        register: u8,
        /// Why.
        why: &'static str,
    },
    /// The controller has an error code set: robocap does not clear it by itself.
    #[error(
        "xArm at {addr}: controller error code {error} (warning {warn}) is set; find its cause, \
         clear it (clean_error, or the xArm Studio), then start again"
    )]
    ArmInError {
        /// The arm's address.
        addr: SocketAddr,
        /// Error code.
        error: u8,
        /// Warning code.
        warn: u8,
    },
    /// After `motion_enable`, `set_mode(4)`, `set_state(0)` the arm is still not ready.
    #[error(
        "xArm at {addr}: not ready for joint velocities after set_state(0): state {state}, \
         status {}", StatusBits(*status)
    )]
    NotReady {
        /// The arm's address.
        addr: SocketAddr,
        /// `get_state`'s answer.
        state: u8,
        /// Its status byte.
        status: u8,
    },
    /// The firmware is too old for velocity commands with a duration, or its version text
    /// could not be read.
    #[error("xArm at {addr}: firmware version `{text}`: {why}")]
    Firmware {
        /// The arm's address.
        addr: SocketAddr,
        /// `get_version`'s text.
        text: String,
        /// Why it is refused.
        why: &'static str,
    },
    /// The tool RS485 bus is not at the gripper's 2 Mbaud.
    #[error(
        "xArm at {addr}, register 128 (tool register read) of 0x0A0B: baud index {found}, the \
         gripper needs 11 (2 Mbaud); set it once with the SDK's set_tgpio_modbus_baudrate(2000000)"
    )]
    ToolBaud {
        /// The arm's address.
        addr: SocketAddr,
        /// The index read.
        found: i32,
    },
    /// The gripper answered a Modbus request with an exception or a mismatched response.
    #[error("xArm at {addr}, register 124 (gripper), gripper register 0x{gripper_register:04X}: {}",
        match exception { Some(c) => format!("Modbus exception {c}"), None => "unexpected Modbus response".to_string() })]
    Modbus {
        /// The arm's address.
        addr: SocketAddr,
        /// The gripper register addressed.
        gripper_register: u16,
        /// The Modbus exception code, if it was one.
        exception: Option<u8>,
    },
    /// The arm link could not be started.
    #[error("arm link: {what}: {source}")]
    Spawn {
        /// What failed.
        what: &'static str,
        /// The system's reason.
        source: io::Error,
    },
    /// The arm link's configuration does not fit its client.
    #[error("arm link: {what}")]
    Config {
        /// What is wrong.
        what: String,
    },
}

impl ArmError {
    /// No reply in time (the connection may still be fine).
    pub fn is_timeout(&self) -> bool {
        matches!(self, ArmError::Timeout { .. })
    }

    /// The connection is gone or unusable: reconnect.
    pub fn is_connection_lost(&self) -> bool {
        matches!(
            self,
            ArmError::Closed { .. }
                | ArmError::Io { .. }
                | ArmError::Desync { .. }
                | ArmError::WrongEcho { .. }
                | ArmError::Connect { .. }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_bits_say_what_they_mean() {
        assert_eq!(StatusBits(0).to_string(), "0x00");
        assert_eq!(
            StatusBits(0x50).to_string(),
            "0x50 (arm not ready to move, error pending)"
        );
    }
}
