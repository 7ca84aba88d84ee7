//! The simulated xArm end to end over loopback TCP, with a raw client built on
//! `robocap::proto::xarm`: joint velocity with its duration in the report stream, stop, state
//! codes, and the gripper through register 124.

mod rig_support;

use std::time::{Duration, Instant};

use rig_support::*;
use robocap::proto::xarm::cmd::{ReplyBody, Request};
use robocap::proto::xarm::modbus::{
    gripper_reg, registers_i32, RtuRequest, RtuResponse, GRIPPER_ID, ROBOT_RS485_HOST_ID,
};
use robocap::rig::RigConfig;

#[test]
fn joint_velocity_moves_joint_7_until_its_duration_expires_and_stop_stops() {
    let rig = start(RigConfig::default());
    let mut arm = ArmClient::connect(rig.command_addr());
    let reports = ReportReader::connect(rig.report_addr());
    assert!(wait_until(Duration::from_secs(1), || reports.count() > 0));
    let r = reports.last().unwrap();
    assert_eq!((r.state, r.mode), (4, 0), "powered up stopped, mode 0");

    // Not ready yet: the velocity command is refused with the not-ready bit.
    let s = arm.joint7(0.5, Some(0.5));
    assert!(s.not_ready(), "{s:?}");

    arm.ready_for_velocity();
    // The SDK switches to protocol id 3 after its first report; the rig echoes it.
    arm.protocol = 3;
    assert!(wait_until(Duration::from_secs(1), || reports
        .last()
        .is_some_and(|r| r.mode == 4 && r.state == 2)));
    let a0 = arm.joints()[6];
    let t0 = Instant::now();
    let s = arm.joint7(0.5, Some(0.5));
    assert_eq!(s.0, 0, "accepted");
    assert_eq!(arm.state(), 1, "moving");
    std::thread::sleep(Duration::from_millis(900));

    // The report stream: joint 7 rose at 0.5 rad/s for 0.5 s, then held still.
    let series: Vec<(f64, f32, u8)> = reports
        .reports
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _)| *t >= t0)
        .map(|(t, r)| ((*t - t0).as_secs_f64(), r.joint_angles[6], r.state))
        .collect();
    assert!(series.len() >= 80, "{} reports in 0.9 s", series.len());
    let at = |s: f64| {
        series
            .iter()
            .min_by(|a, b| (a.0 - s).abs().total_cmp(&(b.0 - s).abs()))
            .unwrap()
    };
    let mid = at(0.25);
    assert!((mid.1 - a0 - 0.125).abs() < 0.03, "at 0.25 s: {mid:?}");
    assert_eq!(mid.2, 1, "state moving in the report");
    let end = series.last().unwrap();
    assert!(
        (end.1 - a0 - 0.25).abs() < 0.02,
        "after the duration: {end:?}"
    );
    assert_eq!(end.2, 2, "state back to ready");
    let later = at(0.7);
    assert!(
        (later.1 - end.1).abs() < 1e-4,
        "still after 0.7 s: {later:?} vs {end:?}"
    );
    let truth = rig.truth();
    assert!((truth.wrist_angle_rad as f32 - end.1).abs() < 1e-3);

    // Without a duration the joint runs until set_state(4).
    assert_eq!(arm.joint7(0.4, None).0, 0);
    std::thread::sleep(Duration::from_millis(300));
    let s = arm.ack(Request::SetState(4));
    assert!(s.not_ready(), "stopped: {s:?}");
    assert_eq!(arm.state(), 4);
    let j1 = arm.joints()[6];
    assert!(j1 - end.1 > 0.08, "moved {} rad in 0.3 s", j1 - end.1);
    std::thread::sleep(Duration::from_millis(200));
    assert!(
        (arm.joints()[6] - j1).abs() < 1e-4,
        "stopped by set_state(4)"
    );
    assert!(wait_until(Duration::from_millis(200), || reports
        .last()
        .is_some_and(|r| r.state == 4)));
    assert!(arm.joint7(0.4, None).not_ready(), "stopped: refused");

    // Reports come every 10 ms.
    let times: Vec<Instant> = reports
        .reports
        .lock()
        .unwrap()
        .iter()
        .map(|(t, _)| *t)
        .collect();
    let span = (*times.last().unwrap() - times[0]).as_secs_f64();
    let rate = (times.len() - 1) as f64 / span;
    assert!((85.0..=110.0).contains(&rate), "{rate} reports/s");
    rig.stop().unwrap();
}

#[test]
fn version_state_and_error_codes_answer_like_the_controller() {
    let rig = start(RigConfig::default());
    let mut arm = ArmClient::connect(rig.command_addr());
    let v = arm.ask(Request::GetVersion, |_, b| match b {
        ReplyBody::Version(v) => String::from_utf8(v.to_vec()).unwrap(),
        other => panic!("{other:?}"),
    });
    assert!(v.len() < 40 && v.ends_with("v2.3.0"), "{v}");
    assert_eq!(arm.state(), 4);
    assert_eq!(arm.err_warn().1, 0);
    // Mode changes wait for set_state(0).
    arm.ack(Request::MotionEnable {
        servo: 8,
        enable: true,
    });
    arm.ack(Request::SetMode {
        mode: 4,
        detection: None,
    });
    assert_eq!(rig.truth().arm_mode, 0);
    arm.ack(Request::SetState(0));
    assert_eq!(rig.truth().arm_mode, 4);
    assert_eq!(arm.state(), 2);
    // A bad servo id is refused with the invalid bit.
    let mut raw = [0u8; 32];
    let n = Request::MotionEnable {
        servo: 8,
        enable: true,
    }
    .emit(robocap::proto::xarm::frame::Header::private(99), &mut raw)
    .unwrap();
    raw[7] = 9; // servo 9
    use std::io::{Read, Write};
    arm.stream.write_all(&raw[..n]).unwrap();
    let mut reply = [0u8; 8];
    arm.stream.read_exact(&mut reply).unwrap();
    assert_eq!(&reply[..2], &[0, 99], "trans id echoed");
    assert_ne!(reply[7] & 0x08, 0, "invalid bit");
    rig.stop().unwrap();
}

/// One Modbus RTU request to the gripper through register 124; the RTU response bytes.
fn gripper(arm: &mut ArmClient, req: RtuRequest<'_>) -> Vec<u8> {
    let mut pdu = [0u8; 64];
    let n = req.emit(&mut pdu).unwrap();
    arm.ask(
        Request::Rs485Rtu {
            host_id: ROBOT_RS485_HOST_ID,
            pdu: &pdu[..n],
        },
        |s, b| {
            assert!(!s.invalid(), "{s:?}");
            match b {
                ReplyBody::Rs485Rtu { host_id, pdu } => {
                    assert_eq!(host_id, ROBOT_RS485_HOST_ID);
                    pdu.to_vec()
                }
                other => panic!("{other:?}"),
            }
        },
    )
}

fn gripper_pos(arm: &mut ArmClient) -> i32 {
    let rsp = gripper(
        arm,
        RtuRequest::ReadHolding {
            slave: GRIPPER_ID,
            addr: gripper_reg::CURR_POS,
            count: 2,
        },
    );
    match RtuResponse::parse(&rsp).unwrap() {
        RtuResponse::ReadHolding { values, .. } => registers_i32(values).unwrap(),
        other => panic!("{other:?}"),
    }
}

#[test]
fn gripper_commands_through_register_124_drive_the_worlds_gripper() {
    let rig = start(RigConfig::default());
    let mut arm = ArmClient::connect(rig.command_addr());
    // The SDK's check first: tool bus at 2 Mbaud (index 11).
    let baud = arm.ask(
        Request::ToolRead16 {
            host_id: ROBOT_RS485_HOST_ID,
            addr: 0x0A0B,
        },
        |_, b| match b {
            ReplyBody::ToolRead16(v) => v,
            other => panic!("{other:?}"),
        },
    );
    assert_eq!(baud, 11);
    let closed = rig.truth().gripper_opening_mm;
    let p0 = gripper_pos(&mut arm);
    assert!(
        (p0 as f64 / 10.0 - closed).abs() < 0.2,
        "{p0} pulses vs {closed} mm"
    );

    let enable = 1u16.to_be_bytes();
    let rsp = gripper(
        &mut arm,
        RtuRequest::WriteMultiple {
            slave: GRIPPER_ID,
            addr: gripper_reg::CON_EN,
            values: &enable,
        },
    );
    assert!(matches!(
        RtuResponse::parse(&rsp).unwrap(),
        RtuResponse::WriteMultiple { count: 1, .. }
    ));
    let target = 750i32.to_be_bytes();
    gripper(
        &mut arm,
        RtuRequest::WriteMultiple {
            slave: GRIPPER_ID,
            addr: gripper_reg::TARGET_POS,
            values: &target,
        },
    );
    assert!(
        wait_until(Duration::from_secs(4), || (rig.truth().gripper_opening_mm
            - 75.0)
            .abs()
            < 0.5),
        "the world's gripper opened to 75 mm: {}",
        rig.truth().gripper_opening_mm
    );
    assert!((gripper_pos(&mut arm) - 750).abs() <= 5);
    // An unknown register is a Modbus exception, not silence.
    let rsp = gripper(
        &mut arm,
        RtuRequest::ReadHolding {
            slave: GRIPPER_ID,
            addr: 0x4444,
            count: 1,
        },
    );
    assert!(matches!(
        RtuResponse::parse(&rsp).unwrap(),
        RtuResponse::Exception { code: 2, .. }
    ));
    assert!(
        closed < 70.0,
        "started closed on the container ({closed} mm)"
    );
    rig.stop().unwrap();
}
