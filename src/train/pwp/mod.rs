//! `robocap-train pwp`: fits a Poured Weight Predictor to recorded pours.
//!
//! One step: 128 random windows plus a few random trial prefixes cut into consecutive windows,
//! one forward pass over all of them (data-parallel over `threads` workers), the paper's loss
//! and its gradient with respect to the outputs ([`loss`]), one backward pass, one Adam update.
//! After every epoch the validation loss on held-out whole trials is measured and the best
//! epoch's weights are kept.

pub mod config;
pub mod loss;
mod objective;
pub mod series;
pub mod split;

pub use config::{Augment, ContextChoice, PwpTrainConfig, ReferenceChoice};
pub use loss::{LossConfig, LossTerms};
pub use series::PourSeries;

use crate::dataset::{Dataset, TrialKind, ELECTRODES};
use crate::nn::{EmbeddingSpec, ResidualMlp};
use crate::pwp::{
    paper_architecture, HistorySpec, InputContext, InputEncoder, InputReference, PwpCard, PwpModel,
    TrainingInfo, WINDOW_SAMPLES,
};
use crate::rng::Rng;
use crate::train::epochs::{run_epochs, EpochPlan};
use anyhow::{bail, Result};
use loss::WindowRef;
use objective::PwpObjective;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::path::PathBuf;

// The classifier's trainer takes its workers from here.
pub(crate) use crate::train::parallel::{run_parallel, Worker};

/// What to train on and where to report.
pub struct PwpTrainJob<'a> {
    /// The recorded pours.
    pub dataset: &'a Dataset,
    /// How the dataset is named in the card (its path as given).
    pub dataset_label: String,
    /// Train on this substance's trials only.
    pub substance: Option<String>,
    /// Trials never to train or validate on (the test fold of a cross-validation).
    pub exclude: Vec<String>,
    /// Start from this model (fine-tuning); new substances get new embedding rows.
    pub init: Option<PwpModel>,
    /// Hyperparameters.
    pub config: PwpTrainConfig,
    /// JSON-lines log, one record per epoch.
    pub log_path: Option<PathBuf>,
    /// Show a progress bar.
    pub progress: bool,
}

/// One epoch's record in the training log.
#[derive(Debug, Clone, Serialize)]
pub struct EpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss terms over the epoch's steps.
    pub train: LossTerms,
    /// Validation loss terms (no dropout), when there is a validation set.
    pub val: Option<LossTerms>,
    /// Learning rate at the epoch's end.
    pub lr: f32,
    /// Wall-clock seconds of the epoch's training steps (validation excluded).
    pub train_seconds: f64,
    /// Whether these weights are the best so far.
    pub best: bool,
}

/// The trained model and its history.
pub struct PwpTrainOutcome {
    /// Best weights with their card.
    pub model: PwpModel,
    /// Every epoch's record.
    pub epochs: Vec<EpochLog>,
}

/// SHA-256 over the training trials' ids, substances, counts and weights, in order.
pub(crate) fn series_hash(series: &[PourSeries], names: &[String]) -> String {
    let mut h = Sha256::new();
    for s in series {
        h.update(s.id.as_bytes());
        h.update(names[s.substance].as_bytes());
        for v in &s.counts {
            h.update(v.to_le_bytes());
        }
        for v in &s.weight {
            h.update(v.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Grows a model's embedding to `rows`, new rows drawn like a fresh `nn.Embedding`.
fn widen_embedding(mlp: &ResidualMlp, rows: usize, rng: &mut Rng) -> ResidualMlp {
    let mut spec = *mlp.spec();
    let old = spec.embedding.expect("PWP has an embedding");
    if old.rows == rows {
        return mlp.clone();
    }
    spec.embedding = Some(EmbeddingSpec { rows, dim: old.dim });
    let mut params = Vec::with_capacity(spec.param_count());
    params.extend_from_slice(&mlp.params()[..old.rows * old.dim]);
    params.extend((0..(rows - old.rows) * old.dim).map(|_| rng.normal() as f32));
    params.extend_from_slice(&mlp.params()[old.rows * old.dim..]);
    ResidualMlp::from_params(spec, params)
}

/// Trains a PWP as `job` says.
pub fn train_pwp(job: PwpTrainJob<'_>) -> Result<PwpTrainOutcome> {
    let cfg = job.config.clone();
    cfg.validate()?;
    if job.dataset.info.kind != TrialKind::Pour {
        bail!("{}: dataset kind is not pour", job.dataset_label);
    }
    let trials: Vec<_> = job
        .dataset
        .trials
        .iter()
        .filter(|t| {
            job.substance
                .as_ref()
                .is_none_or(|s| &t.meta.substance == s)
        })
        .filter(|t| !job.exclude.contains(&t.id))
        .collect();
    if trials.is_empty() {
        bail!(
            "{}: no trials to train on{}",
            job.dataset_label,
            job.substance
                .as_ref()
                .map(|s| format!(" for substance `{s}`"))
                .unwrap_or_default()
        );
    }
    let mut substances: Vec<String> = job
        .init
        .as_ref()
        .map(|m| m.card.substances.clone())
        .unwrap_or_default();
    let mut found: Vec<String> = trials.iter().map(|t| t.meta.substance.clone()).collect();
    found.sort();
    found.dedup();
    for s in found {
        if !substances.contains(&s) {
            substances.push(s);
        }
    }
    let mut series: Vec<PourSeries> = trials
        .iter()
        .map(|t| {
            let row = substances
                .iter()
                .position(|s| *s == t.meta.substance)
                .expect("listed");
            PourSeries::from_trial(t, row)
        })
        .collect::<Result<_>>()?;

    let mut rng = Rng::seed_from_u64(cfg.seed);
    let mut split_rng = rng.fork(1);
    let mut init_rng = rng.fork(2);
    let mut order_rng = rng.fork(3);
    let prefix_rng = rng.fork(4);
    let augment_rng = rng.fork(5);
    let subs_of: Vec<usize> = series.iter().map(|s| s.substance).collect();
    let (train_idx, val_idx) = split::holdout_split(&subs_of, cfg.val_fraction, &mut split_rng);
    if train_idx.is_empty() {
        bail!("no training trials left after holding out validation trials");
    }
    let train_series: Vec<PourSeries> = train_idx.iter().map(|&i| series[i].clone()).collect();
    // The pours the steps draw from: the training pours, and their time-warped copies.
    let mut fit_idx = train_idx.clone();
    let warp = cfg.augment.time_warp;
    if warp > 0.0 {
        for &i in &train_idx {
            for factor in [1.0 - warp, 1.0 + warp] {
                fit_idx.push(series.len());
                series.push(series[i].time_warped(factor));
            }
        }
    }
    // A fine-tune keeps its model's input; a fresh model reads what the config chose.
    let (norm, reference, context) = match &job.init {
        Some(m) => (
            m.card.kind.normalization.clone(),
            m.card.kind.input_reference.clone(),
            m.card.kind.context,
        ),
        None => {
            let relative = cfg.input_reference == ReferenceChoice::Rest;
            let norm = series::fit_normalization(&train_series, cfg.std_floor_counts, relative);
            let reference = if relative {
                InputReference::Rest {
                    levels: cfg
                        .rest_level_inputs
                        .then(|| series::fit_rest_levels(&train_series, cfg.std_floor_counts)),
                }
            } else {
                InputReference::Absolute
            };
            let c = cfg.context;
            let context = InputContext {
                wrist_deg: c.wrist_angle.then(|| series::fit_wrist(&train_series)),
                history: (c.history_blocks > 0).then_some(HistorySpec {
                    blocks: c.history_blocks,
                    block_samples: c.history_block_samples,
                }),
            };
            (norm, reference, context)
        }
    };
    // Each pour read against its own resting level (a no-op for absolute counts).
    let encoders: Vec<InputEncoder> = series
        .iter()
        .map(|s| {
            let mut enc =
                InputEncoder::from_parts(&norm, &reference, &context, WINDOW_SAMPLES * ELECTRODES);
            enc.set_rest_level(&s.rest_level());
            enc
        })
        .collect();
    let mlp = match &job.init {
        Some(m) => widen_embedding(&m.mlp, substances.len(), &mut init_rng),
        None => {
            let mut spec = paper_architecture(substances.len(), ELECTRODES);
            spec.inputs += reference.extra_inputs(ELECTRODES) + context.extra_inputs();
            spec.dropout = cfg.dropout;
            spec.hidden = cfg.hidden;
            spec.blocks = cfg.blocks;
            let mut mlp = ResidualMlp::init(spec, &mut init_rng);
            start_outputs_alive(&mut mlp, &cfg.loss);
            mlp
        }
    };
    let spec = *mlp.spec();
    let margin = (cfg.prefix_margin_s * 100.0).round() as usize;

    let mut windows: Vec<WindowRef> = fit_idx
        .iter()
        .flat_map(|&t| {
            (0..series[t].window_count()).map(move |start| WindowRef { trial: t, start })
        })
        .collect();
    let plan = EpochPlan {
        epochs: cfg.epochs,
        batch_size: cfg.batch_size,
        schedule: cfg.schedule(),
        weight_decay: cfg.weight_decay,
        threads: cfg.threads,
        log_path: job.log_path.clone(),
        progress: job.progress,
    };
    let mut objective = PwpObjective::new(
        &series,
        &encoders,
        &fit_idx,
        &val_idx,
        &cfg,
        margin,
        (prefix_rng, augment_rng),
    );
    let trained = run_epochs(
        &mut objective,
        mlp,
        &mut windows,
        &plan,
        &mut order_rng,
        &mut rng,
    )?;
    let (history, best_epoch) = (trained.history, trained.best_epoch);
    let mut metrics = serde_json::Map::new();
    metrics.insert("selection_loss".into(), trained.best_loss.into());
    if let Some(v) = history[best_epoch - 1].val {
        metrics.insert("validation".into(), serde_json::to_value(v)?);
    }
    metrics.insert(
        "train".into(),
        serde_json::to_value(history[best_epoch - 1].train)?,
    );
    let ids = |idx: &[usize]| {
        idx.iter()
            .map(|&i| series[i].id.clone())
            .collect::<Vec<_>>()
    };
    let dataset_sha256 = series_hash(&train_series, &substances);
    let training = TrainingInfo {
        dataset: job.dataset_label.clone(),
        dataset_sha256,
        train_trials: ids(&train_idx),
        validation_trials: ids(&val_idx),
        trial_sha256: train_idx
            .iter()
            .chain(&val_idx)
            .map(|&i| (trials[i].id.clone(), trials[i].fingerprint()))
            .collect(),
        seed: cfg.seed,
        epochs: cfg.epochs,
        best_epoch,
        hyperparameters: serde_json::to_value(&cfg)?,
        fine_tuned_from: job.init.as_ref().map(|m| m.card.training.dataset.clone()),
        containers: train_idx
            .iter()
            .map(|&i| trials[i].meta.container.clone())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect(),
        fill_g: fill_range(train_idx.iter().filter_map(|&i| trials[i].meta.fill_g)),
    };
    let mut card = PwpCard::new(spec, substances, norm, training);
    card.kind.input_reference = reference;
    card.kind.context = context;
    card.metrics = metrics;
    Ok(PwpTrainOutcome {
        model: PwpModel {
            mlp: trained.mlp,
            card,
        },
        epochs: history,
    })
}

/// The PWP's outputs pass a ReLU. Started near zero, the grams output is pushed below zero by
/// the many no-flow windows (about 85 % of a recorded pour) and then gets no gradient at all: the
/// network "dies" predicting 0 g. Starting the output biases at plausible values keeps every
/// output alive: 1 g per window, and both offsets at `2 O_min` (0.3 s: the stream's fall plus
/// the scale's lag), outside the hinge.
fn start_outputs_alive(mlp: &mut ResidualMlp, loss: &LossConfig) {
    let slot = mlp
        .spec()
        .tensors()
        .into_iter()
        .find(|t| t.name == "out.bias")
        .expect("out.bias in layout");
    let bias = &mut mlp.params_mut()[slot.range()];
    bias[0] = 1.0;
    bias[1] = 2.0 * loss.o_min_samples;
    bias[2] = 2.0 * loss.o_min_samples;
}

/// Least and greatest of `fills`, grams; `None` when there is none.
fn fill_range(fills: impl Iterator<Item = f64>) -> Option<[f64; 2]> {
    fills.fold(None, |r, f| match r {
        None => Some([f, f]),
        Some([lo, hi]) => Some([lo.min(f), hi.max(f)]),
    })
}
