//! What a PWP may read besides one 0.1 s window of counts: the wrist's tilt when the window
//! ends, and a downsampled history of the counts before the window. The card says which
//! ([`InputContext`]); the trainer, the offline predictions and the control loop's rule all
//! build a [`WindowContext`] with the functions here, so the three read the same thing.
//!
//! Why: one window shows how the content moves now, not how much of it has already left, and
//! a granular bed moves in steps whose grams depend on how far the pour has gone. The tilt and
//! the last second or two of counts say where in the pour the window is.

use super::card::CardError;
use crate::dataset::ELECTRODES;
use serde::{Deserialize, Serialize};

/// Most history blocks a card may ask for.
pub const MAX_HISTORY_BLOCKS: usize = 32;
/// Most samples per history block (1 s at 100 Hz).
pub const MAX_BLOCK_SAMPLES: usize = 100;

/// A standardized scalar input: `(value - mean) / std`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScalarNorm {
    /// Mean over the training samples.
    pub mean: f32,
    /// Standard deviation over the training samples (positive).
    pub std: f32,
}

/// The counts before a window, as `blocks` means of `block_samples` consecutive samples each,
/// the most recent block (ending just before the window's first sample) first. Samples before
/// the recording (or, live, before the cup stood at rest) read as the resting level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistorySpec {
    /// Blocks, at most [`MAX_HISTORY_BLOCKS`].
    pub blocks: usize,
    /// Samples per block, at most [`MAX_BLOCK_SAMPLES`].
    pub block_samples: usize,
}

impl HistorySpec {
    /// Samples the history spans.
    pub fn samples(&self) -> usize {
        self.blocks * self.block_samples
    }

    /// Fills `history` with the block means; `before(k)` is the sample `k + 1` samples before
    /// the window's first one, `None` before the recording began (read as `rest`).
    #[inline]
    pub fn fill<'s>(
        &self,
        history: &mut [[f32; ELECTRODES]; MAX_HISTORY_BLOCKS],
        rest: &[f32; ELECTRODES],
        before: impl Fn(usize) -> Option<&'s [f32]>,
    ) {
        let inv = 1.0 / self.block_samples as f32;
        for (b, block) in history.iter_mut().take(self.blocks).enumerate() {
            let mut sum = [0.0f32; ELECTRODES];
            for k in b * self.block_samples..(b + 1) * self.block_samples {
                let sample = before(k).unwrap_or(rest);
                for e in 0..ELECTRODES {
                    sum[e] += sample[e];
                }
            }
            *block = sum.map(|s| s * inv);
        }
    }

    /// Checks the sizes; the error names the field.
    pub fn validate(&self) -> Result<(), CardError> {
        if !(1..=MAX_HISTORY_BLOCKS).contains(&self.blocks) {
            return Err(CardError::field(
                "context.history.blocks",
                format!("is {}, must be 1..={MAX_HISTORY_BLOCKS}", self.blocks),
            ));
        }
        if !(1..=MAX_BLOCK_SAMPLES).contains(&self.block_samples) {
            return Err(CardError::field(
                "context.history.block_samples",
                format!("is {}, must be 1..={MAX_BLOCK_SAMPLES}", self.block_samples),
            ));
        }
        Ok(())
    }
}

/// What a card's network reads after the window (and the resting level, when rest-referenced):
/// the wrist angle (1 input), then the history (`blocks x ELECTRODES`, standardized like the
/// window's counts). Absent in cards written before it existed: nothing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputContext {
    /// The wrist's tilt from upright at the window's last sample, deg, standardized.
    pub wrist_deg: Option<ScalarNorm>,
    /// The counts before the window.
    pub history: Option<HistorySpec>,
}

impl InputContext {
    /// Whether the network reads nothing beyond the window (and resting level).
    pub fn is_empty(&self) -> bool {
        self.wrist_deg.is_none() && self.history.is_none()
    }

    /// Inputs it adds.
    pub fn extra_inputs(&self) -> usize {
        usize::from(self.wrist_deg.is_some())
            + self
                .history
                .map_or(0, |h| h.blocks.min(MAX_HISTORY_BLOCKS) * ELECTRODES)
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<(), CardError> {
        if let Some(w) = self.wrist_deg {
            if !w.mean.is_finite() {
                return Err(CardError::field("context.wrist_deg.mean", "is not finite"));
            }
            if !(w.std.is_finite() && w.std > 0.0) {
                return Err(CardError::field(
                    "context.wrist_deg.std",
                    "must be finite and positive",
                ));
            }
        }
        if let Some(h) = self.history {
            h.validate()?;
        }
        Ok(())
    }
}

/// One window's context, as its reader knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowContext {
    /// The wrist's tilt from upright at the window's last sample, deg.
    pub wrist_deg: f32,
    /// Raw count means of the blocks before the window, most recent first
    /// ([`HistorySpec::fill`]); only the card's `blocks` are read.
    pub history: [[f32; ELECTRODES]; MAX_HISTORY_BLOCKS],
}

impl WindowContext {
    /// The context of a cup standing upright at `rest` since before the history began.
    pub fn at_rest(rest: &[f32; ELECTRODES]) -> Self {
        WindowContext {
            wrist_deg: 0.0,
            history: [*rest; MAX_HISTORY_BLOCKS],
        }
    }
}

/// The context of the window starting at sample `start` of a recording: `counts` its raw
/// samples (sample-major, [`ELECTRODES`] each), `wrist_deg` the wrist angle at the window's
/// last sample, `rest` its resting level. The trainer and the offline predictions both read
/// a recorded window's context through this, as the control loop's rule reads it live.
pub fn recorded_context(
    context: &InputContext,
    counts: &[f32],
    start: usize,
    wrist_deg: f32,
    rest: &[f32; ELECTRODES],
    out: &mut WindowContext,
) {
    out.wrist_deg = wrist_deg;
    if let Some(h) = context.history {
        h.fill(&mut out.history, rest, |k| {
            (k < start).then(|| {
                let i = start - 1 - k;
                &counts[i * ELECTRODES..(i + 1) * ELECTRODES]
            })
        });
    }
}

/// The last samples seen live, for the history of the next window: a ring allocated once
/// (the control loop's rule pushes every frame's newest sample; nothing allocates after
/// [`PastSamples::new`]).
#[derive(Debug, Clone)]
pub struct PastSamples {
    ring: Vec<[f32; ELECTRODES]>,
    /// Index of the next write.
    head: usize,
    /// Samples held (at most the ring's length).
    len: usize,
}

impl PastSamples {
    /// Room for `samples` samples.
    pub fn new(samples: usize) -> Self {
        PastSamples {
            ring: vec![[0.0; ELECTRODES]; samples.max(1)],
            head: 0,
            len: 0,
        }
    }

    /// Forgets every sample (a new pour).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Appends the newest sample, dropping the oldest when full.
    #[inline]
    pub fn push(&mut self, sample: &[f32]) {
        let slot = &mut self.ring[self.head];
        slot.copy_from_slice(&sample[..ELECTRODES]);
        self.head = (self.head + 1) % self.ring.len();
        self.len = (self.len + 1).min(self.ring.len());
    }

    /// The sample `k` samples before the newest (0 = the newest), if still held.
    #[inline]
    pub fn back(&self, k: usize) -> Option<&[f32]> {
        (k < self.len).then(|| {
            let n = self.ring.len();
            self.ring[(self.head + n - 1 - k) % n].as_slice()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_blocks_are_means_most_recent_first_and_rest_before_the_recording() {
        let spec = HistorySpec {
            blocks: 3,
            block_samples: 2,
        };
        // Samples 0..4 before the window read 10, 11, 12, 13 (k = 0 is the nearest); older
        // samples do not exist.
        let samples: Vec<[f32; ELECTRODES]> =
            (0..4).map(|k| [10.0 + k as f32; ELECTRODES]).collect();
        let mut h = [[0.0; ELECTRODES]; MAX_HISTORY_BLOCKS];
        spec.fill(&mut h, &[100.0; ELECTRODES], |k| {
            samples.get(k).map(|s| s.as_slice())
        });
        assert_eq!(h[0][0], 10.5);
        assert_eq!(h[1][3], 12.5);
        assert_eq!(h[2][9], 100.0);
        assert_eq!(h[3][0], 0.0, "blocks past the spec are untouched");
    }

    #[test]
    fn the_ring_keeps_the_newest_samples() {
        let mut p = PastSamples::new(3);
        assert!(p.back(0).is_none());
        for v in 0..5 {
            p.push(&[v as f32; ELECTRODES]);
        }
        assert_eq!(p.back(0).unwrap()[0], 4.0);
        assert_eq!(p.back(2).unwrap()[0], 2.0);
        assert!(p.back(3).is_none());
        p.clear();
        assert!(p.back(0).is_none());
    }

    #[test]
    fn out_of_range_history_is_named() {
        let c = InputContext {
            wrist_deg: None,
            history: Some(HistorySpec {
                blocks: 1000,
                block_samples: 10,
            }),
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("context.history.blocks"), "{e}");
        let c = InputContext {
            wrist_deg: Some(ScalarNorm {
                mean: 1.0,
                std: 0.0,
            }),
            history: None,
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("wrist_deg.std"));
    }
}
