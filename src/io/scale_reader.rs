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

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

use super::reader::{SerialDevice, SerialReader, SpawnError};
pub use super::reconnect::DEFAULT_REOPEN_EVERY;
use super::serial::PortHealth;
use super::stats::counters;
use super::ScaleSample;
use crate::proto::scale::{NotReading, ScaleLine, ScaleLineDecoder, HX711_BAUD};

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

counters! {
    /// Counters of a running scale reader, shared with whoever reports.
    pub struct ScaleReaderStats;
    /// A snapshot of [`ScaleReaderStats`].
    pub struct ScaleCounts;
    /// The counters now.
    pub fn counts;
    {
        /// Non-empty lines seen.
        lines,
        /// Lines that were readings (pushed or, when the ring was full, dropped).
        readings,
        /// Lines that were not readings (all kinds below and status, overload, unit lines).
        not_readings,
        /// Of those, text in no reading format (the HX711 sketch's start banner).
        banners,
        /// Of those, damaged lines: garbage, over-long, malformed, `nan`/`inf`, bare numbers.
        bad_lines,
        /// Bytes of garbage and over-long lines, and of partial lines dropped at a reopen.
        bytes_dropped,
        /// Readings dropped because the ring was full.
        ring_full,
    }
    /// Read errors, reopen attempts and reopens of the port.
    port: PortHealth { read_errors, open_failures, reopens }
}

impl ScaleReaderStats {
    /// Whether the port is open now.
    pub fn connected(&self) -> bool {
        self.port.connected()
    }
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
pub type ScaleReader = SerialReader<ScaleReaderConfig>;

/// Opens the scale at `cfg.path` and starts its reader thread (named `scale-reader`), which
/// pushes into `producer` until `stop` is set (or [`SerialReader::stop_and_join`]).
///
/// Fails, naming role and path (`scale /dev/ttyUSB0: ...`), if the device cannot be opened now;
/// once running, a device that vanishes is reopened instead.
pub fn spawn_scale_reader(
    cfg: ScaleReaderConfig,
    producer: rtrb::Producer<ScaleSample>,
    stop: Arc<AtomicBool>,
) -> Result<ScaleReader, SpawnError> {
    SerialReader::spawn(cfg, producer, stop)
}

/// A scale reader's decoding state (made on its thread; opaque): the line decoder, the
/// stamper, and the decoder's dropped bytes already published.
pub struct LineDecoding {
    decoder: ScaleLineDecoder,
    stamper: ReadStamper,
    published_dropped: u64,
}

impl SerialDevice for ScaleReaderConfig {
    type Sample = ScaleSample;
    type Stats = ScaleReaderStats;
    type Decoder = LineDecoding;
    type Report = ScaleReaderReport;

    fn role(&self) -> String {
        ROLE.to_owned()
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn baud(&self) -> u32 {
        self.baud
    }

    fn reopen_every(&self) -> Duration {
        self.reopen_every
    }

    fn health(stats: &ScaleReaderStats) -> &PortHealth {
        &stats.port
    }

    fn decoder(&self) -> LineDecoding {
        LineDecoding {
            decoder: ScaleLineDecoder::new(),
            stamper: ReadStamper::new(self.baud),
            published_dropped: 0,
        }
    }

    fn bytes(
        &self,
        state: &mut LineDecoding,
        bytes: &[u8],
        read_ns: u64,
        stats: &ScaleReaderStats,
        out: &mut rtrb::Producer<ScaleSample>,
    ) {
        let LineDecoding {
            decoder,
            stamper,
            published_dropped,
        } = state;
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
                        if out.push(sample).is_err() {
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
        if dropped > *published_dropped {
            stats.bytes_dropped.add(dropped - *published_dropped);
            *published_dropped = dropped;
        }
    }

    fn reopened(&self, state: &mut LineDecoding, stats: &ScaleReaderStats) {
        // The decoder has no reset: drop the partial line and start afresh. The stamper keeps
        // its last stamp, so stamps go on increasing.
        stats.bytes_dropped.add(state.decoder.pending() as u64);
        state.decoder = ScaleLineDecoder::new();
        state.published_dropped = 0;
    }

    fn finish(&self, _: &mut LineDecoding, _: &ScaleReaderStats) {
        // Every read published its dropped bytes already.
    }

    fn report(self, stats: &ScaleReaderStats, panicked: bool) -> ScaleReaderReport {
        ScaleReaderReport {
            path: self.path,
            baud: self.baud,
            counts: stats.counts(),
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
