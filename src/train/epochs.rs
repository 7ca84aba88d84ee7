//! The one training loop of the residual MLPs (the PWP and the BC policy): per epoch, shuffle
//! the training items, then per batch assemble, forward, loss, backward ([`super::parallel`]),
//! Adam with warm-up and decay; after the epoch, check the weights are finite, validate, keep
//! the best weights, log a JSON line. What differs between models, the batch and its loss,
//! the validation and the log record, is an [`Objective`].

use super::parallel::{train_step, BatchInputs, Worker};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::ResidualMlp;
use crate::output::PendingFile;
use crate::rng::Rng;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What one model's training adds to [`run_epochs`].
pub trait Objective {
    /// What the epoch shuffles and cuts into batches (a window, a labeled sample).
    type Item;
    /// The training loss of one step; the epoch reports their running mean.
    type Terms: Copy + Default;
    /// What a validation pass measures.
    type Validation: Copy;
    /// One epoch's line in the training log.
    type Record: Serialize;

    /// Assembles the batch of `items` (and any rows the objective adds of its own).
    fn assemble(&mut self, items: &[Self::Item]);

    /// The batch last assembled.
    fn batch(&self) -> BatchInputs<'_>;

    /// The batch's loss for the network's `outputs`, its gradient written into `doutputs`.
    fn loss(&self, outputs: &[f32], doutputs: &mut [f32]) -> Self::Terms;

    /// Folds step `k`'s (0-based) terms into the epoch's running mean.
    fn add_to_mean(mean: &mut Self::Terms, step: &Self::Terms, k: usize);

    /// The progress bar's message for the epoch's running mean.
    fn step_message(mean: &Self::Terms) -> String;

    /// Measures `mlp` on the held-out data, `None` when there is none.
    fn validate(&self, mlp: &ResidualMlp) -> Option<Self::Validation>;

    /// The loss the best epoch is chosen by (lower is better): the validation's when there
    /// is one, else the training loss.
    fn selection_loss(train: &Self::Terms, val: Option<&Self::Validation>) -> f64;

    /// The epoch's losses for the per-epoch line on stderr.
    fn epoch_message(train: &Self::Terms, val: Option<&Self::Validation>) -> String;

    /// The epoch's record for the log.
    fn record(epoch: EpochSummary<Self::Terms, Self::Validation>) -> Self::Record;
}

/// What [`run_epochs`] knows of an epoch when it is done.
#[derive(Debug, Clone, Copy)]
pub struct EpochSummary<T, V> {
    /// 1-based epoch.
    pub epoch: usize,
    /// Running mean of the steps' training terms.
    pub train: T,
    /// Validation, when there is a validation set.
    pub val: Option<V>,
    /// Learning rate of the epoch's last step.
    pub lr: f32,
    /// Wall-clock seconds of the epoch's training steps (validation excluded).
    pub train_seconds: f64,
    /// Whether these weights are the best so far.
    pub best: bool,
}

/// Adam's learning rate over a run: linear warm-up over `warmup_steps`, then linear decay to
/// 2 % of `peak` at the last step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Peak learning rate.
    pub peak: f32,
    /// Steps of linear warm-up.
    pub warmup_steps: usize,
}

impl Schedule {
    /// Learning rate at optimizer step `step` of `total`.
    pub fn lr_at(&self, step: usize, total: usize) -> f32 {
        if step < self.warmup_steps {
            return self.peak * (step + 1) as f32 / self.warmup_steps as f32;
        }
        let rest = total.saturating_sub(self.warmup_steps).max(1);
        let done = step - self.warmup_steps;
        self.peak * (1.0 - done as f32 / rest as f32).max(0.02)
    }
}

/// How long and how hard to train, and where to report.
#[derive(Debug, Clone)]
pub struct EpochPlan {
    /// Passes over the items (at least one).
    pub epochs: usize,
    /// Items per step (at least one).
    pub batch_size: usize,
    /// Learning rate over the steps.
    pub schedule: Schedule,
    /// Adam's L2 weight decay.
    pub weight_decay: f32,
    /// Data-parallel workers per step (at least one).
    pub threads: usize,
    /// JSON-lines log, one record per epoch; written under a temporary name and renamed over
    /// the old log only when the run succeeds, so a failed run never truncates the previous
    /// run's log.
    pub log_path: Option<PathBuf>,
    /// Show a progress bar and per-epoch lines.
    pub progress: bool,
}

/// The best epoch's weights and every epoch's record.
pub struct Trained<R> {
    /// The network with the best epoch's parameters.
    pub mlp: ResidualMlp,
    /// Epoch whose weights were kept (1-based).
    pub best_epoch: usize,
    /// Its [`Objective::selection_loss`].
    pub best_loss: f64,
    /// Every epoch's record, in order.
    pub history: Vec<R>,
}

/// Why training stopped before its last epoch.
#[derive(Debug, thiserror::Error)]
pub enum EpochError {
    /// A parameter became NaN or infinite.
    #[error("training diverged in epoch {epoch}: a parameter is not finite (lower lr?)")]
    Diverged {
        /// The epoch (1-based) after which it was found.
        epoch: usize,
    },
    /// The training log could not be created or written.
    #[error("writing {}: {source}", path.display())]
    Log {
        /// The log's destination.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Trains `mlp` on `items` for `plan.epochs` epochs of `objective`: items shuffled by `order`
/// every epoch, dropout drawn by `plan.threads` workers forked from `root` (streams 100, 101,
/// ...), and returns the best epoch's weights.
///
/// # Panics
/// When `plan.epochs`, `plan.batch_size` or `plan.threads` is zero (the trainers' configs
/// refuse them first).
pub fn run_epochs<O: Objective>(
    objective: &mut O,
    mut mlp: ResidualMlp,
    items: &mut [O::Item],
    plan: &EpochPlan,
    order: &mut Rng,
    root: &mut Rng,
) -> Result<Trained<O::Record>, EpochError> {
    assert!(
        plan.epochs > 0 && plan.batch_size > 0 && plan.threads > 0,
        "epochs, batch_size and threads must be positive"
    );
    let spec = *mlp.spec();
    let steps_per_epoch = items.len().div_ceil(plan.batch_size);
    let total_steps = steps_per_epoch * plan.epochs;
    let adam_cfg = AdamConfig {
        lr: plan.schedule.peak,
        weight_decay: plan.weight_decay,
        ..AdamConfig::default()
    };
    let mut adam = Adam::new(spec.param_count());
    let mut workers = Worker::team(plan.threads, spec.param_count(), root);
    let (mut out, mut dout) = (Vec::new(), Vec::new());
    let mut log = plan
        .log_path
        .as_deref()
        .map(|p| PendingFile::create(p).map_err(|source| log_error(p, source)))
        .transpose()?;
    let mut history = Vec::with_capacity(plan.epochs);
    let mut best: Option<(f64, usize, Vec<f32>)> = None;
    let mut step = 0usize;
    for epoch in 1..=plan.epochs {
        order.shuffle(items);
        let bar = progress_bar(plan.progress, steps_per_epoch as u64, epoch, plan.epochs);
        let started = Instant::now();
        let mut train = O::Terms::default();
        for (k, chunk) in items.chunks(plan.batch_size).enumerate() {
            objective.assemble(chunk);
            let terms = train_step(
                &mlp,
                &mut workers,
                objective.batch(),
                &mut out,
                &mut dout,
                |o, d| objective.loss(o, d),
            );
            let lr = plan.schedule.lr_at(step, total_steps);
            let parts: Vec<&[f32]> = workers.iter().map(|w| w.grads.as_slice()).collect();
            adam.step_parts(&adam_cfg, lr, mlp.params_mut(), &parts, plan.threads);
            step += 1;
            O::add_to_mean(&mut train, &terms, k);
            if k % 20 == 0 {
                bar.set_message(O::step_message(&train));
            }
            bar.inc(1);
        }
        let train_seconds = started.elapsed().as_secs_f64();
        bar.finish_and_clear();
        if !mlp.params().iter().all(|v| v.is_finite()) {
            return Err(EpochError::Diverged { epoch });
        }
        let val = objective.validate(&mlp);
        let score = O::selection_loss(&train, val.as_ref());
        let is_best = best.as_ref().is_none_or(|(b, _, _)| score < *b);
        if is_best {
            best = Some((score, epoch, mlp.params().to_vec()));
        }
        if plan.progress {
            eprintln!(
                "epoch {epoch:>3}/{}: {} {train_seconds:.1}s{}",
                plan.epochs,
                O::epoch_message(&train, val.as_ref()),
                if is_best { " *" } else { "" }
            );
        }
        let rec = O::record(EpochSummary {
            epoch,
            train,
            val,
            lr: plan.schedule.lr_at(step.saturating_sub(1), total_steps),
            train_seconds,
            best: is_best,
        });
        if let Some(f) = log.as_mut() {
            write_record(f, &rec).map_err(|source| log_error(f.dest(), source))?;
        }
        history.push(rec);
    }
    let (best_loss, best_epoch, best_params) = best.expect("at least one epoch");
    if let Some(f) = log {
        let dest = f.dest().to_owned();
        f.commit().map_err(|source| log_error(&dest, source))?;
    }
    Ok(Trained {
        mlp: ResidualMlp::from_params(spec, best_params),
        best_epoch,
        best_loss,
        history,
    })
}

fn log_error(path: &Path, source: std::io::Error) -> EpochError {
    EpochError::Log {
        path: path.to_owned(),
        source,
    }
}

/// One JSON line, flushed so that a long run's log can be followed while it trains.
fn write_record(f: &mut PendingFile, rec: &impl Serialize) -> std::io::Result<()> {
    serde_json::to_writer(&mut *f, rec)?;
    writeln!(f)?;
    f.flush()
}

/// The epoch's progress bar (hidden unless `show`).
fn progress_bar(show: bool, len: u64, epoch: usize, epochs: usize) -> indicatif::ProgressBar {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_then_decays_to_a_floor() {
        let s = Schedule {
            peak: 1e-3,
            warmup_steps: 100,
        };
        assert!(s.lr_at(0, 1000) < s.lr_at(50, 1000));
        assert_eq!(s.lr_at(99, 1000), s.peak);
        assert!(s.lr_at(900, 1000) < s.lr_at(200, 1000));
        assert_eq!(s.lr_at(5000, 1000), 0.02 * s.peak);
    }
}
