//! The scale reader thread: serial port in, [`ScaleSample`]s out into a wait-free ring. The
//! scale is ground truth for recording trials; the controller never acts on it.
//!
//! Same shape as the [Teensy reader](super::teensy_reader): it blocks on the port (20 ms read
//! timeout), classifies every line with [`ScaleLineDecoder`] (the HX711 sketch's `grams:`
//! lines; A&D, Sartorius SBI and OHAUS balance lines too), pushes every reading with a stamp
//! (below), counts every other line (the sketch's start banner is one), counts a full ring
//! instead of waiting on it, and reopens a vanished device every `reopen_every`. An Arduino
//! resets when its port is opened, so after a reopen expect a silent boot, the banner again,
//! then readings.
//!
//! Stamps strictly increase, reading after reading, across reads and reopens. One read often
//! completes several lines (a late wake-up, a USB bridge that batches): the last line of the
//! read keeps the read's own time ([`robocap_rt::now_ns`] when it returned), and each earlier
//! line is placed back by the time the bytes after it took on the wire at the port's baud rate
//! (`bytes x 10 bits / baud`: start, 8 data and stop bit), never to or before the previous
//! reading's stamp. [`ScaleSample::lines_after_in_read`] says which it was: 0 for the read's
//! own time, the number of lines that followed in the same read otherwise.

use std::io;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::Serialize;

use super::serial::{self, PortEvent, READ_TIMEOUT};
use super::{Counter, ScaleSample};
use crate::proto::scale::{NotReading, ScaleLine, ScaleLineDecoder, HX711_BAUD};

/// Default pause between attempts to reopen a vanished scale.
pub const DEFAULT_REOPEN_EVERY: Duration = Duration::from_millis(250);

/// What the scale reader reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScaleReaderConfig {
    /// The device (`/dev/ttyUSB0`, the rig's `scale`).
    pub path: PathBuf,
    /// Its baud rate: [`HX711_BAUD`] for the authors' sketch, a balance's setting otherwise.
    /// Also what the stamps of lines completed by one read are placed back by.
    pub baud: u32,
    /// Pause between attempts to reopen it after it vanished.
    pub reopen_every: Duration,
}

impl ScaleReaderConfig {
    /// The HX711 sketch's 57600 baud, reopening every [`DEFAULT_REOPEN_EVERY`].
    pub fn new(path: impl Into<PathBuf>) -> ScaleReaderConfig {
        ScaleReaderConfig {
            path: path.into(),
            baud: HX711_BAUD,
            reopen_every: DEFAULT_REOPEN_EVERY,
        }
    }
}

/// The scale's name in errors and logs.
pub const ROLE: &str = "scale";

/// Counters of a running scale reader, shared with whoever reports.
#[derive(Debug, Default)]
pub struct ScaleReaderStats {
    /// Non-empty lines seen.
    pub lines: Counter,
    /// Lines that were readings (pushed or, when the ring was full, dropped).
    pub readings: Counter,
    /// Lines that were not readings (all kinds below and status, overload, unit lines).
    pub not_readings: Counter,
    /// Of those, text in no reading format (the HX711 sketch's start banner).
    pub banners: Counter,
    /// Of those, damaged lines: garbage, over-long, malformed, `nan`/`inf`, bare numbers.
    pub bad_lines: Counter,
    /// Bytes of garbage and over-long lines, and of partial lines dropped at a reopen.
    pub bytes_dropped: Counter,
    /// Readings dropped because the ring was full.
    pub ring_full: Counter,
    /// Read errors, reopen attempts and reopens of the port.
    pub port: serial::PortHealth,
}

impl ScaleReaderStats {
    /// Whether the port is open now.
    pub fn connected(&self) -> bool {
        self.port.connected()
    }

    /// The counters now.
    pub fn counts(&self) -> ScaleCounts {
        ScaleCounts {
            lines: self.lines.get(),
            readings: self.readings.get(),
            not_readings: self.not_readings.get(),
            banners: self.banners.get(),
            bad_lines: self.bad_lines.get(),
            bytes_dropped: self.bytes_dropped.get(),
            ring_full: self.ring_full.get(),
            read_errors: self.port.read_errors.get(),
            open_failures: self.port.open_failures.get(),
            reopens: self.port.reopens.get(),
        }
    }
}

/// A snapshot of [`ScaleReaderStats`]; fields as there.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ScaleCounts {
    pub lines: u64,
    pub readings: u64,
    pub not_readings: u64,
    pub banners: u64,
    pub bad_lines: u64,
    pub bytes_dropped: u64,
    pub ring_full: u64,
    pub read_errors: u64,
    pub open_failures: u64,
    pub reopens: u64,
}

/// What a scale reader did, when it was stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ScaleReaderReport {
    /// Its device.
    pub path: PathBuf,
    /// The baud rate it was opened at.
    pub baud: u32,
    /// Its counters at the end.
    #[serde(flatten)]
    pub counts: ScaleCounts,
    /// Whether its thread panicked (a bug: it must not, on any input).
    pub panicked: bool,
}

/// A running scale reader thread.
#[derive(Debug)]
pub struct ScaleReader {
    cfg: ScaleReaderConfig,
    stats: Arc<ScaleReaderStats>,
    halt: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

/// Opens the scale at `cfg.path` and starts its reader thread (named `scale-reader`), which
/// pushes into `producer` until `stop` is set (or [`ScaleReader::stop_and_join`]).
///
/// Fails, naming role and path (`scale /dev/ttyUSB0: ...`), if the device cannot be opened now;
/// once running, a device that vanishes is reopened instead.
pub fn spawn_scale_reader(
    cfg: ScaleReaderConfig,
    producer: rtrb::Producer<ScaleSample>,
    stop: Arc<AtomicBool>,
) -> io::Result<ScaleReader> {
    let port = serial::open(ROLE, &cfg.path, cfg.baud, READ_TIMEOUT)?;
    let stats = Arc::new(ScaleReaderStats::default());
    stats.port.set_connected(true);
    let halt = Arc::new(AtomicBool::new(false));
    let thread = {
        let (cfg, stats, halt) = (cfg.clone(), stats.clone(), halt.clone());
        std::thread::Builder::new()
            .name(format!("{ROLE}-reader"))
            .spawn(move || {
                let _ = robocap_rt::request_priority(robocap_rt::IO_PRIORITY);
                run(cfg, port, producer, &stats, &stop, &halt)
            })?
    };
    Ok(ScaleReader {
        cfg,
        stats,
        halt,
        thread,
    })
}

impl ScaleReader {
    /// Its counters, live.
    pub fn stats(&self) -> &Arc<ScaleReaderStats> {
        &self.stats
    }

    /// Its configuration.
    pub fn config(&self) -> &ScaleReaderConfig {
        &self.cfg
    }

    /// Whether its thread has ended (the shared stop flag was set).
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Stops this reader (not others watching the same `stop` flag), waits for its thread
    /// (at most about one read timeout, 20 ms) and reports what it did.
    pub fn stop_and_join(self) -> ScaleReaderReport {
        self.halt.store(true, Ordering::Relaxed);
        let panicked = self.thread.join().is_err();
        if panicked {
            tracing::error!("{ROLE} reader thread panicked");
        }
        ScaleReaderReport {
            path: self.cfg.path,
            baud: self.cfg.baud,
            counts: self.stats.counts(),
            panicked,
        }
    }
}

/// Stamps the lines one read completed: strictly increasing, the last line of a read at the
/// read's own time, earlier ones placed back by the wire time of the bytes after them.
#[derive(Debug, Clone, Copy)]
pub struct ReadStamper {
    /// Nanoseconds one byte takes on the wire (10 bits), at least 1.
    byte_ns: u64,
    /// The last stamp given (0: none yet).
    last_ns: u64,
}

impl ReadStamper {
    /// A stamper for a port at `baud` (0 is taken as 1).
    pub fn new(baud: u32) -> ReadStamper {
        ReadStamper {
            byte_ns: (10_000_000_000 / u64::from(baud.max(1))).max(1),
            last_ns: 0,
        }
    }

    /// The stamp of a line of a read that returned at `read_ns`, followed in that read by
    /// `bytes_after` bytes: `read_ns - bytes_after x byte time`, but always after the
    /// previous stamp (by at least 1 ns).
    pub fn stamp(&mut self, read_ns: u64, bytes_after: usize) -> u64 {
        let back = self.byte_ns.saturating_mul(bytes_after as u64);
        let t = read_ns
            .saturating_sub(back)
            .max(self.last_ns.saturating_add(1));
        self.last_ns = t;
        t
    }
}

/// Splits one read into segments, each ending after a line's terminator run (CR, LF, CR LF,
/// and any empty lines after it) or at the end of the read, and calls `on` with the segment,
/// the bytes of the read after it, and how many lines later segments complete.
fn segments(bytes: &[u8], mut on: impl FnMut(&[u8], usize, usize)) {
    let is_end = |b: &u8| *b == b'\n' || *b == b'\r';
    // A segment with text before its terminator completes a line. (The first may complete
    // one without: the end of a line begun in an earlier read. It has no segment before it
    // to count it, so it need not be counted.)
    let completes = |seg: &[u8]| seg.iter().position(is_end).is_some_and(|p| p > 0);
    let mut total = 0usize;
    let mut start = 0;
    let bounds = |start: usize| -> usize {
        let rest = &bytes[start..];
        match rest.iter().position(is_end) {
            None => bytes.len(),
            Some(p) => {
                let run = rest[p..].iter().take_while(|b| is_end(b)).count();
                start + p + run
            }
        }
    };
    while start < bytes.len() {
        let end = bounds(start);
        if completes(&bytes[start..end]) {
            total += 1;
        }
        start = end;
    }
    let mut seen = 0usize;
    start = 0;
    while start < bytes.len() {
        let end = bounds(start);
        let seg = &bytes[start..end];
        if completes(seg) {
            seen += 1;
        }
        on(seg, bytes.len() - end, total - seen);
        start = end;
    }
}

/// The thread's body.
fn run(
    cfg: ScaleReaderConfig,
    port: serial::SerialIn,
    mut producer: rtrb::Producer<ScaleSample>,
    stats: &ScaleReaderStats,
    stop: &AtomicBool,
    halt: &AtomicBool,
) {
    let mut decoder = ScaleLineDecoder::new();
    let mut stamper = ReadStamper::new(cfg.baud);
    let mut published_dropped = 0u64;
    let mut buf = [0u8; 256];
    serial::supervise(
        port,
        || serial::open(ROLE, &cfg.path, cfg.baud, READ_TIMEOUT),
        cfg.reopen_every,
        || stop.load(Ordering::Relaxed) || halt.load(Ordering::Relaxed),
        &mut buf,
        |event| match event {
            PortEvent::Bytes(bytes) => {
                let read_ns = robocap_rt::now_ns();
                segments(bytes, |seg, bytes_after, lines_after| {
                    decoder.feed(seg, |line| {
                        stats.lines.add(1);
                        match line {
                            ScaleLine::Reading(r) => {
                                stats.readings.add(1);
                                let sample = ScaleSample {
                                    grams: r.grams,
                                    received_ns: stamper.stamp(read_ns, bytes_after),
                                    lines_after_in_read: lines_after.min(255) as u8,
                                };
                                if producer.push(sample).is_err() {
                                    stats.ring_full.add(1);
                                }
                            }
                            ScaleLine::Other(n) => {
                                stats.not_readings.add(1);
                                match n {
                                    NotReading::Banner => stats.banners.add(1),
                                    NotReading::Garbage
                                    | NotReading::TooLong { .. }
                                    | NotReading::Malformed { .. }
                                    | NotReading::NotANumber { .. }
                                    | NotReading::BareNumber => stats.bad_lines.add(1),
                                    _ => {}
                                }
                            }
                        }
                    })
                });
                let dropped = decoder.stats().bytes_dropped;
                if dropped > published_dropped {
                    stats.bytes_dropped.add(dropped - published_dropped);
                    published_dropped = dropped;
                }
            }
            PortEvent::Lost(_) | PortEvent::OpenFailed(_) => {
                stats.port.note(ROLE, &cfg.path, cfg.reopen_every, &event)
            }
            PortEvent::Reopened => {
                stats.port.note(ROLE, &cfg.path, cfg.reopen_every, &event);
                // The decoder has no reset: drop the partial line and start afresh. The
                // stamper keeps its last stamp, so stamps go on increasing.
                stats.bytes_dropped.add(decoder.pending() as u64);
                decoder = ScaleLineDecoder::new();
                published_dropped = 0;
            }
        },
    );
    stats.port.set_connected(false);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(bytes: &[u8]) -> Vec<(Vec<u8>, usize, usize)> {
        let mut out = Vec::new();
        segments(bytes, |s, after, lines| {
            out.push((s.to_vec(), after, lines))
        });
        out
    }

    #[test]
    fn a_read_splits_after_each_terminator_run() {
        let got = split(b"grams:1\r\ngrams:2\r\ngra");
        assert_eq!(
            got,
            vec![
                (b"grams:1\r\n".to_vec(), 12, 1),
                (b"grams:2\r\n".to_vec(), 3, 0),
                (b"gra".to_vec(), 0, 0),
            ]
        );
        // The LF of a CR LF split across reads completes nothing (the CR did, in the read
        // before): the line after it is the read's last.
        assert_eq!(
            split(b"\ngrams:3\n"),
            vec![(b"\n".to_vec(), 8, 1), (b"grams:3\n".to_vec(), 0, 0)]
        );
        assert_eq!(
            split(b"ms:4\r\n\r\n"),
            vec![(b"ms:4\r\n\r\n".to_vec(), 0, 0)]
        );
        assert!(split(b"").is_empty());
    }

    #[test]
    fn stamps_strictly_increase_and_place_earlier_lines_back() {
        // 57600 baud: 173_611 ns a byte.
        let mut s = ReadStamper::new(57_600);
        assert_eq!(s.byte_ns, 173_611);
        let read = 10_000_000_000;
        let a = s.stamp(read, 24);
        let b = s.stamp(read, 12);
        let c = s.stamp(read, 0);
        assert_eq!((a, b, c), (read - 24 * 173_611, read - 12 * 173_611, read));
        // Placed back before the previous stamp: just after it instead.
        let d = s.stamp(read + 1_000, 12);
        let e = s.stamp(read + 1_000, 0);
        assert_eq!((d, e), (read + 1, read + 1_000));
        // A clock that stands still (or a read stamped earlier): still increasing.
        assert_eq!(s.stamp(read, 0), read + 1_001);
        assert_eq!(ReadStamper::new(0).byte_ns, 10_000_000_000);
    }
}
