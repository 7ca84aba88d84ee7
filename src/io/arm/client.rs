//! A blocking client of the xArm controller's command port (502, the private TCP protocol).
//!
//! One request at a time: [`XarmClient::call`] writes the frame, then reads until the reply
//! that echoes the request's transaction id, protocol id (always 2 here, which the controller
//! and the rig accept; the SDK's switch to 3 is not needed) and register. Every frame is
//! written and read by [`crate::proto::xarm`]; this file encodes nothing itself.
//!
//! * **Timeouts.** Connecting, writing and waiting for a reply are each bounded by the
//!   client's `io_timeout` (e.g. 200 ms). A reply that comes after its request timed out is
//!   recognised by its older transaction id when the next call reads, dropped and counted
//!   ([`XarmClient::take_stale_replies`]); the connection stays usable.
//! * **Status byte.** [`XarmClient::call`] hands back every reply with its status; the typed
//!   helpers check it: queries fail only on 0x08 (invalid), setup calls also on 0x40 (error
//!   pending), motion calls also on 0x10 (not ready). The `send_*` variants do not check, so
//!   that the arm thread can pass the status on.
//! * **Errors** ([`ArmError`]) name the address, the register and what happened.
//! * **Velocity.** [`XarmClient::set_joint7_velocity`] always carries a duration (> 0 s, at
//!   most [`MAX_VELOCITY_DURATION_S`]): if robocap stalls, the arm stops by itself.
//! * **Gripper.** Modbus RTU frames for the xArm gripper (slave 8) through register 124, after
//!   checking, as the SDK does, that tool register `0x0A0B` (read through register 128) says
//!   2 Mbaud.
//!
//! The client allocates nothing per call (fixed buffers); only errors (an `io::Error`, a
//! version string) may.

use std::fmt;
use std::io::{self, Read as _, Write as _};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use robocap_rt::now_ns;

use crate::proto::xarm::cmd::{mode, reg, state, CmdError, Reply, ReplyBody, Request, Status};
use crate::proto::xarm::cmd::{ALL_SERVOS, JOINTS};
use crate::proto::xarm::frame::{Frame, Header, StreamSplitter, PROTOCOL_PRIVATE};
use crate::proto::xarm::modbus::{
    gripper_reg, registers_i32, tool_reg, RtuRequest, RtuResponse, GRIPPER_BAUD_INDEX, GRIPPER_ID,
    ROBOT_RS485_HOST_ID,
};

/// Gripper position pulses per millimetre of opening (850 pulses = 85 mm, fully open).
pub const GRIPPER_PULSES_PER_MM: f32 = 10.0;
/// Widest opening the gripper reaches, mm.
pub const GRIPPER_MAX_OPENING_MM: f32 = 85.0;
/// Fastest joint velocity the client sends, rad/s (the xArm's joint limit is 180 deg/s).
pub const MAX_JOINT_SPEED_RAD_S: f32 = std::f32::consts::PI;
/// Longest duration a velocity command may carry, s: longer would defeat the point of the
/// duration (a stalled robocap must not leave the arm moving for long).
pub const MAX_VELOCITY_DURATION_S: f32 = 1.0;
/// Oldest firmware whose `vc_set_joint_velocity` honours a duration.
pub const MIN_FIRMWARE: FirmwareVersion = FirmwareVersion {
    major: 1,
    minor: 8,
    patch: 0,
};
/// Firmware from which `set_mode` carries the detection byte (the SDK sends it as 0).
const SET_MODE_DETECTION_FROM: FirmwareVersion = FirmwareVersion {
    major: 1,
    minor: 10,
    patch: 0,
};

/// Largest reply frame an [`OwnedReply`] holds (a 255-byte version text or a 125-register
/// Modbus read fit).
pub const MAX_REPLY_LEN: usize = 272;
/// Largest request frame the client writes.
const MAX_REQUEST_LEN: usize = 128;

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

/// A firmware version `vX.Y.Z`, as the SDK's `_check_version` reads it from `get_version`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
pub struct FirmwareVersion {
    /// X.
    pub major: u16,
    /// Y.
    pub minor: u16,
    /// Z.
    pub patch: u16,
}

impl FirmwareVersion {
    /// The last `vX.Y.Z` (or `VX.Y.Z`) in a version text, e.g. `7,7,XI1303,AC1303,v2.3.0`.
    pub fn parse(text: &str) -> Option<FirmwareVersion> {
        let b = text.as_bytes();
        for start in (0..b.len()).rev() {
            if b[start] != b'v' && b[start] != b'V' {
                continue;
            }
            let mut parts = text[start + 1..].splitn(3, '.');
            let mut num = |last: bool| -> Option<u16> {
                let p = parts.next()?;
                let digits = if last {
                    let end = p.find(|c: char| !c.is_ascii_digit()).unwrap_or(p.len());
                    &p[..end]
                } else {
                    p
                };
                if digits.is_empty() || !digits.bytes().all(|c| c.is_ascii_digit()) {
                    return None;
                }
                digits.parse().ok()
            };
            if let (Some(major), Some(minor), Some(patch)) = (num(false), num(false), num(true)) {
                return Some(FirmwareVersion {
                    major,
                    minor,
                    patch,
                });
            }
        }
        None
    }
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

/// A reply frame copied out of the client's buffers, with the times of its round trip.
///
/// Invariant: the bytes are a frame that [`Reply::parse`] accepted.
#[derive(Clone, Copy)]
pub struct OwnedReply {
    bytes: [u8; MAX_REPLY_LEN],
    /// Bytes used in `bytes`; `7..=MAX_REPLY_LEN`.
    len: usize,
    /// When the request had been written, [`robocap_rt::now_ns`].
    pub written_ns: u64,
    /// When the reply had been read.
    pub received_ns: u64,
}

impl fmt::Debug for OwnedReply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OwnedReply")
            .field("reply", &self.reply())
            .field("written_ns", &self.written_ns)
            .field("received_ns", &self.received_ns)
            .finish()
    }
}

impl OwnedReply {
    /// The frame's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// Transaction and protocol ids.
    pub fn header(&self) -> Header {
        Frame::new_unchecked(self.bytes()).header()
    }

    /// The register.
    pub fn register(&self) -> u8 {
        Frame::new_unchecked(self.bytes()).register()
    }

    /// The status byte.
    pub fn status(&self) -> Status {
        Status(Frame::new_unchecked(self.bytes()).status())
    }

    /// The parsed reply.
    pub fn reply(&self) -> Reply<'_> {
        match Reply::parse(&Frame::new_unchecked(self.bytes())) {
            Ok(r) => r,
            // The bytes were parsed by `XarmClient::call` before they were stored.
            Err(e) => unreachable!("an OwnedReply holds only parsed replies: {e}"),
        }
    }
}

/// How strictly a helper reads a reply's status byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// Only 0x08 (invalid) fails: queries, stops, the tool bus.
    Query,
    /// 0x08 and 0x40 (error pending) fail: enabling, modes.
    Setup,
    /// 0x08, 0x40 and 0x10 (not ready) fail: anything that should make the arm move.
    Motion,
}

impl Expect {
    fn failing_bits(self) -> u8 {
        match self {
            Expect::Query => Status::INVALID,
            Expect::Setup => Status::INVALID | Status::ERROR,
            Expect::Motion => Status::INVALID | Status::ERROR | Status::NOT_READY,
        }
    }

    /// Whether a status passes.
    pub fn accepts(self, status: Status) -> bool {
        status.0 & self.failing_bits() == 0
    }
}

/// Error and warning codes (register 15).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct ErrWarn {
    /// Controller error code (0 = none).
    pub error: u8,
    /// Controller warning code (0 = none).
    pub warn: u8,
}

/// A blocking client of the command port; see the module docs.
pub struct XarmClient {
    addr: SocketAddr,
    stream: TcpStream,
    io_timeout: Duration,
    splitter: StreamSplitter<1024>,
    /// Last transaction id used; the next is `trans_id % 65535 + 1` (1..=65535, as the SDK).
    trans_id: u16,
    firmware: Option<FirmwareVersion>,
    stale_replies: u64,
}

impl fmt::Debug for XarmClient {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("XarmClient")
            .field("addr", &self.addr)
            .field("io_timeout", &self.io_timeout)
            .field("trans_id", &self.trans_id)
            .field("firmware", &self.firmware)
            .finish()
    }
}

impl XarmClient {
    /// Connects within `io_timeout`, with TCP_NODELAY and `io_timeout` as the write timeout
    /// and the bound on every reply.
    pub fn connect(addr: SocketAddr, io_timeout: Duration) -> Result<XarmClient, ArmError> {
        let stream =
            TcpStream::connect_timeout(&addr, io_timeout).map_err(|source| ArmError::Connect {
                addr,
                timeout: io_timeout,
                source,
            })?;
        let setup = || -> io::Result<()> {
            stream.set_nodelay(true)?;
            stream.set_write_timeout(Some(io_timeout))?;
            stream.set_read_timeout(Some(io_timeout))
        };
        setup().map_err(|source| ArmError::Socket { addr, source })?;
        Ok(XarmClient {
            addr,
            stream,
            io_timeout,
            splitter: StreamSplitter::command(),
            trans_id: 0,
            firmware: None,
            stale_replies: 0,
        })
    }

    /// The arm's address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The bound on connecting, writing and every reply.
    pub fn io_timeout(&self) -> Duration {
        self.io_timeout
    }

    /// The firmware version, once [`XarmClient::get_version`] has read it.
    pub fn firmware(&self) -> Option<FirmwareVersion> {
        self.firmware
    }

    /// Replies dropped since the last call of this because they came after their request had
    /// timed out (recognised by their transaction id).
    pub fn take_stale_replies(&mut self) -> u64 {
        std::mem::take(&mut self.stale_replies)
    }

    /// Sends one request and waits for its reply (same transaction id, protocol id 2 and
    /// register); the status byte is not checked here.
    pub fn call(&mut self, request: Request<'_>) -> Result<OwnedReply, ArmError> {
        let addr = self.addr;
        let register = request.register();
        let at = Site::Register(register);
        self.trans_id = self.trans_id % u16::MAX + 1;
        let sent = Header {
            trans_id: self.trans_id,
            protocol: PROTOCOL_PRIVATE,
        };
        let mut out = [0u8; MAX_REQUEST_LEN];
        let n = request
            .emit(sent, &mut out)
            .map_err(|error| ArmError::BadFrame {
                addr,
                register,
                error,
            })?;
        self.stream
            .write_all(&out[..n])
            .map_err(|source| ArmError::Io {
                addr,
                at,
                op: "write",
                source,
            })?;
        let written_ns = now_ns();
        let deadline = Instant::now() + self.io_timeout;
        let mut input = [0u8; 1024];
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                return Err(ArmError::Timeout {
                    addr,
                    at,
                    timeout: self.io_timeout,
                });
            }
            if let Err(source) = self.stream.set_read_timeout(Some(remaining)) {
                return Err(ArmError::Socket { addr, source });
            }
            let got = match self.stream.read(&mut input) {
                Ok(0) => return Err(ArmError::Closed { addr, at }),
                Ok(got) => got,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Err(ArmError::Timeout {
                        addr,
                        at,
                        timeout: self.io_timeout,
                    })
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(ArmError::Io {
                        addr,
                        at,
                        op: "read",
                        source,
                    })
                }
            };
            let received_ns = now_ns();
            let mut result: Option<Result<OwnedReply, ArmError>> = None;
            let mut stale = 0u64;
            self.splitter.feed(&input[..got], |frame| {
                if matches!(result, Some(Err(_))) {
                    return;
                }
                let bytes = match frame {
                    Ok(b) => b,
                    Err(detail) => {
                        result = Some(Err(ArmError::Desync { addr, at, detail }));
                        return;
                    }
                };
                let f = Frame::new_unchecked(bytes);
                if f.trans_id() != sent.trans_id || result.is_some() {
                    // A late reply to a request that timed out (or, after ours, one that
                    // answers nothing we sent).
                    stale += 1;
                    return;
                }
                result = Some(owned(addr, register, sent, bytes, written_ns, received_ns));
            });
            self.stale_replies += stale;
            if let Some(r) = result {
                return r;
            }
        }
    }

    /// [`XarmClient::call`], then the status byte checked as `expect` says.
    pub fn call_checked(
        &mut self,
        request: Request<'_>,
        expect: Expect,
    ) -> Result<OwnedReply, ArmError> {
        let reply = self.call(request)?;
        self.check(&reply, expect)?;
        Ok(reply)
    }

    /// Checks a reply's status byte as `expect` says.
    pub fn check(&self, reply: &OwnedReply, expect: Expect) -> Result<(), ArmError> {
        if expect.accepts(reply.status()) {
            Ok(())
        } else {
            Err(ArmError::Rejected {
                addr: self.addr,
                register: reply.register(),
                status: reply.status().0,
            })
        }
    }

    fn unexpected(&self, register: u8, what: &'static str) -> ArmError {
        ArmError::Unexpected {
            addr: self.addr,
            register,
            what,
        }
    }

    /// Register 1: the version text (e.g. `7,7,XI1303ROBOCAP,AC1303RIG,v2.3.0`); also keeps
    /// the firmware version it names ([`XarmClient::firmware`]).
    pub fn get_version(&mut self) -> Result<String, ArmError> {
        let reply = self.call_checked(Request::GetVersion, Expect::Query)?;
        let ReplyBody::Version(v) = reply.reply().body else {
            return Err(self.unexpected(reg::GET_VERSION, "not a version text"));
        };
        let text = String::from_utf8_lossy(v).into_owned();
        self.firmware = FirmwareVersion::parse(&text);
        Ok(text)
    }

    /// Register 11: enable (or disable) servo 1-7, or all with [`ALL_SERVOS`].
    pub fn motion_enable(&mut self, servo: u8, enable: bool) -> Result<(), ArmError> {
        self.call_checked(Request::MotionEnable { servo, enable }, Expect::Setup)
            .map(drop)
    }

    /// Register 19: a [`mode`] (4 = joint velocity); it takes effect at the next
    /// `set_state(0)`. Sends the detection byte (0) from firmware 1.10 on, as the SDK does.
    pub fn set_mode(&mut self, m: u8) -> Result<(), ArmError> {
        let detection = self
            .firmware
            .is_some_and(|f| f >= SET_MODE_DETECTION_FROM)
            .then_some(0);
        self.call_checked(Request::SetMode { mode: m, detection }, Expect::Setup)
            .map(drop)
    }

    /// Register 12: a [`state`] value. `set_state(0)` must leave the arm ready (motion
    /// check); any other state only must not be invalid.
    pub fn set_state(&mut self, s: u8) -> Result<(), ArmError> {
        let expect = if s == state::MOTION {
            Expect::Motion
        } else {
            Expect::Query
        };
        self.call_checked(Request::SetState(s), expect).map(drop)
    }

    /// Register 12 with 4: stop now (clears the arm's command buffer; it needs
    /// `set_state(0)` before it moves again).
    pub fn emergency_stop(&mut self) -> Result<(), ArmError> {
        self.set_state(state::STOP)
    }

    /// Register 13: 1 moving, 2 ready, 3 paused, 4 stopped; with the reply's status.
    pub fn get_state(&mut self) -> Result<(u8, Status), ArmError> {
        let reply = self.call_checked(Request::GetState, Expect::Query)?;
        match reply.reply().body {
            ReplyBody::State(s) => Ok((s, reply.status())),
            _ => Err(self.unexpected(reg::GET_STATE, "not a state")),
        }
    }

    /// Register 15: error and warning codes.
    pub fn get_err_warn(&mut self) -> Result<ErrWarn, ArmError> {
        let reply = self.call_checked(Request::GetErrWarn, Expect::Query)?;
        match reply.reply().body {
            ReplyBody::ErrWarn { error, warn } => Ok(ErrWarn { error, warn }),
            _ => Err(self.unexpected(reg::GET_ERROR, "not error and warning codes")),
        }
    }

    /// Register 16: clear the error code (the arm stays stopped; it then needs
    /// `motion_enable` and `set_state(0)`).
    pub fn clean_error(&mut self) -> Result<(), ArmError> {
        self.call_checked(Request::CleanError, Expect::Setup)
            .map(drop)
    }

    /// Register 42: joint angles, rad.
    pub fn get_joint_pos(&mut self) -> Result<[f32; JOINTS], ArmError> {
        let reply = self.call_checked(Request::GetJointPos, Expect::Query)?;
        match reply.reply().body {
            ReplyBody::JointPos(j) => Ok(j),
            _ => Err(self.unexpected(reg::GET_JOINT_POS, "not joint angles")),
        }
    }

    /// The register-81 request for a joint-7 velocity (all other joints 0), or why it is
    /// refused: a non-finite or too fast velocity, a duration that is not in
    /// `(0, MAX_VELOCITY_DURATION_S]`.
    pub fn joint7_velocity_request(
        rad_s: f32,
        duration_s: f32,
    ) -> Result<Request<'static>, &'static str> {
        if !rad_s.is_finite() || rad_s.abs() > MAX_JOINT_SPEED_RAD_S {
            return Err("joint 7 velocity must be finite and at most pi rad/s");
        }
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_VELOCITY_DURATION_S) {
            return Err("a velocity command needs a duration in (0, 1] s, so that the arm stops by itself if robocap stalls");
        }
        let mut speeds = [0.0; JOINTS];
        speeds[JOINTS - 1] = rad_s;
        Ok(Request::VcSetJointVelocity {
            speeds,
            sync: true,
            duration: Some(duration_s),
        })
    }

    /// Register 81 for joint 7, without checking the status byte (the arm thread passes it
    /// on); see [`XarmClient::joint7_velocity_request`] for what is refused.
    pub fn send_joint7_velocity(
        &mut self,
        rad_s: f32,
        duration_s: f32,
    ) -> Result<OwnedReply, ArmError> {
        let request =
            Self::joint7_velocity_request(rad_s, duration_s).map_err(|why| ArmError::Refused {
                addr: self.addr,
                register: reg::VC_SET_JOINTV,
                why,
            })?;
        self.call(request)
    }

    /// Register 81: joint 7 at `rad_s` for `duration_s` (always a duration; see
    /// [`XarmClient::joint7_velocity_request`]); fails unless the arm took it.
    pub fn set_joint7_velocity(&mut self, rad_s: f32, duration_s: f32) -> Result<(), ArmError> {
        let reply = self.send_joint7_velocity(rad_s, duration_s)?;
        self.check(&reply, Expect::Motion)
    }

    /// Gets the arm ready for joint velocities, the way robocap starts a pour:
    ///
    /// 1. `get_version`: firmware at least 1.8.0 (durations), else [`ArmError::Firmware`];
    /// 2. `get_err_warn`: an error code set is *not* cleared here ([`ArmError::ArmInError`]);
    /// 3. `motion_enable(8, true)`, `set_mode(4)`, `set_state(0)`;
    /// 4. `get_state` must say 2 (ready) or 1 (moving) with no not-ready bit, else
    ///    [`ArmError::NotReady`].
    pub fn prepare_for_velocity(&mut self) -> Result<FirmwareVersion, ArmError> {
        let text = self.get_version()?;
        let addr = self.addr;
        let Some(firmware) = self.firmware else {
            return Err(ArmError::Firmware {
                addr,
                text,
                why: "no vX.Y.Z in it",
            });
        };
        if firmware < MIN_FIRMWARE {
            return Err(ArmError::Firmware {
                addr,
                text,
                why: "before 1.8.0 velocity commands carry no duration, so a stalled robocap \
                      could leave the arm moving",
            });
        }
        let ew = self.get_err_warn()?;
        if ew.error != 0 {
            return Err(ArmError::ArmInError {
                addr,
                error: ew.error,
                warn: ew.warn,
            });
        }
        if ew.warn != 0 {
            tracing::warn!(%addr, warn = ew.warn, "xArm reports a warning code; continuing");
        }
        self.motion_enable(ALL_SERVOS, true)?;
        self.set_mode(mode::JOINT_VELOCITY)?;
        self.set_state(state::MOTION)?;
        let (s, status) = self.get_state()?;
        if !matches!(s, state::SLEEPING | state::MOVING) || status.not_ready() {
            return Err(ArmError::NotReady {
                addr,
                state: s,
                status: status.0,
            });
        }
        Ok(firmware)
    }

    // -- tool bus and gripper ------------------------------------------------------------

    /// Register 128: a tool-board register, e.g. [`tool_reg::MODBUS_BAUDRATE`].
    pub fn tool_read16(&mut self, addr: u16) -> Result<i32, ArmError> {
        let reply = self.call_checked(
            Request::ToolRead16 {
                host_id: ROBOT_RS485_HOST_ID,
                addr,
            },
            Expect::Query,
        )?;
        match reply.reply().body {
            ReplyBody::ToolRead16(v) => Ok(v),
            _ => Err(self.unexpected(reg::TGPIO_R16B, "not a tool register value")),
        }
    }

    /// Checks, as the SDK does before gripper calls, that tool register `0x0A0B` says baud
    /// index 11 (2 Mbaud); robocap does not reconfigure the tool board.
    pub fn gripper_check_baud(&mut self) -> Result<(), ArmError> {
        let found = self.tool_read16(tool_reg::MODBUS_BAUDRATE)?;
        if found == GRIPPER_BAUD_INDEX {
            Ok(())
        } else {
            Err(ArmError::ToolBaud {
                addr: self.addr,
                found,
            })
        }
    }

    /// Writes gripper registers from `gripper_register` on (Modbus 0x10 through register
    /// 124), without judging the answer; see [`XarmClient::check_gripper_write`].
    pub fn send_gripper_write(
        &mut self,
        gripper_register: u16,
        values: &[u16],
    ) -> Result<OwnedReply, ArmError> {
        let mut data = [0u8; 8];
        if values.is_empty() || values.len() > data.len() / 2 {
            return Err(ArmError::Refused {
                addr: self.addr,
                register: reg::RS485_RTU,
                why: "robocap writes 1 to 4 gripper registers at a time",
            });
        }
        for (chunk, v) in data.chunks_exact_mut(2).zip(values) {
            chunk.copy_from_slice(&v.to_be_bytes());
        }
        let rtu = RtuRequest::WriteMultiple {
            slave: GRIPPER_ID,
            addr: gripper_register,
            values: &data[..2 * values.len()],
        };
        self.send_rtu(rtu)
    }

    fn send_rtu(&mut self, rtu: RtuRequest<'_>) -> Result<OwnedReply, ArmError> {
        let mut pdu = [0u8; 32];
        let n = rtu.emit(&mut pdu).map_err(|_| ArmError::Refused {
            addr: self.addr,
            register: reg::RS485_RTU,
            why: "the Modbus request does not encode",
        })?;
        self.call(Request::Rs485Rtu {
            host_id: ROBOT_RS485_HOST_ID,
            pdu: &pdu[..n],
        })
    }

    /// Judges the answer to a gripper write: status 0x08 (nothing answered on the bus), a
    /// Modbus exception, or a response that does not echo the write are errors.
    pub fn check_gripper_write(
        &self,
        reply: &OwnedReply,
        gripper_register: u16,
        count: u16,
    ) -> Result<(), ArmError> {
        self.check(reply, Expect::Query)?;
        match self.rtu_response(reply)? {
            RtuResponse::WriteMultiple { addr, count: c, .. }
                if addr == gripper_register && c == count =>
            {
                Ok(())
            }
            RtuResponse::Exception { code, .. } => Err(ArmError::Modbus {
                addr: self.addr,
                gripper_register,
                exception: Some(code),
            }),
            _ => Err(ArmError::Modbus {
                addr: self.addr,
                gripper_register,
                exception: None,
            }),
        }
    }

    fn rtu_response<'r>(&self, reply: &'r OwnedReply) -> Result<RtuResponse<'r>, ArmError> {
        let ReplyBody::Rs485Rtu { pdu, .. } = reply.reply().body else {
            return Err(self.unexpected(reg::RS485_RTU, "not an RTU response"));
        };
        RtuResponse::parse(pdu)
            .map_err(|_| self.unexpected(reg::RS485_RTU, "malformed Modbus RTU response"))
    }

    /// Writes gripper registers and checks the answer.
    pub fn gripper_write(&mut self, gripper_register: u16, values: &[u16]) -> Result<(), ArmError> {
        let reply = self.send_gripper_write(gripper_register, values)?;
        self.check_gripper_write(&reply, gripper_register, values.len() as u16)
    }

    /// Reads `K` gripper registers from `gripper_register` on (Modbus 0x03).
    pub fn gripper_read<const K: usize>(
        &mut self,
        gripper_register: u16,
    ) -> Result<[u16; K], ArmError> {
        let reply = self.send_rtu(RtuRequest::ReadHolding {
            slave: GRIPPER_ID,
            addr: gripper_register,
            count: K as u16,
        })?;
        self.check(&reply, Expect::Query)?;
        match self.rtu_response(&reply)? {
            RtuResponse::ReadHolding { values, .. } if values.len() == 2 * K => {
                Ok(core::array::from_fn(|i| {
                    u16::from_be_bytes([values[2 * i], values[2 * i + 1]])
                }))
            }
            RtuResponse::Exception { code, .. } => Err(ArmError::Modbus {
                addr: self.addr,
                gripper_register,
                exception: Some(code),
            }),
            _ => Err(ArmError::Modbus {
                addr: self.addr,
                gripper_register,
                exception: None,
            }),
        }
    }

    /// Enables (or disables) the gripper (register `0x0100`).
    pub fn gripper_enable(&mut self, on: bool) -> Result<(), ArmError> {
        self.gripper_write(gripper_reg::CON_EN, &[u16::from(on)])
    }

    /// Puts the gripper in position mode (register `0x0101` = 0).
    pub fn gripper_position_mode(&mut self) -> Result<(), ArmError> {
        self.gripper_write(gripper_reg::CON_MODE, &[0])
    }

    /// The baud check, enable and position mode: what the gripper needs before targets.
    pub fn prepare_gripper(&mut self) -> Result<(), ArmError> {
        self.gripper_check_baud()?;
        self.gripper_enable(true)?;
        self.gripper_position_mode()
    }

    /// The target-position registers (`0x0700`, two, big-endian `i32` pulses) for an opening
    /// in mm, or why it is refused.
    pub fn gripper_target_registers(opening_mm: f32) -> Result<[u16; 2], &'static str> {
        if !(opening_mm.is_finite() && (0.0..=GRIPPER_MAX_OPENING_MM).contains(&opening_mm)) {
            return Err("gripper opening must lie in 0..=85 mm");
        }
        let pulses = (opening_mm * GRIPPER_PULSES_PER_MM).round() as i32 as u32;
        Ok([(pulses >> 16) as u16, pulses as u16])
    }

    /// Sends a gripper target opening in mm, without judging the answer (the arm thread
    /// passes the status on); see [`XarmClient::check_gripper_write`].
    pub fn send_gripper_opening_mm(&mut self, opening_mm: f32) -> Result<OwnedReply, ArmError> {
        let regs = Self::gripper_target_registers(opening_mm).map_err(|why| ArmError::Refused {
            addr: self.addr,
            register: reg::RS485_RTU,
            why,
        })?;
        self.send_gripper_write(gripper_reg::TARGET_POS, &regs)
    }

    /// Moves the gripper to an opening in mm (after [`XarmClient::prepare_gripper`]).
    pub fn gripper_set_opening_mm(&mut self, opening_mm: f32) -> Result<(), ArmError> {
        let reply = self.send_gripper_opening_mm(opening_mm)?;
        self.check_gripper_write(&reply, gripper_reg::TARGET_POS, 2)
    }

    /// The gripper's opening now, mm (register `0x0702`).
    pub fn gripper_opening_mm(&mut self) -> Result<f32, ArmError> {
        let regs: [u16; 2] = self.gripper_read(gripper_reg::CURR_POS)?;
        let mut b = [0u8; 4];
        b[..2].copy_from_slice(&regs[0].to_be_bytes());
        b[2..].copy_from_slice(&regs[1].to_be_bytes());
        let pulses = registers_i32(&b).unwrap_or(0);
        Ok(pulses as f32 / GRIPPER_PULSES_PER_MM)
    }
}

/// Checks a reply frame with the request's transaction id and copies it out.
fn owned(
    addr: SocketAddr,
    register: u8,
    sent: Header,
    bytes: &[u8],
    written_ns: u64,
    received_ns: u64,
) -> Result<OwnedReply, ArmError> {
    let frame = Frame::new_unchecked(bytes);
    let got = frame.header();
    if got.protocol != sent.protocol || frame.register() != register {
        return Err(ArmError::WrongEcho {
            addr,
            register,
            sent,
            got,
            got_register: frame.register(),
        });
    }
    if bytes.len() > MAX_REPLY_LEN {
        return Err(ArmError::BadFrame {
            addr,
            register,
            error: CmdError::BufferTooSmall {
                need: bytes.len(),
                have: MAX_REPLY_LEN,
            },
        });
    }
    Reply::parse(&frame).map_err(|error| ArmError::BadFrame {
        addr,
        register,
        error,
    })?;
    let mut out = OwnedReply {
        bytes: [0; MAX_REPLY_LEN],
        len: bytes.len(),
        written_ns,
        received_ns,
    };
    out.bytes[..bytes.len()].copy_from_slice(bytes);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firmware_versions_parse_like_the_sdk() {
        let v = |s| FirmwareVersion::parse(s);
        assert_eq!(
            v("7,7,XI1303ROBOCAP,AC1303RIG,v2.3.0"),
            Some(FirmwareVersion {
                major: 2,
                minor: 3,
                patch: 0
            })
        );
        assert_eq!(
            v("xArm7 v1.10.12-beta"),
            Some(FirmwareVersion {
                major: 1,
                minor: 10,
                patch: 12
            })
        );
        assert_eq!(v("no version"), None);
        assert_eq!(v("v1.2"), None);
        assert!(v("v1.7.9").unwrap() < MIN_FIRMWARE);
        assert!(v("V1.8.0").unwrap() >= MIN_FIRMWARE);
    }

    #[test]
    fn velocity_requests_always_carry_a_duration() {
        let ok = XarmClient::joint7_velocity_request(0.3, 0.1).unwrap();
        assert_eq!(
            ok,
            Request::VcSetJointVelocity {
                speeds: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3],
                sync: true,
                duration: Some(0.1)
            }
        );
        for (v, d) in [
            (0.3, 0.0),
            (0.3, -1.0),
            (0.3, f32::NAN),
            (0.3, 5.0),
            (f32::INFINITY, 0.1),
            (4.0, 0.1),
        ] {
            assert!(
                XarmClient::joint7_velocity_request(v, d).is_err(),
                "{v} {d}"
            );
        }
    }

    #[test]
    fn gripper_targets_are_pulses() {
        assert_eq!(XarmClient::gripper_target_registers(85.0), Ok([0, 850]));
        assert_eq!(XarmClient::gripper_target_registers(30.04), Ok([0, 300]));
        assert!(XarmClient::gripper_target_registers(86.0).is_err());
        assert!(XarmClient::gripper_target_registers(-1.0).is_err());
    }

    #[test]
    fn status_bits_say_what_they_mean() {
        assert_eq!(StatusBits(0).to_string(), "0x00");
        assert_eq!(
            StatusBits(0x50).to_string(),
            "0x50 (arm not ready to move, error pending)"
        );
    }
}
