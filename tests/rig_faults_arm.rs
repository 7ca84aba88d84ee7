//! The arm's faults over loopback TCP: delayed and stalled replies (measured), an error code
//! raised mid-motion, and dropped connections.

mod rig_support;

use std::io::Read;
use std::time::{Duration, Instant};

use rig_support::*;
use robocap::proto::xarm::cmd::Request;
use robocap::rig::{Device, RigConfig};

fn round_trips(arm: &mut ArmClient, n: usize) -> Vec<Duration> {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            arm.state();
            t.elapsed()
        })
        .collect()
}

#[test]
fn replies_are_delayed_and_stall_as_configured() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.reply_delay_ms = 25.0;
    cfg.faults.arm.reply_jitter_ms = 5.0;
    let delayed = start(cfg);
    let mut cfg = RigConfig {
        seed: 5,
        ..RigConfig::default()
    };
    cfg.faults.arm.stall_p = 0.4;
    cfg.faults.arm.stall_ms = 190.0;
    let stalling = start(cfg);
    let plain = start(RigConfig::default());

    let rtt = round_trips(&mut ArmClient::connect(plain.command_addr()), 10);
    assert!(
        rtt.iter().all(|d| *d < Duration::from_millis(100)),
        "{rtt:?}"
    );

    let rtt = round_trips(&mut ArmClient::connect(delayed.command_addr()), 8);
    for d in &rtt {
        assert!(
            *d >= Duration::from_millis(25) && *d < Duration::from_millis(120),
            "{rtt:?}"
        );
    }
    let c = delayed.link_stats(Device::ArmCommand);
    assert_eq!((c.delayed_units, c.stalls), (8, 0));

    let rtt = round_trips(&mut ArmClient::connect(stalling.command_addr()), 12);
    let stalled = rtt
        .iter()
        .filter(|d| **d >= Duration::from_millis(190))
        .count();
    let quick = rtt
        .iter()
        .filter(|d| **d < Duration::from_millis(120))
        .count();
    assert_eq!(stalled + quick, rtt.len(), "{rtt:?}");
    assert!(stalled >= 1 && quick >= 1, "{rtt:?}");
    assert!(
        rtt.iter().all(|d| *d < Duration::from_millis(400)),
        "{rtt:?}"
    );
    assert_eq!(
        stalling.link_stats(Device::ArmCommand).stalls,
        stalled as u64,
        "every long round trip is one injected stall"
    );
    for r in [delayed, stalling, plain] {
        r.stop().unwrap();
    }
}

#[test]
fn an_error_code_mid_motion_stops_the_arm_until_cleaned() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.error_code = Some(31);
    cfg.faults.arm.error_after_motion_s = 0.3;
    let rig = start(cfg);
    let mut arm = ArmClient::connect(rig.command_addr());
    let reports = ReportReader::connect(rig.report_addr());
    arm.ready_for_velocity();
    let t0 = Instant::now();
    assert_eq!(arm.joint7(0.5, None).0, 0);
    std::thread::sleep(Duration::from_millis(150));
    let (s, err, warn) = arm.err_warn();
    assert_eq!((err, warn), (0, 0), "no error yet");
    assert!(!s.error());
    assert!(
        wait_until(Duration::from_secs(1), || arm.err_warn().1 == 31),
        "error 31 raised"
    );
    let raised = t0.elapsed();
    assert!(
        raised >= Duration::from_millis(280) && raised < Duration::from_millis(700),
        "raised after {raised:?}"
    );
    let (s, _, _) = arm.err_warn();
    assert!(s.error() && s.not_ready(), "status bits: {s:?}");
    assert_eq!(arm.state(), 4);
    let j = arm.joints()[6];
    assert!(
        (j - 0.15).abs() < 0.03,
        "stopped where the error struck: {j}"
    );
    std::thread::sleep(Duration::from_millis(100));
    assert!((arm.joints()[6] - j).abs() < 1e-4, "no motion in error");
    assert!(wait_until(Duration::from_millis(200), || reports
        .last()
        .is_some_and(|r| r.state == 4)));
    assert!(
        arm.joint7(0.5, None).error(),
        "motion refused while in error"
    );

    let s = arm.ack(Request::CleanError);
    assert!(!s.error(), "{s:?}");
    assert_eq!(arm.err_warn().1, 0);
    assert_eq!(arm.state(), 4, "still stopped after clean_error");
    arm.ready_for_velocity();
    assert_eq!(
        arm.joint7(0.2, Some(0.2)).0,
        0,
        "moves again once re-enabled"
    );
    assert_eq!(rig.truth().error_code, 0);
    rig.stop().unwrap();
}

#[test]
fn dropped_connections_close_the_sockets_and_reconnecting_works() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.drop_after_s = Some(0.4);
    cfg.faults.arm.drop_count = 1;
    let rig = start(cfg);
    let mut arm = ArmClient::connect(rig.command_addr());
    let reports = ReportReader::connect(rig.report_addr());
    let t0 = Instant::now();
    assert_eq!(arm.state(), 4);
    // The server closes the socket: a read returns EOF (or a reset) without any request.
    let mut buf = [0u8; 16];
    arm.stream
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let r = arm.stream.read(&mut buf);
    let closed_after = t0.elapsed();
    assert!(matches!(r, Ok(0) | Err(_)), "{r:?}");
    assert!(
        closed_after >= Duration::from_millis(350) && closed_after < Duration::from_millis(1000),
        "closed after {closed_after:?}"
    );
    assert!(arm.try_call(Request::GetState).is_err());
    assert!(
        wait_until(Duration::from_millis(500), || reports.closed()),
        "the report connection is dropped too"
    );
    let c = rig.link_stats(Device::ArmCommand);
    assert_eq!(c.cuts, 1);
    assert_eq!(rig.link_stats(Device::ArmReport).cuts, 1);

    // drop_count = 1: the next connection stays.
    let mut arm = ArmClient::connect(rig.command_addr());
    let reports = ReportReader::connect(rig.report_addr());
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(arm.state(), 4);
    assert!(!reports.closed());
    assert!(reports.count() > 40);
    rig.stop().unwrap();
}
