//! The PWP loss of the paper, `L = L_weight + 0.2 L_aux + 1.0 L_p1 + 0.1 L_p2`, with its
//! gradient with respect to the network outputs.
//!
//! All positions and offsets are in samples (100 Hz). For a window starting at sample `s` with
//! outputs `(dw, o_s, o_e)`:
//! - `L_weight`: mean of `(dw - d)^2` with `d = w(s + h + o_e) - w(s + o_s)`, `h` the window
//!   length, `w` the measured weight interpolated linearly (so gradients reach the offsets);
//!   `d` below `target_floor_g` counts as 0 (no flow; the authors' 0.3 g scale-noise floor).
//! - `L_p1`: hinge `mean(relu(O_min - o_s)) + mean(relu(O_min - o_e))`, `O_min` = 15 samples.
//! - `L_aux`: for a prefix of a trial cut into consecutive non-overlapping windows, the sum of
//!   their `dw` must equal the measured weight at the end of the last one,
//!   `w(s_last + h + o_e_last)`; mean over prefixes of the squared error.
//! - `L_p2`: within a prefix, the end offset of each window equals the start offset of the next,
//!   mean of the squared differences; mean over prefixes.
//! - `L_track` (not in the paper; weight 0 reproduces it): within a prefix, the running sum
//!   after *every* window must equal the measured weight at that window's end,
//!   `w(s_j + h + o_e_j)`; mean over the prefix's windows of the squared error, mean over
//!   prefixes. `L_aux` asks this of the last window only, so a prefix of 100 windows teaches
//!   the running estimate (what the controller stops on) at one moment; `L_track` at 100.

use super::series::PourSeries;
use crate::pwp::WINDOW_SAMPLES;
use serde::{Deserialize, Serialize};

/// Weights and constants of the loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossConfig {
    /// Weight of `L_aux` (paper: 0.2).
    pub aux_weight: f32,
    /// Weight of `L_p1` (paper: 1.0).
    pub p1_weight: f32,
    /// Weight of `L_p2` (paper: 0.1).
    pub p2_weight: f32,
    /// `O_min` of the hinge, samples (paper: 15 = 0.15 s).
    pub o_min_samples: f32,
    /// Weight of `L_track` (paper: none, 0).
    pub track_weight: f32,
    /// Targets below this count as no flow, grams (authors: 0.3).
    pub target_floor_g: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            aux_weight: 0.2,
            p1_weight: 1.0,
            p2_weight: 0.1,
            o_min_samples: 15.0,
            track_weight: 0.0,
            target_floor_g: 0.3,
        }
    }
}

/// A window of the main batch: trial index and start sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowRef {
    /// Index into the series slice.
    pub trial: usize,
    /// First sample.
    pub start: usize,
}

/// A prefix of a trial: `windows` consecutive windows from `first_start`, occupying consecutive
/// rows of the batch from `first_row`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PrefixRef {
    /// Index into the series slice.
    pub trial: usize,
    /// Start sample of the first window.
    pub first_start: usize,
    /// Number of windows.
    pub windows: usize,
    /// Batch row of the first window.
    pub first_row: usize,
}

/// Sums of the loss terms over a batch, so that chunks of a validation pass can be added up.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossSums {
    /// Sum of squared window errors.
    pub weight_sq: f64,
    /// Sum of the two hinges over windows.
    pub p1: f64,
    /// Windows counted.
    pub windows: usize,
    /// Sum over prefixes of the squared sum error.
    pub aux_sq: f64,
    /// Sum over prefixes of the mean squared offset mismatch.
    pub p2: f64,
    /// Sum over prefixes of the mean squared running-sum error.
    pub track_sq: f64,
    /// Prefixes counted.
    pub prefixes: usize,
}

/// The loss terms, each a mean.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LossTerms {
    /// `L_weight`.
    pub weight: f64,
    /// `L_aux`.
    pub aux: f64,
    /// `L_p1`.
    pub p1: f64,
    /// `L_p2`.
    pub p2: f64,
    /// `L_track` (0 in logs written before it existed).
    #[serde(default)]
    pub track: f64,
    /// Weighted total.
    pub total: f64,
}

impl LossSums {
    /// Adds another chunk's sums.
    pub fn add(&mut self, o: &LossSums) {
        self.weight_sq += o.weight_sq;
        self.p1 += o.p1;
        self.windows += o.windows;
        self.aux_sq += o.aux_sq;
        self.p2 += o.p2;
        self.track_sq += o.track_sq;
        self.prefixes += o.prefixes;
    }

    /// Means and the weighted total.
    pub fn terms(&self, cfg: &LossConfig) -> LossTerms {
        let per = |s: f64, n: usize| if n == 0 { 0.0 } else { s / n as f64 };
        let weight = per(self.weight_sq, self.windows);
        let p1 = per(self.p1, self.windows);
        let aux = per(self.aux_sq, self.prefixes);
        let p2 = per(self.p2, self.prefixes);
        let track = per(self.track_sq, self.prefixes);
        LossTerms {
            weight,
            aux,
            p1,
            p2,
            track,
            total: weight
                + cfg.aux_weight as f64 * aux
                + cfg.p1_weight as f64 * p1
                + cfg.p2_weight as f64 * p2
                + cfg.track_weight as f64 * track,
        }
    }
}

/// Loss sums of a batch whose outputs are `out` (`[rows, 3]`), with main windows in rows
/// `0..main.len()` and prefixes where their [`PrefixRef`] says. When `dout` is given it receives
/// the gradient of the batch's total loss (means over this batch) with respect to `out`.
pub fn batch_loss(
    out: &[f32],
    main: &[WindowRef],
    prefixes: &[PrefixRef],
    series: &[PourSeries],
    cfg: &LossConfig,
    mut dout: Option<&mut [f32]>,
) -> LossSums {
    let h = WINDOW_SAMPLES as f32;
    let mut sums = LossSums::default();
    if let Some(d) = dout.as_deref_mut() {
        d.fill(0.0);
    }
    let inv_b = 1.0 / main.len().max(1) as f32;
    for (row, w) in main.iter().enumerate() {
        let s = &series[w.trial];
        let (dw, o_s, o_e) = (out[row * 3], out[row * 3 + 1], out[row * 3 + 2]);
        let (w_end, slope_end) = s.weight_at(w.start as f32 + h + o_e);
        let (w_start, slope_start) = s.weight_at(w.start as f32 + o_s);
        let raw = w_end - w_start;
        let floored = raw < cfg.target_floor_g;
        let target = if floored { 0.0 } else { raw };
        let err = dw - target;
        sums.weight_sq += (err as f64).powi(2);
        let hinge_s = (cfg.o_min_samples - o_s).max(0.0);
        let hinge_e = (cfg.o_min_samples - o_e).max(0.0);
        sums.p1 += (hinge_s + hinge_e) as f64;
        if let Some(d) = dout.as_deref_mut() {
            let g = 2.0 * err * inv_b;
            d[row * 3] += g;
            if !floored {
                d[row * 3 + 1] += g * slope_start;
                d[row * 3 + 2] -= g * slope_end;
            }
            let p1 = cfg.p1_weight * inv_b;
            if hinge_s > 0.0 {
                d[row * 3 + 1] -= p1;
            }
            if hinge_e > 0.0 {
                d[row * 3 + 2] -= p1;
            }
        }
    }
    sums.windows = main.len();

    let inv_p = 1.0 / prefixes.len().max(1) as f32;
    for p in prefixes {
        let s = &series[p.trial];
        let rows = p.first_row..p.first_row + p.windows;
        let total: f32 = rows.clone().map(|r| out[r * 3]).sum();
        let last = p.first_row + p.windows - 1;
        let last_start = p.first_start + (p.windows - 1) * WINDOW_SAMPLES;
        let (w_end, slope_end) = s.weight_at(last_start as f32 + h + out[last * 3 + 2]);
        let err = total - w_end;
        sums.aux_sq += (err as f64).powi(2);
        let pairs = p.windows.saturating_sub(1);
        let mut mismatch = 0.0f64;
        for r in p.first_row..last {
            mismatch += ((out[r * 3 + 2] - out[(r + 1) * 3 + 1]) as f64).powi(2);
        }
        if pairs > 0 {
            sums.p2 += mismatch / pairs as f64;
        }
        if cfg.track_weight > 0.0 {
            track_prefix(out, p, s, cfg, inv_p, &mut sums, dout.as_deref_mut());
        }
        if let Some(d) = dout.as_deref_mut() {
            let g = cfg.aux_weight * 2.0 * err * inv_p;
            for r in rows {
                d[r * 3] += g;
            }
            d[last * 3 + 2] -= g * slope_end;
            if pairs > 0 {
                let k = cfg.p2_weight * 2.0 * inv_p / pairs as f32;
                for r in p.first_row..last {
                    let diff = out[r * 3 + 2] - out[(r + 1) * 3 + 1];
                    d[r * 3 + 2] += k * diff;
                    d[(r + 1) * 3 + 1] -= k * diff;
                }
            }
        }
    }
    sums.prefixes = prefixes.len();
    sums
}

/// `L_track` of one prefix into `sums`, and its gradient into `dout` (see the module docs).
fn track_prefix(
    out: &[f32],
    p: &PrefixRef,
    s: &PourSeries,
    cfg: &LossConfig,
    inv_p: f32,
    sums: &mut LossSums,
    dout: Option<&mut [f32]>,
) {
    let h = WINDOW_SAMPLES as f32;
    let m = p.windows;
    let mut running = 0.0f32;
    let mut sq = 0.0f64;
    // Each window's error after its own grams, and the slope of the weight at its end.
    let mut errors = Vec::with_capacity(m);
    for j in 0..m {
        let r = p.first_row + j;
        running += out[r * 3];
        let start = p.first_start + j * WINDOW_SAMPLES;
        let (w_end, slope) = s.weight_at(start as f32 + h + out[r * 3 + 2]);
        let err = running - w_end;
        sq += (err as f64).powi(2);
        errors.push((err, slope));
    }
    sums.track_sq += sq / m as f64;
    if let Some(d) = dout {
        let k = cfg.track_weight * 2.0 * inv_p / m as f32;
        // d/d dw_i sums the errors of every window from i on: a reverse running sum.
        let mut later = 0.0f32;
        for j in (0..m).rev() {
            let r = p.first_row + j;
            let (err, slope) = errors[j];
            later += err;
            d[r * 3] += k * later;
            d[r * 3 + 2] -= k * err * slope;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::ELECTRODES;
    use crate::nn::testing::{assert_close, finite_diff, SmallRng};

    fn ramp_series() -> Vec<PourSeries> {
        // A pour whose weight rises smoothly (quadratically, so slopes vary) after sample 40.
        let n = 200;
        let weight = (0..n)
            .map(|i| {
                let t = (i as f32 - 40.0).max(0.0);
                0.02 * t * t + 0.5 * t
            })
            .collect();
        vec![PourSeries {
            id: "ramp".into(),
            substance: 0,
            counts: vec![0.0; n * ELECTRODES],
            weight,
            wrist_deg: vec![0.0; n],
        }]
    }

    /// The loss gradient with respect to every output, against finite differences.
    #[test]
    fn gradient_matches_finite_differences() {
        let series = ramp_series();
        let cfg = LossConfig {
            track_weight: 0.5,
            ..LossConfig::default()
        };
        let main = vec![
            WindowRef {
                trial: 0,
                start: 50,
            },
            WindowRef {
                trial: 0,
                start: 73,
            },
            WindowRef { trial: 0, start: 5 },
        ];
        let prefixes = vec![PrefixRef {
            trial: 0,
            first_start: 3,
            windows: 9,
            first_row: 3,
        }];
        let rows = 3 + 9;
        let mut rng = SmallRng(21);
        // Offsets around 10..25 samples (both sides of O_min), grams around 0..8.
        let out: Vec<f32> = (0..rows)
            .flat_map(|_| {
                let a = rng.next_f32();
                let b = rng.next_f32();
                let c = rng.next_f32();
                [4.0 + 4.0 * a, 17.3 + 7.0 * b, 16.1 + 7.0 * c]
            })
            .collect();
        let total = |o: &[f32]| {
            batch_loss(o, &main, &prefixes, &series, &cfg, None)
                .terms(&cfg)
                .total
        };
        let mut grad = vec![0.0; rows * 3];
        batch_loss(&out, &main, &prefixes, &series, &cfg, Some(&mut grad));
        assert_close(&grad, &finite_diff(&out, total), 2e-2);
    }

    #[test]
    fn floor_and_hinge_behave_as_the_paper_says() {
        let series = ramp_series();
        let cfg = LossConfig::default();
        // A window before the flow: target floored to 0; a perfect zero prediction costs nothing
        // but the hinge on offsets below O_min.
        let main = [WindowRef { trial: 0, start: 0 }];
        let s = batch_loss(&[0.0, 20.0, 20.0], &main, &[], &series, &cfg, None).terms(&cfg);
        assert_eq!(s.weight, 0.0);
        assert_eq!(s.p1, 0.0);
        let s = batch_loss(&[0.0, 10.0, 20.0], &main, &[], &series, &cfg, None).terms(&cfg);
        assert!((s.p1 - 5.0).abs() < 1e-6);
    }
}
