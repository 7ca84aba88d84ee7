//! Recorded pours as the trainer sees them: raw counts and the scale weight resampled onto the
//! capacitance clock, both as flat `f32` arrays indexed by sample.

use crate::dataset::wrist::{TiltProfile, WristAngle};
use crate::dataset::{Trial, ELECTRODES};
use crate::pwp::{rest_level, Normalization, WINDOW_SAMPLES};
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
    /// The wrist's tilt at each capacitance sample, deg (`arm.csv`, or the authors' profile).
    pub wrist_deg: Vec<f32>,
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
        let wrist = WristAngle::of(trial, TiltProfile::default());
        let wrist_deg = cap.t_s.iter().map(|t| wrist.deg(*t) as f32).collect();
        Ok(PourSeries {
            id: trial.id.clone(),
            substance,
            counts,
            weight,
            wrist_deg,
        })
    }

    /// The pour as if everything had happened `factor` times as fast: sample `i` of the copy
    /// is the recording at sample position `i x factor` (counts, scale and wrist linearly
    /// interpolated together), named `<id>@x<factor>`.
    pub fn time_warped(&self, factor: f32) -> PourSeries {
        let n = self.len();
        let len = (((n - 1) as f32 / factor).floor() as usize + 1).max(1);
        let mut counts = Vec::with_capacity(len * ELECTRODES);
        let mut weight = Vec::with_capacity(len);
        let mut wrist_deg = Vec::with_capacity(len);
        for i in 0..len {
            let pos = i as f32 * factor;
            let lo = (pos.floor() as usize).min(n - 1);
            let hi = (lo + 1).min(n - 1);
            let frac = pos - lo as f32;
            let lerp = |a: f32, b: f32| a + frac * (b - a);
            for e in 0..ELECTRODES {
                counts.push(lerp(
                    self.counts[lo * ELECTRODES + e],
                    self.counts[hi * ELECTRODES + e],
                ));
            }
            weight.push(lerp(self.weight[lo], self.weight[hi]));
            wrist_deg.push(lerp(self.wrist_deg[lo], self.wrist_deg[hi]));
        }
        PourSeries {
            id: format!("{}@x{factor:.2}", self.id),
            substance: self.substance,
            counts,
            weight,
            wrist_deg,
        }
    }

    /// The resting level of the pour ([`rest_level`] of its first window).
    pub fn rest_level(&self) -> [f32; ELECTRODES] {
        rest_level(self.window(0))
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

/// Mean and standard deviation of each electrode over all samples of `series` (less each
/// pour's resting level when `relative`), no standard deviation below `std_floor` counts.
pub fn fit_normalization(series: &[PourSeries], std_floor: f32, relative: bool) -> Normalization {
    let mut stats = Moments::default();
    for s in series {
        let rest = if relative {
            s.rest_level()
        } else {
            [0.0; ELECTRODES]
        };
        for sample in s.counts.chunks_exact(ELECTRODES) {
            stats.add(sample, &rest);
        }
    }
    stats.normalization(std_floor)
}

/// Mean and standard deviation of the wrist angle over every sample of `series`, no standard
/// deviation below 1 deg.
pub fn fit_wrist(series: &[PourSeries]) -> crate::pwp::ScalarNorm {
    let (mut sum, mut sq, mut n) = (0.0f64, 0.0f64, 0usize);
    for v in series.iter().flat_map(|s| &s.wrist_deg) {
        sum += f64::from(*v);
        sq += f64::from(*v).powi(2);
        n += 1;
    }
    let n = n.max(1) as f64;
    let mean = sum / n;
    crate::pwp::ScalarNorm {
        mean: mean as f32,
        std: ((sq / n - mean * mean).max(0.0).sqrt() as f32).max(1.0),
    }
}

/// Mean and standard deviation of the pours' resting levels, per electrode, no standard
/// deviation below `std_floor` counts (the levels of a rest-referenced model's extra inputs).
pub fn fit_rest_levels(series: &[PourSeries], std_floor: f32) -> Normalization {
    let mut stats = Moments::default();
    for s in series {
        stats.add(&s.rest_level(), &[0.0; ELECTRODES]);
    }
    stats.normalization(std_floor)
}

/// Running sums for a per-electrode mean and standard deviation.
#[derive(Default)]
struct Moments {
    sum: [f64; ELECTRODES],
    sq: [f64; ELECTRODES],
    n: usize,
}

impl Moments {
    fn add(&mut self, sample: &[f32], less: &[f32; ELECTRODES]) {
        for e in 0..ELECTRODES {
            let v = f64::from(sample[e] - less[e]);
            self.sum[e] += v;
            self.sq[e] += v * v;
        }
        self.n += 1;
    }

    fn normalization(&self, std_floor: f32) -> Normalization {
        let n = self.n.max(1) as f64;
        let mean: Vec<f32> = self.sum.iter().map(|s| (s / n) as f32).collect();
        let std = (0..ELECTRODES)
            .map(|e| {
                let var = (self.sq[e] / n - (self.sum[e] / n).powi(2)).max(0.0);
                // A dead electrode must not divide by zero, nor a quiet one be blown up.
                (var.sqrt() as f32).max(std_floor.max(1e-3))
            })
            .collect();
        Normalization { mean, std }
    }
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
            wrist_deg: vec![0.0; 4],
        };
        assert_eq!(s.weight_at(1.5), (2.0, 2.0));
        assert_eq!(s.weight_at(0.0), (0.0, 0.0));
        assert_eq!(s.weight_at(3.0), (6.0, 0.0));
        assert_eq!(s.weight_at(10.0), (6.0, 0.0));
    }

    fn ramp_series(samples: usize) -> PourSeries {
        PourSeries {
            id: "t".into(),
            substance: 0,
            counts: (0..samples * ELECTRODES)
                .map(|i| 500.0 + (i % ELECTRODES) as f32 * 10.0 + (i / ELECTRODES) as f32)
                .collect(),
            weight: vec![0.0; samples],
            wrist_deg: vec![0.0; samples],
        }
    }

    #[test]
    fn relative_normalization_takes_each_pour_less_its_first_windows_mean() {
        let s = ramp_series(30);
        // Electrode e reads 500 + 10 e + k at sample k; the first window's mean is 500 + 10 e + 4.5.
        assert_eq!(s.rest_level()[3], 534.5);
        let n = fit_normalization(std::slice::from_ref(&s), 0.0, true);
        // Relative counts k - 4.5 for k = 0..29: mean 10, for every electrode.
        assert!(
            n.mean.iter().all(|m| (m - 10.0).abs() < 1e-4),
            "{:?}",
            n.mean
        );
        let a = fit_normalization(std::slice::from_ref(&s), 0.0, false);
        assert!((a.mean[3] - 544.5).abs() < 1e-3, "{:?}", a.mean);
        assert_eq!(n.std, a.std);
    }

    #[test]
    fn a_time_warped_pour_is_the_same_pour_faster() {
        let mut s = ramp_series(101);
        s.weight = (0..101).map(|i| i as f32).collect();
        s.wrist_deg = (0..101).map(|i| 0.09 * i as f32).collect();
        let fast = s.time_warped(1.25);
        assert_eq!(fast.len(), 81);
        // Sample 8 of the copy is sample 10 of the recording, for every series at once.
        assert_eq!(fast.weight[8], 10.0);
        assert!((fast.wrist_deg[8] - 0.9).abs() < 1e-5);
        assert_eq!(
            fast.counts[8 * ELECTRODES + 3],
            s.counts[10 * ELECTRODES + 3]
        );
        // Between samples, interpolated.
        assert!((fast.weight[1] - 1.25).abs() < 1e-6);
        let slow = s.time_warped(0.8);
        assert_eq!(slow.len(), 126);
        assert_eq!(slow.weight[125], 100.0);
        assert_eq!(slow.id, "t@x0.80");
    }

    #[test]
    fn the_std_floor_keeps_a_quiet_electrode_from_being_blown_up() {
        let mut s = ramp_series(40);
        for k in 0..40 {
            s.counts[k * ELECTRODES + 9] = 600.0 + (k % 2) as f32 * 0.5;
        }
        let loose = fit_normalization(std::slice::from_ref(&s), 0.0, false);
        let floored = fit_normalization(std::slice::from_ref(&s), 5.0, false);
        assert!((loose.std[9] - 0.25).abs() < 1e-3, "{}", loose.std[9]);
        assert_eq!(floored.std[9], 5.0);
        // An electrode that moves more than the floor keeps its own spread.
        assert_eq!(floored.std[0], loose.std[0]);
        assert!(floored.std[0] > 5.0);
    }
}
