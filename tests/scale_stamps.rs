//! The scale reader's stamps against a pseudo-terminal of our own: several lines completed by
//! one read get distinct, strictly increasing stamps (the last at the read's time, earlier ones
//! placed back by their bytes' time on the wire at the configured baud rate), and the baud rate
//! of `robocap.toml` is the one the reader is built with.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use robocap::io::scale_reader::{spawn_scale_reader, ScaleReaderConfig};
use robocap::io::ScaleSample;
use robocap::live::deploy::load_setup;
use robocap::live::session::scale_reader_config;
use serialport::{SerialPort as _, TTYPort};

/// A pty: the master to write, the slave's path for the reader.
fn pty() -> (TTYPort, PathBuf) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = PathBuf::from(slave.name().expect("slave name"));
    drop(slave);
    (master, path)
}

fn drain(c: &mut rtrb::Consumer<ScaleSample>) -> Vec<ScaleSample> {
    std::iter::from_fn(|| c.pop().ok()).collect()
}

#[test]
fn lines_completed_by_one_read_get_strictly_increasing_stamps_placed_back_by_the_baud_rate() {
    let (mut master, path) = pty();
    let mut cfg = ScaleReaderConfig::new(path);
    cfg.baud = 9600;
    let byte_ns = 10_000_000_000u64 / 9600;
    let (p, mut consumer) = rtrb::RingBuffer::new(256);
    let reader = spawn_scale_reader(cfg, p, Arc::new(AtomicBool::new(false))).unwrap();
    // Four 12-byte lines in one write, five times over: the reader gets each batch in one read.
    let batch = b"grams:1.00\r\ngrams:2.00\r\ngrams:3.00\r\ngrams:4.00\r\n";
    let before = robocap_rt::now_ns();
    for _ in 0..5 {
        master.write_all(batch).unwrap();
        std::thread::sleep(Duration::from_millis(60));
    }
    let stats = reader.stats().clone();
    let start = Instant::now();
    while stats.readings.get() < 20 && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let report = reader.stop_and_join();
    assert_eq!(report.baud, 9600);
    let s = drain(&mut consumer);
    assert_eq!(s.len(), 20, "{:?}", report.counts);
    for w in s.windows(2) {
        assert!(
            w[1].received_ns > w[0].received_ns,
            "stamps must strictly increase: {w:?}"
        );
    }
    // Placed back before the first write? Never: not before the reader's first read.
    assert!(s[0].received_ns > before - 4 * 12 * byte_ns);
    let mut batched = 0;
    for w in s.windows(2) {
        if w[0].lines_after_in_read == w[1].lines_after_in_read + 1 {
            // Two lines of one read: one line's wire time apart.
            assert_eq!(w[1].received_ns - w[0].received_ns, 12 * byte_ns, "{w:?}");
            batched += 1;
        }
    }
    assert!(
        batched >= 5,
        "{batched} pairs of lines within one read: {s:?}"
    );
    // Each batch's last line is the read's own time.
    assert!(s.iter().filter(|x| x.lines_after_in_read == 0).count() >= 5);
    assert_eq!(
        s.iter().map(|x| x.grams).take(4).collect::<Vec<_>>(),
        [1.0, 2.0, 3.0, 4.0]
    );
}

#[test]
fn the_scale_baud_of_robocap_toml_reaches_the_reader() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("robocap.toml");
    let base = "[devices]\nteensy0 = \"a\"\nteensy1 = \"b\"\narm = \"127.0.0.1\"\n\
                scale = \"/dev/robocap-scale\"\n";
    std::fs::write(&path, format!("{base}scale_baud = 9600\n")).unwrap();
    let cfg = scale_reader_config(&load_setup(&path).unwrap().devices).unwrap();
    assert_eq!(cfg.baud, 9600);
    assert_eq!(cfg.path, PathBuf::from("/dev/robocap-scale"));
    // Without the key, the HX711 sketch's 57600; without a scale, no reader.
    std::fs::write(&path, base).unwrap();
    let cfg = scale_reader_config(&load_setup(&path).unwrap().devices).unwrap();
    assert_eq!(cfg.baud, robocap::proto::scale::HX711_BAUD);
    std::fs::write(&path, base.replace("scale = \"/dev/robocap-scale\"\n", "")).unwrap();
    assert!(scale_reader_config(&load_setup(&path).unwrap().devices).is_none());
}
