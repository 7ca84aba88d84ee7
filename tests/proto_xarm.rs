//! xArm protocol: golden frames both ways, marker-byte emit, Modbus CRC16, the real report, the
//! TCP stream splitters at random split points, and parsers fed arbitrary bytes.
//!
//! Where the golden vectors come from:
//!
//! * `MANUAL_*`: UFACTORY's private TCP protocol manual, `xArm-Developer/ufactory_docs`,
//!   `private_tcp_protocol/p07` (register 1), `p08` (11-19), `p11` (42), `p14` (81), `p16`
//!   (127-128), copied byte for byte.
//! * `GRIPPER_*`: the xArm Gripper user manual, section 3.4.3.2 (Modbus TCP through register
//!   0x7C) and section 3.5.4 (Modbus RTU with CRC16), copied byte for byte.
//! * `SDK_*`: produced by the official Python SDK, `xarm-python-sdk` 1.18.4 from PyPI, in a venv
//!   under `target/`: a `UxbusCmdTcp` over a port object that records what `write` gets and
//!   hands back a prepared reply, then calling `get_version()`, `motion_en(8, 1)`,
//!   `set_mode(4, 0)`, `set_state(0)`, `get_state()`, `get_err_code()`, `clean_err()`,
//!   `get_joint_pos()`, `vc_set_jointv([radians(d) for d in (10, -5, 0, 0, 0, 0, 2.5)], 1, 0.1)`,
//!   `vc_set_jointv([0] * 7, 0, -1)`, `tgpio_addr_r16(0x0A0B)`, `tgpio_addr_w16(0x1A0B, 11)`,
//!   `gripper_modbus_set_pos(500)`, `gripper_modbus_get_pos()`, `gripper_modbus_set_en(1)`,
//!   `gripper_modbus_get_errcode()`, then `set_protocol_identifier(3)` and `get_state()` in that
//!   order (transaction ids 1 to 17). The replies were written by hand and the SDK's parse of
//!   each is noted beside it. CRCs from the SDK's `xarm.core.utils.crc16.crc_modbus`. The real
//!   reports were packed by the layout of the SDK's `_Report30003DataStructure` and read back
//!   through it (`ReportDataStructure.create(30003).update(bytes)`), which returned the values
//!   asserted here.

use robocap::proto::xarm::cmd::{mode, reg, state, Status, JOINTS};
use robocap::proto::xarm::frame::{HEARTBEAT, PROTOCOL_PRIVATE_V3};
use robocap::proto::xarm::modbus::{
    self, check_crc, crc16, gripper_reg, registers_i32, tool_reg, GRIPPER_BAUD_INDEX, GRIPPER_ID,
    ROBOT_RS485_HOST_ID,
};
use robocap::proto::xarm::report::{REAL_REPORT_FT_LEN, REAL_REPORT_LEN};
use robocap::proto::xarm::{
    CmdError, ForceTorque, Frame, FrameError, Header, RealReport, RealReportView, Reply, ReplyBody,
    ReportError, Request, RtuError, RtuRequest, RtuResponse, SplitError, StreamSplitter,
};
use robocap::rng::Rng;
use std::f32::consts::{FRAC_PI_2, PI};

/// Bytes from space-separated hex.
fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex byte"))
        .collect()
}

const MANUAL_GET_VERSION: &str = "00 01 00 02 00 01 01";
const MANUAL_VERSION_REPLY: &str = "00 01 00 02 00 2A 01 00 36 2C 36 2C 58 49 31 32 30 32 2C 41 43 31 33 30 32 2C 76 31 2E 31 32 2E 31 30 00 00 00 00 00 00 00 00 00 00 00 00 00 00";
const MANUAL_MOTION_EN: &str = "00 01 00 02 00 03 0B 08 01";
const MANUAL_MOTION_EN_REPLY: &str = "00 01 00 02 00 02 0B 10";
const MANUAL_SET_STATE: &str = "00 01 00 02 00 02 0C 00";
const MANUAL_SET_STATE_REPLY: &str = "00 01 00 02 00 02 0C 00";
const MANUAL_GET_STATE: &str = "00 01 00 02 00 01 0D";
const MANUAL_GET_STATE_REPLY: &str = "00 01 00 02 00 03 0D 00 02";
const MANUAL_GET_CMDNUM_REPLY: &str = "00 01 00 02 00 04 0E 00 00 00";
const MANUAL_GET_ERR: &str = "00 01 00 02 00 01 0F";
const MANUAL_GET_ERR_REPLY: &str = "00 01 00 02 00 04 0F 00 00 00";
const MANUAL_CLEAN_ERR: &str = "00 01 00 02 00 01 10";
const MANUAL_CLEAN_ERR_REPLY: &str = "00 01 00 02 00 02 10 00";
const MANUAL_SET_MODE: &str = "00 01 00 02 00 03 13 00 00";
const MANUAL_SET_MODE_REPLY: &str = "00 01 00 02 00 02 13 00";
const MANUAL_GET_JOINTS: &str = "00 01 00 02 00 01 2A";
const MANUAL_GET_JOINTS_REPLY: &str = "00 01 00 02 00 1E 2A 00 92 0A 86 3F 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00";
const MANUAL_VC_JOINTV: &str = "00 01 00 02 00 22 51 91 0A 06 3F CC CC CC BD 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 01 CC CC 4C 3E";
const MANUAL_VC_JOINTV_REPLY: &str = "00 01 00 02 00 02 51 00";
const MANUAL_TOOL_W16_BAUD: &str = "00 01 00 02 00 08 7F 09 1A 0B 00 00 30 41";
const MANUAL_TOOL_R16_DIN: &str = "00 01 00 02 00 04 80 09 0A 14";
const MANUAL_TOOL_R16_DIN_REPLY: &str = "00 01 00 02 00 06 80 00 00 00 00 00";
const MANUAL_TOOL_R16_AIN_REPLY: &str = "00 01 00 02 00 06 80 00 00 00 07 0D";
/// The manual's reply to register 127 has no status byte (length 1): not a valid reply.
const MANUAL_TOOL_W16_REPLY_SHORT: &str = "00 01 00 02 00 01 7F";

const GRIPPER_SET_MODE: &str = "00 01 00 02 00 0B 7C 09 08 10 01 01 00 01 02 00 00";
const GRIPPER_SET_MODE_REPLY: &str = "00 01 00 02 00 09 7C 00 09 08 10 01 01 00 01";
const GRIPPER_SET_POS: &str = "00 01 00 02 00 0D 7C 09 08 10 07 00 00 02 04 00 00 C8 43";
const GRIPPER_SET_POS_REPLY: &str = "00 01 00 02 00 09 7C 00 09 08 10 07 00 00 02";
const GRIPPER_GET_POS: &str = "00 01 00 02 00 08 7C 09 08 03 07 02 00 02";
/// Registers value as printed in the manual ("position: 400"); the SDK reads it big-endian.
const GRIPPER_GET_POS_REPLY: &str = "00 01 00 02 00 0A 7C 00 09 08 03 04 00 00 C8 43";
/// RTU frames with CRC, gripper manual 3.5.4 (set mode, enable, speed 1500 r/min).
const GRIPPER_RTU: [(&str, &str); 3] = [
    (
        "08 10 01 01 00 01 02 00 00 DD 11",
        "08 10 01 01 00 01 51 6C",
    ),
    (
        "08 10 01 00 00 01 02 00 01 1D 00",
        "08 10 01 00 00 01 00 AC",
    ),
    (
        "08 10 03 03 00 01 02 05 DC FD FA",
        "08 10 03 03 00 01 F1 14",
    ),
];

const SDK_GET_VERSION: &str = "00 01 00 02 00 01 01";
/// Reply text `7,3,XI1303,AC1303,v2.5.0`, NUL-padded to 40; the SDK returned it as the version.
const SDK_VERSION_REPLY: &str = "00 01 00 02 00 2A 01 00 37 2C 33 2C 58 49 31 33 30 33 2C 41 43 31 33 30 33 2C 76 32 2E 35 2E 30 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00";
const SDK_MOTION_EN: &str = "00 02 00 02 00 03 0B 08 01";
const SDK_SET_MODE_4: &str = "00 03 00 02 00 03 13 04 00";
const SDK_SET_STATE_0: &str = "00 04 00 02 00 02 0C 00";
const SDK_GET_STATE: &str = "00 05 00 02 00 01 0D";
const SDK_GET_ERR: &str = "00 06 00 02 00 01 0F";
/// Status 0x40 (error), error 22, warning 0: the SDK returned code 1 (ERR_CODE) and [22, 0].
const SDK_GET_ERR_REPLY: &str = "00 06 00 02 00 04 0F 40 16 00";
const SDK_CLEAN_ERR: &str = "00 07 00 02 00 01 10";
const SDK_GET_JOINTS: &str = "00 08 00 02 00 01 2A";
/// `struct.pack('<7f', 0.1, -0.2, 0.3, 1.5707964, -1.0, 0.0, 3.1415927)`; the SDK returned
/// those values (as f32).
const SDK_GET_JOINTS_REPLY: &str = "00 08 00 02 00 1E 2A 00 CD CC CC 3D CD CC 4C BE 9A 99 99 3E DB 0F C9 3F 00 00 80 BF 00 00 00 00 DB 0F 49 40";
/// 10, -5, 0, 0, 0, 0, 2.5 deg/s in radians, sync, duration 0.1 s.
const SDK_VC_JOINTV: &str = "00 09 00 02 00 22 51 C2 B8 32 3E C2 B8 B2 BD 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 C2 B8 32 3D 01 CD CC CC 3D";
/// All zero, no sync, no duration (`duration=-1`).
const SDK_VC_JOINTV_NO_DURATION: &str = "00 0A 00 02 00 1E 51 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00";
const SDK_TOOL_R16_BAUD: &str = "00 0B 00 02 00 04 80 09 0A 0B";
/// Baud index 11 as big-endian i32: the SDK returned [0, 11].
const SDK_TOOL_R16_BAUD_REPLY: &str = "00 0B 00 02 00 06 80 00 00 00 00 0B";
const SDK_TOOL_W16_BAUD: &str = "00 0C 00 02 00 08 7F 09 1A 0B 00 00 30 41";
const SDK_GRIPPER_SET_POS_500: &str = "00 0D 00 02 00 0D 7C 09 08 10 07 00 00 02 04 00 00 01 F4";
/// The SDK returned [0, 9, 8, 16, 7, 0, 0, 2].
const SDK_GRIPPER_SET_POS_REPLY: &str = "00 0D 00 02 00 09 7C 00 09 08 10 07 00 00 02";
const SDK_GRIPPER_GET_POS: &str = "00 0E 00 02 00 08 7C 09 08 03 07 02 00 02";
/// The SDK returned [0, 500].
const SDK_GRIPPER_GET_POS_REPLY: &str = "00 0E 00 02 00 0A 7C 00 09 08 03 04 00 00 01 F4";
const SDK_GRIPPER_ENABLE: &str = "00 0F 00 02 00 0B 7C 09 08 10 01 00 00 01 02 00 01";
const SDK_GRIPPER_GET_ERR: &str = "00 10 00 02 00 08 7C 09 08 03 00 0F 00 01";
/// The SDK returned [0, 0].
const SDK_GRIPPER_GET_ERR_REPLY: &str = "00 10 00 02 00 08 7C 00 09 08 03 02 00 00";
/// After `set_protocol_identifier(3)`.
const SDK_GET_STATE_P3: &str = "00 11 00 03 00 01 0D";
/// The SDK accepted it and returned [0, 2].
const SDK_GET_STATE_P3_REPLY: &str = "00 11 00 03 00 03 0D 00 02";

/// Real report, 87 bytes: state 2, mode 4, cmd_num 3, the joint angles above, pose
/// (207, 0, 112, pi, 0, 0), torques (0.5, -1.25, 2, 0, 0.125, -0.5, 0).
const SDK_REPORT_87: &str = "00 00 00 57 42 00 03 CD CC CC 3D CD CC 4C BE 9A 99 99 3E DB 0F C9 3F 00 00 80 BF 00 00 00 00 DB 0F 49 40 00 00 4F 43 00 00 00 00 00 00 E0 42 DB 0F 49 40 00 00 00 00 00 00 00 00 00 00 00 3F 00 00 A0 BF 00 00 00 40 00 00 00 00 00 00 00 3E 00 00 00 BF 00 00 00 00";
/// Bytes 87..135 of the 135-byte report (size field 135, same first part): external force
/// (1, 2, 3, 0.1, 0.2, 0.3) and raw force (their negatives).
const SDK_REPORT_135_TAIL: &str = "00 00 80 3F 00 00 00 40 00 00 40 40 CD CC CC 3D CD CC 4C 3E 9A 99 99 3E 00 00 80 BF 00 00 00 C0 00 00 40 C0 CD CC CC BD CD CC 4C BE 9A 99 99 BE";

const SDK_ANGLES: [f32; JOINTS] = [0.1, -0.2, 0.3, FRAC_PI_2, -1.0, 0.0, PI];

fn deg(d: f64) -> f32 {
    d.to_radians() as f32
}

/// Every request golden vector with its typed value.
fn request_goldens() -> Vec<(&'static str, Request<'static>)> {
    let zero = [0f32; JOINTS];
    vec![
        (MANUAL_GET_VERSION, Request::GetVersion),
        (
            MANUAL_MOTION_EN,
            Request::MotionEnable {
                servo: 8,
                enable: true,
            },
        ),
        (MANUAL_SET_STATE, Request::SetState(state::MOTION)),
        (MANUAL_GET_STATE, Request::GetState),
        (MANUAL_GET_ERR, Request::GetErrWarn),
        (MANUAL_CLEAN_ERR, Request::CleanError),
        (
            MANUAL_SET_MODE,
            Request::SetMode {
                mode: mode::POSITION,
                detection: Some(0),
            },
        ),
        (MANUAL_GET_JOINTS, Request::GetJointPos),
        (
            MANUAL_VC_JOINTV,
            Request::VcSetJointVelocity {
                // The manual's floats are truncated, not the nearest f32: pi/6, -0.1, 0.2 as
                // printed.
                speeds: [
                    f32::from_le_bytes([0x91, 0x0A, 0x06, 0x3F]),
                    f32::from_le_bytes([0xCC, 0xCC, 0xCC, 0xBD]),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ],
                sync: true,
                duration: Some(f32::from_le_bytes([0xCC, 0xCC, 0x4C, 0x3E])),
            },
        ),
        (
            MANUAL_TOOL_W16_BAUD,
            Request::ToolWrite16 {
                host_id: ROBOT_RS485_HOST_ID,
                addr: tool_reg::MODBUS_BAUDRATE_WRITE,
                value: 11.0,
            },
        ),
        (
            MANUAL_TOOL_R16_DIN,
            Request::ToolRead16 {
                host_id: ROBOT_RS485_HOST_ID,
                addr: tool_reg::DIGITAL_IN,
            },
        ),
        (
            GRIPPER_SET_MODE,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x10, 0x01, 0x01, 0x00, 0x01, 0x02, 0x00, 0x00],
            },
        ),
        (
            GRIPPER_SET_POS,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[
                    0x08, 0x10, 0x07, 0x00, 0x00, 0x02, 0x04, 0x00, 0x00, 0xC8, 0x43,
                ],
            },
        ),
        (
            GRIPPER_GET_POS,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x03, 0x07, 0x02, 0x00, 0x02],
            },
        ),
        (SDK_GET_VERSION, Request::GetVersion),
        (
            SDK_MOTION_EN,
            Request::MotionEnable {
                servo: 8,
                enable: true,
            },
        ),
        (
            SDK_SET_MODE_4,
            Request::SetMode {
                mode: mode::JOINT_VELOCITY,
                detection: Some(0),
            },
        ),
        (SDK_SET_STATE_0, Request::SetState(0)),
        (SDK_GET_STATE, Request::GetState),
        (SDK_GET_ERR, Request::GetErrWarn),
        (SDK_CLEAN_ERR, Request::CleanError),
        (SDK_GET_JOINTS, Request::GetJointPos),
        (
            SDK_VC_JOINTV,
            Request::VcSetJointVelocity {
                speeds: [deg(10.0), deg(-5.0), 0.0, 0.0, 0.0, 0.0, deg(2.5)],
                sync: true,
                duration: Some(0.1),
            },
        ),
        (
            SDK_VC_JOINTV_NO_DURATION,
            Request::VcSetJointVelocity {
                speeds: zero,
                sync: false,
                duration: None,
            },
        ),
        (
            SDK_TOOL_R16_BAUD,
            Request::ToolRead16 {
                host_id: 9,
                addr: tool_reg::MODBUS_BAUDRATE,
            },
        ),
        (
            SDK_TOOL_W16_BAUD,
            Request::ToolWrite16 {
                host_id: 9,
                addr: tool_reg::MODBUS_BAUDRATE_WRITE,
                value: 11.0,
            },
        ),
        (
            SDK_GRIPPER_SET_POS_500,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[
                    0x08, 0x10, 0x07, 0x00, 0x00, 0x02, 0x04, 0x00, 0x00, 0x01, 0xF4,
                ],
            },
        ),
        (
            SDK_GRIPPER_GET_POS,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x03, 0x07, 0x02, 0x00, 0x02],
            },
        ),
        (
            SDK_GRIPPER_ENABLE,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x10, 0x01, 0x00, 0x00, 0x01, 0x02, 0x00, 0x01],
            },
        ),
        (
            SDK_GRIPPER_GET_ERR,
            Request::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x03, 0x00, 0x0F, 0x00, 0x01],
            },
        ),
        (SDK_GET_STATE_P3, Request::GetState),
    ]
}

/// Every reply golden vector with its typed value.
fn reply_goldens() -> Vec<(&'static str, Reply<'static>)> {
    let mut manual_joints = [0f32; JOINTS];
    manual_joints[0] = f32::from_le_bytes([0x92, 0x0A, 0x86, 0x3F]); // 1.0471 rad
    vec![
        (
            MANUAL_VERSION_REPLY,
            Reply::ok(ReplyBody::Version(b"6,6,XI1202,AC1302,v1.12.10")),
        ),
        (
            MANUAL_MOTION_EN_REPLY,
            Reply {
                status: Status(Status::NOT_READY),
                body: ReplyBody::Ack {
                    register: reg::MOTION_EN,
                },
            },
        ),
        (
            MANUAL_SET_STATE_REPLY,
            Reply::ok(ReplyBody::Ack {
                register: reg::SET_STATE,
            }),
        ),
        (
            MANUAL_GET_STATE_REPLY,
            Reply::ok(ReplyBody::State(state::SLEEPING)),
        ),
        (MANUAL_GET_CMDNUM_REPLY, Reply::ok(ReplyBody::CmdNum(0))),
        (
            MANUAL_GET_ERR_REPLY,
            Reply::ok(ReplyBody::ErrWarn { error: 0, warn: 0 }),
        ),
        (
            MANUAL_CLEAN_ERR_REPLY,
            Reply::ok(ReplyBody::Ack {
                register: reg::CLEAN_ERR,
            }),
        ),
        (
            MANUAL_SET_MODE_REPLY,
            Reply::ok(ReplyBody::Ack {
                register: reg::SET_MODE,
            }),
        ),
        (
            MANUAL_GET_JOINTS_REPLY,
            Reply::ok(ReplyBody::JointPos(manual_joints)),
        ),
        (
            MANUAL_VC_JOINTV_REPLY,
            Reply::ok(ReplyBody::Ack {
                register: reg::VC_SET_JOINTV,
            }),
        ),
        (
            MANUAL_TOOL_R16_DIN_REPLY,
            Reply::ok(ReplyBody::ToolRead16(0)),
        ),
        (
            MANUAL_TOOL_R16_AIN_REPLY,
            Reply::ok(ReplyBody::ToolRead16(0x070D)),
        ),
        (
            GRIPPER_SET_MODE_REPLY,
            Reply::ok(ReplyBody::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x10, 0x01, 0x01, 0x00, 0x01],
            }),
        ),
        (
            GRIPPER_SET_POS_REPLY,
            Reply::ok(ReplyBody::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x10, 0x07, 0x00, 0x00, 0x02],
            }),
        ),
        (
            GRIPPER_GET_POS_REPLY,
            Reply::ok(ReplyBody::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x03, 0x04, 0x00, 0x00, 0xC8, 0x43],
            }),
        ),
        (
            SDK_VERSION_REPLY,
            Reply::ok(ReplyBody::Version(b"7,3,XI1303,AC1303,v2.5.0")),
        ),
        (
            SDK_GET_ERR_REPLY,
            Reply {
                status: Status(Status::ERROR),
                body: ReplyBody::ErrWarn { error: 22, warn: 0 },
            },
        ),
        (
            SDK_GET_JOINTS_REPLY,
            Reply::ok(ReplyBody::JointPos(SDK_ANGLES)),
        ),
        (
            SDK_TOOL_R16_BAUD_REPLY,
            Reply::ok(ReplyBody::ToolRead16(GRIPPER_BAUD_INDEX)),
        ),
        (
            SDK_GRIPPER_SET_POS_REPLY,
            Reply::ok(ReplyBody::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x10, 0x07, 0x00, 0x00, 0x02],
            }),
        ),
        (
            SDK_GRIPPER_GET_POS_REPLY,
            Reply::ok(ReplyBody::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x03, 0x04, 0x00, 0x00, 0x01, 0xF4],
            }),
        ),
        (
            SDK_GRIPPER_GET_ERR_REPLY,
            Reply::ok(ReplyBody::Rs485Rtu {
                host_id: 9,
                pdu: &[0x08, 0x03, 0x02, 0x00, 0x00],
            }),
        ),
        (SDK_GET_STATE_P3_REPLY, Reply::ok(ReplyBody::State(2))),
    ]
}

/// Emit into a buffer pre-filled with a marker; return what was written, checking the bytes
/// after it are untouched.
fn emit_over_marker(emit: impl FnOnce(&mut [u8]) -> usize, marker: u8) -> Vec<u8> {
    let mut buf = [marker; 256];
    let n = emit(&mut buf);
    assert!(buf[n..].iter().all(|&b| b == marker), "wrote past {n}");
    buf[..n].to_vec()
}

#[test]
fn requests_golden_both_ways() {
    for (golden, want) in request_goldens() {
        let bytes = hex(golden);
        let frame = Frame::new_checked(&bytes[..]).unwrap();
        let got = Request::parse(&frame).unwrap_or_else(|e| panic!("{golden}: {e}"));
        assert_eq!(got, want, "{golden}");
        assert_eq!(want.buffer_len(), bytes.len(), "{golden}");
        for marker in [0xA5, 0x00, 0xFF] {
            let out = emit_over_marker(|b| want.emit(frame.header(), b).unwrap(), marker);
            assert_eq!(out, bytes, "{golden}");
        }
    }
}

#[test]
fn replies_golden_both_ways() {
    for (golden, want) in reply_goldens() {
        let bytes = hex(golden);
        let frame = Frame::new_checked(&bytes[..]).unwrap();
        let got = Reply::parse(&frame).unwrap_or_else(|e| panic!("{golden}: {e}"));
        assert_eq!(got, want, "{golden}");
        assert_eq!(want.buffer_len(), bytes.len(), "{golden}");
        for marker in [0xA5, 0x00, 0xFF] {
            let out = emit_over_marker(|b| want.emit(frame.header(), b).unwrap(), marker);
            assert_eq!(out, bytes, "{golden}");
        }
    }
}

#[test]
fn frame_view_reads_the_header() {
    let bytes = hex(SDK_GET_STATE_P3);
    let f = Frame::new_checked(&bytes[..]).unwrap();
    assert_eq!(
        f.header(),
        Header {
            trans_id: 17,
            protocol: PROTOCOL_PRIVATE_V3
        }
    );
    assert_eq!(
        (f.length(), f.register(), f.total_len()),
        (1, reg::GET_STATE, 7)
    );
    assert!(f.request_params().is_empty());
    let reply = hex(SDK_GRIPPER_GET_POS_REPLY);
    let f = Frame::new_checked(&reply[..]).unwrap();
    f.check_reply_len().unwrap();
    assert_eq!(f.status(), 0);
    assert_eq!(f.reply_params(), &hex("09 08 03 04 00 00 01 F4")[..]);
    assert!(Frame::new_checked(&HEARTBEAT[..]).unwrap().is_heartbeat());
    assert!(!f.is_heartbeat());
}

#[test]
fn malformed_frames_are_named() {
    assert_eq!(
        Frame::new_checked(&hex("00 01 00 02 00")[..]).err(),
        Some(FrameError::Truncated { have: 5, need: 6 })
    );
    assert_eq!(
        Frame::new_checked(&hex("00 01 00 02 00 03 0B 08")[..]).err(),
        Some(FrameError::Truncated { have: 8, need: 9 })
    );
    assert_eq!(
        Frame::new_checked(&hex("00 01 00 02 00 00")[..]).err(),
        Some(FrameError::LengthTooSmall { length: 0 })
    );
    // The manual's 127 reply lacks the status byte: rejected, not guessed at.
    let short = hex(MANUAL_TOOL_W16_REPLY_SHORT);
    assert_eq!(
        Reply::parse(&Frame::new_unchecked(&short[..])),
        Err(CmdError::Frame(FrameError::LengthTooSmall { length: 1 }))
    );
    let p = |s: &str| {
        let b = hex(s);
        Request::parse(&Frame::new_unchecked(&b[..])).map(|_| ())
    };
    assert_eq!(
        p("00 01 00 02 00 03 0B 09 01"),
        Err(CmdError::BadParam {
            register: 11,
            offset: 0
        })
    );
    assert_eq!(
        p("00 01 00 02 00 03 0B 08 02"),
        Err(CmdError::BadParam {
            register: 11,
            offset: 1
        })
    );
    assert_eq!(
        p("00 01 00 02 00 02 0D 00"),
        Err(CmdError::ParamLen {
            register: 13,
            found: 1
        })
    );
    assert_eq!(
        p("00 01 00 02 00 01 63"),
        Err(CmdError::UnknownRegister(99))
    );
    let r = |s: &str| {
        let b = hex(s);
        Reply::parse(&Frame::new_unchecked(&b[..])).map(|_| ())
    };
    assert_eq!(
        r("00 01 00 02 00 03 2A 00 00"),
        Err(CmdError::ParamLen {
            register: 42,
            found: 1
        })
    );
    assert_eq!(
        r("00 01 00 02 00 03 0B 00 00"),
        Err(CmdError::ParamLen {
            register: 11,
            found: 1
        })
    );
}

#[test]
fn status_bits_follow_the_sdk() {
    let s = Status(0x10);
    assert!(s.not_ready() && !s.error() && !s.warning() && !s.invalid());
    assert!(Status(0x40).error() && Status(0x20).warning() && Status(0x08).invalid());
    assert_eq!(Status::OK, Status(0));
}

#[test]
fn version_reply_is_nul_terminated_in_40_bytes() {
    let h = Header::private(1);
    let v39 = [b'v'; 39];
    let r = Reply::ok(ReplyBody::Version(&v39));
    let out = emit_over_marker(|b| r.emit(h, b).unwrap(), 0xA5);
    assert_eq!(out.len(), 6 + 2 + 40);
    assert_eq!(out[8 + 39], 0, "the SDK cuts at the first NUL");
    assert_eq!(
        Reply::ok(ReplyBody::Version(&[b'v'; 40])).emit(h, &mut [0; 64]),
        Err(CmdError::TooLong { register: 1 })
    );
    assert_eq!(
        Reply::ok(ReplyBody::State(2)).emit(h, &mut [0; 8]),
        Err(CmdError::BufferTooSmall { need: 9, have: 8 })
    );
    assert_eq!(
        Request::GetState.emit(h, &mut [0; 6]),
        Err(CmdError::BufferTooSmall { need: 7, have: 6 })
    );
}

#[test]
fn gripper_tunnel_pdus_parse_and_emit() {
    // Requests inside register 124, as the SDK's gripper calls build them.
    let cases: [(&str, RtuRequest<'static>); 4] = [
        (
            SDK_GRIPPER_SET_POS_500,
            RtuRequest::WriteMultiple {
                slave: GRIPPER_ID,
                addr: gripper_reg::TARGET_POS,
                values: &[0, 0, 0x01, 0xF4],
            },
        ),
        (
            SDK_GRIPPER_GET_POS,
            RtuRequest::ReadHolding {
                slave: GRIPPER_ID,
                addr: gripper_reg::CURR_POS,
                count: 2,
            },
        ),
        (
            SDK_GRIPPER_ENABLE,
            RtuRequest::WriteMultiple {
                slave: GRIPPER_ID,
                addr: gripper_reg::CON_EN,
                values: &[0, 1],
            },
        ),
        (
            GRIPPER_SET_MODE,
            RtuRequest::WriteMultiple {
                slave: GRIPPER_ID,
                addr: gripper_reg::CON_MODE,
                values: &[0, 0],
            },
        ),
    ];
    for (golden, want) in cases {
        let bytes = hex(golden);
        let frame = Frame::new_checked(&bytes[..]).unwrap();
        let Request::Rs485Rtu { host_id, pdu } = Request::parse(&frame).unwrap() else {
            panic!("{golden}")
        };
        assert_eq!(host_id, ROBOT_RS485_HOST_ID);
        assert_eq!(RtuRequest::parse(pdu), Ok(want), "{golden}");
        assert_eq!(emit_over_marker(|b| want.emit(b).unwrap(), 0xA5), pdu);
        assert_eq!(want.buffer_len(), pdu.len());
    }
    // Responses inside replies.
    let bytes = hex(SDK_GRIPPER_GET_POS_REPLY);
    let frame = Frame::new_checked(&bytes[..]).unwrap();
    let Ok(Reply {
        body: ReplyBody::Rs485Rtu { pdu, .. },
        ..
    }) = Reply::parse(&frame)
    else {
        panic!()
    };
    let resp = RtuResponse::parse(pdu).unwrap();
    let RtuResponse::ReadHolding { slave: 8, values } = resp else {
        panic!("{resp:?}")
    };
    assert_eq!(registers_i32(values), Some(500));
    assert_eq!(modbus::register_u16(values, 1), Some(500));
    assert_eq!(emit_over_marker(|b| resp.emit(b).unwrap(), 0xA5), pdu);
    let bytes = hex(SDK_GRIPPER_SET_POS_REPLY);
    let frame = Frame::new_checked(&bytes[..]).unwrap();
    let Ok(Reply {
        body: ReplyBody::Rs485Rtu { pdu, .. },
        ..
    }) = Reply::parse(&frame)
    else {
        panic!()
    };
    assert_eq!(
        RtuResponse::parse(pdu),
        Ok(RtuResponse::WriteMultiple {
            slave: 8,
            addr: gripper_reg::TARGET_POS,
            count: 2
        })
    );
    // An exception response.
    let exc = RtuResponse::Exception {
        slave: 8,
        function: 0x03,
        code: 2,
    };
    let out = emit_over_marker(|b| exc.emit(b).unwrap(), 0xA5);
    assert_eq!(out, [0x08, 0x83, 0x02]);
    assert_eq!(RtuResponse::parse(&out), Ok(exc));
    // Malformed PDUs are named.
    assert_eq!(
        RtuRequest::parse(&[8, 3, 7]),
        Err(RtuError::Truncated { len: 3 })
    );
    assert_eq!(
        RtuRequest::parse(&[8, 6, 0, 0, 0, 1]),
        Err(RtuError::UnknownFunction(6))
    );
    assert_eq!(
        RtuRequest::parse(&[8, 0x10, 7, 0, 0, 2, 3, 0, 0, 1]),
        Err(RtuError::Inconsistent)
    );
    assert_eq!(
        RtuRequest::parse(&[8, 3, 7, 0, 0, 0]),
        Err(RtuError::RegisterCount(0))
    );
    assert_eq!(
        RtuResponse::parse(&[8, 3, 3, 0, 0, 1]),
        Err(RtuError::Inconsistent)
    );
}

#[test]
fn crc16_golden_vectors() {
    // The CRC-16/MODBUS catalogue check value: "123456789" -> 0x4B37 (SDK: 37 4B on the wire).
    assert_eq!(crc16(b"123456789"), 0x4B37);
    // SDK crc_modbus, wire order low byte first.
    for (body, wire) in [
        ("08 10 07 00 00 02 04 00 00 01 F4", [0xFB, 0x14]),
        ("08 03 07 02 00 02", [0x64, 0x26]),
        ("08 03 0A 0B 00 01", [0xF6, 0x89]),
    ] {
        assert_eq!(crc16(&hex(body)).to_le_bytes(), wire, "{body}");
    }
    // Gripper manual RTU frames: parse with the CRC checked, emit with the CRC added.
    for (req, resp) in GRIPPER_RTU {
        let (req, resp) = (hex(req), hex(resp));
        let r = RtuRequest::parse_adu(&req).unwrap();
        assert_eq!(emit_over_marker(|b| r.emit_adu(b).unwrap(), 0xA5), req);
        let s = RtuResponse::parse_adu(&resp).unwrap();
        assert_eq!(emit_over_marker(|b| s.emit_adu(b).unwrap(), 0xA5), resp);
        assert_eq!(check_crc(&req).unwrap(), &req[..req.len() - 2]);
        let mut bad = req.clone();
        bad[3] ^= 0x01;
        assert!(matches!(check_crc(&bad), Err(RtuError::Crc { .. })));
    }
    assert_eq!(check_crc(&[1, 2, 3]), Err(RtuError::Truncated { len: 3 }));
}

fn sdk_report() -> RealReport {
    RealReport {
        state: 2,
        mode: 4,
        cmd_num: 3,
        joint_angles: SDK_ANGLES,
        tcp_pose: [207.0, 0.0, 112.0, PI, 0.0, 0.0],
        joint_torques: [0.5, -1.25, 2.0, 0.0, 0.125, -0.5, 0.0],
        force_torque: None,
    }
}

#[test]
fn real_report_golden_both_ways() {
    let bytes = hex(SDK_REPORT_87);
    assert_eq!(bytes.len(), REAL_REPORT_LEN);
    let view = RealReportView::new_checked(&bytes[..]).unwrap();
    assert_eq!(
        (view.size(), view.state(), view.mode(), view.cmd_num()),
        (87, 2, 4, 3)
    );
    assert_eq!(RealReport::parse(&view), Ok(sdk_report()));
    for marker in [0xA5, 0x00] {
        assert_eq!(
            emit_over_marker(|b| sdk_report().emit(b).unwrap(), marker),
            bytes
        );
    }

    let mut long = bytes.clone();
    long[3] = 135;
    long.extend_from_slice(&hex(SDK_REPORT_135_TAIL));
    assert_eq!(long.len(), REAL_REPORT_FT_LEN);
    let ft = ForceTorque {
        external: [1.0, 2.0, 3.0, 0.1, 0.2, 0.3],
        raw: [-1.0, -2.0, -3.0, -0.1, -0.2, -0.3],
    };
    let want = RealReport {
        force_torque: Some(ft),
        ..sdk_report()
    };
    assert_eq!(
        RealReport::parse(&RealReportView::new_checked(&long[..]).unwrap()),
        Ok(want)
    );
    assert_eq!(emit_over_marker(|b| want.emit(b).unwrap(), 0xA5), long);

    assert_eq!(
        RealReportView::new_checked(&bytes[..86]).err(),
        Some(ReportError::Truncated { have: 86, need: 87 })
    );
    let mut small = bytes.clone();
    small[3] = 80;
    assert_eq!(
        RealReportView::new_checked(&small[..]).err(),
        Some(ReportError::SizeField(80))
    );
    assert_eq!(
        RealReport {
            state: 16,
            ..sdk_report()
        }
        .emit(&mut [0; 200]),
        Err(ReportError::Nibble)
    );
    assert_eq!(
        sdk_report().emit(&mut [0; 86]),
        Err(ReportError::BufferTooSmall { need: 87, have: 86 })
    );
}

/// Feed `bytes` in random chunks; collect frames (as owned bytes) and errors in order.
fn split_chunked<const N: usize>(
    s: &mut StreamSplitter<N>,
    bytes: &[u8],
    rng: &mut Rng,
    max_chunk: usize,
) -> Vec<Result<Vec<u8>, SplitError>> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = rng.range_inclusive(1, max_chunk).min(rest.len());
        s.feed(&rest[..n], |r| out.push(r.map(<[u8]>::to_vec)));
        rest = &rest[n..];
    }
    out
}

#[test]
fn command_splitter_reassembles_frames_at_any_split() {
    let mut frames: Vec<Vec<u8>> = request_goldens().iter().map(|(g, _)| hex(g)).collect();
    frames.extend(reply_goldens().iter().map(|(g, _)| hex(g)));
    frames.push(HEARTBEAT.to_vec());
    let mut rng = Rng::seed_from_u64(31);
    for iter in 0..500 {
        rng.shuffle(&mut frames);
        let stream: Vec<u8> = frames.concat();
        let mut s = StreamSplitter::<1024>::command();
        let max_chunk = [1, 2, 7, 64, 1000][iter % 5];
        let out = split_chunked(&mut s, &stream, &mut rng, max_chunk);
        let want: Vec<Result<Vec<u8>, SplitError>> = frames.iter().cloned().map(Ok).collect();
        assert_eq!(out, want, "iteration {iter}");
        assert_eq!(s.pending(), 0);
        assert_eq!(s.stats().frames, frames.len() as u64);
    }
}

#[test]
fn command_splitter_skips_bad_sizes_and_resumes() {
    let state = hex(SDK_GET_STATE);
    let mut stream = state.clone();
    stream.extend_from_slice(&hex("00 02 00 02 00 00")); // length 0: too short
    stream.extend_from_slice(&state);
    // Length 200 in a 64-byte splitter: too long, its 206 bytes skipped.
    stream.extend_from_slice(&hex("00 03 00 02 00 C8"));
    stream.extend_from_slice(&[0xEE; 200]);
    stream.extend_from_slice(&state);
    let mut rng = Rng::seed_from_u64(32);
    for _ in 0..200 {
        let mut s = StreamSplitter::<64>::command();
        let out = split_chunked(&mut s, &stream, &mut rng, 50);
        assert_eq!(
            out,
            vec![
                Ok(state.clone()),
                Err(SplitError::TooShort { size: 6 }),
                Ok(state.clone()),
                Err(SplitError::TooLong { size: 206 }),
                Ok(state.clone()),
            ]
        );
        assert_eq!(s.stats().bytes_skipped, 6 + 206);
        assert_eq!(s.stats().errors, 2);
    }
}

#[test]
fn report_splitter_reassembles_reports_at_any_split() {
    let mut rng = Rng::seed_from_u64(33);
    let mut stream = Vec::new();
    let mut want = Vec::new();
    for k in 0..300u16 {
        let mut r = sdk_report();
        r.cmd_num = k;
        r.joint_angles[0] = f32::from(k) * 0.01;
        if k % 3 == 0 {
            r.force_torque = Some(ForceTorque::default());
        }
        let mut buf = [0u8; 256];
        let n = r.emit(&mut buf).unwrap();
        stream.extend_from_slice(&buf[..n]);
        want.push(r);
    }
    for max_chunk in [1, 4, 87, 135, 1000] {
        let mut s = StreamSplitter::<1024>::report();
        let out = split_chunked(&mut s, &stream, &mut rng, max_chunk);
        let got: Vec<RealReport> = out
            .iter()
            .map(|r| {
                let b = r.as_ref().unwrap();
                RealReport::parse(&RealReportView::new_checked(&b[..]).unwrap()).unwrap()
            })
            .collect();
        assert_eq!(got, want, "chunks up to {max_chunk}");
    }
}

#[test]
fn splitters_never_panic_and_account_for_every_byte() {
    let mut rng = Rng::seed_from_u64(34);
    for iter in 0..3000 {
        let len = rng.below(3000);
        let bytes: Vec<u8> = (0..len)
            .map(|_| {
                if rng.below(3) == 0 {
                    0
                } else {
                    rng.next_u64() as u8
                }
            })
            .collect();
        let mut s = if iter % 2 == 0 {
            StreamSplitter::<256>::command()
        } else {
            StreamSplitter::<256>::report()
        };
        let out = split_chunked(&mut s, &bytes, &mut rng, 1 + iter % 300);
        let framed: usize = out
            .iter()
            .filter_map(|r| r.as_ref().ok())
            .map(Vec::len)
            .sum();
        let st = s.stats();
        assert_eq!(st.frames + st.errors, out.len() as u64);
        // Bytes still to skip of an over-long frame are not yet counted anywhere.
        assert!(framed as u64 + st.bytes_skipped + s.pending() as u64 <= len as u64);
        for f in out.iter().filter_map(|r| r.as_ref().ok()) {
            // A command frame is a whole, checked frame; so the view never panics on it.
            if iter % 2 == 0 {
                let frame = Frame::new_checked(&f[..]).unwrap();
                assert_eq!(frame.total_len(), f.len());
                let _ = Request::parse(&frame);
                let _ = Reply::parse(&frame);
            } else {
                let _ = RealReportView::new_checked(&f[..]).map(|v| RealReport::parse(&v));
            }
        }
    }
}

/// Parse arbitrary and mutated frames; whatever parses must emit back to the same bytes (the
/// version text excepted: it is cut at its NUL and padded to 40 on emit).
#[test]
fn parsers_never_panic_and_what_parses_emits_back() {
    let mut rng = Rng::seed_from_u64(35);
    let mut seeds: Vec<Vec<u8>> = request_goldens().iter().map(|(g, _)| hex(g)).collect();
    seeds.extend(reply_goldens().iter().map(|(g, _)| hex(g)));
    let (mut req_ok, mut rep_ok) = (0, 0);
    for iter in 0..50_000 {
        let mut b = if iter % 4 == 0 {
            (0..rng.below(64)).map(|_| rng.next_u64() as u8).collect()
        } else {
            seeds[rng.below(seeds.len())].clone()
        };
        for _ in 0..rng.below(4) {
            if b.is_empty() {
                break;
            }
            let i = rng.below(b.len());
            match rng.below(3) {
                0 => b[i] ^= 1 << rng.below(8),
                1 => {
                    b.remove(i);
                }
                _ => b.insert(i, rng.next_u64() as u8),
            }
        }
        let frame = Frame::new_unchecked(&b[..]);
        let Ok(()) = frame.check_len() else { continue };
        let total = frame.total_len();
        if let Ok(r) = Request::parse(&frame) {
            req_ok += 1;
            let mut out = [0u8; 512];
            let n = r.emit(frame.header(), &mut out).unwrap();
            assert_eq!(&out[..n], &b[..total], "{r:?}");
            if let Request::Rs485Rtu { pdu, .. } = r {
                if let Ok(p) = RtuRequest::parse(pdu) {
                    let m = p.emit(&mut out).unwrap();
                    assert_eq!(&out[..m], pdu);
                }
            }
        }
        if let Ok(r) = Reply::parse(&frame) {
            rep_ok += 1;
            if !matches!(r.body, ReplyBody::Version(_)) {
                let mut out = [0u8; 512];
                let n = r.emit(frame.header(), &mut out).unwrap();
                assert_eq!(&out[..n], &b[..total], "{r:?}");
            }
            if let ReplyBody::Rs485Rtu { pdu, .. } = r.body {
                if let Ok(p) = RtuResponse::parse(pdu) {
                    let mut out = [0u8; 512];
                    let m = p.emit(&mut out).unwrap();
                    assert_eq!(&out[..m], pdu);
                }
            }
        }
        let _ = RealReportView::new_checked(&b[..]).map(|v| RealReport::parse(&v));
        let _ = RtuRequest::parse_adu(&b);
        let _ = RtuResponse::parse_adu(&b);
    }
    assert!(req_ok > 1000 && rep_ok > 1000, "{req_ok} {rep_ok}");
}
