//! `robocap-train bc`: fits the behaviour-cloning stop policy to oracle demonstrations
//! ([`crate::bc::demos`]).
//!
//! Samples, per training demonstration (each window ending at sample `k`):
//! - label 0 ("keep tilting"): every tick in the `near_ticks` before the rotate-back tick,
//!   every `far_stride`th one earlier (down to the first full window);
//! - label 1 ("rotate back"): the rotate-back tick and the next `after_ticks - 1` of its late
//!   twin (the same pour tilting on, [`crate::bc::demos`]), plus `back_ticks` of the
//!   demonstration's own rotate-back (0 by default).
//!
//! Each input is the window's counts standardized per electrode (mean/std of the training
//! demonstrations, as the PWP) ++ `target_g / 100`, with the substance's embedding row.
//!
//! Class imbalance is handled by that sampling: a demonstration has some 800-1,200 forward
//! ticks and, at the moment, one decision; thinning the far, easy forward ticks and taking the
//! rotate-back states from the late twin leaves about 235 against 150 per demonstration,
//! while both sides of the moment keep their full per-tick density, so the 0.5 crossing is
//! not pulled off the moment by a class weight (`pos_weight`, 1 by default; `None` balances
//! the counts by weight instead).
//!
//! One step: `batch_size` shuffled samples, forward (with dropout) and backward over
//! `threads` data-parallel workers, weighted binary cross entropy on the logits
//! ([`loss::weighted_bce`]), Adam with linear warm-up and decay.
//! After every epoch the loss on held-out whole demonstrations is measured and the best
//! epoch's weights are kept.

pub mod config;
pub mod loss;
mod objective;
mod samples;

pub use config::BcTrainConfig;

use crate::bc::demos::{late_of, stop_tick_of};
use crate::bc::{paper_architecture, BcCard, BcModel};
use crate::dataset::{Dataset, TrialKind, ELECTRODES};
use crate::nn::ResidualMlp;
use crate::pwp::{TrainingInfo, WINDOW_SAMPLES};
use crate::rng::Rng;
use crate::train::epochs::{run_epochs, EpochPlan};
use crate::train::pwp::series::{fit_normalization, PourSeries};
use crate::train::pwp::series_hash;
use crate::train::pwp::split::holdout_split;
use anyhow::{bail, Context, Result};
use objective::BcObjective;
use samples::{samples_of, Demo};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::path::PathBuf;

/// What to train on and where to report.
pub struct BcTrainJob<'a> {
    /// The demonstrations (`robocap-train bc-demos`).
    pub dataset: &'a Dataset,
    /// How the dataset is named in the card (its path as given).
    pub dataset_label: String,
    /// Hyperparameters.
    pub config: BcTrainConfig,
    /// JSON-lines log, one record per epoch.
    pub log_path: Option<PathBuf>,
    /// Show a progress bar and per-epoch lines.
    pub progress: bool,
}

/// Loss and accuracy of one pass.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct BcTerms {
    /// Weighted mean binary cross entropy.
    pub bce: f64,
    /// Share of "keep tilting" samples the policy keeps tilting on (p <= 0.5).
    pub forward_accuracy: f64,
    /// Share of "rotate back" samples it rotates back on (p > 0.5).
    pub back_accuracy: f64,
}

/// When the policy would have rotated back on the held-out demonstrations, replayed tick by
/// tick along each one's own forward tilt.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StopTiming {
    /// Demonstrations judged.
    pub trials: usize,
    /// Mean |first tick with p > 0.5 - the oracle's tick|, s, over those where it fired
    /// within the kept ticks.
    pub mean_abs_s: f64,
    /// Mean signed difference, s (negative: early).
    pub mean_s: f64,
    /// Demonstrations where it never fired within the kept ticks (it would pour on).
    pub never: usize,
}

/// One epoch's record in the training log.
#[derive(Debug, Clone, Serialize)]
pub struct BcEpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's steps (with dropout).
    pub train_bce: f64,
    /// Validation terms (no dropout), when there is a validation set. Taken over every
    /// forward tick of the held-out demonstrations (not thinned like the training samples:
    /// the same ticks the timing replays), so mostly easy ones: it runs below the training loss.
    pub val: Option<BcTerms>,
    /// Validation stop timing.
    pub val_timing: Option<StopTiming>,
    /// Learning rate at the epoch's end.
    pub lr: f32,
    /// Wall-clock seconds of the epoch's training steps.
    pub train_seconds: f64,
    /// Whether these weights are the best so far.
    pub best: bool,
}

/// The trained model and its history.
pub struct BcTrainOutcome {
    /// Best weights with their card.
    pub model: BcModel,
    /// Every epoch's record.
    pub epochs: Vec<BcEpochLog>,
}

/// SHA-256 over the training demonstrations' series (ids, substances, counts, weights) and
/// their targets and rotate-back ticks.
fn demos_hash(demos: &[Demo], names: &[String]) -> String {
    let series: Vec<PourSeries> = demos.iter().map(|d| d.series.clone()).collect();
    let mut h = Sha256::new();
    h.update(series_hash(&series, names).as_bytes());
    for d in demos {
        h.update(d.target_g.to_le_bytes());
        h.update((d.stop_tick as u64).to_le_bytes());
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Trains a BC policy as `job` says.
pub fn train_bc(job: BcTrainJob<'_>) -> Result<BcTrainOutcome> {
    let cfg = job.config.clone();
    cfg.validate()?;
    if cfg.back_ticks == 0 && cfg.after_ticks == 0 {
        bail!("after_ticks or back_ticks must keep at least one rotate-back tick");
    }
    if job.dataset.info.kind != TrialKind::Pour {
        bail!("{}: dataset kind is not pour", job.dataset_label);
    }
    let substances = job.dataset.substances();
    let mut demos = Vec::new();
    for t in job.dataset.trials.iter().filter(|t| late_of(t).is_none()) {
        let ctx = || format!("{}: trial {}", job.dataset_label, t.id);
        let target_g = t
            .meta
            .target_g
            .with_context(|| format!("{}: meta.json has no target_g", ctx()))?;
        let stop_tick = stop_tick_of(t)
            .with_context(|| format!("{}: meta.json has no stop_s (rotate-back moment)", ctx()))?;
        let row = substances
            .iter()
            .position(|s| *s == t.meta.substance)
            .expect("listed");
        let series = PourSeries::from_trial(t, row).with_context(ctx)?;
        if stop_tick < WINDOW_SAMPLES || stop_tick >= series.len() {
            bail!(
                "{}: rotate-back tick {stop_tick} is outside its {} samples",
                ctx(),
                series.len()
            );
        }
        let late = match job
            .dataset
            .trials
            .iter()
            .find(|l| late_of(l) == Some(&t.id))
        {
            Some(l) => {
                if stop_tick_of(l) != Some(stop_tick) {
                    bail!(
                        "{}: its late twin {} has another rotate-back tick",
                        ctx(),
                        l.id
                    );
                }
                Some(
                    PourSeries::from_trial(l, row)
                        .with_context(|| format!("{}: trial {}", job.dataset_label, l.id))?,
                )
            }
            None => None,
        };
        demos.push(Demo {
            series,
            late,
            target_g: target_g as f32,
            stop_tick,
        });
    }
    if demos.is_empty() {
        bail!("{}: no demonstrations", job.dataset_label);
    }

    let mut rng = Rng::seed_from_u64(cfg.seed);
    let mut split_rng = rng.fork(1);
    let mut init_rng = rng.fork(2);
    let mut order_rng = rng.fork(3);
    // Stratify by (substance, target): every group keeps demonstrations on both sides.
    let mut targets: Vec<i64> = demos.iter().map(|d| d.target_g.round() as i64).collect();
    targets.sort_unstable();
    targets.dedup();
    let groups: Vec<usize> = demos
        .iter()
        .map(|d| {
            let ti = targets
                .binary_search(&(d.target_g.round() as i64))
                .expect("listed");
            d.series.substance * targets.len() + ti
        })
        .collect();
    let (train_idx, val_idx) = holdout_split(&groups, cfg.val_fraction, &mut split_rng);
    if train_idx.is_empty() {
        bail!("no training demonstrations left after holding out validation ones");
    }
    let train_demos: Vec<Demo> = train_idx.iter().map(|&i| demos[i].clone()).collect();
    let norm = fit_normalization(
        &train_demos
            .iter()
            .map(|d| d.series.clone())
            .collect::<Vec<_>>(),
        // The paper's normalization, as its PWP had (BC is its baseline, not a new model).
        1.0,
        false,
    );
    let mut spec = paper_architecture(substances.len(), ELECTRODES);
    spec.dropout = cfg.dropout;
    let mlp = ResidualMlp::init(spec, &mut init_rng);
    let card_probe = BcCard::new(
        spec,
        substances.clone(),
        norm.clone(),
        TrainingInfo::untrained("", 0),
    );
    let target_scale = card_probe.kind.target_scale_g as f32;

    let mut samples = Vec::new();
    for &t in &train_idx {
        samples_of(t, &demos[t], &cfg, &mut samples);
    }
    let n_pos = samples.iter().filter(|s| s.label > 0.5).count();
    let n_neg = samples.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        bail!("the training samples hold only one class ({n_pos} rotate-back, {n_neg} forward)");
    }
    let pos_weight = cfg.pos_weight.unwrap_or(n_neg as f32 / n_pos as f32);
    if job.progress {
        eprintln!(
            "{} demonstrations ({} train, {} validation), {n_neg} keep-tilting and {n_pos} rotate-back samples, rotate-back weight {pos_weight:.1}",
            demos.len(),
            train_idx.len(),
            val_idx.len()
        );
    }
    let plan = EpochPlan {
        epochs: cfg.epochs,
        batch_size: cfg.batch_size,
        schedule: cfg.schedule(),
        weight_decay: cfg.weight_decay,
        threads: cfg.threads,
        log_path: job.log_path.clone(),
        progress: job.progress,
    };
    let mut objective = BcObjective {
        demos: &demos,
        val_idx: &val_idx,
        cfg: &cfg,
        norm: &norm,
        target_scale,
        pos_weight,
        batch: Default::default(),
    };
    let trained = run_epochs(
        &mut objective,
        mlp,
        &mut samples,
        &plan,
        &mut order_rng,
        &mut rng,
    )?;
    let chosen = &trained.history[trained.best_epoch - 1];
    let mut metrics = serde_json::Map::new();
    metrics.insert("selection_loss".into(), trained.best_loss.into());
    metrics.insert("train_bce".into(), chosen.train_bce.into());
    if let Some(v) = chosen.val {
        metrics.insert("validation".into(), serde_json::to_value(v)?);
    }
    if let Some(t) = chosen.val_timing {
        metrics.insert("validation_stop_timing".into(), serde_json::to_value(t)?);
    }
    metrics.insert(
        "samples".into(),
        serde_json::json!({"keep_tilting": n_neg, "rotate_back": n_pos, "rotate_back_weight": pos_weight}),
    );
    let ids = |idx: &[usize]| {
        idx.iter()
            .map(|&i| demos[i].series.id.clone())
            .collect::<Vec<_>>()
    };
    let training = TrainingInfo {
        dataset: job.dataset_label.clone(),
        dataset_sha256: demos_hash(&train_demos, &substances),
        train_trials: ids(&train_idx),
        validation_trials: ids(&val_idx),
        trial_sha256: Default::default(),
        seed: cfg.seed,
        epochs: cfg.epochs,
        best_epoch: trained.best_epoch,
        hyperparameters: serde_json::to_value(&cfg)?,
        fine_tuned_from: None,
        containers: Vec::new(),
        fill_g: None,
    };
    let mut card = BcCard::new(spec, substances, norm, training);
    card.metrics = metrics;
    Ok(BcTrainOutcome {
        model: BcModel {
            mlp: trained.mlp,
            card,
        },
        epochs: trained.history,
    })
}
