//! A PWP run over a whole recorded trial: one prediction per window, and the running estimate
//! of the grams poured, accumulated exactly as the control tick accumulates it.
//!
//! Two ways of cutting a trial into 0.1 s windows (`W` = [`crate::pwp::WINDOW_SAMPLES`] = 10
//! samples at 100 Hz):
//!
//! - non-overlapping (`stride_samples == W`): window `k` covers samples `10k..10k+9`, and the
//!   estimate adds each window's `dw_g` whole;
//! - sliding (`stride_samples < W`, e.g. 1 sample = 10 ms): a window starts every stride, and
//!   since consecutive windows overlap, each adds only `dw_g * stride / W` ([`accumulate`]).
//!   This is the estimate the controller acts on.
//!
//! In both cases a row's `t_s` is the time of the window's first sample, and the first row is
//! the first full window (start sample 0). The CSV written by [`write_predictions_csv`] is the
//! contract of DESIGN.md ("Predictions of a PWP over a recorded trial").

use crate::dataset::wrist::{TiltProfile, WristAngle};
use crate::dataset::{Trial, ELECTRODES};
use crate::pwp::context::recorded_context;
use crate::pwp::{rest_level, PwpCard, PwpOutput, PwpPredictor, WindowContext};
use anyhow::{bail, ensure, Context, Result};
use robocap_controller::accumulate;
use serde::Serialize;
use std::path::Path;

/// Windows per [`PwpPredictor::predict_batch`] call in [`predict_trial`]; a predictor used
/// there must have been built with at least this capacity (see [`batch_predictor`]).
pub const PREDICT_BATCH: usize = 256;

/// Header of a predictions CSV.
pub const CSV_HEADER: &str = "t_s,dw_g,o_start_s,o_end_s,w_hat_g";

/// One window's prediction and the running estimate after it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PredictionRow {
    /// Time of the window's first sample (from `capacitance.csv`), seconds.
    pub t_s: f64,
    /// Grams predicted to leave the container during the window.
    pub dw_g: f32,
    /// Predicted delay from the window's start until its flow reaches the scale, seconds.
    pub o_start_s: f32,
    /// Predicted delay from the window's end until its flow reaches the scale, seconds.
    pub o_end_s: f32,
    /// Estimated grams poured so far, this window included.
    pub w_hat_g: f64,
}

/// Recomputes `w_hat_g` of every row from its `dw_g`, starting from 0 g, with [`accumulate`].
pub fn accumulate_rows(rows: &mut [PredictionRow], stride_samples: usize, window_samples: usize) {
    let mut w_hat = 0.0;
    for row in rows {
        w_hat = accumulate(w_hat, row.dw_g, stride_samples, window_samples);
        row.w_hat_g = w_hat;
    }
}

/// Longest stride accepted, samples (an hour at 100 Hz; `--stride 1e300` saturated).
pub const MAX_STRIDE_SAMPLES: usize = 360_000;

/// Converts a stride in seconds into samples at `sample_rate_hz`; the stride must be a
/// positive whole number of sample periods (0.01 s at 100 Hz).
pub fn stride_samples(stride_s: f64, sample_rate_hz: f64) -> Result<usize> {
    ensure!(
        stride_s.is_finite() && stride_s > 0.0,
        "stride must be a positive number of seconds, got {stride_s}"
    );
    let samples = stride_s * sample_rate_hz;
    ensure!(
        samples <= MAX_STRIDE_SAMPLES as f64,
        "stride {stride_s} s is longer than {MAX_STRIDE_SAMPLES} samples ({} s at {sample_rate_hz} Hz)",
        MAX_STRIDE_SAMPLES as f64 / sample_rate_hz
    );
    let rounded = samples.round();
    if rounded < 1.0 || (samples - rounded).abs() > 1e-6 * rounded.max(1.0) {
        bail!(
            "stride {stride_s} s is not a multiple of the sample period {} s ({sample_rate_hz} Hz)",
            1.0 / sample_rate_hz
        );
    }
    Ok(rounded as usize)
}

/// Duration of a model's window in seconds (0.1 s for the paper's PWP).
pub fn window_seconds(card: &PwpCard) -> f64 {
    card.window_samples as f64 / card.sample_rate_hz
}

/// The embedding row of `substance` in a model's card, or an error listing what it knows.
pub fn substance_row(card: &PwpCard, substance: &str) -> Result<usize> {
    card.substance_row(substance).with_context(|| {
        format!(
            "substance `{substance}` is not in the model's card; the model knows: {}",
            card.substances.join(", ")
        )
    })
}

/// A predictor with room for [`PREDICT_BATCH`] windows, as [`predict_trial`] needs.
pub fn batch_predictor(model: crate::pwp::PwpModel) -> PwpPredictor {
    PwpPredictor::new(model, PREDICT_BATCH)
}

/// Number of windows of `window` samples starting every `stride` samples in `n` samples.
pub fn window_count(n: usize, window: usize, stride: usize) -> usize {
    if n < window || stride == 0 {
        0
    } else {
        (n - window) / stride + 1
    }
}

/// Runs the PWP over every window of `trial` (a window every `stride_samples`, starting at
/// sample 0) and returns one row per window with the accumulated estimate.
///
/// A rest-referenced model reads the trial against its first window ([`rest_level`]); a model
/// that reads the wrist angle gets `arm.csv`'s, or the authors' tilt ([`TiltProfile`]) for a
/// trial without one, at each window's last sample.
///
/// Errors when the trial's substance is not in the model's card (the message lists the
/// model's substances), when `stride_samples` is 0 or when the model's electrode count differs
/// from the dataset's. A trial shorter than one window gives no rows.
///
/// # Panics
/// When `pred` was built with a capacity below [`PREDICT_BATCH`] (use [`batch_predictor`]).
pub fn predict_trial(
    pred: &mut PwpPredictor,
    trial: &Trial,
    stride_samples: usize,
) -> Result<Vec<PredictionRow>> {
    ensure!(stride_samples > 0, "stride must be at least one sample");
    let card = &pred.model().card;
    let substance = substance_row(card, &trial.meta.substance)
        .with_context(|| format!("trial {}", trial.id))?;
    ensure!(
        card.electrodes == ELECTRODES,
        "the model reads {} electrodes, the dataset has {ELECTRODES}",
        card.electrodes
    );
    let window = card.window_samples;
    let cap = &trial.capacitance;
    ensure!(
        cap.t_s.len() == cap.counts.len(),
        "trial {}: {} timestamps but {} count rows",
        trial.id,
        cap.t_s.len(),
        cap.counts.len()
    );
    let flat: &[f32] = cap.counts.as_flattened();
    let n = window_count(cap.counts.len(), window, stride_samples);
    let len = window * ELECTRODES;
    let rest = if n > 0 {
        rest_level(&flat[..len])
    } else {
        [0.0; ELECTRODES]
    };
    // A recording starts with the cup standing still: its first window is the resting level.
    pred.set_rest_level(&rest);
    let context = pred.model().card.kind.context;
    let wrist = WristAngle::of(trial, TiltProfile::default());
    let mut contexts = vec![WindowContext::at_rest(&rest); PREDICT_BATCH];

    let mut rows = Vec::with_capacity(n);
    let mut windows = vec![0.0f32; PREDICT_BATCH * len];
    let substances = [substance; PREDICT_BATCH];
    let mut out = [PwpOutput {
        dw_g: 0.0,
        o_start_s: 0.0,
        o_end_s: 0.0,
    }; PREDICT_BATCH];
    let mut w_hat = 0.0;
    let mut first = 0;
    while first < n {
        let batch = (n - first).min(PREDICT_BATCH);
        for (b, dst) in windows[..batch * len].chunks_exact_mut(len).enumerate() {
            let start = (first + b) * stride_samples;
            dst.copy_from_slice(&flat[start * ELECTRODES..start * ELECTRODES + len]);
            let wrist_deg = wrist.deg(cap.t_s[start + window - 1]) as f32;
            recorded_context(&context, flat, start, wrist_deg, &rest, &mut contexts[b]);
        }
        pred.predict_batch(
            &windows[..batch * len],
            &contexts[..batch],
            &substances[..batch],
            &mut out[..batch],
        );
        for (b, o) in out[..batch].iter().enumerate() {
            let start = (first + b) * stride_samples;
            w_hat = accumulate(w_hat, o.dw_g, stride_samples, window);
            rows.push(PredictionRow {
                t_s: cap.t_s[start],
                dw_g: o.dw_g,
                o_start_s: o.o_start_s,
                o_end_s: o.o_end_s,
                w_hat_g: w_hat,
            });
        }
        first += batch;
    }
    Ok(rows)
}

/// Writes rows as a predictions CSV (header [`CSV_HEADER`]), creating parent folders.
pub fn write_predictions_csv(path: &Path, rows: &[PredictionRow]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut text = String::with_capacity(64 * (rows.len() + 1));
    text.push_str(CSV_HEADER);
    text.push('\n');
    for r in rows {
        use std::fmt::Write as _;
        writeln!(
            text,
            "{},{},{},{},{}",
            r.t_s, r.dw_g, r.o_start_s, r.o_end_s, r.w_hat_g
        )
        .expect("writing to a String");
    }
    crate::output::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows_with_dw(dw: f32, n: usize) -> Vec<PredictionRow> {
        (0..n)
            .map(|k| PredictionRow {
                t_s: k as f64 * 0.01,
                dw_g: dw,
                o_start_s: 0.0,
                o_end_s: 0.0,
                w_hat_g: f64::NAN,
            })
            .collect()
    }

    #[test]
    fn accumulate_scales_by_stride_over_window() {
        assert_eq!(accumulate(1.0, 2.0, 10, 10), 3.0);
        assert!((accumulate(1.0, 2.0, 1, 10) - 1.2).abs() < 1e-12);
        assert!((accumulate(0.0, 4.0, 5, 10) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn sliding_accumulation_of_constant_dw_is_n_dw_tenth() {
        let dw = 6.5f32;
        for n in [1usize, 7, 100, 1991] {
            let mut rows = rows_with_dw(dw, n);
            accumulate_rows(&mut rows, 1, 10);
            let expected = n as f64 * f64::from(dw) * 0.1;
            let last = rows.last().unwrap().w_hat_g;
            assert!(
                (last - expected).abs() < 1e-9 * expected,
                "{last} vs {expected}"
            );
            assert!(rows.windows(2).all(|w| w[1].w_hat_g >= w[0].w_hat_g));
        }
    }

    #[test]
    fn non_overlapping_accumulation_is_cumulative_sum() {
        let mut rows = rows_with_dw(0.0, 4);
        for (r, dw) in rows.iter_mut().zip([1.0f32, 2.0, 0.5, 3.0]) {
            r.dw_g = dw;
        }
        accumulate_rows(&mut rows, 10, 10);
        let w: Vec<f64> = rows.iter().map(|r| r.w_hat_g).collect();
        assert_eq!(w, vec![1.0, 3.0, 3.5, 6.5]);
    }

    #[test]
    fn stride_conversion() {
        assert_eq!(stride_samples(0.01, 100.0).unwrap(), 1);
        assert_eq!(stride_samples(0.1, 100.0).unwrap(), 10);
        assert_eq!(stride_samples(0.03, 100.0).unwrap(), 3);
        assert!(stride_samples(0.015, 100.0).is_err());
        assert!(stride_samples(0.0, 100.0).is_err());
        assert!(stride_samples(-0.01, 100.0).is_err());
        assert!(stride_samples(0.001, 100.0).is_err());
        assert!(stride_samples(f64::NAN, 100.0).is_err());
    }

    #[test]
    fn window_counts() {
        assert_eq!(window_count(2001, 10, 10), 200);
        assert_eq!(window_count(2001, 10, 1), 1992);
        assert_eq!(window_count(9, 10, 1), 0);
        assert_eq!(window_count(10, 10, 1), 1);
        assert_eq!(window_count(10, 10, 0), 0);
    }

    #[test]
    fn predict_trial_with_a_constant_model() {
        use crate::eval::crossval::tests::{card, constant_model};
        use crate::eval::pwp::tests::ramp_trial;
        let trial = ramp_trial("w", "water", 10.0, 1.0);
        let model = constant_model(card(&["rice", "water"], &[], &[]), [2.0, 30.0, 40.0]);
        let mut pred = batch_predictor(model);
        let rows = predict_trial(&mut pred, &trial, 1).unwrap();
        assert_eq!(rows.len(), 2001 - 9);
        for (k, r) in rows.iter().enumerate() {
            assert_eq!(r.t_s, trial.capacitance.t_s[k]);
            assert_eq!(r.dw_g, 2.0);
            assert!((r.o_start_s - 0.3).abs() < 1e-6 && (r.o_end_s - 0.4).abs() < 1e-6);
            assert!((r.w_hat_g - (k + 1) as f64 * 0.2).abs() < 1e-9);
        }
        let rows = predict_trial(&mut pred, &trial, 10).unwrap();
        assert_eq!(rows.len(), 200);
        assert_eq!(rows[199].t_s, trial.capacitance.t_s[1990]);
        assert!((rows[199].w_hat_g - 400.0).abs() < 1e-9);

        assert!(predict_trial(&mut pred, &trial, 0).is_err());
        let oil = ramp_trial("o", "oil", 10.0, 1.0);
        let err = format!("{:#}", predict_trial(&mut pred, &oil, 1).unwrap_err());
        assert!(
            err.contains("`oil`") && err.contains("rice, water"),
            "{err}"
        );
    }

    #[test]
    fn a_rest_referenced_model_reads_a_trial_against_its_first_window() {
        use crate::eval::crossval::tests::card;
        use crate::eval::pwp::tests::ramp_trial;
        use crate::pwp::{InputReference, Normalization};
        let mut trial = ramp_trial("w", "water", 10.0, 1.0);
        for (i, c) in trial.capacitance.counts.iter_mut().enumerate() {
            for (e, v) in c.iter_mut().enumerate() {
                *v = 600.0 + e as f32 * 9.0 + ((i * 7 + e * 13) % 29) as f32;
            }
        }
        let flat = trial.capacitance.counts.as_flattened().to_vec();
        let mut c = card(&["water"], &[], &[]);
        c.kind.input_reference = InputReference::Rest {
            levels: Some(Normalization {
                mean: vec![640.0; ELECTRODES],
                std: vec![30.0; ELECTRODES],
            }),
        };
        c.architecture.inputs += ELECTRODES;
        c.validate().unwrap();
        let mlp =
            crate::nn::ResidualMlp::init(c.architecture, &mut crate::rng::Rng::seed_from_u64(8));
        let model = crate::pwp::PwpModel { mlp, card: c };
        let rows = predict_trial(&mut batch_predictor(model.clone()), &trial, 5).unwrap();
        // One window at a time, told the first window's level by hand.
        let mut by_hand = PwpPredictor::new(model.clone(), 1);
        by_hand.set_rest_level(&rest_level(&flat[..10 * ELECTRODES]));
        // Told another level, the same windows read differently.
        let mut elsewhere = PwpPredictor::new(model, 1);
        elsewhere.set_rest_level(&[700.0; ELECTRODES]);
        let mut differ = 0;
        for (k, r) in rows.iter().enumerate() {
            let w = &flat[k * 5 * ELECTRODES..(k * 5 + 10) * ELECTRODES];
            let o = by_hand.predict(w, 0);
            assert!(
                (o.dw_g - r.dw_g).abs() <= 1e-5 * (1.0 + o.dw_g.abs()),
                "row {k}"
            );
            differ += usize::from((elsewhere.predict(w, 0).dw_g - r.dw_g).abs() > 1e-4);
        }
        assert!(differ > rows.len() / 2, "{differ} of {}", rows.len());
    }

    #[test]
    fn predict_trial_batches_match_single_window_predictions() {
        use crate::eval::crossval::tests::card;
        use crate::eval::pwp::tests::ramp_trial;
        let mut trial = ramp_trial("w", "water", 10.0, 1.0);
        for (i, c) in trial.capacitance.counts.iter_mut().enumerate() {
            for (e, v) in c.iter_mut().enumerate() {
                *v = ((i * 7 + e * 13) % 29) as f32 - 14.0;
            }
        }
        let c = card(&["water"], &[], &[]);
        let mlp =
            crate::nn::ResidualMlp::init(c.architecture, &mut crate::rng::Rng::seed_from_u64(5));
        let mut pred = batch_predictor(crate::pwp::PwpModel { mlp, card: c });
        let flat = trial.capacitance.counts.as_flattened().to_vec();
        for stride in [1usize, 3, 10] {
            let rows = predict_trial(&mut pred, &trial, stride).unwrap();
            assert_eq!(rows.len(), window_count(2001, 10, stride));
            let mut w_hat = 0.0;
            for (k, r) in rows.iter().enumerate() {
                let s = k * stride * ELECTRODES;
                let o = pred.predict(&flat[s..s + 10 * ELECTRODES], 0);
                assert!(
                    (o.dw_g - r.dw_g).abs() <= 1e-5 * (1.0 + o.dw_g.abs()),
                    "row {k}"
                );
                assert!((o.o_end_s - r.o_end_s).abs() <= 1e-5 * (1.0 + o.o_end_s.abs()));
                w_hat = accumulate(w_hat, r.dw_g, stride, 10);
                assert_eq!(r.w_hat_g, w_hat);
            }
        }
    }

    #[test]
    fn csv_has_contract_header() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/x.csv");
        let mut rows = rows_with_dw(1.0, 3);
        accumulate_rows(&mut rows, 10, 10);
        write_predictions_csv(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], CSV_HEADER);
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[2], "0.01,1,0,0,2");
    }
}
