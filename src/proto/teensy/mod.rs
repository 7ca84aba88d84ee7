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
//! `0xFF` is a legal data byte: a count of `0xFFFF`, `0xFF00` or `0x00FF`, or timestamp bytes
//! (every stamp in the last 16.7 s before the `micros()` wrap starts with `FF`), can put
//! `FF FF FF` anywhere. The authors' reader trusts the first `FF FF FF` it sees; [`TeensyDecoder`]
//! trusts no 17 bytes unless the byte stream and the board's clock both say they are one whole
//! frame. The frame has no checksum, so what there is to go on is:
//!
//! * *structure*: a header every 17 bytes;
//! * *the grid*: the board stamps a sample every 10 ms, so a real frame's stamp is `k` periods
//!   (within [`DecoderConfig::tolerance_us`]) after the last delivered frame's, `k >= 1`;
//! * *byte accounting*: between two real frames `k` periods apart the stream carries exactly
//!   `17 * (k - 1)` bytes. More means bytes were inserted, fewer that bytes were lost.
//!
//! Structure and grid alone are not enough. When a burst of garbage lands inside frame `N`, a
//! false `FF FF FF` in the garbage can lie exactly 17 bytes before the end of `N`: that window
//! (false header, garbage, the tail of `N`'s counts, `N`'s *real* stamp) is one period after
//! frame `N - 1` and the next real frame follows it contiguously. Only the byte accounting tells:
//! bytes were dropped before it, more than the grid allows.
//!
//! # The acceptance rules
//!
//! The decoder looks at the 17 bytes that start at the first `FF FF FF` of what it holds (the
//! *candidate*; bytes before it are dropped) and judges them by what directly precedes them:
//!
//! 1. **A delivered frame** (no byte dropped since). A candidate one period after it is delivered
//!    at once, as soon as its last byte arrives: the real-time path waits for nothing. A
//!    candidate `k >= 2` periods after it (whole frames lost) is delivered once the next frame
//!    confirms it (`FF FF FF` 17 bytes on, a stamp one period later); one off the grid (a new
//!    time base) once the next *two* do.
//! 2. **Dropped bytes.** If the candidate is on the grid of the last delivered frame (`k`
//!    periods) and the bytes carried since that frame are `17 * (k - 1)` or fewer by less than a
//!    frame (bytes were lost, none inserted), and no `FF FF FF` lies inside it (a window shifted
//!    early by lost bytes carries the real frame's header inside it), it is delivered once the
//!    next frame confirms it. Otherwise (more bytes than the grid allows, a large loss, or a
//!    header inside) it is *untrusted*: consumed whole, counted in
//!    [`DecoderStats::frames_untrusted`], its counts never delivered. A candidate off the grid, or
//!    with no frame delivered yet, becomes an untrusted start of a new time base when the next
//!    two frames confirm it (else it is rejected).
//! 3. **An untrusted frame.** A candidate one period after it is delivered at once if it is also
//!    on the grid of the last delivered frame; after an untrusted start of a new time base, once
//!    the next frame confirms it. Anything else is judged as after dropped bytes (2).
//! 4. **Nothing** (the first byte of the stream, or after [`TeensyDecoder::reset`]): delivered
//!    once the next two frames confirm it.
//!
//! A rejected candidate costs its first byte; the search for `FF FF FF` resumes one byte later.
//! A delivered frame's [`Decoded::missed_before`] counts the periods since the previous delivered
//! frame less one, so it covers lost, rejected and untrusted frames alike.
//!
//! What this costs: a burst of garbage between two frames, or inside one, costs the frame after
//! it too (it is untrusted: it cannot be told from garbage ending in a real tail); joining a
//! stream mid-frame costs the first whole frame for the same reason; a lost byte costs only its
//! frame, and the frame after it arrives 10 ms late (it waits for its confirmation); a corrupted
//! header or stamp byte costs only its frame. The controller bridges gaps; it cannot unsee a
//! false sample.
//!
//! Every decision looks at a fixed set of bytes at fixed offsets from the candidate and is taken
//! as soon as those bytes are there, so the frames and the counters do not depend on how the
//! stream is cut into reads. Stamps are `u32` microseconds and wrap every 71.6 minutes; every
//! step is a wrapping subtraction and every product is computed in `u64`, so the wrap is
//! invisible and no [`DecoderConfig`] can overflow.
//!
//! # What cannot be detected
//!
//! * A byte overwritten in place, length intact: a wrong count byte is delivered as is (the
//!   controller's plausibility check, not the decoder, must catch it); a wrong stamp byte is
//!   caught unless the stamp stays within the tolerance.
//! * Damage inside a frame that directly follows a delivered frame, when the bytes that end up
//!   in its stamp are by chance within the tolerance of one period (for example the stamp's high
//!   bytes replaced by `FF` bytes a few milliseconds before the wrap). That frame is delivered
//!   at once by rule 1, which the real-time path needs; the bytes after it betray the damage,
//!   but too late. For random bytes the chance is about `2 * tolerance / 2^32` per damaged frame.
//! * Bytes inserted and as many lost between two frames: the accounting balances, as it does for
//!   an overwrite in place.
//!
//! The decoder never allocates: its buffer is a 64-byte array, enough for a candidate and the two
//! frames that may confirm it. It is meant to run on a reader thread that pushes samples into a
//! wait-free ring for the control loop.

pub mod text;

/// Bytes in one binary frame.
pub const FRAME_LEN: usize = 17;
/// The header that starts every frame.
pub const HEADER: [u8; 3] = [0xFF; 3];
/// Electrodes (counts) per frame: one board reads one jaw's five
/// ([`robocap_controller::JAW_ELECTRODES`], the one definition).
pub use robocap_controller::JAW_ELECTRODES;
/// Teensy LC pins of the five counts, in frame order.
pub const PINS: [u8; JAW_ELECTRODES] = [1, 15, 16, 18, 23];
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
        assert!(
            i < JAW_ELECTRODES,
            "count index {i} out of 0..{JAW_ELECTRODES}"
        );
        let b = &self.buffer.as_ref()[field::count(i)];
        u16::from_le_bytes([b[0], b[1]])
    }

    /// All five counts in pin order.
    pub fn counts(&self) -> [u16; JAW_ELECTRODES] {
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
        assert!(
            i < JAW_ELECTRODES,
            "count index {i} out of 0..{JAW_ELECTRODES}"
        );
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
    pub counts: [u16; JAW_ELECTRODES],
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
///
/// Any values are accepted: every step is a wrapping `u32` difference and every product of
/// periods is computed in `u64`, so nothing overflows. Meaningful values have
/// `0 < tolerance_us < period_us / 2` (else neighbouring grid slots overlap and the grid check
/// weakens); with `period_us == 0` only [`DecoderConfig::is_one_period`] holds, never a longer
/// gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecoderConfig {
    /// Nominal period between frames, microseconds.
    pub period_us: u32,
    /// Largest deviation of a step from a whole number of periods that is still on the grid.
    pub tolerance_us: u32,
    /// Largest step that is still on the grid of the last delivered frame (lost frames, counted
    /// in [`DecoderStats::timestamp_gaps`]); a larger or a backwards step is off the grid: a new
    /// time base (firmware restart, other device, long outage), which needs the stronger
    /// confirmation.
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

    /// How many periods `step` (wrapping difference of two timestamps) is on the grid: `Some(1)`
    /// if [`DecoderConfig::is_one_period`]; `Some(k)`, `k >= 2`, if `step` is within the
    /// tolerance of `k` periods and at most [`DecoderConfig::max_gap_us`]; `None` otherwise.
    pub fn grid_periods(&self, step: u32) -> Option<u32> {
        if self.is_one_period(step) {
            return Some(1);
        }
        if step > self.max_gap_us || self.period_us == 0 {
            return None;
        }
        let (s, p) = (u64::from(step), u64::from(self.period_us));
        let k = (s + p / 2) / p;
        if k >= 2 && s.abs_diff(k * p) <= u64::from(self.tolerance_us) {
            u32::try_from(k).ok()
        } else {
            None
        }
    }
}

/// Counters of a [`TeensyDecoder`]; every byte fed is in exactly one of: a delivered frame, an
/// untrusted frame, the dropped bytes, or [`TeensyDecoder::pending`]:
/// `17 * (frames + frames_untrusted) + bytes_dropped + pending == bytes fed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames delivered.
    pub frames: u64,
    /// Bytes discarded: garbage, rejected candidates' first bytes, partial frames.
    pub bytes_dropped: u64,
    /// Times the decoder lost alignment (each run of dropped bytes counts once).
    pub resyncs: u64,
    /// `FF FF FF` candidates rejected: their confirming frames were not there.
    pub candidates_rejected: u64,
    /// Well-formed frames on the grid consumed whole but not delivered, because what came
    /// before them (dropped bytes the accounting cannot explain, or an untrusted frame that
    /// they do not follow) means they may be garbage ending in a real frame's tail. Their 17
    /// bytes are not in `bytes_dropped`.
    pub frames_untrusted: u64,
    /// Delivered frames whose timestamp step from the previous delivered frame says frames were
    /// lost (or not delivered) in between.
    pub timestamp_gaps: u64,
    /// Frames missing in those gaps (`k - 1` for a step of `k` periods).
    pub frames_missed: u64,
    /// Delivered frames whose step from the previous delivered frame was off the grid
    /// (backwards, longer than [`DecoderConfig::max_gap_us`], or not a whole number of
    /// periods): a new time base.
    pub timestamp_jumps: u64,
}

/// A frame delivered by [`TeensyDecoder`], with what the timestamps say about the gap before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoded {
    /// The frame.
    pub frame: TeensyFrame,
    /// Frames missing between the previous delivered frame and this one (lost, rejected or
    /// untrusted); 0 normally, and after a new time base.
    pub missed_before: u32,
}

/// Buffer capacity: a candidate and the two frames that may confirm it (51 bytes), and a little
/// more.
const BUF_CAP: usize = 64;

/// Largest excess of bytes carried over the grid's `17 * (k - 1)` (a burst) for which a
/// candidate after dropped bytes still counts as on the anchor's grid; beyond it, only the
/// confirmation of a new time base counts.
const MAX_EXCESS: i128 = 2 * FRAME_LEN as i128;

/// What the bytes at the front of the buffer directly follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum After {
    /// Nothing: the start of the stream, or of a [`TeensyDecoder::reset`].
    Start,
    /// The last delivered frame (its stamp is the anchor).
    Delivered,
    /// A frame consumed whole but not delivered.
    Untrusted {
        /// Its stamp.
        micros: u32,
        /// It was on the anchor's grid (else it starts a new time base).
        on_grid: bool,
    },
    /// Dropped bytes.
    Dropped,
}

/// What to do with the candidate at the front of the buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Deliver it.
    Deliver,
    /// Consume it whole without delivering it.
    Untrusted {
        /// See [`After::Untrusted`].
        on_grid: bool,
    },
    /// Drop its first byte.
    Reject,
    /// The bytes that decide are not there yet.
    Wait,
}

/// Whether the frames after a candidate confirm it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Confirmation {
    Yes,
    No,
    Wait,
}

/// Streaming decoder of binary Teensy frames: arbitrary byte chunks in, frames out.
///
/// Never allocates after construction and never panics on any input or configuration. Its
/// output and counters depend only on the bytes fed, not on how they were split into calls to
/// [`TeensyDecoder::feed`]. See the module documentation for the acceptance rules.
#[derive(Debug, Clone)]
pub struct TeensyDecoder {
    buf: [u8; BUF_CAP],
    /// Valid bytes in `buf`; `0..=BUF_CAP`, and below `3 * FRAME_LEN` whenever `feed` copies.
    len: usize,
    /// Stamp of the last delivered frame: the grid every candidate is judged on.
    anchor: Option<u32>,
    /// Bytes dropped or consumed untrusted since the last delivered frame (or the start).
    since_anchor: u64,
    /// What the front of `buf` directly follows.
    after: After,
    /// The last four bytes consumed (dropped or in a frame), oldest first; zeros at the start.
    last4: [u8; 4],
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
            anchor: None,
            since_anchor: 0,
            after: After::Start,
            last4: [0; 4],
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

    /// Forget buffered bytes and the time base (e.g. after reopening the port); stats are kept,
    /// the buffered bytes counted as dropped.
    pub fn reset(&mut self) {
        self.stats.bytes_dropped += self.len as u64;
        self.len = 0;
        self.anchor = None;
        self.since_anchor = 0;
        self.after = After::Start;
        self.last4 = [0; 4];
        self.dropping = false;
    }

    /// Feed a chunk of bytes; `on_frame` is called for every frame it completes, in order.
    ///
    /// All of `input` is consumed; bytes that do not complete a decision yet stay buffered.
    pub fn feed(&mut self, mut input: &[u8], mut on_frame: impl FnMut(Decoded)) {
        loop {
            while let Some(decoded) = self.step() {
                on_frame(decoded);
            }
            if input.is_empty() {
                return;
            }
            // `step` returned None, so it waits for a byte of the candidate or of its two
            // confirming frames: `len < 3 * FRAME_LEN < BUF_CAP`.
            debug_assert!(self.len < 3 * FRAME_LEN);
            let n = (BUF_CAP - self.len).min(input.len());
            self.buf[self.len..self.len + n].copy_from_slice(&input[..n]);
            self.len += n;
            input = &input[n..];
        }
    }

    /// Decode what the buffer allows: `Some` for a frame, `None` when more bytes are needed.
    fn step(&mut self) -> Option<Decoded> {
        loop {
            let start = header_start(&self.buf[..self.len]);
            if start > 0 {
                self.drop_front(start);
            }
            if self.len < FRAME_LEN {
                return None;
            }
            let ts = micros_at(&self.buf, 0);
            match self.judge(ts) {
                Verdict::Deliver => return Some(self.deliver(ts)),
                Verdict::Untrusted { on_grid } => self.consume_untrusted(ts, on_grid),
                Verdict::Reject => {
                    self.stats.candidates_rejected += 1;
                    self.drop_front(1);
                }
                Verdict::Wait => return None,
            }
        }
    }

    /// The rules of the module documentation, for the complete candidate at the front whose
    /// stamp is `ts`. Reads only the candidate and the frames that confirm it.
    fn judge(&self, ts: u32) -> Verdict {
        let cfg = self.config;
        match (self.after, self.anchor) {
            (After::Delivered, Some(anchor)) => {
                if cfg.is_one_period(ts.wrapping_sub(anchor)) {
                    return Verdict::Deliver;
                }
                // Whole frames lost, or a new time base. No bytes were carried in between, so
                // nothing pins `k`, and the grid alone is weak (near the wrap, FF-rich bytes
                // land on it about a third of the time): three frames must agree.
                self.confirmed(2).verdict(Verdict::Deliver)
            }
            (After::Untrusted { micros, on_grid }, anchor) => {
                if cfg.is_one_period(ts.wrapping_sub(micros)) {
                    let on_anchor_grid = on_grid
                        && anchor.is_some_and(|a| cfg.grid_periods(ts.wrapping_sub(a)).is_some());
                    if on_anchor_grid && !inner_header(&self.buf[..FRAME_LEN]) {
                        return Verdict::Deliver;
                    }
                    // A new time base, or FF-rich like the garbage it may be: one more frame
                    // must agree.
                    if on_anchor_grid || !on_grid {
                        match self.confirmed(1) {
                            Confirmation::Yes => return Verdict::Deliver,
                            Confirmation::Wait => return Verdict::Wait,
                            Confirmation::No => {}
                        }
                    }
                }
                self.judge_after_drop(ts)
            }
            (After::Dropped, _) => self.judge_after_drop(ts),
            (After::Start | After::Delivered, _) => self.confirmed(2).verdict(Verdict::Deliver),
        }
    }

    /// Rule 2: a candidate that follows dropped bytes (or an untrusted frame it does not
    /// continue).
    fn judge_after_drop(&self, ts: u32) -> Verdict {
        // Bytes carried since the anchor beyond the `17 * (k - 1)` of the frames between.
        let excess = self
            .anchor
            .and_then(|a| self.config.grid_periods(ts.wrapping_sub(a)))
            .map(|k| {
                i128::from(self.since_anchor) - i128::from(FRAME_LEN as u64 * u64::from(k - 1))
            });
        match excess {
            // Fewer bytes than the grid says: bytes lost. Or a frame lost and a burst inserted,
            // which the count cannot tell apart; the content can. After a loss, the bytes just
            // before the candidate are the damaged frame's stamp, one period earlier, and no
            // header lies inside the candidate (a window shifted early by the loss would carry
            // the real header inside it).
            Some(e) if e <= 0 && -e < FRAME_LEN as i128 => {
                let after_a_frame = self
                    .config
                    .is_one_period(ts.wrapping_sub(u32::from_le_bytes(self.last4)));
                if after_a_frame && !inner_header(&self.buf[..FRAME_LEN]) {
                    self.confirmed(1).verdict(Verdict::Deliver)
                } else {
                    Verdict::Untrusted { on_grid: true }
                }
            }
            // Bytes inserted (a burst): maybe garbage ending in a real frame's tail.
            Some(e) if 0 < e && e <= MAX_EXCESS => Verdict::Untrusted { on_grid: true },
            // Off the grid, or on it by stamp only (the bytes carried say another `k`): a new
            // time base, if three frames agree.
            _ => self
                .confirmed(2)
                .verdict(Verdict::Untrusted { on_grid: false }),
        }
    }

    /// Whether the `n` (1 or 2) frames after the candidate confirm it: `FF FF FF` every 17
    /// bytes, each stamp one period after the one before.
    fn confirmed(&self, n: usize) -> Confirmation {
        for k in 1..=n {
            let at = k * FRAME_LEN;
            if self.len < at + HEADER.len() {
                return Confirmation::Wait;
            }
            if self.buf[at..at + HEADER.len()] != HEADER {
                return Confirmation::No;
            }
            if self.len < at + FRAME_LEN {
                return Confirmation::Wait;
            }
            let step = micros_at(&self.buf, at).wrapping_sub(micros_at(&self.buf, at - FRAME_LEN));
            if !self.config.is_one_period(step) {
                return Confirmation::No;
            }
        }
        Confirmation::Yes
    }

    /// Deliver the frame at the front of the buffer.
    fn deliver(&mut self, ts: u32) -> Decoded {
        let frame = TeensyFrame {
            counts: Frame::new_unchecked(&self.buf[..FRAME_LEN]).counts(),
            micros: ts,
        };
        let mut missed_before = 0;
        if let Some(anchor) = self.anchor {
            match self.config.grid_periods(ts.wrapping_sub(anchor)) {
                Some(1) => {}
                Some(k) => {
                    missed_before = k - 1;
                    self.stats.timestamp_gaps += 1;
                    self.stats.frames_missed += u64::from(missed_before);
                }
                None => self.stats.timestamp_jumps += 1,
            }
        }
        self.anchor = Some(ts);
        self.since_anchor = 0;
        self.after = After::Delivered;
        self.dropping = false;
        self.stats.frames += 1;
        self.consume(FRAME_LEN);
        Decoded {
            frame,
            missed_before,
        }
    }

    /// Consume the frame at the front whole, without delivering it.
    fn consume_untrusted(&mut self, ts: u32, on_grid: bool) {
        self.stats.frames_untrusted += 1;
        self.since_anchor += FRAME_LEN as u64;
        self.after = After::Untrusted {
            micros: ts,
            on_grid,
        };
        self.dropping = false;
        self.consume(FRAME_LEN);
    }

    /// Drop `n` bytes from the front, counting them.
    fn drop_front(&mut self, n: usize) {
        self.stats.bytes_dropped += n as u64;
        self.since_anchor += n as u64;
        self.after = After::Dropped;
        if !self.dropping {
            self.stats.resyncs += 1;
            self.dropping = true;
        }
        self.consume(n);
    }

    fn consume(&mut self, n: usize) {
        debug_assert!(n <= self.len);
        // Shift the consumed bytes through `last4` (at most its four newest matter).
        for &b in &self.buf[n.saturating_sub(4)..n] {
            self.last4 = [self.last4[1], self.last4[2], self.last4[3], b];
        }
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }
}

impl Confirmation {
    /// `yes` if confirmed, [`Verdict::Reject`] if not, [`Verdict::Wait`] if undecided.
    fn verdict(self, yes: Verdict) -> Verdict {
        match self {
            Confirmation::Yes => yes,
            Confirmation::No => Verdict::Reject,
            Confirmation::Wait => Verdict::Wait,
        }
    }
}

/// Index of the first position where `buf` starts with `FF FF FF`, or with as much of it as fits
/// before the end; `buf.len()` if there is none.
fn header_start(buf: &[u8]) -> usize {
    (0..buf.len())
        .find(|&i| buf[i..].iter().take(HEADER.len()).all(|&b| b == 0xFF))
        .unwrap_or(buf.len())
}

/// Whether `FF FF FF` occurs in `frame` (17 bytes) other than at its start: what a window
/// shifted early by lost bytes shows (the real frame's header inside it).
fn inner_header(frame: &[u8]) -> bool {
    frame[1..].windows(HEADER.len()).any(|w| w == HEADER)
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

    #[test]
    fn inner_header_looks_past_the_first_byte_only() {
        let mut f = [0u8; FRAME_LEN];
        f[..3].copy_from_slice(&HEADER);
        assert!(!inner_header(&f));
        f[3] = 0xFF;
        assert!(inner_header(&f), "FF FF FF FF: a header at offset 1");
        f[3] = 0;
        f[14..17].copy_from_slice(&HEADER);
        assert!(inner_header(&f), "at the last offset");
    }

    #[test]
    fn grid_periods_rounds_to_whole_periods_within_the_tolerance() {
        let c = DecoderConfig::default();
        assert_eq!(c.grid_periods(10_000), Some(1));
        assert_eq!(c.grid_periods(7_500), Some(1));
        assert_eq!(c.grid_periods(7_499), None);
        assert_eq!(c.grid_periods(12_501), None);
        assert_eq!(c.grid_periods(20_400), Some(2));
        assert_eq!(c.grid_periods(15_000), None);
        assert_eq!(c.grid_periods(0), None);
        assert_eq!(c.grid_periods(10_000_000), Some(1000));
        assert_eq!(c.grid_periods(10_000_001), None, "beyond max_gap_us");
        assert_eq!(c.grid_periods(u32::MAX), None, "backwards");
        // Extreme configurations: no overflow, no panic.
        let wide = DecoderConfig {
            period_us: u32::MAX,
            tolerance_us: u32::MAX,
            max_gap_us: u32::MAX,
        };
        assert_eq!(wide.grid_periods(u32::MAX), Some(1));
        let tiny = DecoderConfig {
            period_us: 1,
            tolerance_us: 0,
            max_gap_us: u32::MAX,
        };
        assert_eq!(tiny.grid_periods(u32::MAX), Some(u32::MAX));
        let zero = DecoderConfig {
            period_us: 0,
            tolerance_us: 0,
            max_gap_us: u32::MAX,
        };
        assert_eq!(zero.grid_periods(0), Some(1));
        assert_eq!(zero.grid_periods(5), None);
    }
}
