//! Recorded pours as the trainer sees them: raw counts and the scale weight resampled onto the
//! capacitance clock, both as flat `f32` arrays indexed by sample.

use crate::dataset::{Trial, ELECTRODES};
use crate::pwp::{Normalization, WINDOW_SAMPLES};
use anyhow::{bail, Result};

/// One recorded pour, ready for windowing.
#[derive(Debug, Clone)]
pub struct PourSeries {
    /// Trial id.
    pub id: String,
    /// Embedding row of its substance.
    pub substance: usize,
    /// Raw counts, `len x ELECTRODES`, sample-major.
    pub counts: Vec<f32>,
    /// Grams on the scale at each capacitance sample.
    pub weight: Vec<f32>,
}

impl PourSeries {
    /// Builds the series of a trial, resampling its weight onto the capacitance timestamps.
    pub fn from_trial(trial: &Trial, substance: usize) -> Result<Self> {
        let cap = &trial.capacitance;
        if trial.weight.is_none() {
            bail!(
                "trial {}: no weight.csv, the PWP cannot be trained on it",
                trial.id
            );
        }
        if cap.t_s.len() < 2 * WINDOW_SAMPLES {
            bail!("trial {}: only {} samples", trial.id, cap.t_s.len());
        }
        let counts = cap.counts.iter().flat_map(|c| c.iter().copied()).collect();
        let weight = cap
            .t_s
            .iter()
            .map(|t| trial.weight_at(*t).expect("weight present") as f32)
            .collect();
        Ok(PourSeries {
            id: trial.id.clone(),
            substance,
            counts,
            weight,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.weight.len()
    }

    /// Whether the series is empty.
    pub fn is_empty(&self) -> bool {
        self.weight.is_empty()
    }

    /// Number of window start positions (`start + WINDOW_SAMPLES <= len`).
    pub fn window_count(&self) -> usize {
        self.len().saturating_sub(WINDOW_SAMPLES - 1)
    }

    /// The raw window starting at sample `start`.
    #[inline]
    pub fn window(&self, start: usize) -> &[f32] {
        &self.counts[start * ELECTRODES..(start + WINDOW_SAMPLES) * ELECTRODES]
    }

    /// Measured weight at fractional sample position `pos` by linear interpolation, and its
    /// slope in grams per sample (zero beyond the recording, where the value is held), so that
    /// gradients reach the predicted offsets.
    #[inline]
    pub fn weight_at(&self, pos: f32) -> (f32, f32) {
        let n = self.weight.len();
        if pos <= 0.0 {
            return (self.weight[0], 0.0);
        }
        let i = pos.floor() as usize;
        if i + 1 >= n {
            return (self.weight[n - 1], 0.0);
        }
        let frac = pos - i as f32;
        let (a, b) = (self.weight[i], self.weight[i + 1]);
        (a + frac * (b - a), b - a)
    }
}

/// Mean and standard deviation of each electrode over all samples of `series`.
pub fn fit_normalization(series: &[PourSeries]) -> Normalization {
    let mut sum = [0.0f64; ELECTRODES];
    let mut sq = [0.0f64; ELECTRODES];
    let mut n = 0usize;
    for s in series {
        for sample in s.counts.chunks_exact(ELECTRODES) {
            for e in 0..ELECTRODES {
                sum[e] += sample[e] as f64;
                sq[e] += (sample[e] as f64).powi(2);
            }
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    let std = (0..ELECTRODES)
        .map(|e| {
            let var = (sq[e] / n - (sum[e] / n).powi(2)).max(0.0);
            // A dead electrode must not divide by zero: fall back to one count.
            (var.sqrt() as f32).max(1.0)
        })
        .collect();
    Normalization { mean, std }
}

/// Writes the normalized window of `series` at `start` into `dst`.
#[inline]
pub fn normalize_window(dst: &mut [f32], src: &[f32], norm: &Normalization) {
    for (d, s) in dst
        .chunks_exact_mut(ELECTRODES)
        .zip(src.chunks_exact(ELECTRODES))
    {
        for e in 0..ELECTRODES {
            d[e] = (s[e] - norm.mean[e]) / norm.std[e];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_interpolation_and_slope() {
        let s = PourSeries {
            id: "t".into(),
            substance: 0,
            counts: vec![0.0; 4 * ELECTRODES],
            weight: vec![0.0, 1.0, 3.0, 6.0],
        };
        assert_eq!(s.weight_at(1.5), (2.0, 2.0));
        assert_eq!(s.weight_at(0.0), (0.0, 0.0));
        assert_eq!(s.weight_at(3.0), (6.0, 0.0));
        assert_eq!(s.weight_at(10.0), (6.0, 0.0));
    }
}
