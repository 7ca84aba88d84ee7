//! Teensy LC capacitance frames: the authors' binary firmware frame and a streaming decoder.
//!
//! # The frame
//!
//! Each Teensy LC (one per jaw) sends 100 samples a second over USB serial (the baud rate is
//! ignored by USB CDC), each sample one 17-byte frame:
//!
//! | bytes  | content                                                                    |
//! |--------|----------------------------------------------------------------------------|
//! | 0..3   | header `FF FF FF`                                                          |
//! | 3..13  | five little-endian `u16` `touchRead` counts, pins 1, 15, 16, 18, 23 in order |
//! | 13..17 | little-endian `u32` `micros()` timestamp of the sample                     |
//!
//! Source: the contract in `DESIGN.md`, and the authors' reader in their public repository
//! (`yexinhu123456/Cap_Classification_Pouring`, `pouring - control.py`), which waits for three
//! `0xFF` bytes, then reads the counts from bytes 3..13 and the time from bytes 13..17, all
//! little-endian. Electrodes e0-e4 are the first jaw's pins in that order, e5-e9 the second's.
//!
//! # Why the decoder does not trust the header
//!
//! `0xFF` is a legal data byte: a count of `0xFFFF`, `0xFF00` or `0x00FF`, or timestamp bytes, can
//! put `FF FF FF` anywhere inside a frame. The authors' reader trusts the first `FF FF FF` it
//! sees; [`TeensyDecoder`] never does. A candidate frame (17 bytes starting with `FF FF FF`) is
//! judged by its timestamp step from the last delivered frame:
//!
//! * one period (10 ms within a tolerance): accepted at once, as soon as its last byte arrives,
//!   so a decoder in step adds no latency on the real-time path;
//! * anything else (frames were lost, start-up, a firmware restart, or no previous frame):
//!   accepted when the next *two* frames confirm it: `FF FF FF` lines up 17 and 34 bytes after
//!   its start, and each of those frames' timestamps is one period after the one before.
//!
//! A rejected candidate costs one byte and the search for the next `FF FF FF` begins one byte
//! later. A candidate waiting for its confirming frames does not hold up a complete frame behind
//! it that is one period after the last delivered one: that frame is the next one, so what is
//! before it is dropped at once. So the decoder recovers from garbage, a lost byte or a
//! corrupted byte within a few frames, and a frame after lost frames is delivered 20 ms late.
//!
//! Why two confirmations: inside 0xFF-heavy data a wrong alignment can show `FF FF FF` every 17
//! bytes, and its "timestamps" are then made of count bytes whose differences can by chance look
//! like one period; two such coincidences in a row are far rarer. What remains is the in-step
//! rule's own risk: a window of garbage whose four "timestamp" bytes happen to be one period
//! after the last frame, about `2 * tolerance / 2^32` per false candidate for random bytes.
//! Timestamps are `u32` microseconds and wrap every 71.6 minutes; every step is a wrapping
//! subtraction, so the wrap is invisible.
//!
//! What cannot be detected: the frame has no checksum, so a corrupted *count* byte in an
//! otherwise well-formed frame is delivered as is; so is a frame that lost a byte when the byte
//! just before it is `0xFF` (those 17 bytes are a well-formed frame, with counts shifted by one
//! byte, or a timestamp off by its low bytes, which the step check bounds). A frame that needs
//! confirmation but is followed by garbage or a damaged frame cannot be told from noise and is
//! dropped (counted in [`DecoderStats::candidates_rejected`] and
//! [`DecoderStats::bytes_dropped`]).
//!
//! The decoder never allocates: its buffer is a 64-byte array, enough for the three-frame
//! confirmation window. It is meant to run on a reader thread that pushes samples into a
//! wait-free ring for the control loop.

pub mod text;

/// Bytes in one binary frame.
pub const FRAME_LEN: usize = 17;
/// The header that starts every frame.
pub const HEADER: [u8; 3] = [0xFF; 3];
/// Electrodes (counts) per frame, that is per jaw.
pub const ELECTRODES: usize = 5;
/// Teensy LC pins of the five counts, in frame order.
pub const PINS: [u8; ELECTRODES] = [1, 15, 16, 18, 23];
/// Nominal sample period of the firmware, microseconds (100 Hz).
pub const PERIOD_US: u32 = 10_000;

/// Field offsets of the binary frame.
mod field {
    use core::ops::Range;
    pub const HEADER: Range<usize> = 0..3;
    pub const COUNTS: usize = 3;
    pub const MICROS: Range<usize> = 13..17;
    /// Byte range of count `i` (`i < 5`).
    pub const fn count(i: usize) -> Range<usize> {
        COUNTS + 2 * i..COUNTS + 2 * i + 2
    }
}

/// What is wrong with bytes offered as a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// Fewer than [`FRAME_LEN`] bytes.
    Truncated {
        /// Bytes that were there.
        len: usize,
    },
    /// Bytes 0..3 are not `FF FF FF`.
    BadHeader,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Truncated { len } => {
                write!(f, "Teensy frame truncated: {len} of {FRAME_LEN} bytes")
            }
            FrameError::BadHeader => write!(f, "Teensy frame does not start with FF FF FF"),
        }
    }
}

impl std::error::Error for FrameError {}

/// A zero-copy view of a binary frame over any byte buffer.
///
/// After [`Frame::new_checked`] (or a successful [`Frame::check_len`]) no accessor panics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wrap a buffer without checking it; accessors may panic until [`Frame::check_len`] passed.
    pub const fn new_unchecked(buffer: T) -> Frame<T> {
        Frame { buffer }
    }

    /// Wrap a buffer that holds at least [`FRAME_LEN`] bytes.
    pub fn new_checked(buffer: T) -> Result<Frame<T>, FrameError> {
        let frame = Frame::new_unchecked(buffer);
        frame.check_len()?;
        Ok(frame)
    }

    /// Check that every field is inside the buffer (bytes beyond the frame are ignored).
    pub fn check_len(&self) -> Result<(), FrameError> {
        let len = self.buffer.as_ref().len();
        if len < FRAME_LEN {
            Err(FrameError::Truncated { len })
        } else {
            Ok(())
        }
    }

    /// Give the buffer back.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Whether bytes 0..3 are `FF FF FF`.
    pub fn header_ok(&self) -> bool {
        self.buffer.as_ref()[field::HEADER] == HEADER
    }

    /// Count `i` (pin [`PINS`]`[i]`).
    ///
    /// # Panics
    /// If `i >= 5`.
    pub fn count(&self, i: usize) -> u16 {
        assert!(i < ELECTRODES, "count index {i} out of 0..{ELECTRODES}");
        let b = &self.buffer.as_ref()[field::count(i)];
        u16::from_le_bytes([b[0], b[1]])
    }

    /// All five counts in pin order.
    pub fn counts(&self) -> [u16; ELECTRODES] {
        core::array::from_fn(|i| self.count(i))
    }

    /// The `micros()` timestamp.
    pub fn micros(&self) -> u32 {
        let b = &self.buffer.as_ref()[field::MICROS];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    /// Write `FF FF FF` into bytes 0..3.
    pub fn set_header(&mut self) {
        self.buffer.as_mut()[field::HEADER].copy_from_slice(&HEADER);
    }

    /// Write count `i`.
    ///
    /// # Panics
    /// If `i >= 5`.
    pub fn set_count(&mut self, i: usize, value: u16) {
        assert!(i < ELECTRODES, "count index {i} out of 0..{ELECTRODES}");
        self.buffer.as_mut()[field::count(i)].copy_from_slice(&value.to_le_bytes());
    }

    /// Write the timestamp.
    pub fn set_micros(&mut self, value: u32) {
        self.buffer.as_mut()[field::MICROS].copy_from_slice(&value.to_le_bytes());
    }
}

/// One sample of one Teensy: five counts and the firmware's `micros()` when they were read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct TeensyFrame {
    /// `touchRead` counts of pins 1, 15, 16, 18, 23.
    pub counts: [u16; ELECTRODES],
    /// Firmware `micros()` (wraps every 2^32 us).
    pub micros: u32,
}

impl TeensyFrame {
    /// Read a frame from a checked view; fails if the header is not `FF FF FF`.
    pub fn parse<T: AsRef<[u8]>>(frame: &Frame<T>) -> Result<TeensyFrame, FrameError> {
        frame.check_len()?;
        if !frame.header_ok() {
            return Err(FrameError::BadHeader);
        }
        Ok(TeensyFrame {
            counts: frame.counts(),
            micros: frame.micros(),
        })
    }

    /// Read a frame from the first 17 bytes of `bytes`.
    pub fn from_bytes(bytes: &[u8]) -> Result<TeensyFrame, FrameError> {
        TeensyFrame::parse(&Frame::new_checked(bytes)?)
    }

    /// Bytes [`TeensyFrame::emit`] writes: always [`FRAME_LEN`].
    pub const fn buffer_len(&self) -> usize {
        FRAME_LEN
    }

    /// Write the frame, every byte of it.
    pub fn emit(&self, buf: &mut [u8; FRAME_LEN]) {
        let mut frame = Frame::new_unchecked(&mut buf[..]);
        frame.set_header();
        for (i, &c) in self.counts.iter().enumerate() {
            frame.set_count(i, c);
        }
        frame.set_micros(self.micros);
    }

    /// The frame as bytes.
    pub fn to_bytes(&self) -> [u8; FRAME_LEN] {
        let mut buf = [0; FRAME_LEN];
        self.emit(&mut buf);
        buf
    }
}

/// Timing assumptions of [`TeensyDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecoderConfig {
    /// Nominal period between frames, microseconds.
    pub period_us: u32,
    /// Largest deviation of one step from `period_us` that still counts as "next frame".
    pub tolerance_us: u32,
    /// Largest step counted as lost frames ([`DecoderStats::timestamp_gaps`]); a larger or a
    /// backwards step is a timestamp jump (firmware restart, other device). Acceptance does not
    /// depend on it: both need the same confirmation.
    pub max_gap_us: u32,
}

impl Default for DecoderConfig {
    /// 10 ms +- 2.5 ms; gaps up to 10 s are lost frames.
    fn default() -> Self {
        DecoderConfig {
            period_us: PERIOD_US,
            tolerance_us: 2_500,
            max_gap_us: 10_000_000,
        }
    }
}

impl DecoderConfig {
    /// Whether `step` (wrapping difference of two timestamps) is one period.
    pub fn is_one_period(&self, step: u32) -> bool {
        step.abs_diff(self.period_us) <= self.tolerance_us
    }
}

/// Counters of a [`TeensyDecoder`]; every byte that does not end up in a frame is counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames delivered.
    pub frames: u64,
    /// Bytes discarded: garbage, rejected candidates' first bytes, partial frames.
    pub bytes_dropped: u64,
    /// Times the decoder lost alignment (each run of dropped bytes counts once).
    pub resyncs: u64,
    /// `FF FF FF` candidates rejected because neither the timestamp step nor the next header
    /// confirmed them.
    pub candidates_rejected: u64,
    /// Delivered frames whose timestamp step from the previous delivered frame says frames were
    /// lost in between.
    pub timestamp_gaps: u64,
    /// Estimated frames lost in those gaps (`round(step / period) - 1` each).
    pub frames_missed: u64,
    /// Delivered frames whose step from the previous delivered frame was backwards or longer than
    /// [`DecoderConfig::max_gap_us`] (a new time base: restart, wrong device, long outage).
    pub timestamp_jumps: u64,
}

/// A frame delivered by [`TeensyDecoder`], with what the timestamps say about the gap before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoded {
    /// The frame.
    pub frame: TeensyFrame,
    /// Frames estimated lost between the previous delivered frame and this one (0 normally).
    pub missed_before: u32,
}

/// Frames that must confirm a candidate that is not one period after the last frame.
const CONFIRMATIONS: usize = 2;
/// Buffer capacity: the confirmation window (three frames, 51 bytes) and a little more.
const BUF_CAP: usize = 64;

/// Streaming decoder of binary Teensy frames: arbitrary byte chunks in, frames out.
///
/// Never allocates after construction and never panics on any input. See the module
/// documentation for the acceptance rules.
#[derive(Debug, Clone)]
pub struct TeensyDecoder {
    buf: [u8; BUF_CAP],
    /// Valid bytes in `buf`; `0..=BUF_CAP`.
    len: usize,
    /// Timestamp of the last delivered frame.
    last_micros: Option<u32>,
    /// Inside a run of dropped bytes (so a run counts as one resync).
    dropping: bool,
    config: DecoderConfig,
    stats: DecoderStats,
}

impl Default for TeensyDecoder {
    fn default() -> Self {
        TeensyDecoder::new(DecoderConfig::default())
    }
}

impl TeensyDecoder {
    /// A decoder with the given timing assumptions.
    pub fn new(config: DecoderConfig) -> TeensyDecoder {
        TeensyDecoder {
            buf: [0; BUF_CAP],
            len: 0,
            last_micros: None,
            dropping: false,
            config,
            stats: DecoderStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// The timing assumptions.
    pub fn config(&self) -> DecoderConfig {
        self.config
    }

    /// Bytes held waiting for more input (a partial frame or a candidate awaiting confirmation).
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Forget buffered bytes and the time base (e.g. after reopening the port); stats are kept.
    pub fn reset(&mut self) {
        self.stats.bytes_dropped += self.len as u64;
        self.len = 0;
        self.last_micros = None;
        self.dropping = false;
    }

    /// Feed a chunk of bytes; `on_frame` is called for every frame it completes, in order.
    ///
    /// All of `input` is consumed; bytes that do not complete a frame yet stay buffered.
    pub fn feed(&mut self, mut input: &[u8], mut on_frame: impl FnMut(Decoded)) {
        loop {
            while let Some(decoded) = self.step() {
                on_frame(decoded);
            }
            if input.is_empty() {
                return;
            }
            // `step` returned None, so it needs more bytes: `len < 3 * FRAME_LEN < BUF_CAP`.
            let n = (BUF_CAP - self.len).min(input.len());
            self.buf[self.len..self.len + n].copy_from_slice(&input[..n]);
            self.len += n;
            input = &input[n..];
        }
    }

    /// Decode what the buffer allows: `Some` for a frame, `None` when more bytes are needed.
    fn step(&mut self) -> Option<Decoded> {
        'candidate: loop {
            let start = header_start(&self.buf[..self.len]);
            if start > 0 {
                self.drop_front(start);
            }
            if self.len < FRAME_LEN {
                return None;
            }
            let ts = micros_at(&self.buf, 0);
            let in_step = self
                .last_micros
                .is_some_and(|last| self.config.is_one_period(ts.wrapping_sub(last)));
            let confirmations = if in_step { 0 } else { CONFIRMATIONS };
            for k in 1..=confirmations {
                let at = k * FRAME_LEN;
                if self.len >= at + HEADER.len() && self.buf[at..at + HEADER.len()] != HEADER {
                    self.reject();
                    continue 'candidate;
                }
                if self.len < at + FRAME_LEN {
                    if let Some(p) = self.later_frame_in_step() {
                        // A later candidate one period after the last frame is the next frame;
                        // whatever is before it cannot be (it would have to be later in time
                        // and earlier in the stream). Skip it rather than wait on it.
                        self.stats.candidates_rejected += 1;
                        self.drop_front(p);
                        continue 'candidate;
                    }
                    return None;
                }
                let step =
                    micros_at(&self.buf, at).wrapping_sub(micros_at(&self.buf, at - FRAME_LEN));
                if !self.config.is_one_period(step) {
                    self.reject();
                    continue 'candidate;
                }
            }
            return Some(self.accept(ts));
        }
    }

    /// The position of a complete candidate after the front one that is one period after the
    /// last delivered frame, if the buffer holds one.
    fn later_frame_in_step(&self) -> Option<usize> {
        let last = self.last_micros?;
        (1..=self.len.checked_sub(FRAME_LEN)?).find(|&p| {
            self.buf[p..p + HEADER.len()] == HEADER
                && self
                    .config
                    .is_one_period(micros_at(&self.buf, p).wrapping_sub(last))
        })
    }

    /// Reject the candidate at the front: skip its first byte.
    fn reject(&mut self) {
        self.stats.candidates_rejected += 1;
        self.drop_front(1);
    }

    /// Deliver the frame at the front of the buffer.
    fn accept(&mut self, ts: u32) -> Decoded {
        let frame = TeensyFrame {
            counts: Frame::new_unchecked(&self.buf[..FRAME_LEN]).counts(),
            micros: ts,
        };
        let mut missed_before = 0;
        if let Some(last) = self.last_micros {
            let step = ts.wrapping_sub(last);
            if !self.config.is_one_period(step) {
                let p = self.config.period_us.max(1);
                if step > self.config.period_us && step <= self.config.max_gap_us {
                    missed_before = ((step + p / 2) / p).saturating_sub(1).max(1);
                    self.stats.timestamp_gaps += 1;
                    self.stats.frames_missed += u64::from(missed_before);
                } else {
                    self.stats.timestamp_jumps += 1;
                }
            }
        }
        self.last_micros = Some(ts);
        self.stats.frames += 1;
        self.dropping = false;
        self.consume(FRAME_LEN);
        Decoded {
            frame,
            missed_before,
        }
    }

    /// Drop `n` bytes from the front, counting them.
    fn drop_front(&mut self, n: usize) {
        self.stats.bytes_dropped += n as u64;
        if !self.dropping {
            self.stats.resyncs += 1;
            self.dropping = true;
        }
        self.consume(n);
    }

    fn consume(&mut self, n: usize) {
        debug_assert!(n <= self.len);
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }
}

/// Index of the first position where `buf` starts with `FF FF FF`, or with as much of it as fits
/// before the end; `buf.len()` if there is none.
fn header_start(buf: &[u8]) -> usize {
    (0..buf.len())
        .find(|&i| buf[i..].iter().take(HEADER.len()).all(|&b| b == 0xFF))
        .unwrap_or(buf.len())
}

/// The timestamp of a frame starting at `at` (caller guarantees `at + 17 <= buf.len()`).
fn micros_at(buf: &[u8], at: usize) -> u32 {
    Frame::new_unchecked(&buf[at..at + FRAME_LEN]).micros()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_search_keeps_partial_header_at_end() {
        assert_eq!(header_start(&[1, 2, 0xFF, 0xFF]), 2);
        assert_eq!(header_start(&[1, 0xFF, 3, 0xFF]), 3);
        assert_eq!(header_start(&[1, 2, 3]), 3);
        assert_eq!(header_start(&[0xFF, 0xFF, 0xFF, 9]), 0);
        assert_eq!(header_start(&[]), 0);
    }
}
