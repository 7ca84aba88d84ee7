//! Every serial fault of the rig, seen through the real pty and the protocol's decoders:
//! dropped and corrupted bytes, stuck and saturated electrodes, a Teensy that vanishes and
//! comes back, scale overload and garbage lines.

mod rig_support;

use std::time::Duration;

use rig_support::*;
use robocap::proto::scale::{NotReading, ScaleLine, HX711_BAUD};
use robocap::rig::scale::OVERLOAD_G;
use robocap::rig::teensy::SATURATED;
use robocap::rig::{Device, RigConfig, Window};

#[test]
fn dropped_and_corrupted_bytes_show_in_the_decoders_stats() {
    let mut cfg = RigConfig {
        seed: 11,
        ..RigConfig::default()
    };
    cfg.faults.teensy0.drop_p = 0.01;
    cfg.faults.teensy1.corrupt_p = 0.01;
    let rig = start(cfg);
    let reads: Vec<(Vec<u8>, u64)> = std::thread::scope(|scope| {
        let readers: Vec<_> = (0..2)
            .map(|jaw| {
                let rig = &rig;
                scope.spawn(move || {
                    let mut port = open_serial(rig.teensy_path(jaw), 115_200);
                    let (bytes, _, steps) =
                        read_counting_steps(rig, &mut *port, Duration::from_secs(1));
                    (bytes, steps)
                })
            })
            .collect();
        readers.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let sent = |jaw: usize| reads[jaw].1 / 10;
    let bytes: Vec<&Vec<u8>> = reads.iter().map(|(b, _)| b).collect();

    // Lost bytes: frames shorter than 17 bytes are discarded and the timestamps show the gaps.
    let (frames, dec) = decode_teensy(bytes[0]);
    let s = dec.stats();
    let c = rig.link_stats(Device::Teensy0);
    assert!(c.dropped_bytes >= 5, "{c:?}");
    assert_eq!(c.corrupted_bytes, 0);
    assert!(s.bytes_dropped > 0 && s.resyncs > 0, "{s:?}");
    assert!(s.frames_missed > 0 && s.timestamp_gaps > 0, "{s:?}");
    assert!(
        frames.len() as u64 * 100 < sent(0) * 98 && frames.len() as u64 * 10 > sent(0) * 6,
        "{} of {} frames",
        frames.len(),
        sent(0)
    );
    // Frames lost = those the decoder counted missing (plus the first and last partials).
    assert!(
        (frames.len() as u64 + s.frames_missed).abs_diff(sent(0)) <= 4,
        "{} + {} missed of {}",
        frames.len(),
        s.frames_missed,
        sent(0)
    );

    // Altered bytes: no byte is lost, but a corrupted header or timestamp makes the decoder
    // reject a candidate and resynchronise.
    let (frames, dec) = decode_teensy(bytes[1]);
    let s = dec.stats();
    let c = rig.link_stats(Device::Teensy1);
    assert!(c.corrupted_bytes >= 5, "{c:?}");
    assert_eq!(c.dropped_bytes, 0);
    assert!(s.candidates_rejected + s.bytes_dropped > 0, "{s:?}");
    assert!(
        frames.len() as u64 * 10 >= sent(1) * 6,
        "{} of {} frames",
        frames.len(),
        sent(1)
    );
    rig.stop().unwrap();
}

#[test]
fn stuck_and_saturated_electrodes_read_constant() {
    let mut cfg = RigConfig::default();
    cfg.faults.electrodes.stuck = vec![1];
    cfg.faults.electrodes.saturated = vec![8];
    let rig = start(cfg);
    let mut p0 = open_serial(rig.teensy_path(0), 115_200);
    let mut p1 = open_serial(rig.teensy_path(1), 115_200);
    let (b0, _) = read_for(&mut *p0, Duration::from_millis(600));
    let (b1, _) = read_for(&mut *p1, Duration::from_millis(300));
    let (f0, _) = decode_teensy(&b0);
    let (f1, _) = decode_teensy(&b1);
    assert!(f0.len() > 40 && f1.len() > 20);
    let e1: std::collections::BTreeSet<u16> = f0.iter().map(|f| f.counts[1]).collect();
    assert_eq!(e1.len(), 1, "e1 stuck: {e1:?}");
    let e0: std::collections::BTreeSet<u16> = f0.iter().map(|f| f.counts[0]).collect();
    assert!(e0.len() > 1, "e0 is healthy and noisy");
    assert!(f1.iter().all(|f| f.counts[3] == SATURATED), "e8 saturated");
    assert!(f1.iter().all(|f| f.counts[2] < SATURATED), "e7 is healthy");
    rig.stop().unwrap();
}

#[test]
fn a_vanished_teensy_fails_its_reader_and_comes_back() {
    let mut cfg = RigConfig::default();
    cfg.faults.teensy1.vanish = vec![Window {
        at_s: 0.8,
        for_s: 0.7,
    }];
    let rig = start(cfg);
    let path = rig.teensy_path(1).to_owned();
    let mut port = open_serial(&path, 115_200);
    let (bytes, err) = read_for(&mut *port, Duration::from_secs(3));
    let gone_at = rig.time_s();
    let err = err.expect("the read fails when the device vanishes");
    assert!(
        (0.8..1.5).contains(&gone_at),
        "read ended at rig time {gone_at} s: {err}"
    );
    let (frames, _) = decode_teensy(&bytes);
    assert!(
        frames.len() >= 50,
        "{} frames before vanishing",
        frames.len()
    );
    drop(port);
    assert!(
        wait_until(Duration::from_millis(300), || std::fs::symlink_metadata(
            &path
        )
        .is_err()),
        "the symlink goes with the device"
    );
    assert!(rig.teensy_pty(1).is_none());
    assert!(serialport::new(path.to_string_lossy(), 115_200)
        .open()
        .is_err());
    assert!(
        wait_until(Duration::from_secs(2), || path.exists()),
        "the device comes back"
    );
    let back_at = rig.time_s();
    assert!((1.45..2.2).contains(&back_at), "back at {back_at} s");
    let mut port = open_serial(&path, 115_200);
    let (bytes, err) = read_for(&mut *port, Duration::from_millis(400));
    assert!(err.is_none(), "{err:?}");
    let (frames, dec) = decode_teensy(&bytes);
    assert!(
        frames.len() >= 35,
        "{} frames after coming back",
        frames.len()
    );
    assert_eq!(dec.stats().candidates_rejected, 0);
    let c = rig.link_stats(Device::Teensy1);
    assert_eq!((c.vanishes, c.returns), (1, 1));
    assert!(c.vanished_bytes >= 17 * 60, "{c:?}");
    assert_eq!(rig.link_stats(Device::Teensy0).vanishes, 0);
    rig.stop().unwrap();
}

#[test]
fn scale_overload_and_garbage_lines() {
    let mut cfg = RigConfig {
        seed: 3,
        ..RigConfig::default()
    };
    cfg.faults.scale.garbage_p = 0.3;
    cfg.faults.scale.overload = vec![Window {
        at_s: 0.8,
        for_s: 0.5,
    }];
    let rig = start(cfg);
    let mut port = open_serial(rig.scale_path(), HX711_BAUD);
    let (bytes, err) = read_for(&mut *port, Duration::from_millis(1900));
    assert!(err.is_none(), "{err:?}");
    let (lines, dec) = decode_scale(&bytes);
    let mut overloads = 0;
    let mut normal = 0;
    let mut garbage = 0;
    for l in &lines {
        match l {
            ScaleLine::Reading(r) if (r.grams - OVERLOAD_G).abs() < 0.1 => overloads += 1,
            ScaleLine::Reading(r) => {
                assert!(r.grams.abs() < 5.0, "{r:?}");
                normal += 1
            }
            ScaleLine::Other(NotReading::Garbage | NotReading::Malformed { .. }) => garbage += 1,
            ScaleLine::Other(NotReading::Banner) => {}
            other => panic!("{other:?}"),
        }
    }
    assert!(garbage >= 2, "{garbage} garbage lines of {}", lines.len());
    assert!(
        (1..=5).contains(&overloads),
        "{overloads} overload readings"
    );
    assert!(normal >= 5, "{normal} normal readings");
    assert_eq!(dec.stats().lines as usize, lines.len());
    rig.stop().unwrap();
}
