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
//! * **Gripper.** Its requests go over this same connection; they live in
//!   [`super::gripper`].
//!
//! The client allocates nothing per call (fixed buffers); only errors (an `io::Error`, a
//! version string) may.

use std::fmt;
use std::io::{self, Read as _, Write as _};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use robocap_rt::now_ns;

use crate::proto::xarm::cmd::{mode, reg, state, ReplyBody, Request, Status};
use crate::proto::xarm::cmd::{ALL_SERVOS, JOINTS};
use crate::proto::xarm::frame::{Frame, Header, StreamSplitter, PROTOCOL_PRIVATE};

use super::error::{ArmError, Site};
use super::firmware::{FirmwareVersion, MIN_FIRMWARE};
use super::reply::{owned, Expect, OwnedReply};

/// Fastest joint velocity the client sends, rad/s (the xArm's joint limit is 180 deg/s).
pub const MAX_JOINT_SPEED_RAD_S: f32 = std::f32::consts::PI;
/// Longest duration a velocity command may carry, s: longer would defeat the point of the
/// duration (a stalled robocap must not leave the arm moving for long).
pub const MAX_VELOCITY_DURATION_S: f32 = 1.0;
/// Firmware from which `set_mode` carries the detection byte (the SDK sends it as 0).
const SET_MODE_DETECTION_FROM: FirmwareVersion = FirmwareVersion {
    major: 1,
    minor: 10,
    patch: 0,
};

/// Largest request frame the client writes.
const MAX_REQUEST_LEN: usize = 128;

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

    /// A reply that parsed but does not answer what `register` answers.
    pub(super) fn unexpected(&self, register: u8, what: &'static str) -> ArmError {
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
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
