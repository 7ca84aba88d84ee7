//! The BC policy's [`Objective`]: a batch of shuffled labeled samples, weighted binary cross
//! entropy on the logits ([`super::loss`]), and the validation BCE, accuracies and stop timing
//! of the held-out demonstrations replayed tick by tick.

use super::samples::{samples_of, Demo, Sample, INPUTS};
use super::{loss, BcEpochLog, BcTerms, BcTrainConfig, StopTiming};
use crate::bc::sigmoid;
use crate::nn::{MlpWorkspace, ResidualMlp};
use crate::pwp::{Normalization, WINDOW_SAMPLES};
use crate::train::epochs::{EpochSummary, Objective};
use crate::train::parallel::BatchInputs;
use crate::train::pwp::series::normalize_window;

/// A batch being assembled.
#[derive(Default)]
pub(super) struct Batch {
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

/// What a BC run trains on: the demonstrations, which are held out, and how a sample becomes
/// an input row and a weight.
pub(super) struct BcObjective<'a> {
    /// Every demonstration, training and validation.
    pub demos: &'a [Demo],
    /// Indices of the validation demonstrations.
    pub val_idx: &'a [usize],
    /// Hyperparameters.
    pub cfg: &'a BcTrainConfig,
    /// Standardizes the window.
    pub norm: &'a Normalization,
    /// The target input is `target_g / target_scale`.
    pub target_scale: f32,
    /// Weight of a "rotate back" sample in the loss.
    pub pos_weight: f32,
    /// The batch being assembled.
    pub batch: Batch,
}

impl BcObjective<'_> {
    /// A sample's weight in the loss.
    fn weight_of(&self, s: &Sample) -> f32 {
        if s.label > 0.5 {
            self.pos_weight
        } else {
            1.0
        }
    }

    /// Loss, accuracies and stop timing of `mlp` on every forward tick of the held-out
    /// demonstrations.
    fn evaluate(&self, mlp: &ResidualMlp) -> (BcTerms, StopTiming) {
        const CHUNK: usize = 1024;
        let mut ws = MlpWorkspace::new(mlp.spec(), CHUNK);
        // Every tick of the forward tilt, unthinned and without the wrist turning back: the
        // timing replays the forward pour tick by tick.
        let every = BcTrainConfig {
            far_stride: 1,
            back_ticks: 0,
            ..self.cfg.clone()
        };
        let (mut loss_sum, mut weight_sum) = (0.0, 0.0);
        let (mut fwd_ok, mut fwd_n, mut back_ok, mut back_n) = (0usize, 0usize, 0usize, 0usize);
        let mut timing = StopTiming::default();
        let (mut abs_sum, mut sum, mut fired) = (0.0, 0.0, 0usize);
        let mut batch = Batch::default();
        let mut samples = Vec::new();
        let mut logits = Vec::new();
        for &t in self.val_idx {
            let d = &self.demos[t];
            samples.clear();
            samples_of(t, d, &every, &mut samples);
            logits.clear();
            for chunk in samples.chunks(CHUNK) {
                batch.clear();
                for s in chunk {
                    batch.push(d, s, self.norm, self.target_scale, self.weight_of(s));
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
        let bce = if weight_sum > 0.0 {
            loss_sum / weight_sum
        } else {
            0.0
        };
        (
            BcTerms {
                bce,
                forward_accuracy: share(fwd_ok, fwd_n),
                back_accuracy: share(back_ok, back_n),
            },
            timing,
        )
    }
}

impl Objective for BcObjective<'_> {
    type Item = Sample;
    /// The step's weighted mean BCE.
    type Terms = f64;
    type Validation = (BcTerms, StopTiming);
    type Record = BcEpochLog;

    fn assemble(&mut self, items: &[Sample]) {
        self.batch.clear();
        for s in items {
            let w = self.weight_of(s);
            self.batch
                .push(&self.demos[s.trial], s, self.norm, self.target_scale, w);
        }
    }

    fn batch(&self) -> BatchInputs<'_> {
        BatchInputs {
            x: &self.batch.x,
            rows: &self.batch.rows,
        }
    }

    fn loss(&self, outputs: &[f32], doutputs: &mut [f32]) -> f64 {
        let b = &self.batch;
        loss::weighted_bce(outputs, &b.labels, &b.weights, Some(doutputs))
    }

    fn add_to_mean(mean: &mut f64, step: &f64, k: usize) {
        *mean += (step - *mean) / (k + 1) as f64;
    }

    fn step_message(mean: &f64) -> String {
        format!("BCE {mean:.4}")
    }

    fn validate(&self, mlp: &ResidualMlp) -> Option<(BcTerms, StopTiming)> {
        (!self.val_idx.is_empty()).then(|| self.evaluate(mlp))
    }

    fn selection_loss(train: &f64, val: Option<&(BcTerms, StopTiming)>) -> f64 {
        val.map_or(*train, |(v, _)| v.bce)
    }

    fn epoch_message(train: &f64, val: Option<&(BcTerms, StopTiming)>) -> String {
        format!(
            "train BCE {train:.4}{}",
            val.map(|(v, t)| format!(
                " | val BCE {:.4}, forward acc {:.3}, back acc {:.3} | stop {:+.2} s (|{:.2}| s), never {}/{}",
                v.bce, v.forward_accuracy, v.back_accuracy, t.mean_s, t.mean_abs_s, t.never, t.trials
            ))
            .unwrap_or_default()
        )
    }

    fn record(e: EpochSummary<f64, (BcTerms, StopTiming)>) -> BcEpochLog {
        BcEpochLog {
            epoch: e.epoch,
            train_bce: e.train,
            val: e.val.map(|(v, _)| v),
            val_timing: e.val.map(|(_, t)| t),
            lr: e.lr,
            train_seconds: e.train_seconds,
            best: e.best,
        }
    }
}
