//! Typed requests and replies of the registers robocap uses, both directions.
//!
//! The simulated arm parses [`Request`]s and emits [`Reply`]s; the real client emits requests
//! and parses replies. Parameter layouts are those of the official Python SDK
//! (`xarm/core/wrapper/uxbus_cmd.py`, register numbers in `xarm/core/config/x_config.py`
//! `XCONF.UxbusReg`), checked against UFACTORY's protocol manual examples
//! (`xArm-Developer/ufactory_docs`, `private_tcp_protocol/p07`-`p16`).
//!
//! | register | request parameters | reply parameters |
//! |---|---|---|
//! | 1 get_version | none | 40 bytes: NUL-padded ASCII, e.g. `7,3,XI1303,AC1303,v2.5.0` |
//! | 11 motion_enable | `u8` servo (1-7, 8 = all), `u8` enable (0/1) | none |
//! | 12 set_state | `u8` state (0 motion, 3 pause, 4 stop) | none |
//! | 13 get_state | none | `u8` state (1 moving, 2 sleeping, 3 paused, 4 stopped, 5 reset) |
//! | 14 get_cmdnum | none | `u16` BE commands in the buffer |
//! | 15 get_err_warn | none | `u8` error code, `u8` warning code |
//! | 16 clean_error, 17 clean_warn | none | none |
//! | 19 set_mode | `u8` mode (4 = joint velocity), optional `u8` detection (SDK >= fw 1.10 sends 0) | none |
//! | 42 get_joint_pos | none | 7 x `fp32` LE, radians |
//! | 81 vc_set_joint_velocity | 7 x `fp32` LE rad/s, `u8` sync, optional `fp32` duration s | none |
//! | 124 RS485 RTU tunnel | `u8` host id (9 = tool), Modbus RTU PDU without CRC | `u8` host id, RTU response without CRC |
//! | 127 tool register write | `u8` host id, `u16` BE address, `fp32` LE value | none |
//! | 128 tool register read | `u8` host id, `u16` BE address | `i32` BE value |
//!
//! Notes from the SDK: `vc_set_joint_velocity` converts degrees to radians unless
//! `is_radian=True`, and sends the duration only for firmware >= 1.8.0 (a duration lets a
//! stalled client's last command expire); `tgpio_addr_w16` really sends its value as `fp32`
//! (the manual's example writes baud index 11 as `00 00 30 41`); before any gripper call the SDK
//! reads tool register `0x0A0B` through register 128 and expects 11 (2 Mbaud, see
//! [`super::modbus::GRIPPER_BAUD_INDEX`]).

use super::frame::{Frame, FrameError, Header, HEADER_LEN};

/// Register numbers (`XCONF.UxbusReg`).
pub mod reg {
    /// Firmware version string.
    pub const GET_VERSION: u8 = 1;
    /// Enable or disable servos.
    pub const MOTION_EN: u8 = 11;
    /// Set the motion state.
    pub const SET_STATE: u8 = 12;
    /// Get the motion state.
    pub const GET_STATE: u8 = 13;
    /// Get the number of buffered commands.
    pub const GET_CMDNUM: u8 = 14;
    /// Get error and warning codes.
    pub const GET_ERROR: u8 = 15;
    /// Clear the error.
    pub const CLEAN_ERR: u8 = 16;
    /// Clear the warning.
    pub const CLEAN_WAR: u8 = 17;
    /// Set the motion mode.
    pub const SET_MODE: u8 = 19;
    /// Get joint angles.
    pub const GET_JOINT_POS: u8 = 42;
    /// Joint velocity command.
    pub const VC_SET_JOINTV: u8 = 81;
    /// Modbus RTU tunnel to the tool RS485 bus (the gripper).
    pub const RS485_RTU: u8 = 124;
    /// Write a tool-board register (`TGPIO_W16B`).
    pub const TGPIO_W16B: u8 = 127;
    /// Read a tool-board register (`TGPIO_R16B`).
    pub const TGPIO_R16B: u8 = 128;
}

/// `set_state` values.
pub mod state {
    /// Enter the motion state (ready to move).
    pub const MOTION: u8 = 0;
    /// `get_state`: moving.
    pub const MOVING: u8 = 1;
    /// `get_state`: sleeping (ready, no motion).
    pub const SLEEPING: u8 = 2;
    /// Pause (keeps buffered commands).
    pub const PAUSE: u8 = 3;
    /// Stop (clears buffered commands).
    pub const STOP: u8 = 4;
}

/// `set_mode` values.
pub mod mode {
    /// Position control.
    pub const POSITION: u8 = 0;
    /// Servo (streamed joint targets).
    pub const SERVO: u8 = 1;
    /// Joint teaching (manual).
    pub const JOINT_TEACHING: u8 = 2;
    /// Joint velocity control (register 81).
    pub const JOINT_VELOCITY: u8 = 4;
    /// Cartesian velocity control.
    pub const CARTESIAN_VELOCITY: u8 = 5;
}

/// Servo id meaning "all joints" in `motion_enable`.
pub const ALL_SERVOS: u8 = 8;
/// Joints of an xArm 7.
pub const JOINTS: usize = 7;
/// Bytes of the version string parameter.
pub const VERSION_LEN: usize = 40;

/// The status byte of a reply (`check_private_protocol` in the SDK; manual "Status Bit").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Status(pub u8);

impl Status {
    /// Bit 3: the command was invalid or failed (SDK `INVALID`).
    pub const INVALID: u8 = 0x08;
    /// Bit 4: the arm cannot move (SDK `state_is_ready = False`: motion calls say not ready).
    pub const NOT_READY: u8 = 0x10;
    /// Bit 5: a warning is pending.
    pub const WARNING: u8 = 0x20;
    /// Bit 6: an error is pending.
    pub const ERROR: u8 = 0x40;
    /// All clear.
    pub const OK: Status = Status(0);

    /// Bit 3 set.
    pub fn invalid(self) -> bool {
        self.0 & Self::INVALID != 0
    }
    /// Bit 4 set.
    pub fn not_ready(self) -> bool {
        self.0 & Self::NOT_READY != 0
    }
    /// Bit 5 set.
    pub fn warning(self) -> bool {
        self.0 & Self::WARNING != 0
    }
    /// Bit 6 set.
    pub fn error(self) -> bool {
        self.0 & Self::ERROR != 0
    }
}

/// What is wrong with a request or a reply, or why one cannot be emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmdError {
    /// The frame itself is malformed.
    Frame(FrameError),
    /// A register this module does not know (the raw [`Frame`] is still readable).
    UnknownRegister(u8),
    /// The parameters have a length the register does not allow.
    ParamLen {
        /// Register.
        register: u8,
        /// Parameter bytes found.
        found: usize,
    },
    /// A parameter is outside its domain (e.g. enable not 0/1, servo not 1..=8).
    BadParam {
        /// Register.
        register: u8,
        /// Offset of the parameter in the parameters.
        offset: usize,
    },
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// A variable part is too long for the frame or the register (e.g. version over 39 bytes).
    TooLong {
        /// Register.
        register: u8,
    },
}

impl From<FrameError> for CmdError {
    fn from(e: FrameError) -> Self {
        CmdError::Frame(e)
    }
}

impl core::fmt::Display for CmdError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CmdError::Frame(e) => e.fmt(f),
            CmdError::UnknownRegister(r) => write!(f, "unknown xArm register {r}"),
            CmdError::ParamLen { register, found } => {
                write!(
                    f,
                    "register {register}: {found} parameter bytes is not a valid length"
                )
            }
            CmdError::BadParam { register, offset } => {
                write!(
                    f,
                    "register {register}: parameter at byte {offset} is out of range"
                )
            }
            CmdError::BufferTooSmall { need, have } => {
                write!(f, "buffer of {have} bytes, {need} needed")
            }
            CmdError::TooLong { register } => write!(f, "register {register}: payload too long"),
        }
    }
}

impl std::error::Error for CmdError {}

fn f32_le(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn joints_le(b: &[u8]) -> [f32; JOINTS] {
    core::array::from_fn(|i| f32_le(b, 4 * i))
}

fn put_joints(out: &mut [u8], v: &[f32; JOINTS]) {
    for (chunk, x) in out.chunks_exact_mut(4).zip(v) {
        chunk.copy_from_slice(&x.to_le_bytes());
    }
}

/// A request on port 502.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request<'a> {
    /// Register 1.
    GetVersion,
    /// Register 11.
    MotionEnable {
        /// Servo 1-7, or [`ALL_SERVOS`].
        servo: u8,
        /// Enable (1) or disable (0).
        enable: bool,
    },
    /// Register 12, a [`state`] value.
    SetState(u8),
    /// Register 13.
    GetState,
    /// Register 14.
    GetCmdNum,
    /// Register 15.
    GetErrWarn,
    /// Register 16.
    CleanError,
    /// Register 17.
    CleanWarn,
    /// Register 19.
    SetMode {
        /// A [`mode`] value.
        mode: u8,
        /// Payload detection byte, sent by the SDK for firmware >= 1.10 (as 0).
        detection: Option<u8>,
    },
    /// Register 42.
    GetJointPos,
    /// Register 81.
    VcSetJointVelocity {
        /// Joint velocities, rad/s.
        speeds: [f32; JOINTS],
        /// Whether all joints accelerate and decelerate together.
        sync: bool,
        /// Seconds the command stays in force (firmware >= 1.8.0); `None`: until replaced.
        duration: Option<f32>,
    },
    /// Register 124: a Modbus RTU PDU for a device on the tool RS485 bus.
    Rs485Rtu {
        /// Host id: 9 for the robot's tool bus.
        host_id: u8,
        /// The RTU frame without CRC (slave id, function, data); see [`super::modbus`].
        pdu: &'a [u8],
    },
    /// Register 127.
    ToolWrite16 {
        /// Host id (9).
        host_id: u8,
        /// Tool-board register.
        addr: u16,
        /// Value, sent as `fp32` by the SDK.
        value: f32,
    },
    /// Register 128.
    ToolRead16 {
        /// Host id (9).
        host_id: u8,
        /// Tool-board register (`0x0A0B`: RS485 baud index).
        addr: u16,
    },
}

impl<'a> Request<'a> {
    /// The register.
    pub fn register(&self) -> u8 {
        match self {
            Request::GetVersion => reg::GET_VERSION,
            Request::MotionEnable { .. } => reg::MOTION_EN,
            Request::SetState(_) => reg::SET_STATE,
            Request::GetState => reg::GET_STATE,
            Request::GetCmdNum => reg::GET_CMDNUM,
            Request::GetErrWarn => reg::GET_ERROR,
            Request::CleanError => reg::CLEAN_ERR,
            Request::CleanWarn => reg::CLEAN_WAR,
            Request::SetMode { .. } => reg::SET_MODE,
            Request::GetJointPos => reg::GET_JOINT_POS,
            Request::VcSetJointVelocity { .. } => reg::VC_SET_JOINTV,
            Request::Rs485Rtu { .. } => reg::RS485_RTU,
            Request::ToolWrite16 { .. } => reg::TGPIO_W16B,
            Request::ToolRead16 { .. } => reg::TGPIO_R16B,
        }
    }

    /// Parameter bytes.
    pub fn params_len(&self) -> usize {
        match self {
            Request::GetVersion
            | Request::GetState
            | Request::GetCmdNum
            | Request::GetErrWarn
            | Request::CleanError
            | Request::CleanWarn
            | Request::GetJointPos => 0,
            Request::MotionEnable { .. } => 2,
            Request::SetState(_) => 1,
            Request::SetMode { detection, .. } => 1 + usize::from(detection.is_some()),
            Request::VcSetJointVelocity { duration, .. } => {
                4 * JOINTS + 1 + if duration.is_some() { 4 } else { 0 }
            }
            Request::Rs485Rtu { pdu, .. } => 1 + pdu.len(),
            Request::ToolWrite16 { .. } => 7,
            Request::ToolRead16 { .. } => 3,
        }
    }

    /// Bytes of the whole frame [`Request::emit`] writes.
    pub fn buffer_len(&self) -> usize {
        HEADER_LEN + 1 + self.params_len()
    }

    /// Parse a request frame.
    pub fn parse(frame: &Frame<&'a [u8]>) -> Result<Request<'a>, CmdError> {
        frame.check_len()?;
        let register = frame.register();
        let p = frame.request_params_ref();
        let len_is = |ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(CmdError::ParamLen {
                    register,
                    found: p.len(),
                })
            }
        };
        let bad = |offset| CmdError::BadParam { register, offset };
        let bool_at = |at: usize| match p[at] {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(bad(at)),
        };
        Ok(match register {
            reg::GET_VERSION
            | reg::GET_STATE
            | reg::GET_CMDNUM
            | reg::GET_ERROR
            | reg::CLEAN_ERR
            | reg::CLEAN_WAR
            | reg::GET_JOINT_POS => {
                len_is(p.is_empty())?;
                match register {
                    reg::GET_VERSION => Request::GetVersion,
                    reg::GET_STATE => Request::GetState,
                    reg::GET_CMDNUM => Request::GetCmdNum,
                    reg::GET_ERROR => Request::GetErrWarn,
                    reg::CLEAN_ERR => Request::CleanError,
                    reg::CLEAN_WAR => Request::CleanWarn,
                    _ => Request::GetJointPos,
                }
            }
            reg::MOTION_EN => {
                len_is(p.len() == 2)?;
                if !(1..=ALL_SERVOS).contains(&p[0]) {
                    return Err(bad(0));
                }
                Request::MotionEnable {
                    servo: p[0],
                    enable: bool_at(1)?,
                }
            }
            reg::SET_STATE => {
                len_is(p.len() == 1)?;
                Request::SetState(p[0])
            }
            reg::SET_MODE => {
                len_is(p.len() == 1 || p.len() == 2)?;
                Request::SetMode {
                    mode: p[0],
                    detection: p.get(1).copied(),
                }
            }
            reg::VC_SET_JOINTV => {
                len_is(p.len() == 4 * JOINTS + 1 || p.len() == 4 * JOINTS + 5)?;
                Request::VcSetJointVelocity {
                    speeds: joints_le(p),
                    sync: bool_at(4 * JOINTS)?,
                    duration: (p.len() == 4 * JOINTS + 5).then(|| f32_le(p, 4 * JOINTS + 1)),
                }
            }
            reg::RS485_RTU => {
                len_is(p.len() >= 3)?;
                Request::Rs485Rtu {
                    host_id: p[0],
                    pdu: &p[1..],
                }
            }
            reg::TGPIO_W16B => {
                len_is(p.len() == 7)?;
                Request::ToolWrite16 {
                    host_id: p[0],
                    addr: u16::from_be_bytes([p[1], p[2]]),
                    value: f32_le(p, 3),
                }
            }
            reg::TGPIO_R16B => {
                len_is(p.len() == 3)?;
                Request::ToolRead16 {
                    host_id: p[0],
                    addr: u16::from_be_bytes([p[1], p[2]]),
                }
            }
            r => return Err(CmdError::UnknownRegister(r)),
        })
    }

    /// Write the whole frame into the start of `buf`; returns its length.
    pub fn emit(&self, header: Header, buf: &mut [u8]) -> Result<usize, CmdError> {
        if let Request::Rs485Rtu { pdu, .. } = self {
            if pdu.len() < 2 {
                return Err(CmdError::ParamLen {
                    register: reg::RS485_RTU,
                    found: 1 + pdu.len(),
                });
            }
        }
        let need = self.buffer_len();
        let length = u16::try_from(1 + self.params_len()).map_err(|_| CmdError::TooLong {
            register: self.register(),
        })?;
        if buf.len() < need {
            return Err(CmdError::BufferTooSmall {
                need,
                have: buf.len(),
            });
        }
        let mut f = Frame::new_unchecked(&mut buf[..need]);
        f.set_header(header);
        f.set_length(length);
        f.set_register(self.register());
        let p = f.request_params_mut();
        match *self {
            Request::GetVersion
            | Request::GetState
            | Request::GetCmdNum
            | Request::GetErrWarn
            | Request::CleanError
            | Request::CleanWarn
            | Request::GetJointPos => {}
            Request::MotionEnable { servo, enable } => {
                p[0] = servo;
                p[1] = u8::from(enable);
            }
            Request::SetState(s) => p[0] = s,
            Request::SetMode { mode, detection } => {
                p[0] = mode;
                if let Some(d) = detection {
                    p[1] = d;
                }
            }
            Request::VcSetJointVelocity {
                speeds,
                sync,
                duration,
            } => {
                put_joints(&mut p[..4 * JOINTS], &speeds);
                p[4 * JOINTS] = u8::from(sync);
                if let Some(d) = duration {
                    p[4 * JOINTS + 1..].copy_from_slice(&d.to_le_bytes());
                }
            }
            Request::Rs485Rtu { host_id, pdu } => {
                p[0] = host_id;
                p[1..].copy_from_slice(pdu);
            }
            Request::ToolWrite16 {
                host_id,
                addr,
                value,
            } => {
                p[0] = host_id;
                p[1..3].copy_from_slice(&addr.to_be_bytes());
                p[3..7].copy_from_slice(&value.to_le_bytes());
            }
            Request::ToolRead16 { host_id, addr } => {
                p[0] = host_id;
                p[1..3].copy_from_slice(&addr.to_be_bytes());
            }
        }
        Ok(need)
    }
}

/// The parameters of a reply, by register.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplyBody<'a> {
    /// Register 1: the version text (up to the first NUL; at most 39 bytes to emit).
    Version(&'a [u8]),
    /// A register that replies with no parameters (11, 12, 16, 17, 19, 81, 127).
    Ack {
        /// Which register.
        register: u8,
    },
    /// Register 13: a [`state`] value.
    State(u8),
    /// Register 14.
    CmdNum(u16),
    /// Register 15.
    ErrWarn {
        /// Controller error code (0 = none).
        error: u8,
        /// Controller warning code (0 = none).
        warn: u8,
    },
    /// Register 42: joint angles, radians.
    JointPos([f32; JOINTS]),
    /// Register 124: the RTU device's response.
    Rs485Rtu {
        /// Host id echoed (9).
        host_id: u8,
        /// The RTU response without CRC (slave id, function, data); see [`super::modbus`].
        pdu: &'a [u8],
    },
    /// Register 128: the register's value (the SDK reads the 4 bytes as big-endian `i32`).
    ToolRead16(i32),
}

/// Registers whose reply has no parameters.
const ACK_REGISTERS: [u8; 7] = [
    reg::MOTION_EN,
    reg::SET_STATE,
    reg::CLEAN_ERR,
    reg::CLEAN_WAR,
    reg::SET_MODE,
    reg::VC_SET_JOINTV,
    reg::TGPIO_W16B,
];

/// A reply on port 502.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reply<'a> {
    /// The status byte.
    pub status: Status,
    /// The parameters.
    pub body: ReplyBody<'a>,
}

impl<'a> ReplyBody<'a> {
    /// The register.
    pub fn register(&self) -> u8 {
        match self {
            ReplyBody::Version(_) => reg::GET_VERSION,
            ReplyBody::Ack { register } => *register,
            ReplyBody::State(_) => reg::GET_STATE,
            ReplyBody::CmdNum(_) => reg::GET_CMDNUM,
            ReplyBody::ErrWarn { .. } => reg::GET_ERROR,
            ReplyBody::JointPos(_) => reg::GET_JOINT_POS,
            ReplyBody::Rs485Rtu { .. } => reg::RS485_RTU,
            ReplyBody::ToolRead16(_) => reg::TGPIO_R16B,
        }
    }

    /// Parameter bytes.
    pub fn params_len(&self) -> usize {
        match self {
            ReplyBody::Version(_) => VERSION_LEN,
            ReplyBody::Ack { .. } => 0,
            ReplyBody::State(_) => 1,
            ReplyBody::CmdNum(_) | ReplyBody::ErrWarn { .. } => 2,
            ReplyBody::JointPos(_) => 4 * JOINTS,
            ReplyBody::Rs485Rtu { pdu, .. } => 1 + pdu.len(),
            ReplyBody::ToolRead16(_) => 4,
        }
    }
}

impl<'a> Reply<'a> {
    /// A reply with status 0.
    pub const fn ok(body: ReplyBody<'a>) -> Reply<'a> {
        Reply {
            status: Status::OK,
            body,
        }
    }

    /// The register.
    pub fn register(&self) -> u8 {
        self.body.register()
    }

    /// Bytes of the whole frame [`Reply::emit`] writes.
    pub fn buffer_len(&self) -> usize {
        HEADER_LEN + 2 + self.body.params_len()
    }

    /// Parse a reply frame. Parameter lengths are checked exactly, except the version text
    /// (any length up to 255, read up to its first NUL).
    pub fn parse(frame: &Frame<&'a [u8]>) -> Result<Reply<'a>, CmdError> {
        frame.check_reply_len()?;
        let register = frame.register();
        let status = Status(frame.status());
        let p = frame.reply_params_ref();
        let len_is = |n: usize| {
            if p.len() == n {
                Ok(())
            } else {
                Err(CmdError::ParamLen {
                    register,
                    found: p.len(),
                })
            }
        };
        let body = match register {
            reg::GET_VERSION => {
                if p.len() > 255 {
                    return Err(CmdError::ParamLen {
                        register,
                        found: p.len(),
                    });
                }
                let end = p.iter().position(|&b| b == 0).unwrap_or(p.len());
                ReplyBody::Version(&p[..end])
            }
            r if ACK_REGISTERS.contains(&r) => {
                len_is(0)?;
                ReplyBody::Ack { register: r }
            }
            reg::GET_STATE => {
                len_is(1)?;
                ReplyBody::State(p[0])
            }
            reg::GET_CMDNUM => {
                len_is(2)?;
                ReplyBody::CmdNum(u16::from_be_bytes([p[0], p[1]]))
            }
            reg::GET_ERROR => {
                len_is(2)?;
                ReplyBody::ErrWarn {
                    error: p[0],
                    warn: p[1],
                }
            }
            reg::GET_JOINT_POS => {
                len_is(4 * JOINTS)?;
                ReplyBody::JointPos(joints_le(p))
            }
            reg::RS485_RTU => {
                if p.len() < 3 {
                    return Err(CmdError::ParamLen {
                        register,
                        found: p.len(),
                    });
                }
                ReplyBody::Rs485Rtu {
                    host_id: p[0],
                    pdu: &p[1..],
                }
            }
            reg::TGPIO_R16B => {
                len_is(4)?;
                ReplyBody::ToolRead16(i32::from_be_bytes([p[0], p[1], p[2], p[3]]))
            }
            r => return Err(CmdError::UnknownRegister(r)),
        };
        Ok(Reply { status, body })
    }

    /// Write the whole frame into the start of `buf`; returns its length. `header` should be
    /// the request's (the SDK checks both ids).
    pub fn emit(&self, header: Header, buf: &mut [u8]) -> Result<usize, CmdError> {
        let register = self.register();
        if let ReplyBody::Version(v) = self.body {
            // NUL-terminated within 40 bytes: the SDK cuts at the first NUL and would drop the
            // last character of a string with none.
            if v.len() >= VERSION_LEN || v.contains(&0) {
                return Err(CmdError::TooLong { register });
            }
        }
        if !ACK_REGISTERS.contains(&register) && matches!(self.body, ReplyBody::Ack { .. }) {
            return Err(CmdError::UnknownRegister(register));
        }
        if let ReplyBody::Rs485Rtu { pdu, .. } = self.body {
            if pdu.len() < 2 {
                return Err(CmdError::ParamLen {
                    register,
                    found: 1 + pdu.len(),
                });
            }
        }
        let need = self.buffer_len();
        let length = u16::try_from(2 + self.body.params_len())
            .map_err(|_| CmdError::TooLong { register })?;
        if buf.len() < need {
            return Err(CmdError::BufferTooSmall {
                need,
                have: buf.len(),
            });
        }
        let mut f = Frame::new_unchecked(&mut buf[..need]);
        f.set_header(header);
        f.set_length(length);
        f.set_register(register);
        f.set_status(self.status.0);
        let p = f.reply_params_mut();
        match self.body {
            ReplyBody::Version(v) => {
                p[..v.len()].copy_from_slice(v);
                p[v.len()..].fill(0);
            }
            ReplyBody::Ack { .. } => {}
            ReplyBody::State(s) => p[0] = s,
            ReplyBody::CmdNum(n) => p.copy_from_slice(&n.to_be_bytes()),
            ReplyBody::ErrWarn { error, warn } => {
                p[0] = error;
                p[1] = warn;
            }
            ReplyBody::JointPos(j) => put_joints(p, &j),
            ReplyBody::Rs485Rtu { host_id, pdu } => {
                p[0] = host_id;
                p[1..].copy_from_slice(pdu);
            }
            ReplyBody::ToolRead16(v) => p.copy_from_slice(&v.to_be_bytes()),
        }
        Ok(need)
    }
}
