//! The reader threads of `robocap::io` end to end: the virtual rig's ptys (or a pty of our own)
//! opened by path through `io::serial`, bytes decoded by `robocap::proto`, samples taken from
//! the rtrb rings the control thread would drain.

mod rig_support;

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_support::{start, wait_until};
use robocap::io::scale_reader::{spawn_scale_reader, ScaleReaderConfig};
use robocap::io::teensy_reader::{
    spawn_teensy_reader, TeensyFormat, TeensyReader, TeensyReaderConfig,
};
use robocap::io::ScaleSample;
use robocap::rig::{RigConfig, RigHandle, Window};
use robocap::rng::Rng;
use robocap_controller::JawSample;
use serialport::{SerialPort as _, TTYPort};

fn drain<T>(c: &mut rtrb::Consumer<T>) -> Vec<T> {
    std::iter::from_fn(|| c.pop().ok()).collect()
}

/// Spawns binary readers for the rig's jaws, rings of `cap` samples.
fn jaw_readers(
    rig: &RigHandle,
    cap: usize,
    stop: &Arc<AtomicBool>,
) -> Vec<(TeensyReader, rtrb::Consumer<JawSample>)> {
    (0..2u8)
        .map(|jaw| {
            let (p, c) = rtrb::RingBuffer::new(cap);
            let mut cfg = TeensyReaderConfig::new(jaw, rig.teensy_path(jaw.into()));
            cfg.reopen_every = Duration::from_millis(50);
            (spawn_teensy_reader(cfg, p, stop.clone()).expect("spawn"), c)
        })
        .collect()
}

/// Asserts that every micros step is a whole number of 10 ms periods, within the decoder's
/// tolerance; returns the number of steps that were more than one period.
fn assert_period_multiples(jaw: usize, samples: &[JawSample]) -> usize {
    let mut gaps = 0;
    for w in samples.windows(2) {
        let step = w[1].micros.wrapping_sub(w[0].micros);
        let k = (step + 5_000) / 10_000;
        assert!(
            k >= 1 && step.abs_diff(k * 10_000) <= 2_600,
            "teensy{jaw}: micros step {step} us is no whole number of periods"
        );
        if k > 1 {
            gaps += 1;
            assert_eq!(w[1].missed_before, k - 1, "teensy{jaw}: step {step} us");
        }
    }
    gaps
}

#[test]
fn both_jaw_readers_deliver_100_hz_with_increasing_stamps() {
    let rig = start(RigConfig::default());
    let stop = Arc::new(AtomicBool::new(false));
    let mut readers = jaw_readers(&rig, 1024, &stop);
    let steps0 = rig.world_stats().steps;
    std::thread::sleep(Duration::from_secs(1));
    let steps = rig.world_stats().steps - steps0;
    stop.store(true, Ordering::Relaxed);
    assert!(steps >= 500, "the world ran {steps} ms in 1 s");
    for (jaw, (reader, consumer)) in readers.drain(..).enumerate() {
        assert!(
            wait_until(Duration::from_millis(100), || reader.is_finished()),
            "teensy{jaw}: the shared stop flag ends the thread"
        );
        let report = reader.stop_and_join();
        let samples = drain(&mut { consumer });
        let n = samples.len();
        assert!(
            n.abs_diff(steps as usize / 10) <= 5,
            "teensy{jaw}: {n} samples while the world ran {steps} ms"
        );
        let c = report.counts;
        assert!(!report.panicked);
        assert_eq!(c.frames, n as u64);
        assert_eq!((c.ring_full, c.read_errors, c.reopens), (0, 0, 0), "{c:?}");
        assert_eq!(c.candidates_rejected, 0, "teensy{jaw}: {c:?}");
        assert!(c.bytes_dropped <= 17, "teensy{jaw}: {c:?}");
        for s in &samples {
            assert_eq!(s.jaw as usize, jaw);
            assert_eq!(s.missed_before, 0);
            for &count in &s.counts {
                assert!((100..60_000).contains(&count), "teensy{jaw}: count {count}");
            }
        }
        for w in samples.windows(2) {
            let step = w[1].micros.wrapping_sub(w[0].micros);
            assert!(
                (9_850..=10_150).contains(&step),
                "teensy{jaw}: micros step {step} us"
            );
            assert!(w[1].received_ns >= w[0].received_ns, "teensy{jaw}");
        }
        // The host's stamps follow the firmware's clock (loosely: a loaded machine reads late).
        let (first, last) = (samples[0], samples[n - 1]);
        let host_us = (last.received_ns - first.received_ns) / 1_000;
        let board_us = u64::from(last.micros.wrapping_sub(first.micros));
        assert!(
            host_us.abs_diff(board_us) < 100_000,
            "teensy{jaw}: host {host_us} us, board {board_us} us"
        );
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["jaw"], jaw);
        assert_eq!(json["format"], "binary");
        assert_eq!(json["frames"], n);
    }
    rig.stop().unwrap();
}

#[test]
fn damaged_bytes_are_resynced_and_counted() {
    let mut cfg = RigConfig {
        seed: 23,
        ..RigConfig::default()
    };
    cfg.faults.teensy_mut(0).corrupt_p = 0.02;
    cfg.faults.teensy_mut(1).drop_p = 0.02;
    let rig = start(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let readers = jaw_readers(&rig, 1024, &stop);
    let steps0 = rig.world_stats().steps;
    std::thread::sleep(Duration::from_millis(1500));
    let sent = (rig.world_stats().steps - steps0) / 10;
    for (jaw, (reader, mut consumer)) in readers.into_iter().enumerate() {
        let report = reader.stop_and_join();
        let samples = drain(&mut consumer);
        let c = report.counts;
        // About 30 % of the frames are hit; most of the rest come through.
        assert!(
            samples.len() as u64 >= sent / 2,
            "teensy{jaw}: {} of {sent} frames: {c:?}",
            samples.len()
        );
        assert_eq!(c.frames, samples.len() as u64);
        assert!(c.resyncs > 0 && c.bytes_dropped > 0, "teensy{jaw}: {c:?}");
        let gaps = assert_period_multiples(jaw, &samples);
        assert_eq!(c.timestamp_gaps, gaps as u64, "teensy{jaw}: {c:?}");
        let missed: u64 = samples.iter().map(|s| u64::from(s.missed_before)).sum();
        assert_eq!(c.frames_missed, missed);
        if jaw == 1 {
            // Lost bytes shorten frames: those frames are gone and the timestamps say so.
            assert!(gaps > 0 && c.frames_missed > 0, "{c:?}");
            assert!(
                c.frames + c.frames_missed + 10 >= sent,
                "delivered {} + missed {} of {sent}",
                c.frames,
                c.frames_missed
            );
        }
    }
    rig.stop().unwrap();
}

#[test]
fn a_vanished_teensy_is_reopened_and_frames_resume() {
    let mut cfg = RigConfig::default();
    cfg.faults.teensy_mut(1).vanish = vec![Window {
        at_s: 0.5,
        for_s: 0.4,
    }];
    let rig = start(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (p, mut consumer) = rtrb::RingBuffer::new(1024);
    let mut tc = TeensyReaderConfig::new(1, rig.teensy_path(1));
    tc.reopen_every = Duration::from_millis(50);
    let reader = spawn_teensy_reader(tc, p, stop.clone()).expect("spawn");
    assert!(rig.time_s() < 0.5, "spawned before the window");
    let stats = reader.stats().clone();
    assert!(
        wait_until(Duration::from_secs(3), || stats.port.reopens.get() >= 1),
        "reopened: {:?}",
        stats.counts()
    );
    let after_reopen = stats.frames.get();
    assert!(
        wait_until(Duration::from_secs(2), || stats.frames.get()
            >= after_reopen + 20),
        "frames resume: {:?}",
        stats.counts()
    );
    assert!(stats.connected());
    let report = reader.stop_and_join();
    let c = report.counts;
    assert_eq!((c.read_errors, c.reopens), (1, 1), "{c:?}");
    assert!(c.open_failures >= 1, "the symlink is gone a while: {c:?}");
    let samples = drain(&mut consumer);
    let outage = samples
        .windows(2)
        .map(|w| w[1].received_ns - w[0].received_ns)
        .max()
        .unwrap();
    assert!(outage >= 300_000_000, "a gap of {outage} ns in the stamps");
    let i = samples
        .windows(2)
        .position(|w| w[1].received_ns - w[0].received_ns == outage)
        .unwrap();
    assert!(i >= 30, "{i} frames before the outage");
    assert!(samples.len() - i > 20, "frames after it");
    // The board's clock ran on while it was gone.
    let gone_us = samples[i + 1].micros.wrapping_sub(samples[i].micros);
    assert!(gone_us >= 300_000, "{gone_us} us");
    rig.stop().unwrap();
}

#[test]
fn a_full_ring_is_counted_and_the_reader_runs_on() {
    let rig = start(RigConfig::default());
    let stop = Arc::new(AtomicBool::new(false));
    let (p, mut consumer) = rtrb::RingBuffer::new(4);
    let reader =
        spawn_teensy_reader(TeensyReaderConfig::new(0, rig.teensy_path(0)), p, stop).unwrap();
    let stats = reader.stats().clone();
    assert!(
        wait_until(Duration::from_secs(2), || stats.ring_full.get() >= 20),
        "{:?}",
        stats.counts()
    );
    assert!(!reader.is_finished());
    let first = drain(&mut consumer);
    assert_eq!(first.len(), 4, "the ring keeps the first samples");
    // Room again: newer samples arrive.
    assert!(wait_until(Duration::from_secs(1), || consumer.slots() > 0));
    let report = reader.stop_and_join();
    let c = report.counts;
    assert_eq!(c.frames, c.ring_full + 4 + consumer.slots() as u64);
    assert_eq!(c.read_errors, 0);
    let newer = drain(&mut consumer);
    assert!(newer[0].micros.wrapping_sub(first[3].micros) > 100_000);
    rig.stop().unwrap();
}

#[test]
fn the_scale_reader_gets_10_readings_a_second_and_skips_the_banner() {
    let rig = start(RigConfig::default());
    let stop = Arc::new(AtomicBool::new(false));
    let (p, mut consumer) = rtrb::RingBuffer::<ScaleSample>::new(256);
    let reader = spawn_scale_reader(ScaleReaderConfig::new(rig.scale_path()), p, stop).unwrap();
    let steps0 = rig.world_stats().steps;
    std::thread::sleep(Duration::from_millis(1300));
    let steps = rig.world_stats().steps - steps0;
    let report = reader.stop_and_join();
    let c = report.counts;
    let samples = drain(&mut consumer);
    // 0.2 s of boot after the open, then one reading per 100 world steps.
    let expected = (steps as usize).saturating_sub(200) / 100;
    assert!(
        samples.len().abs_diff(expected) <= 2,
        "{} readings while the world ran {steps} ms: {c:?}",
        samples.len()
    );
    assert_eq!(c.readings, samples.len() as u64);
    assert_eq!((c.banners, c.not_readings, c.bad_lines), (1, 1, 0), "{c:?}");
    assert_eq!(c.lines, c.readings + 1);
    assert_eq!((c.ring_full, c.read_errors), (0, 0));
    for s in &samples {
        assert!(s.grams.abs() < 5.0, "{} g with nothing poured", s.grams);
    }
    let span_ms = (samples[samples.len() - 1].received_ns - samples[0].received_ns) / 1_000_000;
    let per = span_ms / (samples.len() as u64 - 1);
    assert!((70..=140).contains(&per), "{per} ms between readings");
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["banners"], 1);
    rig.stop().unwrap();
}

/// A pty of our own: the master to write, the slave's path for a reader.
fn pty() -> (TTYPort, PathBuf) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = PathBuf::from(slave.name().expect("slave name"));
    // The pair's slave is exclusive; the reader opens its own.
    drop(slave);
    (master, path)
}

fn text_reader(
    path: PathBuf,
    cap: usize,
) -> (TeensyReader, rtrb::Consumer<JawSample>, Arc<AtomicBool>) {
    let stop = Arc::new(AtomicBool::new(false));
    let (p, c) = rtrb::RingBuffer::new(cap);
    let mut cfg = TeensyReaderConfig::new(1, path);
    cfg.format = TeensyFormat::Text;
    let reader = spawn_teensy_reader(cfg, p, stop.clone()).expect("spawn");
    (reader, c, stop)
}

#[test]
fn the_text_variant_is_read_from_a_pty() {
    let (mut master, path) = pty();
    let (reader, mut consumer, _stop) = text_reader(path, 64);
    let before_ns = robocap_rt::now_ns();
    master
        .write_all(
            b"c1,c2,c3,c4,c5\r\n\
              101,202,303,404,65535\r\n\
              7,1000,10,20,30,40,50\n\
              8,11000,11,21,31,41,51\n\
              bad\xFFline\n\
              10,31000,12,22,32,42,52\r\n\
              1,2,3\n",
        )
        .unwrap();
    let stats = reader.stats().clone();
    assert!(
        wait_until(Duration::from_secs(2), || stats.frames.get() >= 4
            && stats.lines_rejected.get() >= 3),
        "{:?}",
        stats.counts()
    );
    let report = reader.stop_and_join();
    let s = drain(&mut consumer);
    assert_eq!(s.len(), 4, "{s:?}");
    assert_eq!(s[0].counts, [101, 202, 303, 404, 65535]);
    // Five fields, no timestamp: the host's micros.
    let host_us = (s[0].received_ns / 1_000) as u32;
    assert_eq!(s[0].micros, host_us);
    assert!(s[0].received_ns >= before_ns);
    assert_eq!((s[1].micros, s[1].counts), (1000, [10, 20, 30, 40, 50]));
    assert_eq!((s[2].micros, s[2].missed_before), (11000, 0));
    assert_eq!((s[3].micros, s[3].missed_before), (31000, 1), "seq 9 lost");
    assert!(s.iter().all(|x| x.jaw == 1));
    let c = report.counts;
    assert_eq!(c.frames, 4);
    assert_eq!(c.lines_rejected, 3, "header, garbage, three fields: {c:?}");
    assert_eq!((c.seq_gaps, c.frames_missed, c.timestamp_gaps), (1, 1, 1));
    assert_eq!(
        c.bytes_dropped,
        (b"c1,c2,c3,c4,c5".len() + b"bad\xFFline".len() + b"1,2,3".len()) as u64
    );
    assert_eq!(serde_json::to_value(&report).unwrap()["format"], "text");
}

#[test]
fn random_bytes_never_stop_either_decoder() {
    let mut rng = Rng::seed_from_u64(5);
    let noise: Vec<u8> = (0..20_000)
        .map(|i| match rng.below(4) {
            0 => 0xFF,
            1 if i % 7 == 0 => b'\n',
            1 => b',',
            _ => rng.next_u64() as u8,
        })
        .collect();
    for format in [TeensyFormat::Binary, TeensyFormat::Text] {
        let (mut master, path) = pty();
        let stop = Arc::new(AtomicBool::new(false));
        let (p, _c) = rtrb::RingBuffer::new(8);
        let mut cfg = TeensyReaderConfig::new(0, path);
        cfg.format = format;
        let reader = spawn_teensy_reader(cfg, p, stop).unwrap();
        for chunk in noise.chunks(1000) {
            master.write_all(chunk).unwrap();
        }
        // A good frame or line after the noise still gets through.
        let stats = reader.stats().clone();
        let good = |m: u32| -> Vec<u8> {
            match format {
                TeensyFormat::Binary => robocap::proto::teensy::TeensyFrame {
                    counts: [1, 2, 3, 4, 5],
                    micros: m,
                }
                .to_bytes()
                .to_vec(),
                TeensyFormat::Text => format!("\n1,{m},1,2,3,4,5\n").into_bytes(),
            }
        };
        let frames0 = stats.frames.get();
        let mut m = 0u32;
        let got = wait_until(Duration::from_secs(2), || {
            m = m.wrapping_add(10_000);
            master.write_all(&good(m)).unwrap();
            stats.frames.get() > frames0 + 3
        });
        assert!(got, "{format}: {:?}", stats.counts());
        assert!(!reader.is_finished());
        let report = reader.stop_and_join();
        assert!(!report.panicked);
        assert!(report.counts.bytes_dropped > 0, "{format}: {report:?}");
    }
}

#[test]
fn stop_ends_a_reader_within_100_ms_reading_or_waiting_to_reopen() {
    // Idle port: the read times out every 20 ms and looks at the flags.
    let (_master, path) = pty();
    let (reader, _c, stop) = text_reader(path, 8);
    std::thread::sleep(Duration::from_millis(60));
    let t = Instant::now();
    stop.store(true, Ordering::Relaxed);
    assert!(wait_until(Duration::from_millis(100), || reader.is_finished()));
    reader.stop_and_join();
    assert!(
        t.elapsed() < Duration::from_millis(100),
        "{:?}",
        t.elapsed()
    );

    // Device gone, the next reopen seconds away: stop_and_join still returns at once.
    let (master, path) = pty();
    let stop = Arc::new(AtomicBool::new(false));
    let (p, _c) = rtrb::RingBuffer::new(8);
    let mut cfg = TeensyReaderConfig::new(0, path);
    cfg.reopen_every = Duration::from_secs(10);
    let reader = spawn_teensy_reader(cfg, p, stop.clone()).unwrap();
    drop(master);
    let stats = reader.stats().clone();
    assert!(wait_until(Duration::from_millis(500), || stats
        .port
        .read_errors
        .get()
        == 1));
    assert!(!stats.connected());
    let t = Instant::now();
    let report = reader.stop_and_join();
    assert!(
        t.elapsed() < Duration::from_millis(100),
        "{:?}",
        t.elapsed()
    );
    assert_eq!((report.counts.read_errors, report.counts.reopens), (1, 0));
    assert!(
        !stop.load(Ordering::Relaxed),
        "stop_and_join stops only its reader"
    );
}

#[test]
fn open_errors_name_the_role_and_the_path() {
    let stop = Arc::new(AtomicBool::new(false));
    let (p, _c) = rtrb::RingBuffer::new(8);
    let e = spawn_teensy_reader(
        TeensyReaderConfig::new(1, "/nonexistent/ttyACM7"),
        p,
        stop.clone(),
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("teensy1 /nonexistent/ttyACM7: "), "{msg}");
    let (p, _c) = rtrb::RingBuffer::new(8);
    let e =
        spawn_scale_reader(ScaleReaderConfig::new("/nonexistent/ttyUSB3"), p, stop).unwrap_err();
    assert!(
        e.to_string().starts_with("scale /nonexistent/ttyUSB3: "),
        "{e}"
    );
    assert_eq!("text".parse::<TeensyFormat>(), Ok(TeensyFormat::Text));
    assert!("ascii".parse::<TeensyFormat>().is_err());
}

#[test]
fn a_vanished_scale_is_reopened_and_greets_again() {
    let mut cfg = RigConfig::default();
    cfg.faults.scale.vanish = vec![Window {
        at_s: 0.5,
        for_s: 0.3,
    }];
    let rig = start(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (p, mut consumer) = rtrb::RingBuffer::<ScaleSample>::new(256);
    let mut sc = ScaleReaderConfig::new(rig.scale_path());
    sc.reopen_every = Duration::from_millis(50);
    let reader = spawn_scale_reader(sc, p, stop).unwrap();
    let stats = reader.stats().clone();
    assert!(
        wait_until(Duration::from_secs(3), || stats.port.reopens.get() == 1
            && stats.banners.get() == 2
            && stats.readings.get() >= 6),
        "{:?}",
        stats.counts()
    );
    let c = reader.stop_and_join().counts;
    assert_eq!((c.read_errors, c.reopens, c.bad_lines), (1, 1, 0), "{c:?}");
    assert_eq!(drain(&mut consumer).len() as u64, c.readings);
    rig.stop().unwrap();
}
