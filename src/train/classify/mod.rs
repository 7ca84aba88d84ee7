//! `robocap-train classify`: fits the RoboCAP classifier or the SLURP baseline to labeled
//! closings ([`crate::classify`]).
//!
//! One run: split the closings ([`crate::classify::split`]: random 75/25 by combination,
//! leave the last day out, or all), hold out a validation share of every combination of the
//! training split, fit the standardization on the training split, then full-batch Adam steps
//! (one per epoch) with cross entropy: over the 81 combined classes for RoboCAP, container CE +
//! substance CE for SLURP. Every `eval_every` epochs the validation closings are scored and the
//! weights of the most accurate epoch (the lower loss among equals) are kept; the test split is scored once at the end, never looked at
//! before, and its scores go into the card for the record.
//!
//! RoboCAP's step is data-parallel over `threads` workers (the PWP trainer's workers, their
//! gradients summed in a fixed order), so the same seed gives the same weight file.

pub mod config;
pub mod day_offsets;
mod step;

pub use config::{ClassifyTrainConfig, LrSchedule, Validation, WeightDecayMode};

use day_offsets::estimate_day_offsets;
use step::{Part, Trainee};

use crate::classify::slurp::SlurpActivations;
use crate::classify::split::{
    combined_labels, last_day_validation, split_closings, validation_split,
};
use crate::classify::{
    robocap_architecture, ClassList, ClassifierCard, ClassifierModel, ClassifierNetwork,
    ClassifierScores, InputFeatures, LabeledClosing, SlurpNet, SlurpSpec, SplitInfo, SplitKind,
    Standardization, CLOSING_SAMPLES,
};
use crate::dataset::ELECTRODES;
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::{ResidualMlp, TrainCache};
use crate::pwp::TrainingInfo;
use crate::rng::Rng;
use crate::train::pwp::Worker;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Which classifier to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkKind {
    /// The paper's residual MLP over the 81 combinations.
    Robocap,
    /// The SLURP baseline (two MLPs on `[f, f']`).
    Slurp,
}

impl NetworkKind {
    /// Name on the command line and in file names.
    pub fn as_str(self) -> &'static str {
        match self {
            NetworkKind::Robocap => "robocap",
            NetworkKind::Slurp => "slurp",
        }
    }

    fn input(self) -> InputFeatures {
        match self {
            NetworkKind::Robocap => InputFeatures::Values,
            NetworkKind::Slurp => InputFeatures::ValuesAndGradient,
        }
    }
}

/// What to train on and where to report.
pub struct ClassifyTrainJob<'a> {
    /// Every closing of the dataset ([`crate::classify::load_closings`]).
    pub closings: &'a [LabeledClosing],
    /// How the dataset is named in the card (its path as given).
    pub dataset_label: String,
    /// The network.
    pub network: NetworkKind,
    /// How the test closings are chosen.
    pub split: SplitKind,
    /// Hyperparameters.
    pub config: ClassifyTrainConfig,
    /// JSON-lines log, one record per validated epoch.
    pub log_path: Option<PathBuf>,
    /// Show a progress bar and a line per validation.
    pub progress: bool,
}

/// Loss and accuracies of one pass without dropout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PassScores {
    /// Mean loss (RoboCAP: CE over the combinations; SLURP: container CE + substance CE).
    pub loss: f64,
    /// Container accuracy.
    pub container_accuracy: f64,
    /// Substance accuracy.
    pub substance_accuracy: f64,
    /// Container and substance both right.
    pub overall_accuracy: f64,
}

/// One validated epoch in the training log.
#[derive(Debug, Clone, Serialize)]
pub struct ClassifyEpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Training loss of this epoch's step (with dropout, if any).
    pub train_loss: f64,
    /// Validation scores, when there is a validation set.
    pub val: Option<PassScores>,
    /// Learning rate of the step.
    pub lr: f32,
    /// Seconds of training steps so far (validation excluded).
    pub train_seconds: f64,
    /// Whether these weights are the best so far.
    pub best: bool,
}

/// The trained model and its history.
pub struct ClassifyTrainOutcome {
    /// Best weights with their card (test scores in its metrics).
    pub model: ClassifierModel,
    /// Every validated epoch's record.
    pub epochs: Vec<ClassifyEpochLog>,
    /// Scores on the test split with the kept weights (None for the split `all`).
    pub test: Option<ClassifierScores>,
    /// Seconds of training steps.
    pub train_seconds: f64,
}

/// Adds to every closing of `x` (standardized, `width` features each) an offset per electrode
/// drawn from N(0, `offset_augmentation_counts`), plus one shared by all its electrodes from
/// N(0, `common_offset_augmentation_counts`), the same for all its samples, as a board's
/// offsets change from one day to the next. Only the counts move; their time gradient does not.
fn add_offsets(
    x: &mut [f32],
    width: usize,
    norm: &Standardization,
    cfg: &ClassifyTrainConfig,
    rng: &mut Rng,
) {
    let values = CLOSING_SAMPLES * ELECTRODES;
    let (own, common) = (
        cfg.offset_augmentation_counts,
        cfg.common_offset_augmentation_counts,
    );
    for row in x.chunks_exact_mut(width) {
        // Drawn only when asked for, so runs without it repeat the runs made before it existed.
        let shared = if common > 0.0 {
            common * rng.normal() as f32
        } else {
            0.0
        };
        let offsets: [f32; ELECTRODES] =
            std::array::from_fn(|_| shared + own * rng.normal() as f32);
        for (j, v) in row[..values].iter_mut().enumerate() {
            *v += offsets[j % ELECTRODES] / norm.std[j];
        }
    }
}

/// SHA-256 over the training closings' ids, labels and counts, in order.
fn closings_hash(closings: &[LabeledClosing], idx: &[usize]) -> String {
    let mut h = Sha256::new();
    for &i in idx {
        let c = &closings[i];
        h.update(c.id.as_bytes());
        h.update(c.container.as_bytes());
        h.update(c.substance.as_bytes());
        for row in &c.rows {
            for v in row {
                h.update(v.to_le_bytes());
            }
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn progress_bar(show: bool, epochs: usize, what: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(epochs as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{what} [{{bar:30}}] epoch {{pos}}/{{len}} {{elapsed}} eta {{eta}} {{msg}}"
        ))
        .expect("valid template"),
    );
    bar
}

/// Trains a classifier as `job` says.
pub fn train_classifier(job: ClassifyTrainJob<'_>) -> Result<ClassifyTrainOutcome> {
    let mut cfg = job.config.clone();
    cfg.validate()?;
    let closings = job.closings;
    if closings.is_empty() {
        bail!("{}: no closings to train on", job.dataset_label);
    }
    let classes = ClassList::from_labels(
        closings
            .iter()
            .map(|c| (c.container.as_str(), c.substance.as_str())),
    );
    let labels = combined_labels(closings, &classes);
    let mut rng = Rng::seed_from_u64(cfg.seed);
    let mut split_rng = rng.fork(1);
    let mut val_rng = rng.fork(2);
    let mut init_rng = rng.fork(3);
    let mut aug_rng = rng.fork(4);
    let split = split_closings(
        closings,
        &classes,
        job.split,
        cfg.test_fraction,
        &mut split_rng,
    )
    .with_context(|| format!("splitting {}", job.dataset_label))?;
    let (fit_idx, val_idx) = match cfg.validation {
        Validation::Random => {
            validation_split(&split.train, &labels, cfg.val_fraction, &mut val_rng)
        }
        Validation::LastDay => last_day_validation(closings, &split.train).with_context(|| {
            format!(
                "validating on the last training day of {}",
                job.dataset_label
            )
        })?,
    };
    if fit_idx.is_empty() {
        bail!("no training closings left after holding out test and validation closings");
    }
    if cfg.offset_augmentation_from_days {
        // From the whole training split (validation included), never the test closings; the
        // sizes found go into the card's hyperparameters.
        let spread = estimate_day_offsets(closings, &split.train)
            .with_context(|| format!("sizing the offset augmentation on {}", job.dataset_label))?;
        cfg.offset_augmentation_counts = spread.own_counts as f32;
        cfg.common_offset_augmentation_counts = spread.common_counts as f32;
        if job.progress {
            eprintln!(
                "offset augmentation from {} training days: {:.2} counts per electrode, {:.2} shared",
                spread.days, spread.own_counts, spread.common_counts
            );
        }
    }

    let input = job.network.input();
    let width = input.len(CLOSING_SAMPLES);
    let mut features = vec![0.0f32; closings.len() * width];
    for (c, dst) in closings.iter().zip(features.chunks_exact_mut(width)) {
        input.write(&c.rows, dst);
    }
    // Fitted on the training split (validation included: it is part of it); the test split
    // never shapes the model.
    let train_features: Vec<f32> = split
        .train
        .iter()
        .flat_map(|&i| features[i * width..(i + 1) * width].iter().copied())
        .collect();
    let normalization = Standardization::fit(&train_features, width, cfg.standardization);
    drop(train_features);
    normalization.apply(&mut features);
    let fit = Part::gather(&features, width, &fit_idx, &labels, &classes);
    let val = Part::gather(&features, width, &val_idx, &labels, &classes);
    let test = Part::gather(&features, width, &split.test, &labels, &classes);
    drop(features);

    let mut augmented = if cfg.augments() {
        fit.x.clone()
    } else {
        Vec::new()
    };
    let (nc, ns) = (classes.containers.len(), classes.substances.len());
    let (mut trainee, network) = match job.network {
        NetworkKind::Robocap => {
            let spec = robocap_architecture(width, nc * ns, cfg.dropout);
            let mlp = ResidualMlp::init(spec, &mut init_rng);
            let workers = (0..cfg.threads)
                .map(|i| Worker {
                    cache: TrainCache::default(),
                    grads: vec![0.0; spec.param_count()],
                    rng: rng.fork(100 + i as u64),
                })
                .collect();
            (
                Trainee::Robocap { mlp, workers },
                ClassifierNetwork::Robocap { architecture: spec },
            )
        }
        NetworkKind::Slurp => {
            let spec = SlurpSpec::paper(width, nc, ns);
            let net = SlurpNet::init(spec.clone(), &mut init_rng);
            let grads = vec![0.0; spec.param_count()];
            (
                Trainee::Slurp {
                    net,
                    acts: SlurpActivations::default(),
                    grads,
                },
                ClassifierNetwork::Slurp(spec),
            )
        }
    };
    let adam_cfg = AdamConfig {
        lr: cfg.lr,
        weight_decay: cfg.weight_decay,
        decoupled_weight_decay: cfg.weight_decay_mode == WeightDecayMode::Decoupled,
        ..AdamConfig::default()
    };
    let mut adam = Adam::new(trainee.params().len());
    // Written under a temporary name and renamed over the old log only when the run
    // succeeds (crate::output): a failed run never truncates the previous log.
    let mut log = match &job.log_path {
        Some(p) => Some(
            crate::output::PendingFile::create(p)
                .with_context(|| format!("creating {}", p.display()))?,
        ),
        None => None,
    };
    let what = format!("{} {}", network.name(), job.split.as_str());
    if job.progress {
        eprintln!(
            "{what}: {} closings ({} fit, {} validation, {} test), {nc} containers x {ns} substances, {} parameters",
            closings.len(),
            fit.len(),
            val.len(),
            test.len(),
            trainee.params().len()
        );
    }
    let bar = progress_bar(job.progress, cfg.epochs, &what);
    let mut history = Vec::new();
    let mut best: Option<((f64, f64), usize, Vec<f32>)> = None;
    let mut train_seconds = 0.0;
    let mut stopped_early = false;
    for epoch in 1..=cfg.epochs {
        let lr = cfg.lr_at(epoch - 1);
        let started = Instant::now();
        let x: &[f32] = if cfg.augments() {
            augmented.copy_from_slice(&fit.x);
            add_offsets(&mut augmented, width, &normalization, &cfg, &mut aug_rng);
            &augmented
        } else {
            &fit.x
        };
        let train_loss = trainee.step(&fit, x, &classes, &mut adam, &adam_cfg, lr);
        train_seconds += started.elapsed().as_secs_f64();
        if !trainee.params().iter().all(|v| v.is_finite()) || !train_loss.is_finite() {
            bail!("training diverged in epoch {epoch}: a parameter or the loss is not finite (lower lr?)");
        }
        bar.inc(1);
        if epoch % cfg.eval_every != 0 && epoch != cfg.epochs {
            continue;
        }
        let val_scores = (!val.is_empty()).then(|| trainee.scores(&val, &classes).0);
        // The most accurate epoch on validation, the lower loss among equals: selecting by
        // loss alone kept SLURP's epoch 40 (its loss rises as it grows confident) although its
        // accuracy went on rising to epoch 1000. Without a validation set the last is kept.
        let score = val_scores.map_or((0.0, -(epoch as f64)), |v| (v.overall_accuracy, v.loss));
        let is_best = best
            .as_ref()
            .is_none_or(|(b, _, _)| score.0 > b.0 || (score.0 == b.0 && score.1 < b.1));
        if is_best {
            best = Some((score, epoch, trainee.params().to_vec()));
        }
        let rec = ClassifyEpochLog {
            epoch,
            train_loss,
            val: val_scores,
            lr,
            train_seconds,
            best: is_best,
        };
        bar.set_message(match val_scores {
            Some(v) => format!(
                "loss {train_loss:.4} | val {:.4}, overall {:.3}",
                v.loss, v.overall_accuracy
            ),
            None => format!("loss {train_loss:.4}"),
        });
        if let Some(f) = log.as_mut() {
            serde_json::to_writer(&mut *f, &rec)?;
            writeln!(f)?;
            f.flush()?;
        }
        history.push(rec);
        let best_epoch = best.as_ref().map_or(epoch, |b| b.1);
        if cfg.patience.is_some_and(|p| epoch - best_epoch >= p) {
            stopped_early = true;
            break;
        }
    }
    bar.finish_and_clear();
    let (_, best_epoch, best_params) = best.expect("at least one validated epoch");
    if let Some(f) = log {
        let dest = f.dest().to_owned();
        f.commit()
            .with_context(|| format!("writing {}", dest.display()))?;
    }
    trainee.set_params(&best_params);
    let chosen = history
        .iter()
        .find(|r| r.epoch == best_epoch)
        .expect("logged")
        .clone();
    let (fit_scores, _) = trainee.scores(&fit, &classes);
    let test_scores = (!test.is_empty()).then(|| trainee.scores(&test, &classes).1);
    if job.progress {
        eprintln!(
            "{what}: kept epoch {best_epoch} of {} ({train_seconds:.1} s of training): fit overall {:.3}{}{}",
            history.last().map_or(0, |r| r.epoch),
            fit_scores.overall_accuracy,
            chosen.val.map(|v| format!(", validation overall {:.3}", v.overall_accuracy)).unwrap_or_default(),
            test_scores
                .as_ref()
                .map(|t| format!(
                    ", test container {:.3} substance {:.3} overall {:.3}",
                    t.container_accuracy, t.substance_accuracy, t.overall_accuracy
                ))
                .unwrap_or_default()
        );
    }

    let mut metrics = serde_json::Map::new();
    metrics.insert("fit".into(), serde_json::to_value(fit_scores)?);
    if let Some(v) = chosen.val {
        metrics.insert("validation".into(), serde_json::to_value(v)?);
    }
    if let Some(t) = &test_scores {
        metrics.insert(
            "test".into(),
            serde_json::json!({
                "closings": t.closings,
                "container_accuracy": t.container_accuracy,
                "substance_accuracy": t.substance_accuracy,
                "overall_accuracy": t.overall_accuracy,
                "note": "measured once with the kept weights after training; never used to choose anything",
            }),
        );
    }
    metrics.insert("train_seconds".into(), train_seconds.into());
    metrics.insert("stopped_early".into(), stopped_early.into());
    let ids = |idx: &[usize]| {
        idx.iter()
            .map(|&i| closings[i].id.clone())
            .collect::<Vec<_>>()
    };
    let training = TrainingInfo {
        dataset: job.dataset_label.clone(),
        dataset_sha256: closings_hash(closings, &split.train),
        train_trials: ids(&fit_idx),
        validation_trials: ids(&val_idx),
        trial_sha256: Default::default(),
        seed: cfg.seed,
        epochs: history.last().map_or(0, |r| r.epoch),
        best_epoch,
        hyperparameters: serde_json::json!({
            "network": job.network.as_str(),
            "config": serde_json::to_value(&cfg)?,
        }),
        fine_tuned_from: None,
        containers: Vec::new(),
        fill_g: None,
    };
    let split_info = SplitInfo {
        kind: split.kind,
        seed: cfg.seed,
        test_fraction: (split.kind == SplitKind::Random).then_some(cfg.test_fraction),
        held_out_day: split.held_out_day,
        test_trials: ids(&split.test),
    };
    let mut card = ClassifierCard::new(network, classes, normalization, split_info, training);
    card.metrics = metrics;
    let model = ClassifierModel {
        net: trainee.with_params(best_params),
        card,
    };
    model
        .check()
        .map_err(|e| anyhow::anyhow!("internal: the trained model's card is inconsistent: {e}"))?;
    Ok(ClassifyTrainOutcome {
        model,
        epochs: history,
        test: test_scores,
        train_seconds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::StandardizationScope;

    /// Two closings of ramps, standardized per electrode (std differs by electrode).
    fn standardized() -> (Vec<f32>, Standardization) {
        let width = CLOSING_SAMPLES * ELECTRODES;
        let x: Vec<f32> = (0..2 * width)
            .map(|j| ((j % width) / ELECTRODES) as f32 * (1.0 + (j % ELECTRODES) as f32))
            .collect();
        let norm = Standardization::fit(&x, width, StandardizationScope::PerElectrode);
        let mut x = x;
        norm.apply(&mut x);
        (x, norm)
    }

    /// The offset, in counts, each electrode of each closing was moved by.
    fn offsets_in_counts(
        before: &[f32],
        after: &[f32],
        norm: &Standardization,
    ) -> Vec<[f32; ELECTRODES]> {
        let width = norm.len();
        before
            .chunks_exact(width)
            .zip(after.chunks_exact(width))
            .map(|(b, a)| {
                let per_sample: Vec<f32> =
                    (0..width).map(|j| (a[j] - b[j]) * norm.std[j]).collect();
                // The same offset at every sample of an electrode.
                for j in ELECTRODES..width {
                    assert!((per_sample[j] - per_sample[j % ELECTRODES]).abs() < 1e-3);
                }
                std::array::from_fn(|e| per_sample[e])
            })
            .collect()
    }

    #[test]
    fn common_offsets_move_all_electrodes_alike_and_own_offsets_apart() {
        let (x, norm) = standardized();
        let common_only = ClassifyTrainConfig {
            common_offset_augmentation_counts: 3.0,
            ..ClassifyTrainConfig::default()
        };
        let mut y = x.clone();
        add_offsets(
            &mut y,
            norm.len(),
            &norm,
            &common_only,
            &mut Rng::seed_from_u64(1),
        );
        let moved = offsets_in_counts(&x, &y, &norm);
        for m in &moved {
            assert!(m.iter().all(|v| (v - m[0]).abs() < 1e-3), "{m:?}");
        }
        assert!(
            (moved[0][0] - moved[1][0]).abs() > 1e-3,
            "each closing its own draw"
        );

        let own_only = ClassifyTrainConfig {
            offset_augmentation_counts: 3.0,
            ..ClassifyTrainConfig::default()
        };
        let mut z = x.clone();
        add_offsets(
            &mut z,
            norm.len(),
            &norm,
            &own_only,
            &mut Rng::seed_from_u64(1),
        );
        let moved = offsets_in_counts(&x, &z, &norm);
        assert!(
            moved[0].iter().any(|v| (v - moved[0][0]).abs() > 1e-2),
            "{:?}",
            moved[0]
        );
        // Without a common part the draws are those made before it existed: N(0, 3) per
        // electrode, in electrode order.
        let mut rng = Rng::seed_from_u64(1);
        for m in moved[0] {
            assert!((m - 3.0 * rng.normal() as f32).abs() < 1e-3);
        }
    }
}
