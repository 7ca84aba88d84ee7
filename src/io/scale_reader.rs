//! The scale reader thread: serial port in, [`ScaleSample`]s out into a wait-free ring. The
//! scale is ground truth for recording trials; the controller never acts on it.
//!
//! Same shape as the [Teensy reader](super::teensy_reader): it blocks on the port (20 ms read
//! timeout), classifies every line with [`ScaleLineDecoder`] (the HX711 sketch's `grams:`
//! lines; A&D, Sartorius SBI and OHAUS balance lines too), pushes every reading stamped with
//! [`robocap_rt::now_ns`] when the read that completed its line returned, counts every other
//! line (the sketch's start banner is one), counts a full ring instead of waiting on it, and
//! reopens a vanished device every `reopen_every`. An Arduino resets when its port is opened, so
//! after a reopen expect a silent boot, the banner again, then readings.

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
            .spawn(move || run(cfg, port, producer, &stats, &stop, &halt))?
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
            counts: self.stats.counts(),
            panicked,
        }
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
                let received_ns = robocap_rt::now_ns();
                decoder.feed(bytes, |line| {
                    stats.lines.add(1);
                    match line {
                        ScaleLine::Reading(r) => {
                            stats.readings.add(1);
                            let sample = ScaleSample {
                                grams: r.grams,
                                received_ns,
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
                // The decoder has no reset: drop the partial line and start afresh.
                stats.bytes_dropped.add(decoder.pending() as u64);
                decoder = ScaleLineDecoder::new();
                published_dropped = 0;
            }
        },
    );
    stats.port.set_connected(false);
}
