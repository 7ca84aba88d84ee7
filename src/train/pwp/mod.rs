//! `robocap-train pwp`: fits a Poured Weight Predictor to recorded pours.
//!
//! One step: 128 random windows plus a few random trial prefixes cut into consecutive windows,
//! one forward pass over all of them (data-parallel over `threads` workers), the paper's loss
//! and its gradient with respect to the outputs ([`loss`]), one backward pass, one Adam update.
//! After every epoch the validation loss on held-out whole trials is measured and the best
//! epoch's weights are kept.

pub mod config;
pub mod loss;
pub mod series;
pub mod split;

pub use config::{PwpTrainConfig, ReferenceChoice};
pub use loss::{LossConfig, LossTerms};
pub use series::PourSeries;

use crate::dataset::{Dataset, TrialKind, ELECTRODES};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::{EmbeddingSpec, MlpWorkspace, ResidualMlp, TrainCache};
use crate::pwp::{
    paper_architecture, InputEncoder, InputReference, PwpCard, PwpModel, TrainingInfo,
    WINDOW_SAMPLES,
};
use crate::rng::Rng;
use anyhow::{bail, Context, Result};
use loss::{batch_loss, LossSums, PrefixRef, WindowRef};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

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

/// One data-parallel worker: its share of the batch's activations and its own gradients.
pub(crate) struct Worker {
    pub(crate) cache: TrainCache,
    pub(crate) grads: Vec<f32>,
    pub(crate) rng: Rng,
}

/// A batch being assembled: normalized inputs, embedding rows, and what each row is.
#[derive(Default)]
struct Batch {
    x: Vec<f32>,
    rows: Vec<usize>,
    main: Vec<WindowRef>,
    prefixes: Vec<PrefixRef>,
}

impl Batch {
    fn clear(&mut self) {
        self.x.clear();
        self.rows.clear();
        self.main.clear();
        self.prefixes.clear();
    }

    fn push_window(&mut self, s: &PourSeries, start: usize, enc: &InputEncoder) {
        let n = self.x.len();
        self.x.resize(n + enc.width(), 0.0);
        enc.encode(s.window(start), &mut self.x[n..]);
        self.rows.push(s.substance);
    }

    fn push_prefix(
        &mut self,
        trial: usize,
        s: &PourSeries,
        first_start: usize,
        windows: usize,
        enc: &InputEncoder,
    ) {
        self.prefixes.push(PrefixRef {
            trial,
            first_start,
            windows,
            first_row: self.rows.len(),
        });
        for k in 0..windows {
            self.push_window(s, first_start + k * WINDOW_SAMPLES, enc);
        }
    }

    fn len(&self) -> usize {
        self.rows.len()
    }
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

/// Draws a random prefix of `s`: start offset 0..=20 samples, end between the margins (shrunk
/// to a quarter of the recording for short ones). Returns (first start, windows); the windows
/// always lie inside the recording.
fn draw_prefix(s: &PourSeries, margin: usize, rng: &mut Rng) -> (usize, usize) {
    let len = s.len();
    let margin = margin.min(len / 4);
    let first_start = rng.range_inclusive(0, (2 * WINDOW_SAMPLES).min(len - WINDOW_SAMPLES));
    let lo = margin.max(first_start + WINDOW_SAMPLES).min(len);
    let hi = len.saturating_sub(margin).max(lo);
    let end = rng.range_inclusive(lo, hi);
    (first_start, ((end - first_start) / WINDOW_SAMPLES).max(1))
}

/// Runs forward (with dropout) and, after the loss, backward over the batch, split into
/// contiguous row ranges, one per worker; returns the loss sums of the batch.
fn train_step(
    mlp: &ResidualMlp,
    workers: &mut [Worker],
    batch: &Batch,
    series: &[PourSeries],
    cfg: &LossConfig,
    out: &mut Vec<f32>,
    dout: &mut Vec<f32>,
) -> LossSums {
    let rows = batch.len();
    let inputs = mlp.spec().inputs;
    let chunk = rows.div_ceil(workers.len());
    let ranges: Vec<(usize, usize)> = (0..workers.len())
        .map(|i| ((i * chunk).min(rows), ((i + 1) * chunk).min(rows)))
        .collect();
    let forward = |w: &mut Worker, (lo, hi): (usize, usize)| {
        if hi > lo {
            mlp.forward_train(
                &mut w.cache,
                &batch.x[lo * inputs..hi * inputs],
                &batch.rows[lo..hi],
                hi - lo,
                true,
                &mut w.rng,
            );
        }
    };
    run_parallel(workers, &ranges, forward);
    out.clear();
    for (w, (lo, hi)) in workers.iter().zip(&ranges) {
        if hi > lo {
            out.extend_from_slice(w.cache.outputs(mlp.spec()));
        }
    }
    dout.resize(rows * 3, 0.0);
    let sums = batch_loss(out, &batch.main, &batch.prefixes, series, cfg, Some(dout));
    let dout = &*dout;
    let backward = |w: &mut Worker, (lo, hi): (usize, usize)| {
        w.grads.fill(0.0);
        if hi > lo {
            mlp.backward(
                &mut w.grads,
                &mut w.cache,
                &dout[lo * 3..hi * 3],
                &batch.rows[lo..hi],
            );
        }
    };
    run_parallel(workers, &ranges, backward);
    sums
}

/// Runs `job` for each worker on its range, the first on this thread and the rest on scoped
/// threads; returns when all are done.
pub(crate) fn run_parallel<F>(workers: &mut [Worker], ranges: &[(usize, usize)], job: F)
where
    F: Fn(&mut Worker, (usize, usize)) + Sync,
{
    let (first, rest) = workers.split_first_mut().expect("at least one worker");
    if rest.is_empty() {
        job(first, ranges[0]);
        return;
    }
    std::thread::scope(|scope| {
        for (w, r) in rest.iter_mut().zip(&ranges[1..]) {
            let job = &job;
            scope.spawn(move || job(w, *r));
        }
        job(first, ranges[0]);
    });
}

/// Loss of `mlp` on every window and a fixed set of prefixes of `series[idx]`, without dropout.
fn evaluate(
    mlp: &ResidualMlp,
    series: &[PourSeries],
    idx: &[usize],
    encoders: &[InputEncoder],
    cfg: &LossConfig,
    margin: usize,
) -> LossTerms {
    const CHUNK: usize = 1024;
    let mut ws = MlpWorkspace::new(mlp.spec(), CHUNK);
    let mut sums = LossSums::default();
    let mut batch = Batch::default();
    let mut flush = |batch: &mut Batch, sums: &mut LossSums| {
        if batch.len() > 0 {
            let out = mlp.forward(&mut ws, &batch.x, &batch.rows, batch.len());
            sums.add(&batch_loss(
                out,
                &batch.main,
                &batch.prefixes,
                series,
                cfg,
                None,
            ));
        }
        batch.clear();
    };
    for &t in idx {
        let s = &series[t];
        for start in 0..s.window_count() {
            if batch.len() == CHUNK {
                flush(&mut batch, &mut sums);
            }
            batch.main.push(WindowRef { trial: t, start });
            batch.push_window(s, start, &encoders[t]);
        }
    }
    flush(&mut batch, &mut sums);
    // Prefixes ending at a quarter, half and three quarters of the usable range, and at the end.
    for &t in idx {
        let s = &series[t];
        let margin = margin.min(s.len() / 4);
        let usable = s.len() - 2 * margin;
        for q in 1..=4 {
            let end = if q == 4 {
                s.len()
            } else {
                margin + usable * q / 4
            };
            let windows = (end / WINDOW_SAMPLES).clamp(1, CHUNK);
            batch.push_prefix(t, s, 0, windows, &encoders[t]);
            flush(&mut batch, &mut sums);
        }
    }
    sums.terms(cfg)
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
    let series: Vec<PourSeries> = trials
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
    let mut prefix_rng = rng.fork(4);
    let subs_of: Vec<usize> = series.iter().map(|s| s.substance).collect();
    let (train_idx, val_idx) = split::holdout_split(&subs_of, cfg.val_fraction, &mut split_rng);
    if train_idx.is_empty() {
        bail!("no training trials left after holding out validation trials");
    }
    let train_series: Vec<PourSeries> = train_idx.iter().map(|&i| series[i].clone()).collect();
    // A fine-tune keeps its model's input; a fresh model reads what the config chose.
    let (norm, reference) = match &job.init {
        Some(m) => (m.card.normalization.clone(), m.card.input_reference.clone()),
        None => {
            let relative = cfg.input_reference == ReferenceChoice::Rest;
            let norm = series::fit_normalization(&train_series, cfg.std_floor_counts, relative);
            let reference = if relative {
                InputReference::Rest {
                    levels: series::fit_rest_levels(&train_series, cfg.std_floor_counts),
                }
            } else {
                InputReference::Absolute
            };
            (norm, reference)
        }
    };
    // Each pour read against its own resting level (a no-op for absolute counts).
    let encoders: Vec<InputEncoder> = series
        .iter()
        .map(|s| {
            let mut enc = InputEncoder::from_parts(&norm, &reference, WINDOW_SAMPLES * ELECTRODES);
            enc.set_rest_level(&s.rest_level());
            enc
        })
        .collect();
    let mut mlp = match &job.init {
        Some(m) => widen_embedding(&m.mlp, substances.len(), &mut init_rng),
        None => {
            let mut spec = paper_architecture(substances.len(), ELECTRODES);
            spec.inputs += reference.extra_inputs(ELECTRODES);
            spec.dropout = cfg.dropout;
            let mut mlp = ResidualMlp::init(spec, &mut init_rng);
            start_outputs_alive(&mut mlp, &cfg.loss);
            mlp
        }
    };
    let spec = *mlp.spec();
    let margin = (cfg.prefix_margin_s * 100.0).round() as usize;

    let mut windows: Vec<WindowRef> = train_idx
        .iter()
        .flat_map(|&t| {
            (0..series[t].window_count()).map(move |start| WindowRef { trial: t, start })
        })
        .collect();
    let steps_per_epoch = windows.len().div_ceil(cfg.batch_size);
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
    // The log is written under a temporary name and renamed over the old one only when the
    // run succeeds: a failed run never truncates the previous run's log.
    let mut log = match &job.log_path {
        Some(p) => Some(
            crate::output::PendingFile::create(p)
                .with_context(|| format!("creating {}", p.display()))?,
        ),
        None => None,
    };
    let mut history = Vec::new();
    let mut best: Option<(f64, usize, Vec<f32>)> = None;
    let mut step = 0usize;

    for epoch in 1..=cfg.epochs {
        order_rng.shuffle(&mut windows);
        let bar = progress_bar(job.progress, steps_per_epoch as u64, epoch, cfg.epochs);
        let started = Instant::now();
        let mut epoch_sums = LossSums::default();
        let mut epoch_terms = LossTerms::default();
        for (k, chunk) in windows.chunks(cfg.batch_size).enumerate() {
            batch.clear();
            for w in chunk {
                batch.main.push(*w);
                batch.push_window(&series[w.trial], w.start, &encoders[w.trial]);
            }
            for _ in 0..cfg.aux_prefixes {
                let t = train_idx[prefix_rng.below(train_idx.len())];
                let (first_start, n) = draw_prefix(&series[t], margin, &mut prefix_rng);
                batch.push_prefix(t, &series[t], first_start, n, &encoders[t]);
            }
            let sums = train_step(
                &mlp,
                &mut workers,
                &batch,
                &series,
                &cfg.loss,
                &mut out,
                &mut dout,
            );
            let lr = cfg.lr_at(step, total_steps);
            let parts: Vec<&[f32]> = workers.iter().map(|w| w.grads.as_slice()).collect();
            adam.step_parts(&adam_cfg, lr, mlp.params_mut(), &parts, cfg.threads);
            step += 1;
            // Per-step means, averaged over the epoch.
            let t = sums.terms(&cfg.loss);
            epoch_sums.add(&sums);
            accumulate(&mut epoch_terms, &t, k);
            if k % 20 == 0 {
                bar.set_message(format!(
                    "L {:.3} | weight {:.3} aux {:.1} p1 {:.3} p2 {:.3}",
                    epoch_terms.total,
                    epoch_terms.weight,
                    epoch_terms.aux,
                    epoch_terms.p1,
                    epoch_terms.p2
                ));
            }
            bar.inc(1);
        }
        let train_seconds = started.elapsed().as_secs_f64();
        bar.finish_and_clear();
        if !mlp.params().iter().all(|v| v.is_finite()) {
            bail!("training diverged in epoch {epoch}: a parameter is not finite (lower lr?)");
        }
        let val = (!val_idx.is_empty())
            .then(|| evaluate(&mlp, &series, &val_idx, &encoders, &cfg.loss, margin));
        let score = val.map_or(epoch_terms.total, |v| v.total);
        let is_best = best.as_ref().is_none_or(|(b, _, _)| score < *b);
        if is_best {
            best = Some((score, epoch, mlp.params().to_vec()));
        }
        let rec = EpochLog {
            epoch,
            train: epoch_terms,
            val,
            lr: cfg.lr_at(step.saturating_sub(1), total_steps),
            train_seconds,
            best: is_best,
        };
        if job.progress {
            eprintln!(
                "epoch {epoch:>3}/{}: train {:.4} (weight {:.4}, aux {:.2}, p1 {:.4}, p2 {:.4}){} {:.1}s{}",
                cfg.epochs,
                rec.train.total,
                rec.train.weight,
                rec.train.aux,
                rec.train.p1,
                rec.train.p2,
                val.map(|v| format!(" | val {:.4} (weight {:.4}, aux {:.2})", v.total, v.weight, v.aux)).unwrap_or_default(),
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
    let (best_score, best_epoch, best_params) = best.expect("validate: at least one epoch");
    if let Some(f) = log {
        let dest = f.dest().to_owned();
        f.commit()
            .with_context(|| format!("writing {}", dest.display()))?;
    }
    let mlp = ResidualMlp::from_params(spec, best_params);
    let mut metrics = serde_json::Map::new();
    metrics.insert("selection_loss".into(), best_score.into());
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
        seed: cfg.seed,
        epochs: cfg.epochs,
        best_epoch,
        hyperparameters: serde_json::to_value(&cfg)?,
        fine_tuned_from: job.init.as_ref().map(|m| m.card.training.dataset.clone()),
    };
    let mut card = PwpCard::new(spec, substances, norm, training);
    card.input_reference = reference;
    card.metrics = metrics;
    Ok(PwpTrainOutcome {
        model: PwpModel { mlp, card },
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

/// Running mean of per-step loss terms.
fn accumulate(acc: &mut LossTerms, t: &LossTerms, k: usize) {
    let w = 1.0 / (k + 1) as f64;
    acc.weight += (t.weight - acc.weight) * w;
    acc.aux += (t.aux - acc.aux) * w;
    acc.p1 += (t.p1 - acc.p1) * w;
    acc.p2 += (t.p2 - acc.p2) * w;
    acc.total += (t.total - acc.total) * w;
}

pub(crate) fn progress_bar(
    show: bool,
    len: u64,
    epoch: usize,
    epochs: usize,
) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "epoch {epoch}/{epochs} [{{bar:30}}] {{pos}}/{{len}} {{elapsed}} {{msg}}"
        ))
        .expect("valid template"),
    );
    bar
}
