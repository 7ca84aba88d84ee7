//! Cross-validation aware evaluation of one or more PWP models over a dataset.
//!
//! A pour is never judged by a model that saw it: each trial goes to the first model whose
//! card lists it neither among its training nor its validation trials ([`choose_model`]):
//! by content ([`Trial::fingerprint`], `training.trial_sha256`) when the card has the
//! fingerprints, so that a renamed copy of a training pour is in-sample and another
//! dataset's pour that shares an id is not; by id (`training.train_trials`,
//! `training.validation_trials`) for older cards. Given the fold models of a cross-validation, every trial is thus judged
//! by the model of the fold that held it out. When every model saw a trial it is still
//! evaluated, by the first model that knows its substance, but marked in-sample, and the
//! headline aggregates leave it out unless asked otherwise.
//!
//! The calibration map of a (model, substance) pair is fitted on that model's predictions over
//! its own training trials of that substance present in the dataset (see
//! [`super::pwp::fit_calibration`]), so that calibration, too, only uses data the model was
//! fitted on.

use super::pwp::{aggregate, aligned_pairs, fit_calibration, trial_metrics, Aggregate};
use super::pwp::{TrialMetrics, LEVELS_G, TRACKING_BAND_G};
use crate::dataset::{Dataset, Trial};
use crate::predict::{batch_predictor, predict_trial, window_seconds, PredictionRow};
use crate::pwp::{PwpCard, PwpModel, PwpPredictor};
use anyhow::{bail, ensure, Context, Result};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Whether a model was fitted (trained or validated) on the trial: by content when the card
/// lists its trials' fingerprints, else by id.
pub fn trained_on(card: &PwpCard, trial: &Trial) -> bool {
    let t = &card.training;
    if !t.trial_sha256.is_empty() {
        let fingerprint = trial.fingerprint();
        return t.trial_sha256.values().any(|f| *f == fingerprint);
    }
    t.train_trials.contains(&trial.id) || t.validation_trials.contains(&trial.id)
}

/// Which model judges a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ModelChoice {
    /// Index of the model in the list given.
    pub model: usize,
    /// Whether that model was trained or validated on the trial.
    pub in_sample: bool,
}

/// Picks the model that judges a trial: among the models whose card knows the trial's
/// substance, the first that neither trained nor validated on it; failing that, the first of
/// them, in-sample. Errors when no model knows the substance.
pub fn choose_model(cards: &[&PwpCard], trial: &Trial) -> Result<ModelChoice> {
    let (trial_id, substance) = (trial.id.as_str(), trial.meta.substance.as_str());
    let knows = |c: &&PwpCard| c.substance_row(substance).is_some();
    let candidates: Vec<usize> = (0..cards.len()).filter(|&i| knows(&cards[i])).collect();
    let Some(&first) = candidates.first() else {
        let known: BTreeSet<&str> = cards
            .iter()
            .flat_map(|c| c.substances.iter().map(String::as_str))
            .collect();
        bail!(
            "trial {trial_id}: substance `{substance}` is not in the card of any model given; \
             the models know: {}",
            known.into_iter().collect::<Vec<_>>().join(", ")
        );
    };
    Ok(
        match candidates.iter().find(|&&i| !trained_on(cards[i], trial)) {
            Some(&model) => ModelChoice {
                model,
                in_sample: false,
            },
            None => ModelChoice {
                model: first,
                in_sample: true,
            },
        },
    )
}

/// How to evaluate.
#[derive(Debug, Clone, Copy)]
pub struct PwpEvalConfig {
    /// Samples between window starts (1 = 10 ms, what the controller acts on).
    pub stride_samples: usize,
    /// Worker threads for the predictions (at least 1).
    pub threads: usize,
}

/// One judged trial.
#[derive(Debug, Clone)]
pub struct TrialEvaluation {
    /// Trial id.
    pub id: String,
    /// Its substance.
    pub substance: String,
    /// The model that judged it.
    pub choice: ModelChoice,
    /// The judging model's predictions.
    pub rows: Vec<PredictionRow>,
    /// Its metrics.
    pub metrics: TrialMetrics,
}

/// The calibration map of one (model, substance) pair.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationFit {
    /// Model index.
    pub model: usize,
    /// Substance.
    pub substance: String,
    /// The model's training trials of that substance found in the dataset.
    pub trials: Vec<String>,
    /// `(w_hat, measured)` pairs fitted.
    pub pairs: usize,
    /// `[a, b, c]` of `measured = a + b w_hat + c w_hat^2`; `None`: unavailable.
    pub coefficients: Option<[f64; 3]>,
}

/// A trial that could not be evaluated.
#[derive(Debug, Clone, Serialize)]
pub struct SkippedTrial {
    /// Trial id.
    pub id: String,
    /// Why.
    pub reason: String,
}

/// Means over one group of trials.
#[derive(Debug, Clone, Serialize)]
pub struct GroupSummary {
    /// A substance, or `overall`.
    pub group: String,
    /// The means.
    #[serde(flatten)]
    pub aggregate: Aggregate,
}

/// Everything an evaluation found.
#[derive(Debug, Clone)]
pub struct PwpEvaluation {
    /// Window length of the models, seconds.
    pub window_s: f64,
    /// Stride of the sliding estimate, samples.
    pub stride_samples: usize,
    /// Capacitance sample rate of the models, Hz.
    pub sample_rate_hz: f64,
    /// Judged trials, in dataset order.
    pub trials: Vec<TrialEvaluation>,
    /// Calibration maps, one per (model, substance) pair used.
    pub calibrations: Vec<CalibrationFit>,
    /// Trials left out (no weight.csv).
    pub skipped: Vec<SkippedTrial>,
}

/// Predicts every trial with its judging model, fits the calibration maps on each model's own
/// training trials, and computes the metrics. `progress` advances once per prediction run
/// (judged trials plus calibration trials); its length is set here.
pub fn evaluate_pwp(
    models: &[PwpModel],
    dataset: &Dataset,
    cfg: &PwpEvalConfig,
    progress: &indicatif::ProgressBar,
) -> Result<PwpEvaluation> {
    ensure!(!models.is_empty(), "no model given");
    ensure!(cfg.stride_samples > 0, "stride must be at least one sample");
    let first = &models[0].card;
    for (i, m) in models.iter().enumerate().skip(1) {
        ensure!(
            m.card.window_samples == first.window_samples
                && m.card.sample_rate_hz == first.sample_rate_hz,
            "model {i} reads {} samples at {} Hz, model 0 reads {} at {} Hz; \
             models evaluated together must share their window",
            m.card.window_samples,
            m.card.sample_rate_hz,
            first.window_samples,
            first.sample_rate_hz
        );
    }
    let window_s = window_seconds(first);
    let cards: Vec<&PwpCard> = models.iter().map(|m| &m.card).collect();

    // Who judges what.
    let mut judged: Vec<(usize, ModelChoice)> = Vec::new();
    let mut skipped = Vec::new();
    for (i, t) in dataset.trials.iter().enumerate() {
        if t.weight.is_none() {
            skipped.push(SkippedTrial {
                id: t.id.clone(),
                reason: "no weight.csv".into(),
            });
            continue;
        }
        judged.push((i, choose_model(&cards, t)?));
    }
    ensure!(
        !judged.is_empty(),
        "none of the dataset's {} trials has a weight.csv: nothing to evaluate",
        dataset.trials.len()
    );

    // Calibration data: each (model, substance) pair's training trials in the dataset.
    let pairs_used: BTreeSet<(usize, &str)> = judged
        .iter()
        .map(|(i, c)| (c.model, dataset.trials[*i].meta.substance.as_str()))
        .collect();
    let calibration_trials: Vec<(usize, &str, Vec<usize>)> = pairs_used
        .into_iter()
        .map(|(m, s)| {
            let trials = dataset
                .trials
                .iter()
                .enumerate()
                .filter(|(_, t)| {
                    t.meta.substance == s
                        && t.weight.is_some()
                        && cards[m].training.train_trials.contains(&t.id)
                })
                .map(|(i, _)| i)
                .collect();
            (m, s, trials)
        })
        .collect();

    // Every (model, trial) prediction needed, once.
    let jobs: Vec<(usize, usize)> = judged
        .iter()
        .map(|(i, c)| (c.model, *i))
        .chain(
            calibration_trials
                .iter()
                .flat_map(|(m, _, ts)| ts.iter().map(move |t| (*m, *t))),
        )
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    progress.set_length(jobs.len() as u64);
    let rows = run_predictions(models, &dataset.trials, &jobs, cfg, progress)?;
    let rows_of = |m: usize, t: usize| -> &[PredictionRow] {
        let k = jobs
            .binary_search(&(m, t))
            .expect("every prediction was planned");
        &rows[k]
    };

    let calibrations: Vec<CalibrationFit> = calibration_trials
        .iter()
        .map(|(m, s, ts)| {
            let pairs: Vec<(f64, f64)> = ts
                .iter()
                .flat_map(|&t| aligned_pairs(rows_of(*m, t), &dataset.trials[t], window_s))
                .collect();
            CalibrationFit {
                model: *m,
                substance: s.to_string(),
                trials: ts.iter().map(|&t| dataset.trials[t].id.clone()).collect(),
                pairs: pairs.len(),
                coefficients: fit_calibration(&pairs),
            }
        })
        .collect();

    let trials = judged
        .iter()
        .map(|&(i, choice)| {
            let t = &dataset.trials[i];
            let calibration = calibrations
                .iter()
                .find(|c| c.model == choice.model && c.substance == t.meta.substance)
                .and_then(|c| c.coefficients);
            let rows = rows_of(choice.model, i).to_vec();
            let metrics = trial_metrics(&rows, t, window_s, calibration);
            TrialEvaluation {
                id: t.id.clone(),
                substance: t.meta.substance.clone(),
                choice,
                rows,
                metrics,
            }
        })
        .collect();
    Ok(PwpEvaluation {
        window_s,
        stride_samples: cfg.stride_samples,
        sample_rate_hz: first.sample_rate_hz,
        trials,
        calibrations,
        skipped,
    })
}

/// Rows of the predictions one worker ran, by job index.
type JobRows = Vec<(usize, Vec<PredictionRow>)>;

/// Runs the planned `(model, trial)` predictions on `cfg.threads` workers, each with its own
/// predictors; results come back in the order of `jobs`.
fn run_predictions(
    models: &[PwpModel],
    trials: &[Trial],
    jobs: &[(usize, usize)],
    cfg: &PwpEvalConfig,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<Vec<PredictionRow>>> {
    let next = AtomicUsize::new(0);
    let worker = || -> Result<JobRows> {
        let mut predictors: Vec<Option<PwpPredictor>> = vec![None; models.len()];
        let mut done = Vec::new();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(&(m, t)) = jobs.get(k) else {
                return Ok(done);
            };
            let pred = predictors[m].get_or_insert_with(|| batch_predictor(models[m].clone()));
            let trial = &trials[t];
            progress.set_message(trial.id.clone());
            let rows = predict_trial(pred, trial, cfg.stride_samples)
                .with_context(|| format!("predicting trial {} with model {m}", trial.id))?;
            done.push((k, rows));
            progress.inc(1);
        }
    };
    let threads = cfg.threads.clamp(1, jobs.len().max(1));
    let parts: Vec<Result<JobRows>> = if threads == 1 {
        vec![worker()]
    } else {
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads).map(|_| s.spawn(worker)).collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("prediction worker panicked"))
                .collect()
        })
    };
    let mut out: Vec<Vec<PredictionRow>> = vec![Vec::new(); jobs.len()];
    for part in parts {
        for (k, rows) in part? {
            out[k] = rows;
        }
    }
    Ok(out)
}

impl PwpEvaluation {
    /// Whether a judged trial counts in the headline aggregates.
    pub fn in_headline(t: &TrialEvaluation, include_in_sample: bool) -> bool {
        include_in_sample || !t.choice.in_sample
    }

    /// Means per substance (alphabetical) and then `overall`, over the headline trials.
    pub fn summary(&self, include_in_sample: bool) -> Vec<GroupSummary> {
        let mut groups: BTreeMap<&str, Vec<&TrialMetrics>> = BTreeMap::new();
        let mut all = Vec::new();
        for t in &self.trials {
            if Self::in_headline(t, include_in_sample) {
                groups.entry(&t.substance).or_default().push(&t.metrics);
                all.push(&t.metrics);
            }
        }
        groups
            .into_iter()
            .map(|(g, ms)| GroupSummary {
                group: g.to_string(),
                aggregate: aggregate(&ms),
            })
            .chain(std::iter::once(GroupSummary {
                group: "overall".into(),
                aggregate: aggregate(&all),
            }))
            .collect()
    }

    /// Ids of the trials every model had seen.
    pub fn in_sample_ids(&self) -> Vec<&str> {
        self.trials
            .iter()
            .filter(|t| t.choice.in_sample)
            .map(|t| t.id.as_str())
            .collect()
    }

    /// The whole evaluation, to be written as JSON (`metrics.json`): settings, the models (by `model_labels`, e.g. their
    /// paths), every trial's metrics and judging model, the calibration maps, and the
    /// aggregates per substance and overall (over the headline trials).
    pub fn report<'a>(
        &'a self,
        model_labels: &'a [String],
        dataset_label: &'a str,
        include_in_sample: bool,
    ) -> PwpReport<'a> {
        let mut by_substance = self.summary(include_in_sample);
        let overall = by_substance.pop().expect("overall is always present");
        PwpReport {
            format: REPORT_FORMAT,
            dataset: dataset_label,
            models: model_labels,
            window_s: self.window_s,
            stride_samples: self.stride_samples,
            stride_s: self.stride_samples as f64 / self.sample_rate_hz,
            levels_g: LEVELS_G,
            tracking_band_g: [TRACKING_BAND_G.0, TRACKING_BAND_G.1],
            include_in_sample,
            in_sample_trials: self.in_sample_ids(),
            skipped: &self.skipped,
            aggregates: ReportAggregates {
                overall: overall.aggregate,
                by_substance: by_substance
                    .into_iter()
                    .map(|g| (g.group, g.aggregate))
                    .collect(),
            },
            calibrations: &self.calibrations,
            trials: self
                .trials
                .iter()
                .map(|t| TrialReport {
                    id: &t.id,
                    substance: &t.substance,
                    model: t.choice.model,
                    model_path: model_labels.get(t.choice.model).map(String::as_str),
                    in_sample: t.choice.in_sample,
                    in_headline: Self::in_headline(t, include_in_sample),
                    metrics: &t.metrics,
                })
                .collect(),
        }
    }
}

/// `format` of the JSON written by [`PwpEvaluation::report`].
pub const REPORT_FORMAT: &str = "robocap-eval-pwp/1";

/// What `metrics.json` holds (see [`PwpEvaluation::report`]); serializes in field order.
#[derive(Debug, Serialize)]
pub struct PwpReport<'a> {
    /// Always [`REPORT_FORMAT`].
    pub format: &'static str,
    /// The dataset as given.
    pub dataset: &'a str,
    /// The models as given, in order (trials refer to them by index).
    pub models: &'a [String],
    /// Window length, seconds.
    pub window_s: f64,
    /// Stride of the sliding estimate, samples.
    pub stride_samples: usize,
    /// Stride of the sliding estimate, seconds.
    pub stride_s: f64,
    /// Levels of the level errors, grams.
    pub levels_g: [f64; 4],
    /// Measured range of the tracking error and calibration fits, grams.
    pub tracking_band_g: [f64; 2],
    /// Whether in-sample trials count in the aggregates.
    pub include_in_sample: bool,
    /// Trials that every model trained or validated on.
    pub in_sample_trials: Vec<&'a str>,
    /// Trials not evaluated, with the reason.
    pub skipped: &'a [SkippedTrial],
    /// Means over the headline trials.
    pub aggregates: ReportAggregates,
    /// Calibration maps per (model, substance).
    pub calibrations: &'a [CalibrationFit],
    /// Every judged trial.
    pub trials: Vec<TrialReport<'a>>,
}

/// Aggregates of a [`PwpReport`].
#[derive(Debug, Serialize)]
pub struct ReportAggregates {
    /// Over all headline trials.
    pub overall: Aggregate,
    /// Per substance.
    pub by_substance: BTreeMap<String, Aggregate>,
}

/// One trial of a [`PwpReport`].
#[derive(Debug, Serialize)]
pub struct TrialReport<'a> {
    /// Trial id.
    pub id: &'a str,
    /// Its substance.
    pub substance: &'a str,
    /// Index of the judging model.
    pub model: usize,
    /// The judging model as given.
    pub model_path: Option<&'a str>,
    /// Whether every model had trained or validated on it.
    pub in_sample: bool,
    /// Whether it counts in the aggregates.
    pub in_headline: bool,
    /// Its metrics.
    pub metrics: &'a TrialMetrics,
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::nn::{EmbeddingSpec, MlpSpec, ResidualMlp};
    use crate::pwp::{Normalization, TrainingInfo, CARD_FORMAT};

    pub(crate) fn card(substances: &[&str], train: &[&str], val: &[&str]) -> PwpCard {
        PwpCard {
            format: CARD_FORMAT.into(),
            model: "pwp".into(),
            architecture: MlpSpec {
                inputs: 100,
                embedding: Some(EmbeddingSpec {
                    rows: substances.len(),
                    dim: 4,
                }),
                hidden: 16,
                blocks: 1,
                outputs: 3,
                output_relu: true,
                dropout: 0.0,
            },
            window_samples: 10,
            electrodes: 10,
            sample_rate_hz: 100.0,
            substances: substances.iter().map(|s| s.to_string()).collect(),
            kind: crate::pwp::PwpKind {
                input_reference: Default::default(),
                normalization: Normalization {
                    mean: vec![0.0; 10],
                    std: vec![1.0; 10],
                },
                context: Default::default(),
                weights_dtype: Default::default(),
            },
            outputs: PwpCard::output_names(),
            training: TrainingInfo {
                dataset: "test".into(),
                dataset_sha256: String::new(),
                train_trials: train.iter().map(|s| s.to_string()).collect(),
                validation_trials: val.iter().map(|s| s.to_string()).collect(),
                trial_sha256: Default::default(),
                seed: 0,
                epochs: 0,
                best_epoch: 0,
                hyperparameters: serde_json::Value::Null,
                fine_tuned_from: None,
                containers: Vec::new(),
                fill_g: None,
            },
            metrics: Default::default(),
            trainer_version: "test".into(),
        }
    }

    #[test]
    fn chooses_the_first_model_that_did_not_see_the_trial() {
        let a = card(&["water", "rice"], &["w0", "w1"], &["w2"]);
        let b = card(&["water", "rice"], &["w2", "w3"], &["w0"]);
        let c = card(&["water"], &[], &[]);
        let cards = [&a, &b, &c];
        let trial = |id: &str, s: &str| crate::eval::pwp::tests::ramp_trial(id, s, 10.0, 1.0);
        let pick = |id: &str, s: &str| choose_model(&cards, &trial(id, s)).unwrap();
        assert_eq!(
            pick("w3", "water"),
            ModelChoice {
                model: 0,
                in_sample: false
            }
        );
        assert_eq!(
            pick("w0", "water"),
            ModelChoice {
                model: 2,
                in_sample: false
            }
        );
        assert_eq!(
            pick("w1", "water"),
            ModelChoice {
                model: 1,
                in_sample: false
            }
        );
        // Every model that knows rice saw w0 (train or validation): in-sample, first model.
        assert_eq!(
            pick("w0", "rice"),
            ModelChoice {
                model: 0,
                in_sample: true
            }
        );
        let err = choose_model(&cards, &trial("o0", "oil"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`oil`") && err.contains("rice, water"),
            "{err}"
        );
    }

    #[test]
    fn a_card_with_fingerprints_knows_its_pours_by_content_not_by_id() {
        let seen = crate::eval::pwp::tests::ramp_trial("w0", "water", 10.0, 1.0);
        let mut a = card(&["water"], &["w0"], &[]);
        a.training.trial_sha256 = [("w0".to_string(), seen.fingerprint())].into();
        let b = card(&["water"], &[], &[]);
        let cards = [&a, &b];
        // Another dataset's pour that shares the id: not seen, judged by the first model.
        let other = crate::eval::pwp::tests::ramp_trial("w0", "water", 12.0, 1.0);
        assert_ne!(other.fingerprint(), seen.fingerprint());
        assert_eq!(choose_model(&cards, &other).unwrap().model, 0);
        // The very pour under another name: seen, judged by the second model.
        let mut renamed = seen.clone();
        renamed.id = "copy".into();
        assert_eq!(choose_model(&cards, &renamed).unwrap().model, 1);
        // Without fingerprints (an older card), the id decides.
        a.training.trial_sha256.clear();
        assert_eq!(choose_model(&[&a, &b], &other).unwrap().model, 1);
    }

    /// A model whose weights are all zero but for the output biases: it predicts `out`
    /// (dw_g, o_start and o_end in samples) for every window.
    pub(crate) fn constant_model(c: PwpCard, out: [f32; 3]) -> PwpModel {
        let spec = c.architecture;
        let mut params = vec![0.0f32; spec.param_count()];
        let slot = spec
            .tensors()
            .into_iter()
            .find(|s| s.name == "out.bias")
            .unwrap();
        params[slot.range()].copy_from_slice(&out);
        PwpModel {
            mlp: ResidualMlp::from_params(spec, params),
            card: c,
        }
    }

    #[test]
    fn cross_validated_evaluation_of_constant_models() {
        use crate::dataset::{DatasetInfo, TrialKind};
        use crate::eval::pwp::tests::ramp_trial;
        // 1 g per 0.1 s window = 10 g/s, landing 0.5 s after the window's end; the scale
        // ramps at 10 g/s from 0.6 s, so the sliding estimate is 0.1 g ahead (see the pwp
        // tests), on every trial.
        let trials = vec![
            ramp_trial("w0", "water", 10.0, 0.6),
            ramp_trial("w1", "water", 10.0, 0.6),
            ramp_trial("r0", "rice", 10.0, 0.6),
        ];
        let dataset = Dataset {
            root: "unused".into(),
            info: DatasetInfo::new(TrialKind::Pour),
            trials,
        };
        let out = [1.0, 50.0, 50.0];
        let fold_a = constant_model(card(&["water", "rice"], &["w0"], &[]), out);
        let fold_b = constant_model(card(&["water", "rice"], &["w1"], &["r0"]), out);
        let models = [fold_a, fold_b];
        let cfg = PwpEvalConfig {
            stride_samples: 1,
            threads: 2,
        };
        let ev = evaluate_pwp(&models, &dataset, &cfg, &indicatif::ProgressBar::hidden()).unwrap();
        let choices: Vec<(&str, ModelChoice)> = ev
            .trials
            .iter()
            .map(|t| (t.id.as_str(), t.choice))
            .collect();
        assert_eq!(
            choices,
            vec![
                (
                    "w0",
                    ModelChoice {
                        model: 1,
                        in_sample: false
                    }
                ),
                (
                    "w1",
                    ModelChoice {
                        model: 0,
                        in_sample: false
                    }
                ),
                (
                    "r0",
                    ModelChoice {
                        model: 0,
                        in_sample: false
                    }
                ),
            ]
        );
        for t in &ev.trials {
            assert_eq!(t.rows.len(), 2001 - 9);
            assert!((t.metrics.tracking_g.unwrap() - 0.1).abs() < 1e-6);
        }
        // Water maps are fitted on each fold's own training trial: (w + 0.1 -> w), exact;
        // rice has no training trial in either fold.
        let water_a = &ev
            .calibrations
            .iter()
            .find(|c| c.model == 0 && c.substance == "water");
        let water_a = water_a.unwrap();
        assert_eq!(water_a.trials, vec!["w0".to_string()]);
        let coef = water_a.coefficients.unwrap();
        assert!(
            (coef[0] + 0.1).abs() < 1e-6 && (coef[1] - 1.0).abs() < 1e-8,
            "{coef:?}"
        );
        let rice = ev
            .calibrations
            .iter()
            .find(|c| c.substance == "rice")
            .unwrap();
        assert!(rice.coefficients.is_none());
        assert!(ev.trials[2].metrics.calibrated_levels.is_none());
        let cal = ev.trials[1].metrics.calibrated_level_mean_abs_g.unwrap();
        assert!(cal <= 0.1 + 1e-6, "{cal}");

        let summary = ev.summary(false);
        let groups: Vec<&str> = summary.iter().map(|g| g.group.as_str()).collect();
        assert_eq!(groups, vec!["rice", "water", "overall"]);
        assert_eq!(summary[2].aggregate.trials, 3);
        assert_eq!(summary[1].aggregate.calibrated_trials, 2);
        let labels = ["a".to_string(), "b".to_string()];
        let json = serde_json::to_value(ev.report(&labels, "d", false)).unwrap();
        assert_eq!(json["trials"][0]["model_path"], "b");
        assert_eq!(json["aggregates"]["overall"]["trials"], 3);
    }

    #[test]
    fn trials_without_weight_are_skipped() {
        use crate::dataset::{DatasetInfo, TrialKind};
        use crate::eval::pwp::tests::ramp_trial;
        let mut dry = ramp_trial("w1", "water", 10.0, 0.6);
        dry.weight = None;
        let mut dataset = Dataset {
            root: "unused".into(),
            info: DatasetInfo::new(TrialKind::Pour),
            trials: vec![ramp_trial("w0", "water", 10.0, 0.6), dry],
        };
        let model = constant_model(card(&["water"], &[], &[]), [1.0, 50.0, 50.0]);
        let models = [model];
        let cfg = PwpEvalConfig {
            stride_samples: 10,
            threads: 1,
        };
        let bar = indicatif::ProgressBar::hidden();
        let ev = evaluate_pwp(&models, &dataset, &cfg, &bar).unwrap();
        assert_eq!(ev.trials.len(), 1);
        assert_eq!(ev.skipped[0].id, "w1");
        dataset.trials.remove(0);
        let err = evaluate_pwp(&models, &dataset, &cfg, &bar).unwrap_err();
        assert!(err.to_string().contains("weight.csv"), "{err}");
    }

    #[test]
    fn in_sample_trials_leave_the_headline() {
        use crate::dataset::{DatasetInfo, TrialKind};
        use crate::eval::pwp::tests::ramp_trial;
        let dataset = Dataset {
            root: "unused".into(),
            info: DatasetInfo::new(TrialKind::Pour),
            trials: vec![
                ramp_trial("w0", "water", 10.0, 0.6),
                ramp_trial("w1", "water", 10.0, 0.6),
            ],
        };
        let model = constant_model(card(&["water"], &["w0"], &[]), [1.0, 50.0, 50.0]);
        let cfg = PwpEvalConfig {
            stride_samples: 10,
            threads: 1,
        };
        let ev = evaluate_pwp(&[model], &dataset, &cfg, &indicatif::ProgressBar::hidden()).unwrap();
        assert_eq!(ev.in_sample_ids(), vec!["w0"]);
        assert_eq!(ev.trials[1].rows.len(), 200);
        assert_eq!(ev.summary(false).last().unwrap().aggregate.trials, 1);
        assert_eq!(ev.summary(true).last().unwrap().aggregate.trials, 2);
    }
}
