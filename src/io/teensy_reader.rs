//! The Teensy reader thread: one per jaw, serial port in, [`JawSample`]s out into a wait-free
//! ring for the control thread.
//!
//! ```text
//!  /dev/ttyACM0 ─ serial::SerialIn (poll, 20 ms) ─▶ [u8; 256] ─▶ TeensyDecoder | TextDecoder
//!                                                           ─▶ JawSample ─▶ rtrb::Producer
//! ```
//!
//! * The thread blocks on the port (a 20 ms read timeout, so it notices its stop flags), feeds
//!   every chunk to the decoder and pushes each sample it completes, stamped with
//!   [`robocap_rt::now_ns`] when the read that completed it returned.
//! * The binary format is the firmware's 17-byte frame, decoded by [`TeensyDecoder`]: it
//!   resynchronizes after garbage and is not fooled by `0xFF` inside data. The text format
//!   (`c1,...,c5` or `seq,t_us,c1,...,c5` lines) is decoded by [`TextDecoder`]; a five-field line
//!   has no timestamp, so its sample's `micros` is the host's (low 32 bits of
//!   `received_ns / 1000`), and `missed_before` comes from `seq` where there is one.
//! * A full ring is never waited on: the sample is dropped and counted in `ring_full`.
//! * When the device vanishes (read error, end of file, hang-up) the reader counts a read
//!   error, closes the port and tries to reopen it every `reopen_every` until stopped; after a
//!   reopen the decoder forgets its buffered bytes and its time base.
//! * After the port is open nothing on the per-read path allocates (a fixed buffer, the
//!   decoders' fixed buffers, atomics); only failures (logging, `io::Error`s) do.
//! * It never panics on any input: the decoders do not, and nothing else looks at the bytes.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::reader::{SerialDevice, SerialReader, SpawnError};
pub use super::reconnect::DEFAULT_REOPEN_EVERY;
use super::serial::PortHealth;
use super::stats::counters;
use super::Counter;
use crate::proto::teensy::text::{TextDecoder, TextStats};
use crate::proto::teensy::{DecoderStats, TeensyDecoder};
use robocap_controller::JawSample;

/// Baud rate the port is opened with (USB CDC ignores it; the firmware's `Serial.begin`).
pub const TEENSY_BAUD: u32 = 115_200;

/// What the Teensy sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeensyFormat {
    /// The authors' firmware: 17-byte frames `FF FF FF`, five `u16` counts, `u32` micros.
    #[default]
    Binary,
    /// Text lines `c1,c2,c3,c4,c5` or `seq,t_us,c1,c2,c3,c4,c5`.
    Text,
}

/// A Teensy format name that is neither `binary` nor `text`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown Teensy format `{0}`: expected `binary` or `text`")]
pub struct UnknownFormat(pub String);

impl std::str::FromStr for TeensyFormat {
    type Err = UnknownFormat;

    /// `binary` or `text`.
    fn from_str(s: &str) -> Result<Self, UnknownFormat> {
        match s {
            "binary" => Ok(TeensyFormat::Binary),
            "text" => Ok(TeensyFormat::Text),
            _ => Err(UnknownFormat(s.to_owned())),
        }
    }
}

impl std::fmt::Display for TeensyFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TeensyFormat::Binary => "binary",
            TeensyFormat::Text => "text",
        })
    }
}

/// What a Teensy reader reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TeensyReaderConfig {
    /// Which jaw: 0 (e0-e4) or 1 (e5-e9); copied into every [`JawSample`] and the role name.
    pub jaw: u8,
    /// The device (`/dev/ttyACM0`, a `/dev/serial/by-id/...` link, the rig's `teensy0`).
    pub path: PathBuf,
    /// What it sends.
    pub format: TeensyFormat,
    /// Pause between attempts to reopen it after it vanished.
    pub reopen_every: Duration,
}

impl TeensyReaderConfig {
    /// Binary frames, reopening every [`DEFAULT_REOPEN_EVERY`].
    pub fn new(jaw: u8, path: impl Into<PathBuf>) -> TeensyReaderConfig {
        TeensyReaderConfig {
            jaw,
            path: path.into(),
            format: TeensyFormat::Binary,
            reopen_every: DEFAULT_REOPEN_EVERY,
        }
    }

    /// The device's name in errors and logs: `teensy0`, `teensy1`.
    pub fn role(&self) -> String {
        format!("teensy{}", self.jaw)
    }
}

counters! {
    /// Counters of a running Teensy reader, shared with whoever reports.
    ///
    /// The decoder's own counters (`bytes_dropped` ... `seq_gaps`) are published after every
    /// read, and add up over reopens.
    pub struct TeensyReaderStats;
    /// A snapshot of [`TeensyReaderStats`].
    pub struct TeensyCounts;
    /// The counters now.
    pub fn counts;
    {
        /// Samples decoded (pushed or, when the ring was full, dropped).
        frames,
        /// Samples dropped because the ring was full.
        ring_full,
        /// Bytes that ended in no sample (binary: garbage, rejected candidates, partial
        /// frames, but not untrusted frames, counted in `frames_untrusted`; text: rejected
        /// lines).
        bytes_dropped,
        /// Binary: times the decoder lost alignment.
        resyncs,
        /// Binary: `FF FF FF` candidates rejected.
        candidates_rejected,
        /// Binary: well-formed frames not delivered because of what came before them (garbage
        /// that could end in a real frame's tail); the next sample's `missed_before` covers
        /// them.
        frames_untrusted,
        /// Samples whose timestamp step says samples were lost before them (text: any step
        /// that is not one period).
        timestamp_gaps,
        /// Samples estimated lost in those gaps (binary: from timestamps; text: from `seq`).
        frames_missed,
        /// Binary: samples after a backwards or very long timestamp step (a new time base).
        timestamp_jumps,
        /// Text: lines rejected (not 5 or 7 decimal fields, garbage, too long).
        lines_rejected,
        /// Text: samples whose `seq` does not follow the previous one.
        seq_gaps,
    }
    /// Read errors, reopen attempts and reopens of the port.
    port: PortHealth { read_errors, open_failures, reopens }
}

impl TeensyReaderStats {
    /// Whether the port is open now.
    pub fn connected(&self) -> bool {
        self.port.connected()
    }
}

/// What a Teensy reader did, when it was stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TeensyReaderReport {
    /// Its jaw.
    pub jaw: u8,
    /// Its device.
    pub path: PathBuf,
    /// Its format.
    pub format: TeensyFormat,
    /// Its counters at the end.
    #[serde(flatten)]
    pub counts: TeensyCounts,
    /// Whether its thread panicked (a bug: it must not, on any input).
    pub panicked: bool,
}

/// A running Teensy reader thread.
pub type TeensyReader = SerialReader<TeensyReaderConfig>;

/// Opens the Teensy at `cfg.path` and starts its reader thread (named `teensy<jaw>-reader`),
/// which pushes into `producer` until `stop` is set (or [`SerialReader::stop_and_join`]).
///
/// Fails, naming role and path (`teensy0 /dev/ttyACM0: ...`), if the device cannot be opened
/// now; once running, a device that vanishes is reopened instead.
pub fn spawn_teensy_reader(
    cfg: TeensyReaderConfig,
    producer: rtrb::Producer<JawSample>,
    stop: Arc<AtomicBool>,
) -> Result<TeensyReader, SpawnError> {
    SerialReader::spawn(cfg, producer, stop)
}

impl SerialDevice for TeensyReaderConfig {
    type Sample = JawSample;
    type Stats = TeensyReaderStats;
    type Decoder = JawDecoding;
    type Report = TeensyReaderReport;

    fn role(&self) -> String {
        TeensyReaderConfig::role(self)
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn baud(&self) -> u32 {
        TEENSY_BAUD
    }

    fn reopen_every(&self) -> Duration {
        self.reopen_every
    }

    fn health(stats: &TeensyReaderStats) -> &PortHealth {
        &stats.port
    }

    fn decoder(&self) -> JawDecoding {
        JawDecoding(Decoder::new(self.format))
    }

    fn bytes(
        &self,
        JawDecoding(decoder): &mut JawDecoding,
        bytes: &[u8],
        read_ns: u64,
        stats: &TeensyReaderStats,
        out: &mut rtrb::Producer<JawSample>,
    ) {
        decoder.feed(bytes, self.jaw, read_ns, stats, |sample| {
            stats.frames.add(1);
            if out.push(sample).is_err() {
                stats.ring_full.add(1);
            }
        });
        decoder.publish(stats);
    }

    fn reopened(&self, JawDecoding(decoder): &mut JawDecoding, stats: &TeensyReaderStats) {
        decoder.reset(stats);
    }

    fn finish(&self, JawDecoding(decoder): &mut JawDecoding, stats: &TeensyReaderStats) {
        decoder.publish(stats);
    }

    fn report(self, stats: &TeensyReaderStats, panicked: bool) -> TeensyReaderReport {
        TeensyReaderReport {
            jaw: self.jaw,
            path: self.path,
            format: self.format,
            counts: stats.counts(),
            panicked,
        }
    }
}

/// Adds to `counter` what `now` has beyond what was published (`published`), and remembers it.
fn publish_delta(counter: &Counter, now: u64, published: &mut u64) {
    if now > *published {
        counter.add(now - *published);
        *published = now;
    }
}

/// A Teensy reader's decoding state (made on its thread; opaque).
pub struct JawDecoding(Decoder);

/// Either decoder, with the counters already published from it.
enum Decoder {
    Binary {
        dec: TeensyDecoder,
        published: DecoderStats,
    },
    Text {
        dec: TextDecoder,
        published: TextStats,
        last_seq: Option<u32>,
    },
}

/// Largest forward `seq` step counted as lost lines; a larger one is a restart.
const MAX_SEQ_GAP: u32 = 1_000_000;

impl Decoder {
    fn new(format: TeensyFormat) -> Decoder {
        match format {
            TeensyFormat::Binary => Decoder::Binary {
                dec: TeensyDecoder::default(),
                published: DecoderStats::default(),
            },
            TeensyFormat::Text => Decoder::Text {
                dec: TextDecoder::default(),
                published: TextStats::default(),
                last_seq: None,
            },
        }
    }

    /// Decodes `bytes`, handing every sample to `push`.
    fn feed(
        &mut self,
        bytes: &[u8],
        jaw: u8,
        received_ns: u64,
        stats: &TeensyReaderStats,
        mut push: impl FnMut(JawSample),
    ) {
        match self {
            Decoder::Binary { dec, .. } => dec.feed(bytes, |d| {
                push(JawSample {
                    jaw,
                    counts: d.frame.counts,
                    micros: d.frame.micros,
                    received_ns,
                    missed_before: d.missed_before,
                })
            }),
            Decoder::Text { dec, last_seq, .. } => dec.feed(bytes, |line| {
                let Ok(s) = line else { return };
                let mut missed_before = 0;
                if let Some(seq) = s.seq {
                    if let Some(last) = *last_seq {
                        let skipped = seq.wrapping_sub(last).wrapping_sub(1);
                        if skipped <= MAX_SEQ_GAP {
                            missed_before = skipped;
                            stats.frames_missed.add(u64::from(skipped));
                        }
                    }
                    *last_seq = Some(seq);
                }
                push(JawSample {
                    jaw,
                    counts: s.counts,
                    micros: s.micros.unwrap_or((received_ns / 1_000) as u32),
                    received_ns,
                    missed_before,
                })
            }),
        }
    }

    /// Publishes the decoder's counters into `stats`.
    fn publish(&mut self, stats: &TeensyReaderStats) {
        match self {
            Decoder::Binary { dec, published } => {
                let now = dec.stats();
                let p = published;
                publish_delta(
                    &stats.bytes_dropped,
                    now.bytes_dropped,
                    &mut p.bytes_dropped,
                );
                publish_delta(&stats.resyncs, now.resyncs, &mut p.resyncs);
                publish_delta(
                    &stats.candidates_rejected,
                    now.candidates_rejected,
                    &mut p.candidates_rejected,
                );
                publish_delta(
                    &stats.frames_untrusted,
                    now.frames_untrusted,
                    &mut p.frames_untrusted,
                );
                publish_delta(
                    &stats.timestamp_gaps,
                    now.timestamp_gaps,
                    &mut p.timestamp_gaps,
                );
                publish_delta(
                    &stats.frames_missed,
                    now.frames_missed,
                    &mut p.frames_missed,
                );
                publish_delta(
                    &stats.timestamp_jumps,
                    now.timestamp_jumps,
                    &mut p.timestamp_jumps,
                );
            }
            Decoder::Text { dec, published, .. } => {
                let now = dec.stats();
                let p = published;
                publish_delta(
                    &stats.bytes_dropped,
                    now.bytes_dropped,
                    &mut p.bytes_dropped,
                );
                publish_delta(&stats.lines_rejected, now.rejected, &mut p.rejected);
                publish_delta(
                    &stats.timestamp_gaps,
                    now.timestamp_gaps,
                    &mut p.timestamp_gaps,
                );
                publish_delta(&stats.seq_gaps, now.seq_gaps, &mut p.seq_gaps);
            }
        }
    }

    /// Forgets buffered bytes and the time base (after a reopen); counters add up.
    fn reset(&mut self, stats: &TeensyReaderStats) {
        match self {
            Decoder::Binary { dec, .. } => {
                dec.reset();
                self.publish(stats);
            }
            Decoder::Text { dec, .. } => {
                // TextDecoder has no reset: count the partial line as dropped, start a new one.
                stats.bytes_dropped.add(dec.pending() as u64);
                self.publish(stats);
                *self = Decoder::new(TeensyFormat::Text);
            }
        }
    }
}
