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

pub use config::BcTrainConfig;

use crate::bc::demos::{label_at, late_of, stop_tick_of};
use crate::bc::{paper_architecture, sigmoid, BcCard, BcModel};
use crate::dataset::{Dataset, TrialKind, ELECTRODES};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::{MlpWorkspace, ResidualMlp, TrainCache};
use crate::pwp::{Normalization, TrainingInfo, WINDOW_SAMPLES};
use crate::rng::Rng;
use crate::train::pwp::series::{fit_normalization, normalize_window, PourSeries};
use crate::train::pwp::split::holdout_split;
use crate::train::pwp::{progress_bar, run_parallel, series_hash, Worker};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Inputs per sample: the window plus the target.
const INPUTS: usize = WINDOW_SAMPLES * ELECTRODES + 1;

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

/// One demonstration as the trainer sees it.
#[derive(Debug, Clone)]
struct Demo {
    series: PourSeries,
    /// Its late twin, if the dataset has one.
    late: Option<PourSeries>,
    target_g: f32,
    stop_tick: usize,
}

/// One sample: the window of `trial` (its late twin when `late`) ending at sample `end`.
#[derive(Debug, Clone, Copy)]
struct Sample {
    trial: usize,
    end: usize,
    late: bool,
    label: f32,
}

/// The samples of demonstration `t`, as the module documentation says.
fn samples_of(t: usize, d: &Demo, cfg: &BcTrainConfig, out: &mut Vec<Sample>) {
    let k = d.stop_tick;
    let stride = cfg.far_stride.max(1);
    let near_from = k.saturating_sub(cfg.near_ticks);
    for end in WINDOW_SAMPLES - 1..k {
        if end < near_from && (near_from - end) % stride != 0 {
            continue;
        }
        out.push(Sample {
            trial: t,
            end,
            late: false,
            label: label_at(end, k),
        });
    }
    if let Some(late) = &d.late {
        for end in k..(k + cfg.after_ticks).min(late.len()) {
            out.push(Sample {
                trial: t,
                end,
                late: true,
                label: label_at(end, k),
            });
        }
    }
    for end in k..(k + cfg.back_ticks).min(d.series.len()) {
        out.push(Sample {
            trial: t,
            end,
            late: false,
            label: label_at(end, k),
        });
    }
}

/// A batch being assembled.
#[derive(Default)]
struct Batch {
    x: Vec<f32>,
    rows: Vec<usize>,
    labels: Vec<f32>,
    weights: Vec<f32>,
}

impl Batch {
    fn clear(&mut self) {
        self.x.clear();
        self.rows.clear();
        self.labels.clear();
        self.weights.clear();
    }

    fn push(&mut self, d: &Demo, s: &Sample, norm: &Normalization, target_scale: f32, w: f32) {
        let n = self.x.len();
        self.x.resize(n + INPUTS, 0.0);
        let start = s.end + 1 - WINDOW_SAMPLES;
        let series = match (&d.late, s.late) {
            (Some(late), true) => late,
            _ => &d.series,
        };
        normalize_window(&mut self.x[n..n + INPUTS - 1], series.window(start), norm);
        self.x[n + INPUTS - 1] = d.target_g / target_scale;
        self.rows.push(d.series.substance);
        self.labels.push(s.label);
        self.weights.push(w);
    }

    fn len(&self) -> usize {
        self.rows.len()
    }
}

/// Forward (with dropout), loss, backward over the workers; returns the batch's loss.
fn train_step(
    mlp: &ResidualMlp,
    workers: &mut [Worker],
    batch: &Batch,
    out: &mut Vec<f32>,
    dout: &mut Vec<f32>,
) -> f64 {
    let rows = batch.len();
    let chunk = rows.div_ceil(workers.len());
    let ranges: Vec<(usize, usize)> = (0..workers.len())
        .map(|i| ((i * chunk).min(rows), ((i + 1) * chunk).min(rows)))
        .collect();
    run_parallel(workers, &ranges, |w, (lo, hi)| {
        if hi > lo {
            mlp.forward_train(
                &mut w.cache,
                &batch.x[lo * INPUTS..hi * INPUTS],
                &batch.rows[lo..hi],
                hi - lo,
                true,
                &mut w.rng,
            );
        }
    });
    out.clear();
    for (w, (lo, hi)) in workers.iter().zip(&ranges) {
        if hi > lo {
            out.extend_from_slice(w.cache.outputs(mlp.spec()));
        }
    }
    dout.resize(rows, 0.0);
    let loss = loss::weighted_bce(out, &batch.labels, &batch.weights, Some(dout));
    let dout = &*dout;
    run_parallel(workers, &ranges, |w, (lo, hi)| {
        w.grads.fill(0.0);
        if hi > lo {
            mlp.backward(
                &mut w.grads,
                &mut w.cache,
                &dout[lo..hi],
                &batch.rows[lo..hi],
            );
        }
    });
    loss
}

/// Loss, accuracies and stop timing of `mlp` on every kept sample of `demos[idx]`.
fn evaluate(
    mlp: &ResidualMlp,
    demos: &[Demo],
    idx: &[usize],
    cfg: &BcTrainConfig,
    norm: &Normalization,
    target_scale: f32,
    pos_weight: f32,
) -> (BcTerms, StopTiming) {
    const CHUNK: usize = 1024;
    let mut ws = MlpWorkspace::new(mlp.spec(), CHUNK);
    // Every tick of the forward tilt, unthinned and without the wrist turning back: the
    // timing replays the forward pour tick by tick.
    let every = BcTrainConfig {
        far_stride: 1,
        back_ticks: 0,
        ..cfg.clone()
    };
    let (mut loss_sum, mut weight_sum) = (0.0, 0.0);
    let (mut fwd_ok, mut fwd_n, mut back_ok, mut back_n) = (0usize, 0usize, 0usize, 0usize);
    let mut timing = StopTiming::default();
    let (mut abs_sum, mut sum, mut fired) = (0.0, 0.0, 0usize);
    let mut batch = Batch::default();
    let mut samples = Vec::new();
    let mut logits = Vec::new();
    for &t in idx {
        let d = &demos[t];
        samples.clear();
        samples_of(t, d, &every, &mut samples);
        logits.clear();
        for chunk in samples.chunks(CHUNK) {
            batch.clear();
            for s in chunk {
                let w = if s.label > 0.5 { pos_weight } else { 1.0 };
                batch.push(d, s, norm, target_scale, w);
            }
            let z = mlp.forward(&mut ws, &batch.x, &batch.rows, batch.len());
            for ((z, y), w) in z.iter().zip(&batch.labels).zip(&batch.weights) {
                loss_sum += f64::from(*w) * loss::bce_with_logits(*z, *y);
                weight_sum += f64::from(*w);
            }
            logits.extend_from_slice(z);
        }
        let mut first = None;
        for (s, z) in samples.iter().zip(&logits) {
            let back = sigmoid(*z) > 0.5;
            if s.label > 0.5 {
                back_n += 1;
                back_ok += usize::from(back);
            } else {
                fwd_n += 1;
                fwd_ok += usize::from(!back);
            }
            if back && first.is_none() {
                first = Some(s.end);
            }
        }
        timing.trials += 1;
        match first {
            Some(k) => {
                let dt = (k as f64 - d.stop_tick as f64) / 100.0;
                abs_sum += dt.abs();
                sum += dt;
                fired += 1;
            }
            None => timing.never += 1,
        }
    }
    let share = |ok: usize, n: usize| if n == 0 { 0.0 } else { ok as f64 / n as f64 };
    timing.mean_abs_s = if fired > 0 {
        abs_sum / fired as f64
    } else {
        0.0
    };
    timing.mean_s = if fired > 0 { sum / fired as f64 } else { 0.0 };
    (
        BcTerms {
            bce: if weight_sum > 0.0 {
                loss_sum / weight_sum
            } else {
                0.0
            },
            forward_accuracy: share(fwd_ok, fwd_n),
            back_accuracy: share(back_ok, back_n),
        },
        timing,
    )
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
    if cfg.batch_size == 0 || cfg.threads == 0 || cfg.epochs == 0 {
        bail!("epochs, batch_size and threads must be positive");
    }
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
    let mut mlp = ResidualMlp::init(spec, &mut init_rng);
    let card_probe = BcCard::new(
        spec,
        substances.clone(),
        norm.clone(),
        TrainingInfo::untrained("", 0),
    );
    let target_scale = card_probe.target_scale_g as f32;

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
    let steps_per_epoch = samples.len().div_ceil(cfg.batch_size);
    let total_steps = steps_per_epoch * cfg.epochs;
    let adam_cfg = AdamConfig {
        lr: cfg.lr,
        weight_decay: cfg.weight_decay,
        ..AdamConfig::default()
    };
    let mut adam = Adam::new(spec.param_count());
    let mut workers: Vec<Worker> = (0..cfg.threads)
        .map(|i| Worker {
            cache: TrainCache::default(),
            grads: vec![0.0; spec.param_count()],
            rng: rng.fork(100 + i as u64),
        })
        .collect();
    let (mut out, mut dout) = (Vec::new(), Vec::new());
    let mut batch = Batch::default();
    // Written under a temporary name and renamed over the old log only when the run
    // succeeds (crate::output): a failed run never truncates the previous log.
    let mut log = match &job.log_path {
        Some(p) => Some(
            crate::output::PendingFile::create(p)
                .with_context(|| format!("creating {}", p.display()))?,
        ),
        None => None,
    };
    if job.progress {
        eprintln!(
            "{} demonstrations ({} train, {} validation), {n_neg} keep-tilting and {n_pos} rotate-back samples, rotate-back weight {pos_weight:.1}",
            demos.len(),
            train_idx.len(),
            val_idx.len()
        );
    }
    let mut history = Vec::new();
    let mut best: Option<(f64, usize, Vec<f32>)> = None;
    let mut step = 0usize;
    for epoch in 1..=cfg.epochs {
        order_rng.shuffle(&mut samples);
        let bar = progress_bar(job.progress, steps_per_epoch as u64, epoch, cfg.epochs);
        let started = Instant::now();
        let mut train_bce = 0.0;
        for (k, chunk) in samples.chunks(cfg.batch_size).enumerate() {
            batch.clear();
            for s in chunk {
                let w = if s.label > 0.5 { pos_weight } else { 1.0 };
                batch.push(&demos[s.trial], s, &norm, target_scale, w);
            }
            let l = train_step(&mlp, &mut workers, &batch, &mut out, &mut dout);
            let lr = cfg.lr_at(step, total_steps);
            let parts: Vec<&[f32]> = workers.iter().map(|w| w.grads.as_slice()).collect();
            adam.step_parts(&adam_cfg, lr, mlp.params_mut(), &parts, cfg.threads);
            step += 1;
            train_bce += (l - train_bce) / (k + 1) as f64;
            if k % 20 == 0 {
                bar.set_message(format!("BCE {train_bce:.4}"));
            }
            bar.inc(1);
        }
        let train_seconds = started.elapsed().as_secs_f64();
        bar.finish_and_clear();
        if !mlp.params().iter().all(|v| v.is_finite()) {
            bail!("training diverged in epoch {epoch}: a parameter is not finite (lower lr?)");
        }
        let (val, val_timing) = if val_idx.is_empty() {
            (None, None)
        } else {
            let (v, t) = evaluate(
                &mlp,
                &demos,
                &val_idx,
                &cfg,
                &norm,
                target_scale,
                pos_weight,
            );
            (Some(v), Some(t))
        };
        let score = val.map_or(train_bce, |v| v.bce);
        let is_best = best.as_ref().is_none_or(|(b, _, _)| score < *b);
        if is_best {
            best = Some((score, epoch, mlp.params().to_vec()));
        }
        let rec = BcEpochLog {
            epoch,
            train_bce,
            val,
            val_timing,
            lr: cfg.lr_at(step.saturating_sub(1), total_steps),
            train_seconds,
            best: is_best,
        };
        if job.progress {
            eprintln!(
                "epoch {epoch:>3}/{}: train BCE {:.4}{}{} {:.1}s{}",
                cfg.epochs,
                rec.train_bce,
                val.map(|v| format!(
                    " | val BCE {:.4}, forward acc {:.3}, back acc {:.3}",
                    v.bce, v.forward_accuracy, v.back_accuracy
                ))
                .unwrap_or_default(),
                val_timing
                    .map(|t| format!(
                        " | stop {:+.2} s (|{:.2}| s), never {}/{}",
                        t.mean_s, t.mean_abs_s, t.never, t.trials
                    ))
                    .unwrap_or_default(),
                train_seconds,
                if is_best { " *" } else { "" }
            );
        }
        if let Some(f) = log.as_mut() {
            serde_json::to_writer(&mut *f, &rec)?;
            writeln!(f)?;
            f.flush()?;
        }
        history.push(rec);
    }
    let (best_score, best_epoch, best_params) = best.expect("at least one epoch");
    if let Some(f) = log {
        let dest = f.dest().to_owned();
        f.commit()
            .with_context(|| format!("writing {}", dest.display()))?;
    }
    let mlp = ResidualMlp::from_params(spec, best_params);
    let chosen = &history[best_epoch - 1];
    let mut metrics = serde_json::Map::new();
    metrics.insert("selection_loss".into(), best_score.into());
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
        seed: cfg.seed,
        epochs: cfg.epochs,
        best_epoch,
        hyperparameters: serde_json::to_value(&cfg)?,
        fine_tuned_from: None,
    };
    let mut card = BcCard::new(spec, substances, norm, training);
    card.metrics = metrics;
    Ok(BcTrainOutcome {
        model: BcModel { mlp, card },
        epochs: history,
    })
}
