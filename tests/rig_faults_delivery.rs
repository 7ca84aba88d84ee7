//! The rig's faults of a busy lab PC, each alone, seen through the real pty or socket and the
//! protocol's decoders: Teensy delivery stalls (late frames with their sampling stamps),
//! garbage bursts inside frames (counted byte for byte), scale lines batched into one read,
//! an arm that stops mid-tilt, and a wrist that starts tilted.

mod rig_support;

use std::time::{Duration, Instant};

use rig_support::*;
use robocap::proto::scale::{ScaleLine, HX711_BAUD};
use robocap::proto::teensy::{TeensyDecoder, TeensyFrame};
use robocap::rig::{Device, RigConfig, Window};
use serialport::SerialPort;

/// Every read of `port` for `dur`, with when it returned.
fn reads_for(port: &mut dyn SerialPort, dur: Duration) -> Vec<(Instant, Vec<u8>)> {
    let end = Instant::now() + dur;
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while Instant::now() < end {
        match port.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => out.push((Instant::now(), buf[..n].to_vec())),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    out
}

/// Frames decoded from `reads`, each with the arrival time of the read that completed it.
fn frames_by_arrival(reads: &[(Instant, Vec<u8>)]) -> (Vec<(Instant, TeensyFrame)>, TeensyDecoder) {
    let mut dec = TeensyDecoder::default();
    let mut frames = Vec::new();
    for (at, bytes) in reads {
        dec.feed(bytes, |d| frames.push((*at, d.frame)));
    }
    (frames, dec)
}

#[test]
fn a_delivery_stall_writes_every_held_frame_at_once_with_its_sampling_stamp() {
    let mut cfg = RigConfig::default();
    cfg.faults.teensy0.stall = vec![Window {
        at_s: 0.6,
        for_s: 0.3,
    }];
    let rig = start(cfg);
    let mut port = open_serial(rig.teensy_path(0), 115_200);
    let reads = reads_for(&mut *port, Duration::from_millis(1400));
    let (frames, dec) = frames_by_arrival(&reads);
    let s = dec.stats();
    assert!(frames.len() > 100, "{} frames", frames.len());
    // Every frame arrives, late or not: the stamps step by 10 ms throughout.
    assert_eq!(
        (s.timestamp_gaps, s.frames_missed, s.bytes_dropped),
        (0, 0, 0),
        "{s:?}"
    );
    for w in frames.windows(2) {
        let step = w[1].1.micros.wrapping_sub(w[0].1.micros);
        assert!((9_800..=10_200).contains(&step), "step {step} us");
    }
    // The longest silence of the port is the stall; what ends it is one burst of frames
    // whose stamps span the stall: sampled on time, delivered late.
    let (i, gap) = reads
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i + 1, w[1].0 - w[0].0))
        .max_by_key(|(_, g)| *g)
        .unwrap();
    assert!(
        gap >= Duration::from_millis(250) && gap < Duration::from_millis(400),
        "longest silence {gap:?}"
    );
    let burst_at = reads[i].0;
    let burst: Vec<&TeensyFrame> = frames
        .iter()
        .filter(|(at, _)| at.duration_since(burst_at) < Duration::from_millis(3))
        .filter(|(at, _)| *at >= burst_at)
        .map(|(_, f)| f)
        .collect();
    assert!(
        (28..=33).contains(&burst.len()),
        "{} frames in the burst (one write of ~30)",
        burst.len()
    );
    let span_us = burst.last().unwrap().micros.wrapping_sub(burst[0].micros);
    assert!(
        (270_000..=320_000).contains(&span_us),
        "the burst's stamps span {span_us} us"
    );
    let c = rig.link_stats(Device::Teensy0);
    assert_eq!(c.stalls, 1, "{c:?}");
    assert!((28..=31).contains(&c.stalled_units), "{c:?}");
    assert!((295_000..=340_000).contains(&c.longest_stall_us), "{c:?}");
    assert_eq!(rig.link_stats(Device::Teensy1).stalls, 0);
    rig.stop().unwrap();
}

#[test]
fn random_delivery_stalls_lose_nothing() {
    let mut cfg = RigConfig {
        seed: 3,
        ..RigConfig::default()
    };
    cfg.faults.teensy1.stall_per_s = 3.0;
    let rig = start(cfg);
    let mut port = open_serial(rig.teensy_path(1), 115_200);
    let reads = reads_for(&mut *port, Duration::from_millis(2000));
    let (frames, dec) = frames_by_arrival(&reads);
    let s = dec.stats();
    assert_eq!((s.timestamp_gaps, s.bytes_dropped), (0, 0), "{s:?}");
    assert!(frames.len() > 120, "{}", frames.len());
    let c = rig.link_stats(Device::Teensy1);
    assert!(c.stalls >= 2, "{c:?}");
    // Default lengths 50-300 ms: 5-30 frames held each.
    assert!(c.stalled_units >= 5 * (c.stalls - 1), "{c:?}");
    assert!(c.longest_stall_us <= 320_000, "{c:?}");
    let gaps = reads
        .windows(2)
        .filter(|w| w[1].0 - w[0].0 >= Duration::from_millis(45))
        .count() as u64;
    assert!(
        gaps + 1 >= c.stalls && gaps <= c.stalls + 1,
        "{gaps} silences, {c:?}"
    );
    rig.stop().unwrap();
}

#[test]
fn garbage_bursts_inside_frames_are_counted_byte_for_byte() {
    let mut cfg = RigConfig {
        seed: 8,
        ..RigConfig::default()
    };
    let t = &mut cfg.faults.teensy0;
    t.garbage_frame_p = 0.1;
    // Nothing reaches the pty before 0.4 s: the reader, open by then, sees every unit sent.
    t.stall = vec![Window {
        at_s: 0.0,
        for_s: 0.4,
    }];
    let rig = start(cfg);
    let stats = rig.live_link_stats(Device::Teensy0);
    let mut port = serialport::new(rig.teensy_path(0).to_string_lossy(), 115_200)
        .timeout(Duration::from_millis(50))
        .open()
        .unwrap();
    assert!(rig.time_s() < 0.35, "opened before the first write");
    let reads = reads_for(&mut *port, Duration::from_millis(1500));
    rig.stop().unwrap();
    // Final counts: the rig wrote exactly what its Teensy sent plus what was inserted.
    let c = stats.counts();
    assert_eq!(
        c.unread_bytes + c.overflow_bytes + c.dropped_bytes,
        0,
        "{c:?}"
    );
    assert_eq!(c.bytes, 17 * c.units);
    assert_eq!(c.written_bytes, c.bytes + c.inserted_bytes, "{c:?}");
    assert!(c.garbage_bursts >= 8, "{c:?}");
    assert!(c.inserted_bytes >= c.garbage_bursts && c.inserted_bytes <= 16 * c.garbage_bursts);

    // The reader got all of it but what the pty held when the rig closed it.
    let got: Vec<u8> = reads.iter().flat_map(|(_, b)| b.clone()).collect();
    let n = got.len() as u64;
    assert!(
        n <= c.written_bytes && c.written_bytes - n <= 3 * 33,
        "{n} of {c:?}"
    );
    let (frames, dec) = frames_by_arrival(&reads);
    let s = dec.stats();
    // Every inserted byte is outside the frames the decoder delivered (but those of the few
    // units lost at the close), and no frame that arrived whole is lost.
    let not_delivered = n - 17 * s.frames;
    assert!(
        not_delivered + 3 * 16 >= c.inserted_bytes,
        "{s:?} {c:?}, {n} bytes"
    );
    assert!(
        frames.len() as u64 + s.frames_missed + 3 >= c.units - c.garbage_bursts,
        "{s:?} {c:?}"
    );
    for (_, f) in &frames {
        assert!(f.counts.iter().all(|&x| x > 0 && x < u16::MAX), "{f:?}");
    }
}

#[test]
fn batched_scale_lines_arrive_in_one_read() {
    let mut cfg = RigConfig::default();
    cfg.faults.scale.batch_lines = 3;
    let rig = start(cfg);
    let mut port = open_serial(rig.scale_path(), HX711_BAUD);
    let reads = reads_for(&mut *port, Duration::from_millis(2000));
    let lines_per_read: Vec<usize> = reads
        .iter()
        .map(|(_, b)| b.windows(2).filter(|w| w == b"\r\n").count())
        .collect();
    // The banner comes on its own at open, then reads of three lines each.
    let batched = lines_per_read.iter().filter(|&&n| n == 3).count();
    assert!(batched >= 4, "lines per read: {lines_per_read:?}");
    assert!(
        lines_per_read.iter().skip(1).all(|&n| n == 3 || n == 0),
        "lines per read: {lines_per_read:?}"
    );
    // Reads come about 0.3 s apart, not 0.1.
    let data: Vec<Instant> = reads
        .iter()
        .zip(&lines_per_read)
        .filter(|(_, &n)| n == 3)
        .map(|((at, _), _)| *at)
        .collect();
    for w in data.windows(2) {
        let d = w[1] - w[0];
        assert!(d >= Duration::from_millis(230), "{d:?}");
    }
    let bytes: Vec<u8> = reads.iter().flat_map(|(_, b)| b.clone()).collect();
    let (lines, _) = decode_scale(&bytes);
    let readings = lines
        .iter()
        .filter(|l| matches!(l, ScaleLine::Reading(_)))
        .count();
    assert_eq!(readings, 3 * batched, "every batched line is a reading");
    let c = rig.link_stats(Device::Scale);
    assert!(
        c.batches >= batched as u64 && c.batched_units == 3 * c.batches,
        "{c:?}"
    );
    rig.stop().unwrap();
}

#[test]
fn the_arm_stops_mid_tilt_and_reports_state_4() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.stop_after_motion_s = Some(0.3);
    let rig = start(cfg);
    let mut arm = ArmClient::connect(rig.command_addr());
    let reports = ReportReader::connect(rig.report_addr());
    arm.ready_for_velocity();
    let t0 = Instant::now();
    assert_eq!(arm.joint7(0.5, None).0, 0);
    std::thread::sleep(Duration::from_millis(150));
    assert_eq!(arm.state(), 1, "moving");
    assert!(
        wait_until(Duration::from_secs(1), || arm.state() == 4),
        "stopped"
    );
    let stopped = t0.elapsed();
    assert!(
        stopped >= Duration::from_millis(280) && stopped < Duration::from_millis(700),
        "stopped after {stopped:?}"
    );
    let (s, err, warn) = arm.err_warn();
    assert_eq!((err, warn), (0, 0), "a stop, not an error");
    assert!(s.not_ready() && !s.error(), "{s:?}");
    let j = arm.joints()[6];
    assert!((j - 0.15).abs() < 0.03, "stopped where it stood: {j} rad");
    std::thread::sleep(Duration::from_millis(150));
    assert!(
        (arm.joints()[6] - j).abs() < 1e-4,
        "no motion after the stop"
    );
    assert!(
        wait_until(Duration::from_millis(200), || reports.last().is_some_and(
            |r| r.state == 4 && (r.joint_angles[6] - j).abs() < 1e-3
        )),
        "the reports say state 4 at the same angle: {:?}",
        reports.last()
    );
    assert!(
        arm.joint7(0.5, None).not_ready(),
        "motion refused while stopped"
    );
    assert_eq!(rig.truth().arm_state, 4);
    assert!(rig.truth().wrist_velocity_rad_s == 0.0);
    rig.stop().unwrap();
}

#[test]
fn the_wrist_can_start_tilted() {
    let mut cfg = RigConfig::default();
    cfg.world.initial_wrist_deg = Some(20.0);
    let rig = start(cfg);
    let mut arm = ArmClient::connect(rig.command_addr());
    let reports = ReportReader::connect(rig.report_addr());
    let want = 20f32.to_radians();
    assert!((arm.joints()[6] - want).abs() < 1e-3, "{:?}", arm.joints());
    assert!(wait_until(Duration::from_millis(300), || reports
        .last()
        .is_some_and(|r| (r.joint_angles[6] - want).abs() < 1e-3)));
    let t = rig.truth();
    assert!((t.wrist_angle_rad - want as f64).abs() < 1e-3, "{t:?}");
    assert_eq!(t.poured_g, 0.0, "20 deg is below the lip: nothing spilt");
    // Reads are unharmed: the stream flows as ever.
    let mut port = open_serial(rig.teensy_path(0), 115_200);
    let (bytes, err) = read_for(&mut *port, Duration::from_millis(300));
    assert!(err.is_none());
    assert!(decode_teensy(&bytes).0.len() >= 20);
    let upright = start(RigConfig::default());
    assert_eq!(ArmClient::connect(upright.command_addr()).joints()[6], 0.0);
    upright.stop().unwrap();
    rig.stop().unwrap();
}
