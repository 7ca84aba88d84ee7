//! Metrics of a Poured Weight Predictor on one recorded pour, and their means over trials.
//!
//! Every metric compares the running estimate `w_hat` of a [`PredictionRow`] with the measured
//! weight `w` at the time that estimate refers to. The PWP says that the flow of the window
//! starting at `t_k` reaches the scale `o_end_k` seconds after the window's end, so the row is
//! aligned to `t_k + window + o_end_k` ([`aligned_time`]), and `w` there is the linear
//! interpolation of `weight.csv` ([`Trial::weight_at`], held at the ends of the recording).
//!
//! - tracking error: mean `|w_hat_k - w(aligned_k)|` over the rows whose measured value lies in
//!   [`TRACKING_BAND_G`] (the pour is under way and the cup not yet empty);
//! - final-total error: `w_hat` of the last row minus the last measured weight, signed;
//! - level errors: for each level `L` of [`LEVELS_G`], the first row whose estimate reaches
//!   `L`, and `w(aligned) - L` there: the error a controller stopping at `L` would make before
//!   overpour; raw, and after a per-substance quadratic calibration map of the estimate
//!   ([`fit_calibration`]).

use super::fit::{eval_quadratic, fit_quadratic};
use crate::dataset::Trial;
use crate::predict::PredictionRow;
use serde::Serialize;

/// The stop levels of the paper's evaluation, grams.
pub const LEVELS_G: [f64; 4] = [50.0, 75.0, 100.0, 125.0];

/// Measured weights (grams, inclusive) at which a row counts for tracking and calibration.
pub const TRACKING_BAND_G: (f64, f64) = (5.0, 145.0);

/// Time whose measured weight a row's estimate is compared with: the window's end plus its
/// predicted end offset.
#[inline]
pub fn aligned_time(row: &PredictionRow, window_s: f64) -> f64 {
    row.t_s + window_s + f64::from(row.o_end_s)
}

/// Measured weight at a row's [`aligned_time`]; `None` without a weight series.
#[inline]
pub fn measured_at(trial: &Trial, row: &PredictionRow, window_s: f64) -> Option<f64> {
    trial.weight_at(aligned_time(row, window_s))
}

/// Whether a measured weight lies in [`TRACKING_BAND_G`].
#[inline]
pub fn in_band(measured_g: f64) -> bool {
    (TRACKING_BAND_G.0..=TRACKING_BAND_G.1).contains(&measured_g)
}

/// `(w_hat, measured)` of every row whose measured weight lies in [`TRACKING_BAND_G`]: the
/// terms of the tracking error and the data of a calibration fit.
pub fn aligned_pairs(rows: &[PredictionRow], trial: &Trial, window_s: f64) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| {
            let w = measured_at(trial, r, window_s)?;
            in_band(w).then_some((r.w_hat_g, w))
        })
        .collect()
}

/// Mean absolute difference of the pairs; `None` without pairs.
pub fn mean_abs_error(pairs: &[(f64, f64)]) -> Option<f64> {
    mean(pairs.iter().map(|(e, m)| (e - m).abs()))
}

/// Mean of the values; `None` when there are none.
pub fn mean(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values
        .into_iter()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Where the estimate first reached a level, and the measured weight it then referred to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LevelCrossing {
    /// The level, grams.
    pub level_g: f64,
    /// Index of the first row whose estimate reached the level (`None`: never reached).
    pub row: Option<usize>,
    /// That row's `t_s` (window start), seconds.
    pub t_s: Option<f64>,
    /// That row's estimate (raw or calibrated, as the crossing was computed), grams.
    pub estimate_g: Option<f64>,
    /// Measured weight at that row's aligned time, grams.
    pub measured_g: Option<f64>,
    /// `measured - level`, grams (positive: more was poured than the estimate said).
    pub error_g: Option<f64>,
}

/// For each level, the first row where `estimate(w_hat) >= level` and the error
/// `w(aligned) - level` there. `estimate` maps a row's `w_hat_g` (identity for raw, the
/// calibration map for calibrated).
pub fn level_crossings(
    rows: &[PredictionRow],
    trial: &Trial,
    window_s: f64,
    levels: &[f64],
    estimate: impl Fn(f64) -> f64,
) -> Vec<LevelCrossing> {
    levels
        .iter()
        .map(|&level| {
            let hit = rows
                .iter()
                .enumerate()
                .map(|(k, r)| (k, r, estimate(r.w_hat_g)))
                .find(|(_, _, e)| *e >= level);
            match hit {
                Some((k, r, e)) => {
                    let measured = measured_at(trial, r, window_s);
                    LevelCrossing {
                        level_g: level,
                        row: Some(k),
                        t_s: Some(r.t_s),
                        estimate_g: Some(e),
                        measured_g: measured,
                        error_g: measured.map(|m| m - level),
                    }
                }
                None => LevelCrossing {
                    level_g: level,
                    row: None,
                    t_s: None,
                    estimate_g: None,
                    measured_g: None,
                    error_g: None,
                },
            }
        })
        .collect()
}

/// Mean `|error|` over the crossings that have one.
pub fn mean_abs_level_error(crossings: &[LevelCrossing]) -> Option<f64> {
    mean(crossings.iter().filter_map(|c| c.error_g.map(f64::abs)))
}

/// Calibration map `measured = a + b w_hat + c w_hat^2` from the aligned pairs of training
/// trials ([`aligned_pairs`]); `None` with fewer than 3 pairs.
pub fn fit_calibration(pairs: &[(f64, f64)]) -> Option<[f64; 3]> {
    if pairs.len() < 3 {
        return None;
    }
    let (xs, ys): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
    let coef = fit_quadratic(&xs, &ys);
    coef.iter().all(|c| c.is_finite()).then_some(coef)
}

/// Every metric of one trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialMetrics {
    /// Prediction rows.
    pub rows: usize,
    /// Rows whose measured weight lies in the tracking band.
    pub tracking_rows: usize,
    /// Mean `|w_hat - w(aligned)|` over those rows, grams.
    pub tracking_g: Option<f64>,
    /// Estimate at the last row, grams.
    pub final_estimate_g: Option<f64>,
    /// Last measured weight of the recording, grams.
    pub final_measured_g: Option<f64>,
    /// `final_estimate - final_measured`, grams.
    pub final_error_g: Option<f64>,
    /// `|final_error|`, grams.
    pub final_abs_error_g: Option<f64>,
    /// Raw level crossings, one per level.
    pub levels: Vec<LevelCrossing>,
    /// Mean `|error|` of the raw crossings, grams.
    pub level_mean_abs_g: Option<f64>,
    /// Calibration map used, `[a, b, c]` (`None`: unavailable).
    pub calibration: Option<[f64; 3]>,
    /// Crossings of the calibrated estimate, when a map is available.
    pub calibrated_levels: Option<Vec<LevelCrossing>>,
    /// Mean `|error|` of the calibrated crossings, grams.
    pub calibrated_level_mean_abs_g: Option<f64>,
}

/// Computes every metric of `trial` from its prediction rows. `window_s` is the model's window
/// length (0.1 s), `calibration` the substance's map if one is available.
pub fn trial_metrics(
    rows: &[PredictionRow],
    trial: &Trial,
    window_s: f64,
    calibration: Option<[f64; 3]>,
) -> TrialMetrics {
    let pairs = aligned_pairs(rows, trial, window_s);
    let final_estimate_g = rows.last().map(|r| r.w_hat_g);
    let final_measured_g = trial.weight.as_ref().and_then(|w| w.grams.last().copied());
    let final_error_g = final_estimate_g.zip(final_measured_g).map(|(e, m)| e - m);
    let levels = level_crossings(rows, trial, window_s, &LEVELS_G, |w| w);
    let calibrated_levels = calibration
        .map(|c| level_crossings(rows, trial, window_s, &LEVELS_G, |w| eval_quadratic(&c, w)));
    TrialMetrics {
        rows: rows.len(),
        tracking_rows: pairs.len(),
        tracking_g: mean_abs_error(&pairs),
        final_estimate_g,
        final_measured_g,
        final_error_g,
        final_abs_error_g: final_error_g.map(f64::abs),
        level_mean_abs_g: mean_abs_level_error(&levels),
        levels,
        calibration,
        calibrated_level_mean_abs_g: calibrated_levels.as_deref().and_then(mean_abs_level_error),
        calibrated_levels,
    }
}

/// Mean `|error|` at one level over trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LevelAggregate {
    /// The level, grams.
    pub level_g: f64,
    /// Mean `|measured - level|` over the trials whose estimate reached the level.
    pub mean_abs_g: Option<f64>,
    /// Trials whose estimate reached the level (and had a measured weight there).
    pub crossed: usize,
    /// Trials whose estimate never reached it.
    pub missed: usize,
}

/// Means of the trial metrics over a group of trials (a substance, or all).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    /// Trials in the group.
    pub trials: usize,
    /// Mean tracking error, grams.
    pub tracking_g: Option<f64>,
    /// Mean signed final-total error, grams.
    pub final_error_g: Option<f64>,
    /// Mean absolute final-total error, grams.
    pub final_abs_error_g: Option<f64>,
    /// Raw level errors, one per level of [`LEVELS_G`].
    pub levels: Vec<LevelAggregate>,
    /// Mean over trials of each trial's mean raw level error, grams.
    pub level_mean_abs_g: Option<f64>,
    /// Trials with a calibration map.
    pub calibrated_trials: usize,
    /// Calibrated level errors, one per level.
    pub calibrated_levels: Vec<LevelAggregate>,
    /// Mean over calibrated trials of each trial's mean calibrated level error, grams.
    pub calibrated_level_mean_abs_g: Option<f64>,
}

fn level_aggregates<'a>(
    lists: impl Iterator<Item = &'a [LevelCrossing]> + Clone,
) -> Vec<LevelAggregate> {
    LEVELS_G
        .iter()
        .enumerate()
        .map(|(i, &level_g)| {
            let errors: Vec<f64> = lists
                .clone()
                .filter_map(|l| l.get(i).and_then(|c| c.error_g))
                .map(f64::abs)
                .collect();
            let missed = lists
                .clone()
                .filter(|l| l.get(i).is_none_or(|c| c.row.is_none()))
                .count();
            LevelAggregate {
                level_g,
                crossed: errors.len(),
                mean_abs_g: mean(errors),
                missed,
            }
        })
        .collect()
}

/// Means over trials (each metric over the trials that have it).
pub fn aggregate(metrics: &[&TrialMetrics]) -> Aggregate {
    let calibrated = metrics
        .iter()
        .filter_map(|m| m.calibrated_levels.as_deref());
    Aggregate {
        trials: metrics.len(),
        tracking_g: mean(metrics.iter().filter_map(|m| m.tracking_g)),
        final_error_g: mean(metrics.iter().filter_map(|m| m.final_error_g)),
        final_abs_error_g: mean(metrics.iter().filter_map(|m| m.final_abs_error_g)),
        levels: level_aggregates(metrics.iter().map(|m| m.levels.as_slice())),
        level_mean_abs_g: mean(metrics.iter().filter_map(|m| m.level_mean_abs_g)),
        calibrated_trials: calibrated.clone().count(),
        calibrated_levels: level_aggregates(calibrated),
        calibrated_level_mean_abs_g: mean(
            metrics.iter().filter_map(|m| m.calibrated_level_mean_abs_g),
        ),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::dataset::{Capacitance, Trial, TrialMeta, WeightSeries, ELECTRODES};
    use crate::predict::accumulate_rows;

    /// A 20 s trial at 100 Hz whose measured weight rises linearly at `rate` g/s from
    /// `start_s` until 150 g, then stays.
    pub(crate) fn ramp_trial(id: &str, substance: &str, rate: f64, start_s: f64) -> Trial {
        let t: Vec<f64> = (0..2001).map(|i| i as f64 * 0.01).collect();
        let grams = t
            .iter()
            .map(|&t| ((t - start_s).max(0.0) * rate).min(150.0))
            .collect();
        Trial {
            id: id.into(),
            meta: TrialMeta::new(substance, "pp"),
            capacitance: Capacitance::new(t.clone(), vec![[0.0; ELECTRODES]; t.len()]),
            weight: Some(WeightSeries::new(t, grams)),
            arm: None,
        }
    }

    /// Rows of a perfect predictor of `ramp_trial` at `stride` samples with end offset
    /// `o_end_s`: each window's dw is what the scale gains over the window shifted by the
    /// offset, so the estimate at a row equals the measured weight at its aligned time,
    /// plus `bias_g`.
    fn perfect_rows(trial: &Trial, stride: usize, o_end_s: f32, bias_g: f64) -> Vec<PredictionRow> {
        let n = trial.capacitance.len();
        let mut rows = Vec::new();
        let mut start = 0;
        while start + 10 <= n {
            let t = trial.capacitance.t_s[start];
            let row = PredictionRow {
                t_s: t,
                dw_g: 0.0,
                o_start_s: o_end_s,
                o_end_s,
                w_hat_g: 0.0,
            };
            rows.push(row);
            start += stride;
        }
        // Set w_hat directly to the truth; tests of the accumulation itself live in predict.
        for r in &mut rows {
            r.w_hat_g = trial.weight_at(aligned_time(r, 0.1)).unwrap() + bias_g;
        }
        rows
    }

    #[test]
    fn perfect_predictor_on_a_ramp_has_zero_errors() {
        let trial = ramp_trial("a", "water", 10.0, 2.0);
        for stride in [1, 10] {
            let rows = perfect_rows(&trial, stride, 0.5, 0.0);
            let m = trial_metrics(&rows, &trial, 0.1, None);
            assert!(m.tracking_rows > 100);
            assert!(m.tracking_g.unwrap() < 1e-9, "{:?}", m.tracking_g);
            assert!(m.final_error_g.unwrap().abs() < 1e-9);
            for c in &m.levels {
                assert!(c.error_g.unwrap().abs() < 1e-6, "{c:?}");
            }
            assert!(m.level_mean_abs_g.unwrap() < 1e-6);
            assert!(m.calibrated_levels.is_none());
        }
    }

    #[test]
    fn constant_bias_gives_expected_errors() {
        // w_hat = w + 2: tracking 2 g, final +2 g. The ramp (10 g/s, 0.1 g per 10 ms row)
        // starts half a row late, so the aligned measured weights are 0.05 g off the tenths:
        // the estimate reaches L first where w = L - 2 + 0.05, an error of -1.95 g at every
        // level, with 0.05 g of margin against rounding either way.
        let trial = ramp_trial("a", "water", 10.0, 2.005);
        let rows = perfect_rows(&trial, 1, 0.25, 2.0);
        let m = trial_metrics(&rows, &trial, 0.1, None);
        assert!((m.tracking_g.unwrap() - 2.0).abs() < 1e-9);
        assert!((m.final_error_g.unwrap() - 2.0).abs() < 1e-9);
        assert!((m.final_abs_error_g.unwrap() - 2.0).abs() < 1e-9);
        for c in &m.levels {
            assert!((c.error_g.unwrap() + 1.95).abs() < 1e-6, "{c:?}");
            assert!(
                (c.estimate_g.unwrap() - c.level_g - 0.05).abs() < 1e-6,
                "{c:?}"
            );
        }
        assert!((m.level_mean_abs_g.unwrap() - 1.95).abs() < 1e-6);
    }

    #[test]
    fn calibration_removes_a_bias_learned_on_a_training_trial() {
        let train = ramp_trial("train", "water", 8.0, 1.0);
        let test = ramp_trial("test", "water", 12.0, 3.0);
        // Estimate = 0.9 w + 2 on both: the map w = (e - 2) / 0.9 is linear, so exact.
        let distort = |rows: &mut Vec<PredictionRow>| {
            for r in rows.iter_mut() {
                r.w_hat_g = 0.9 * r.w_hat_g + 2.0;
            }
        };
        let mut train_rows = perfect_rows(&train, 1, 0.2, 0.0);
        distort(&mut train_rows);
        let coef = fit_calibration(&aligned_pairs(&train_rows, &train, 0.1)).unwrap();
        assert!(
            (coef[1] - 1.0 / 0.9).abs() < 1e-9 && coef[2].abs() < 1e-9,
            "{coef:?}"
        );
        let mut rows = perfect_rows(&test, 1, 0.2, 0.0);
        distort(&mut rows);
        let m = trial_metrics(&rows, &test, 0.1, Some(coef));
        assert!(m.level_mean_abs_g.unwrap() > 1.0);
        let cal = m.calibrated_level_mean_abs_g.unwrap();
        // The calibrated estimate crosses within one row (0.12 g) of the level.
        assert!(cal < 0.13, "{cal}");
    }

    #[test]
    fn levels_never_reached_are_missing() {
        let trial = ramp_trial("a", "water", 10.0, 2.0);
        let mut rows = perfect_rows(&trial, 10, 0.0, 0.0);
        for r in &mut rows {
            r.w_hat_g = r.w_hat_g.min(80.0);
        }
        let m = trial_metrics(&rows, &trial, 0.1, None);
        assert!(m.levels[0].error_g.is_some() && m.levels[1].error_g.is_some());
        assert!(m.levels[2].row.is_none() && m.levels[3].error_g.is_none());
        let agg = aggregate(&[&m, &m]);
        assert_eq!(agg.trials, 2);
        assert_eq!(agg.levels[0].crossed, 2);
        assert_eq!(agg.levels[2].missed, 2);
        assert!(agg.levels[2].mean_abs_g.is_none());
        assert_eq!(agg.calibrated_trials, 0);
    }

    #[test]
    fn aggregate_means_over_trials() {
        // Biases +2 and -4 on the half-row ramp: level errors -1.95 and +4.05 (see above).
        let trial = ramp_trial("a", "water", 10.0, 2.005);
        let a = trial_metrics(&perfect_rows(&trial, 1, 0.25, 2.0), &trial, 0.1, None);
        let b = trial_metrics(&perfect_rows(&trial, 1, 0.25, -4.0), &trial, 0.1, None);
        let agg = aggregate(&[&a, &b]);
        assert!((agg.tracking_g.unwrap() - 3.0).abs() < 1e-6);
        assert!((agg.final_error_g.unwrap() + 1.0).abs() < 1e-6);
        assert!((agg.final_abs_error_g.unwrap() - 3.0).abs() < 1e-6);
        for l in &agg.levels {
            assert!((l.mean_abs_g.unwrap() - 3.0).abs() < 1e-6, "{l:?}");
            assert_eq!((l.crossed, l.missed), (2, 0));
        }
        assert!((agg.level_mean_abs_g.unwrap() - 3.0).abs() < 1e-6);
    }

    #[test]
    fn accumulated_constant_flow_tracks_a_matching_ramp() {
        // A predictor saying 1 g per 0.1 s window (10 g/s), accumulated at stride 1, against a
        // scale ramp of 10 g/s starting at t = 0.1 + o_end: the estimate after row k is
        // (k + 1) * 0.1 g while the aligned measured weight is k * 0.1 g.
        let o_end = 0.5f32;
        let trial = ramp_trial("a", "water", 10.0, 0.1 + f64::from(o_end));
        let mut rows: Vec<PredictionRow> = (0..1992)
            .map(|k| PredictionRow {
                t_s: k as f64 * 0.01,
                dw_g: 1.0,
                o_start_s: o_end,
                o_end_s: o_end,
                w_hat_g: 0.0,
            })
            .collect();
        accumulate_rows(&mut rows, 1, 10);
        let m = trial_metrics(&rows, &trial, 0.1, None);
        assert!(
            (m.tracking_g.unwrap() - 0.1).abs() < 1e-6,
            "{:?}",
            m.tracking_g
        );
        // The estimate reaches L at the row where the measured weight is L - 0.1 (or, when
        // rounding leaves the sum a hair short, one row later, where it is L).
        for c in &m.levels {
            let e = c.error_g.unwrap();
            assert!((-0.1 - 1e-6..=1e-6).contains(&e), "{c:?}");
        }
    }
}
