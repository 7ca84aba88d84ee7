//! The xArm controller's private TCP protocol (port 502) and its "real" report stream (port
//! 30003), as the official Python SDK speaks them.
//!
//! * [`frame`]: the frame view ([`Frame`]), ids ([`Header`]), and [`StreamSplitter`] that cuts
//!   TCP byte streams into frames or reports.
//! * [`cmd`]: typed [`Request`]s and [`Reply`]s of the registers robocap uses.
//! * [`modbus`]: the gripper's Modbus RTU frames tunnelled through register 124, and the CRC16.
//! * [`report`]: the 87/135-byte real report.
//!
//! What the SDK (`XArmAPI`) does when it connects, so that a simulated arm can satisfy it: it
//! takes only an address and uses the fixed ports 502 and 30001-30003 (`report_type='real'`
//! selects 30003; the default 'rich' report is 30002); it first asks `get_version` (register 1)
//! and parses the text before the first NUL, which must fit in 40 bytes; once its report thread
//! runs it switches to protocol id 3 and rejects replies that do not echo the id; a status byte
//! with bit 0x10 makes its motion calls return "not ready"; before gripper calls it reads tool
//! register `0x0A0B` through register 128 and expects 11 (2 Mbaud).
//!
//! The firmware version in the `get_version` text (`<type>,<axes>,<arm sn>,<box sn>,vX.Y.Z`,
//! matched by the SDK's `_check_version` regular expression) changes what the SDK sends: from
//! 1.8.0 `vc_set_joint_velocity` carries its duration, from 1.8.6 the protocol id switches to 3
//! (and the SDK then sends `get_state` when the link has been idle for 30 s, disconnecting after
//! 90 s), from 1.10.0 `set_mode` carries the detection byte.
//!
//! Golden vectors: UFACTORY's protocol manual examples (`xArm-Developer/ufactory_docs`) and the
//! xArm Gripper user manual, plus frames produced by the SDK's own encoders
//! (`tests/proto_xarm.rs` says which is which).

pub mod cmd;
pub mod frame;
pub mod modbus;
pub mod report;

pub use cmd::{CmdError, Reply, ReplyBody, Request, Status};
pub use frame::{Frame, FrameError, Framing, Header, SplitError, SplitStats, StreamSplitter};
pub use modbus::{RtuError, RtuRequest, RtuResponse};
pub use report::{ForceTorque, RealReport, RealReportView, ReportError};

/// The control port.
pub const CONTROL_PORT: u16 = 502;
/// The "normal" report port.
pub const REPORT_NORMAL_PORT: u16 = 30001;
/// The "rich" report port (the SDK's default report type).
pub const REPORT_RICH_PORT: u16 = 30002;
/// The "real" report port (`report_type='real'`).
pub const REPORT_REAL_PORT: u16 = 30003;
