//! From two jaws' sample streams to the 0.1 s window the PWP reads, judged by the samples'
//! own stamps, not by when the host happened to deliver them.
//!
//! Each Teensy stamps every sample with its `micros()`, on its own 10 ms grid. A busy host
//! delivers them late and in bursts (a tty or USB CDC stall of 50-300 ms, then everything at
//! once); garbage on the line can make the decoder lose a frame or, if bytes are overwritten
//! in place, deliver wrong counts. So:
//!
//! - **Sequence from stamps.** Every sample gets a sequence number on its board's grid:
//!   the previous one plus the whole periods between their stamps (`round(step / 10 ms)`, at
//!   least 1). Missing numbers are frames that never arrived (lost or rejected by the decoder).
//! - **Plausibility.** A sample is accepted only if every count is in `[counts_min,
//!   counts_max]` and within `max_step_counts` per elapsed frame of the jaw's last accepted
//!   sample, or within `max_step_counts` of the sample rejected just before it (a real level
//!   change shows twice in a row; garbage does not). The authors' 40 real pours never move an
//!   electrode by more than 64 counts in 10 ms (99.99 % of steps are under 17), so the default
//!   of 120 passes every real step and stops the 0xFF-rich garbage counts (65535, 57155, ...)
//!   and in-range impostors (767 among neighbours of 611). A rejected sample is a gap.
//! - **Slots.** Frames are made slot by slot: slot `n` joins jaw 0's sample number
//!   `base0 + n` and jaw 1's `base1 + n`, the bases fixed when both jaws have first spoken. A
//!   slot is complete once both jaws have delivered a sample at or past it; a gap inside a
//!   jaw's stream is bridged by linear interpolation between the samples either side (so it
//!   costs no accuracy and no fault unless it is long). Late but complete deliveries simply
//!   complete several slots at once: the controller catches up from the stamped samples.
//! - **Lag.** How far the completed slots are behind the boards' present: each jaw's arrival
//!   offset (host arrival less the sample's grid time) is tracked as a running minimum, which
//!   is the undelayed delivery; the present on a board's grid is `now - offset`. The
//!   controller extrapolates its estimate over the lag beyond one period (a stalled delivery).
//!
//! Everything is in fixed buffers: nothing here allocates.

use crate::messages::JawSample;
use crate::{ELECTRODES, JAW_ELECTRODES, SAMPLE_PERIOD_NS, WINDOW_LEN, WINDOW_SAMPLES};

/// Samples per jaw held while waiting for the other jaw (0.64 s at 100 Hz: longer than any
/// delivery stall the jaw timeout allows).
pub const JAW_BACKLOG: usize = 64;
/// A stamp step of more than this many periods (or a backwards one) is a new time base (a
/// board restart, a reopened port): counted, and taken as one period.
const MAX_STEP_PERIODS: u64 = 1_000;
/// How fast the arrival offset may rise, ns per sample: 2 us per 10 ms covers a board clock
/// 200 ppm slower than the host's (crystals are within about 50 ppm).
const OFFSET_RELAX_NS: i64 = 2_000;
/// The step allowance grows with the frames since the last accepted sample, up to this many.
const MAX_STEP_FRAMES: u64 = 10;

/// What a jaw's samples must satisfy to be believed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plausibility {
    /// Counts below are implausible (0 is a broken read).
    pub counts_min: u16,
    /// Counts above are implausible (65535 is touchRead's overflow).
    pub counts_max: u16,
    /// Largest change of one electrode in one 10 ms frame.
    pub max_step_counts: u16,
}

/// Why a sample was not believed, or an electrode not trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implausible {
    /// A count outside `[counts_min, counts_max]`.
    OutOfRange {
        /// Electrode e0-e9.
        electrode: u8,
        /// The count read.
        count: u16,
    },
    /// A count too far from the jaw's last believed one.
    Jump {
        /// Electrode e0-e9.
        electrode: u8,
        /// The last believed count.
        from: u16,
        /// The count read.
        count: u16,
    },
    /// The same count on every fresh sample for too long.
    Stuck {
        /// Electrode e0-e9.
        electrode: u8,
        /// The repeated count.
        count: u16,
        /// Fresh samples in a row.
        samples: u32,
    },
}

/// One accepted sample on its board's grid.
#[derive(Debug, Clone, Copy)]
struct Stamped {
    seq: u64,
    counts: [u16; JAW_ELECTRODES],
    received_ns: u64,
}

/// What happened to one jaw's samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct JawCounts {
    /// Samples received.
    pub samples: u64,
    /// Samples rejected as implausible.
    pub rejected: u64,
    /// Frames missing from the stamps (never arrived: lost or rejected by the decoder).
    pub missed: u64,
    /// Slots bridged by interpolation (a missing or rejected sample).
    pub bridged: u64,
    /// Stamp steps taken as a new time base.
    pub jumps: u64,
    /// Accepted samples dropped because the other jaw stayed silent past the backlog.
    pub overflowed: u64,
}

/// One jaw's stream: sequence, plausibility, backlog.
#[derive(Debug, Clone, Default)]
struct JawStream {
    pending: heapless::Deque<Stamped, JAW_BACKLOG>,
    /// Sequence number and stamp of the newest sample received (accepted or not).
    seq: Option<u64>,
    micros: u32,
    /// The newest accepted sample: sequence and counts.
    accepted: Option<(u64, [u16; JAW_ELECTRODES])>,
    /// The sample rejected just before, if the last one was rejected.
    candidate: Option<[u16; JAW_ELECTRODES]>,
    /// Why the newest rejected sample was rejected (jaw-local electrode numbers).
    last_cause: Option<Implausible>,
    /// The longest hole in the stamps so far, frames, and the newest such hole.
    hole: u64,
    last_arrival_ns: Option<u64>,
    /// Running minimum of `received_ns - seq * period`.
    offset_ns: Option<i64>,
    /// The sample the newest slot used (the left end of an interpolation).
    consumed: Option<Stamped>,
    counts: JawCounts,
}

impl JawStream {
    fn push(&mut self, s: &JawSample, limits: &Plausibility) {
        self.counts.samples += 1;
        let seq = match self.seq {
            None => 0,
            Some(prev) => {
                let step = u64::from(s.micros.wrapping_sub(self.micros));
                let periods = (step + PERIOD_US / 2) / PERIOD_US;
                let periods = if periods > MAX_STEP_PERIODS {
                    self.counts.jumps += 1;
                    1
                } else {
                    periods.max(1)
                };
                self.counts.missed += periods - 1;
                prev + periods
            }
        };
        self.seq = Some(seq);
        self.micros = s.micros;
        self.last_arrival_ns = Some(s.received_ns);
        let grid = s.received_ns as i64 - (seq * SAMPLE_PERIOD_NS) as i64;
        self.offset_ns = Some(
            self.offset_ns
                .map_or(grid, |o| (o + OFFSET_RELAX_NS).min(grid)),
        );

        match self.judge(seq, &s.counts, limits) {
            None => {
                if let Some((last, _)) = self.accepted {
                    self.hole = self.hole.max(seq - last - 1);
                }
                self.accepted = Some((seq, s.counts));
                self.candidate = None;
                let stamped = Stamped {
                    seq,
                    counts: s.counts,
                    received_ns: s.received_ns,
                };
                if let Err(stamped) = self.pending.push_back(stamped) {
                    self.pending.pop_front();
                    self.counts.overflowed += 1;
                    let _ = self.pending.push_back(stamped);
                }
            }
            Some(cause) => {
                self.counts.rejected += 1;
                self.last_cause = Some(cause);
                self.candidate = Some(s.counts);
            }
        }
    }

    /// `None` if the sample is believed, else why not.
    fn judge(
        &self,
        seq: u64,
        counts: &[u16; JAW_ELECTRODES],
        limits: &Plausibility,
    ) -> Option<Implausible> {
        for (e, &c) in counts.iter().enumerate() {
            if c < limits.counts_min || c > limits.counts_max {
                return Some(Implausible::OutOfRange {
                    electrode: e as u8,
                    count: c,
                });
            }
        }
        let (last_seq, last) = self.accepted?;
        let frames = (seq - last_seq).clamp(1, MAX_STEP_FRAMES) as u32;
        let allowance = u32::from(limits.max_step_counts) * frames;
        let near = |a: &[u16; JAW_ELECTRODES], allowed: u32| {
            a.iter()
                .zip(counts)
                .position(|(&x, &c)| u32::from(x.abs_diff(c)) > allowed)
        };
        let jumped = near(&last, allowance)?;
        // A level that really moved shows on two samples in a row; garbage does not.
        if self
            .candidate
            .is_some_and(|cand| near(&cand, u32::from(limits.max_step_counts)).is_none())
        {
            return None;
        }
        Some(Implausible::Jump {
            electrode: jumped as u8,
            from: last[jumped],
            count: counts[jumped],
        })
    }

    /// Frames on the grid since the newest accepted sample, if the newest sample was rejected.
    fn rejected_run(&self) -> u64 {
        match (self.seq, self.accepted) {
            (Some(seq), Some((acc, _))) if seq > acc => seq - acc,
            (Some(_), None) if self.counts.rejected > 0 => self.counts.rejected,
            _ => 0,
        }
    }

    /// The sample for sequence `seq` without consuming it: exact, bridged, or not yet known.
    fn peek(&self, seq: u64) -> Option<([u16; JAW_ELECTRODES], bool, u64)> {
        let next = self.pending.iter().find(|s| s.seq >= seq)?;
        if next.seq == seq {
            return Some((next.counts, true, next.received_ns));
        }
        let Some(prev) = self.consumed.filter(|p| p.seq < seq) else {
            return Some((next.counts, false, next.received_ns));
        };
        let f = (seq - prev.seq) as f64 / (next.seq - prev.seq) as f64;
        let counts = core::array::from_fn(|e| {
            let (a, b) = (f64::from(prev.counts[e]), f64::from(next.counts[e]));
            (a + (b - a) * f).round() as u16
        });
        Some((counts, false, next.received_ns))
    }

    /// Consumes the samples up to `seq`, after [`JawStream::peek`] gave a frame for it.
    fn consume(&mut self, seq: u64, exact: bool) {
        while self.pending.front().is_some_and(|s| s.seq <= seq) {
            self.consumed = self.pending.pop_front();
        }
        if !exact {
            self.counts.bridged += 1;
        }
    }
}

/// The boards' period in microseconds, as the stamps count it.
const PERIOD_US: u64 = SAMPLE_PERIOD_NS / 1_000;

/// Both jaws' streams and the slot counter that joins them.
#[derive(Debug, Clone)]
pub struct JawStreams {
    jaws: [JawStream; 2],
    limits: Plausibility,
    /// Each jaw's sequence number of slot 0, once both have spoken.
    base: Option<[u64; 2]>,
    /// The next slot to make.
    next_slot: u64,
}

/// One slot's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignedFrame {
    /// Slot number: 10 ms of board time per slot since the first.
    pub slot: u64,
    /// e0-e9: jaw 0's five electrodes, then jaw 1's.
    pub counts: [u16; ELECTRODES],
    /// Which jaws' samples are real (not bridged).
    pub fresh: [bool; 2],
    /// Arrival of the newest sample the frame used, ns.
    pub newest_ns: u64,
}

impl JawStreams {
    /// Streams judged by `limits`.
    pub fn new(limits: Plausibility) -> JawStreams {
        JawStreams {
            jaws: Default::default(),
            limits,
            base: None,
            next_slot: 0,
        }
    }

    /// Takes this tick's samples (`jaws[j]` in arrival order).
    pub fn push(&mut self, jaws: [&[JawSample]; 2]) {
        for (stream, samples) in self.jaws.iter_mut().zip(jaws) {
            for s in samples {
                stream.push(s, &self.limits);
            }
        }
        if self.base.is_none() {
            if let (Some(a), Some(b)) = (self.jaws[0].pending.back(), self.jaws[1].pending.back()) {
                // Pair the two boards by what arrived last: neither clock knows the other.
                self.base = Some([a.seq, b.seq]);
                for stream in &mut self.jaws {
                    let newest = stream.pending.back().map(|s| s.seq).unwrap_or(0);
                    while stream.pending.front().is_some_and(|s| s.seq < newest) {
                        stream.pending.pop_front();
                    }
                }
            }
        }
    }

    /// The next complete slot's frame, if both jaws have delivered that far.
    pub fn next_frame(&mut self) -> Option<AlignedFrame> {
        let base = self.base?;
        let seq = base.map(|b| b + self.next_slot);
        let a = self.jaws[0].peek(seq[0])?;
        let b = self.jaws[1].peek(seq[1])?;
        self.jaws[0].consume(seq[0], a.1);
        self.jaws[1].consume(seq[1], b.1);
        let mut counts = [0u16; ELECTRODES];
        counts[..JAW_ELECTRODES].copy_from_slice(&a.0);
        counts[JAW_ELECTRODES..].copy_from_slice(&b.0);
        let slot = self.next_slot;
        self.next_slot += 1;
        Some(AlignedFrame {
            slot,
            counts,
            fresh: [a.1, b.1],
            newest_ns: a.2.max(b.2),
        })
    }

    /// Arrival of each jaw's newest sample (believed or not), ns.
    pub fn last_arrival_ns(&self) -> [Option<u64>; 2] {
        [0, 1].map(|j| self.jaws[j].last_arrival_ns)
    }

    /// How far the frames made so far lag the boards' present at `now_ns`, beyond one period:
    /// 0 while deliveries are on time, the stall's length while one is stalled. 0 before the
    /// first frame.
    pub fn lag_ns(&self, now_ns: u64) -> u64 {
        let Some(base) = self.base else { return 0 };
        if self.next_slot == 0 {
            return 0;
        }
        (0..2)
            .filter_map(|j| {
                let offset = self.jaws[j].offset_ns?;
                let made = (base[j] + self.next_slot - 1) * SAMPLE_PERIOD_NS;
                let present = now_ns as i64 - offset;
                Some((present - made as i64 - SAMPLE_PERIOD_NS as i64).max(0) as u64)
            })
            .max()
            .unwrap_or(0)
    }

    /// Per jaw: the run of rejected samples now, frames, and the longest hole in its stamps
    /// between two believed samples, frames.
    pub fn runs(&self) -> [(u64, u64); 2] {
        [0, 1].map(|j| (self.jaws[j].rejected_run(), self.jaws[j].hole))
    }

    /// Why jaw `jaw`'s newest rejected sample was rejected, electrodes numbered e0-e9.
    pub fn last_cause(&self, jaw: usize) -> Option<Implausible> {
        let offset = (jaw * JAW_ELECTRODES) as u8;
        self.jaws[jaw].last_cause.map(|c| match c {
            Implausible::OutOfRange { electrode, count } => Implausible::OutOfRange {
                electrode: electrode + offset,
                count,
            },
            Implausible::Jump {
                electrode,
                from,
                count,
            } => Implausible::Jump {
                electrode: electrode + offset,
                from,
                count,
            },
            stuck => stuck,
        })
    }

    /// Forgets the holes seen so far: what matters is the stream from the pour's start on
    /// (a burst while waiting to pour costs nothing).
    pub fn forget_holes(&mut self) {
        for jaw in &mut self.jaws {
            jaw.hole = 0;
        }
    }

    /// What happened to each jaw's samples.
    pub fn counts(&self) -> [JawCounts; 2] {
        [self.jaws[0].counts, self.jaws[1].counts]
    }
}

/// The last [`WINDOW_SAMPLES`] frames, in a fixed buffer.
#[derive(Debug, Clone)]
pub struct SampleWindow {
    frames: [[u16; ELECTRODES]; WINDOW_SAMPLES],
    /// Index of the oldest frame once full; next slot to write.
    head: usize,
    len: usize,
}

impl Default for SampleWindow {
    fn default() -> Self {
        SampleWindow {
            frames: [[0; ELECTRODES]; WINDOW_SAMPLES],
            head: 0,
            len: 0,
        }
    }
}

impl SampleWindow {
    /// Adds the newest frame, dropping the oldest once full.
    pub fn push(&mut self, frame: [u16; ELECTRODES]) {
        self.frames[self.head] = frame;
        self.head = (self.head + 1) % WINDOW_SAMPLES;
        self.len = (self.len + 1).min(WINDOW_SAMPLES);
    }

    /// Whether it holds a whole window.
    pub fn is_full(&self) -> bool {
        self.len == WINDOW_SAMPLES
    }

    /// Writes the window oldest frame first, sample-major (`out[s * 10 + e]`), as raw counts:
    /// the layout a PWP reads ([`crate::Window`]).
    pub fn write_to(&self, out: &mut [f32; WINDOW_LEN]) {
        let start = if self.is_full() { self.head } else { 0 };
        for s in 0..WINDOW_SAMPLES {
            let frame = &self.frames[(start + s) % WINDOW_SAMPLES];
            for (e, &c) in frame.iter().enumerate() {
                out[s * ELECTRODES + e] = f32::from(c);
            }
        }
    }
}

/// Stuck electrodes: the same count on every fresh sample for too long.
#[derive(Debug, Clone)]
pub struct ElectrodeHealth {
    last: [Option<u16>; ELECTRODES],
    /// Fresh samples in a row with the same count.
    repeats: [u32; ELECTRODES],
}

impl Default for ElectrodeHealth {
    fn default() -> Self {
        ElectrodeHealth {
            last: [None; ELECTRODES],
            repeats: [0; ELECTRODES],
        }
    }
}

impl ElectrodeHealth {
    /// Checks a frame; only the electrodes of jaws with a fresh sample count.
    pub fn check(&mut self, frame: &AlignedFrame, stuck_samples: u32) -> Option<Implausible> {
        let mut verdict = None;
        for (e, &count) in frame.counts.iter().enumerate() {
            if !frame.fresh[e / JAW_ELECTRODES] {
                continue;
            }
            if self.last[e] == Some(count) {
                self.repeats[e] += 1;
            } else {
                self.last[e] = Some(count);
                self.repeats[e] = 0;
            }
            if self.repeats[e] >= stuck_samples {
                verdict.get_or_insert(Implausible::Stuck {
                    electrode: e as u8,
                    count,
                    samples: self.repeats[e],
                });
            }
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: Plausibility = Plausibility {
        counts_min: 1,
        counts_max: 65_000,
        max_step_counts: 120,
    };

    fn sample(jaw: u8, base: u16, k: u32, at: u64) -> JawSample {
        JawSample {
            jaw,
            counts: core::array::from_fn(|i| base + i as u16),
            micros: 5_000_000 + k * 10_000,
            received_ns: at,
            missed_before: 0,
        }
    }

    #[test]
    fn slots_join_the_jaws_by_their_stamps_and_catch_up_after_a_stall() {
        let mut s = JawStreams::new(LIMITS);
        s.push([&[sample(0, 100, 0, 1)], &[]]);
        assert!(s.next_frame().is_none(), "jaw 1 never seen");
        s.push([&[sample(0, 101, 1, 2)], &[sample(1, 500, 7, 3)]]);
        let f = s.next_frame().unwrap();
        assert_eq!(f.counts, [101, 102, 103, 104, 105, 500, 501, 502, 503, 504]);
        assert_eq!((f.slot, f.fresh), (0, [true, true]));
        assert!(s.next_frame().is_none());
        // Jaw 1 stalls for three samples, then delivers them all at once.
        for k in 2..5 {
            s.push([&[sample(0, 100 + k as u16, k, 10 * k as u64)], &[]]);
            assert!(s.next_frame().is_none(), "slot {k} waits for jaw 1");
        }
        let late: Vec<JawSample> = (8..11).map(|k| sample(1, 500 + k as u16, k, 50)).collect();
        s.push([&[], &late]);
        let caught: Vec<AlignedFrame> = std::iter::from_fn(|| s.next_frame()).collect();
        assert_eq!(caught.len(), 3);
        assert_eq!(caught[2].counts[0], 104);
        assert_eq!(caught[2].counts[5], 510);
        assert!(caught.iter().all(|f| f.fresh == [true, true]));
        assert_eq!(s.counts()[1].missed, 0);
    }

    #[test]
    fn garbage_is_a_bridged_gap_and_a_real_level_change_is_believed() {
        let mut s = JawStreams::new(LIMITS);
        let mut frames = Vec::new();
        for k in 0..8u32 {
            let mut a = sample(0, 600 + 2 * k as u16, k, u64::from(k));
            let b = sample(1, 600, k, u64::from(k));
            if k == 3 {
                a.counts[2] = 65_535; // out of range
            }
            if k == 5 {
                a.counts[0] = 767; // in range, but no electrode moves 150 counts in 10 ms
            }
            s.push([&[a], &[b]]);
            frames.extend(std::iter::from_fn(|| s.next_frame()));
        }
        assert_eq!(frames.len(), 8);
        assert_eq!(s.counts()[0].rejected, 2);
        // The rejected samples are bridged between their neighbours.
        assert_eq!(frames[3].counts[2], 608);
        assert!(!frames[3].fresh[0]);
        assert_eq!(frames[5].counts[0], 610);
        assert!(frames.iter().all(|f| f.counts.iter().all(|&c| c < 700)));

        // A real step shows twice and is believed from its second sample on.
        let mut s = JawStreams::new(LIMITS);
        for k in 0..6u32 {
            let level = if k < 3 { 600 } else { 900 };
            s.push([&[sample(0, level, k, 0)], &[sample(1, 600, k, 0)]]);
        }
        assert_eq!(s.counts()[0].rejected, 1);
        assert_eq!(s.runs()[0].0, 0);
    }

    #[test]
    fn the_lag_is_the_stall_beyond_one_period() {
        let mut s = JawStreams::new(LIMITS);
        let ms = 1_000_000u64;
        for k in 0..5u32 {
            let at = 1_000 * ms + u64::from(k) * 10 * ms + 2 * ms;
            s.push([&[sample(0, 600, k, at)], &[sample(1, 600, k, at)]]);
            while s.next_frame().is_some() {}
        }
        let last = 1_000 * ms + 40 * ms + 2 * ms;
        assert_eq!(s.lag_ns(last + 5 * ms), 0, "on time");
        assert_eq!(s.lag_ns(last + 130 * ms), 120 * ms, "stalled 130 ms");
    }

    #[test]
    fn the_window_is_written_oldest_first() {
        let mut w = SampleWindow::default();
        let mut out = [0f32; 100];
        for k in 0..13u16 {
            w.push([k; 10]);
            assert_eq!(w.is_full(), k >= 9);
        }
        w.write_to(&mut out);
        for s in 0..10 {
            assert_eq!(out[s * 10], (s + 3) as f32);
            assert_eq!(out[s * 10 + 9], (s + 3) as f32);
        }
    }

    #[test]
    fn stuck_needs_fresh_repeats() {
        let mut h = ElectrodeHealth::default();
        let mut frame = AlignedFrame {
            slot: 0,
            counts: [700; 10],
            fresh: [true, true],
            newest_ns: 0,
        };
        for k in 0..5u16 {
            frame.counts = core::array::from_fn(|e| 700 + k + e as u16);
            frame.counts[3] = 650;
            let v = h.check(&frame, 4);
            assert_eq!(v.is_some(), k == 4, "{k}: {v:?}");
        }
        // Bridged frames (not fresh) never make an electrode stuck.
        let mut h = ElectrodeHealth::default();
        frame.fresh = [false, false];
        for _ in 0..10 {
            assert_eq!(h.check(&frame, 4), None);
        }
    }
}
