//! From two jaws' sample streams to the 0.1 s window the PWP reads.
//!
//! The Teensys are not synchronised and each has its own clock, so frames are made on the
//! controller's clock: every tick takes the newest sample each jaw delivered since the last
//! tick (sample and hold) and joins them into one 10-electrode frame. At 100 Hz on both sides
//! that is one fresh sample per jaw per tick; a late or missing sample repeats the previous one
//! for a tick, and a jaw silent for `jaw_timeout_s` is a fault. The window then spans exactly
//! the last ten ticks, 0.1 s of controller time, whatever either board's crystal does.

use crate::dataset::ELECTRODES;
use crate::io::{JawSample, JAW_ELECTRODES};
use crate::pwp::WINDOW_SAMPLES;

/// The newest sample of each jaw, held between arrivals.
#[derive(Debug, Clone, Default)]
pub struct JawAligner {
    latest: [Option<JawSample>; 2],
    /// Frames each jaw's decoder reported lost.
    missed: [u64; 2],
    /// Ticks at which a jaw had no new sample.
    held: [u64; 2],
}

/// This tick's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignedFrame {
    /// e0-e9: jaw 0's five electrodes, then jaw 1's.
    pub counts: [u16; ELECTRODES],
    /// Which jaws delivered a new sample this tick.
    pub fresh: [bool; 2],
    /// Arrival of the newest sample in the frame, ns.
    pub newest_ns: u64,
}

impl JawAligner {
    /// Takes this tick's samples (`jaws[j]` in arrival order) and returns the frame, once both
    /// jaws have delivered at least one sample.
    pub fn update(&mut self, jaws: [&[JawSample]; 2]) -> Option<AlignedFrame> {
        let mut fresh = [false; 2];
        for (j, samples) in jaws.iter().enumerate() {
            for s in samples.iter() {
                self.missed[j] += u64::from(s.missed_before);
            }
            if let Some(s) = samples.last() {
                self.latest[j] = Some(*s);
                fresh[j] = true;
            } else {
                self.held[j] += 1;
            }
        }
        let (a, b) = (self.latest[0]?, self.latest[1]?);
        let mut counts = [0u16; ELECTRODES];
        counts[..JAW_ELECTRODES].copy_from_slice(&a.counts);
        counts[JAW_ELECTRODES..].copy_from_slice(&b.counts);
        Some(AlignedFrame {
            counts,
            fresh,
            newest_ns: a.received_ns.max(b.received_ns),
        })
    }

    /// Arrival time of each jaw's newest sample, ns.
    pub fn last_received_ns(&self) -> [Option<u64>; 2] {
        self.latest.map(|s| s.map(|s| s.received_ns))
    }

    /// Frames lost per jaw (decoder's estimate) and ticks held per jaw.
    pub fn losses(&self) -> ([u64; 2], [u64; 2]) {
        (self.missed, self.held)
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
    /// the layout [`crate::pwp::PwpPredictor::predict`] normalizes.
    pub fn write_to(&self, out: &mut [f32; WINDOW_SAMPLES * ELECTRODES]) {
        let start = if self.is_full() { self.head } else { 0 };
        for s in 0..WINDOW_SAMPLES {
            let frame = &self.frames[(start + s) % WINDOW_SAMPLES];
            for (e, &c) in frame.iter().enumerate() {
                out[s * ELECTRODES + e] = f32::from(c);
            }
        }
    }
}

/// Per-electrode plausibility: range and stuck values, on fresh samples only.
#[derive(Debug, Clone)]
pub struct ElectrodeHealth {
    last: [Option<u16>; ELECTRODES],
    /// Fresh samples in a row with the same count.
    repeats: [u32; ELECTRODES],
}

/// An implausible electrode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implausible {
    OutOfRange {
        electrode: u8,
        count: u16,
    },
    Stuck {
        electrode: u8,
        count: u16,
        samples: u32,
    },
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
    /// Checks a frame; only the electrodes of jaws with a fresh sample count towards "stuck".
    pub fn check(
        &mut self,
        frame: &AlignedFrame,
        range: (u16, u16),
        stuck_samples: u32,
    ) -> Option<Implausible> {
        let mut verdict = None;
        for (e, &count) in frame.counts.iter().enumerate() {
            if count < range.0 || count > range.1 {
                verdict.get_or_insert(Implausible::OutOfRange {
                    electrode: e as u8,
                    count,
                });
            }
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

    fn sample(jaw: u8, base: u16, at: u64) -> JawSample {
        JawSample {
            jaw,
            counts: core::array::from_fn(|i| base + i as u16),
            micros: 0,
            received_ns: at,
            missed_before: 0,
        }
    }

    #[test]
    fn frames_join_the_newest_sample_of_each_jaw_and_hold_a_missing_one() {
        let mut a = JawAligner::default();
        assert!(
            a.update([&[sample(0, 100, 1)], &[]]).is_none(),
            "jaw 1 never seen"
        );
        let f = a
            .update([
                &[sample(0, 200, 2), sample(0, 300, 3)],
                &[sample(1, 500, 4)],
            ])
            .unwrap();
        assert_eq!(f.counts, [300, 301, 302, 303, 304, 500, 501, 502, 503, 504]);
        assert_eq!(f.fresh, [true, true]);
        assert_eq!(f.newest_ns, 4);
        let f = a.update([&[], &[sample(1, 600, 5)]]).unwrap();
        assert_eq!(&f.counts[..5], &[300, 301, 302, 303, 304], "held");
        assert_eq!(f.fresh, [false, true]);
        assert_eq!(a.losses().1, [1, 1]);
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
    fn stuck_needs_fresh_repeats_and_range_is_checked_every_frame() {
        let mut h = ElectrodeHealth::default();
        let mut frame = AlignedFrame {
            counts: [700; 10],
            fresh: [true, true],
            newest_ns: 0,
        };
        for k in 0..5u16 {
            frame.counts = core::array::from_fn(|e| 700 + k + e as u16);
            frame.counts[3] = 650;
            let v = h.check(&frame, (1, 65_000), 4);
            assert_eq!(v.is_some(), k == 4, "{k}: {v:?}");
        }
        // Held frames (not fresh) never make an electrode stuck.
        let mut h = ElectrodeHealth::default();
        frame.fresh = [false, false];
        for _ in 0..10 {
            assert_eq!(h.check(&frame, (1, 65_000), 4), None);
        }
        frame.counts[7] = 65_535;
        assert_eq!(
            h.check(&frame, (1, 65_000), 4),
            Some(Implausible::OutOfRange {
                electrode: 7,
                count: 65_535
            })
        );
    }
}
