//! The PWP's [`Objective`]: a batch of shuffled windows plus a few random trial prefixes cut
//! into consecutive windows, the paper's loss ([`super::loss`]), and the validation loss on
//! every window and a fixed set of prefixes of the held-out trials.

use super::config::Augment;
use super::loss::{batch_loss, LossConfig, LossSums, LossTerms, PrefixRef, WindowRef};
use super::{EpochLog, PourSeries, PwpTrainConfig};
use crate::dataset::ELECTRODES;
use crate::nn::{MlpWorkspace, ResidualMlp};
use crate::pwp::context::{recorded_context, MAX_HISTORY_BLOCKS};
use crate::pwp::{InputEncoder, WindowContext, WINDOW_SAMPLES};
use crate::rng::Rng;
use crate::train::epochs::{EpochSummary, Objective};
use crate::train::parallel::BatchInputs;

/// A batch being assembled: normalized inputs, embedding rows, and what each row is.
struct Batch {
    x: Vec<f32>,
    rows: Vec<usize>,
    main: Vec<WindowRef>,
    prefixes: Vec<PrefixRef>,
    /// The window being encoded, its context and (augmented) raw counts.
    ctx: WindowContext,
    raw: Vec<f32>,
}

impl Default for Batch {
    fn default() -> Self {
        Batch {
            x: Vec::new(),
            rows: Vec::new(),
            main: Vec::new(),
            prefixes: Vec::new(),
            ctx: WindowContext::at_rest(&[0.0; ELECTRODES]),
            raw: Vec::new(),
        }
    }
}

/// One draw of [`Augment`]'s changes, applied to a window, its history and resting level.
struct Perturbation {
    gain: [f32; ELECTRODES],
    offset: [f32; ELECTRODES],
    noise_counts: f32,
    wrist_deg: f32,
}

impl Perturbation {
    fn draw(a: &Augment, rng: &mut Rng) -> Self {
        let mut normal = |std: f32| std * rng.normal() as f32;
        let gain = std::array::from_fn(|_| 1.0 + normal(a.gain_std));
        let offset = std::array::from_fn(|_| normal(a.offset_counts));
        let wrist_deg = normal(a.wrist_jitter_deg);
        Perturbation {
            gain,
            offset,
            noise_counts: a.noise_counts,
            wrist_deg,
        }
    }

    /// `rest + gain (count - rest) + offset (+ noise)` for each electrode of each sample.
    fn apply(&self, samples: &mut [f32], rest: &[f32; ELECTRODES], rng: &mut Rng, noisy: bool) {
        for sample in samples.chunks_exact_mut(ELECTRODES) {
            for e in 0..ELECTRODES {
                let mut v = rest[e] + self.gain[e] * (sample[e] - rest[e]) + self.offset[e];
                if noisy && self.noise_counts > 0.0 {
                    v += self.noise_counts * rng.normal() as f32;
                }
                sample[e] = v;
            }
        }
    }
}

impl Batch {
    fn clear(&mut self) {
        self.x.clear();
        self.rows.clear();
        self.main.clear();
        self.prefixes.clear();
    }

    /// Encodes the window of `s` at `start` with its context, changed by `augment` (a drawn
    /// perturbation and the noise's stream).
    fn push_window(
        &mut self,
        s: &PourSeries,
        start: usize,
        enc: &InputEncoder,
        augment: Option<(&Perturbation, &mut Rng)>,
    ) {
        let n = self.x.len();
        self.x.resize(n + enc.width(), 0.0);
        let rest = *enc.rest();
        let wrist_deg = s.wrist_deg[start + WINDOW_SAMPLES - 1];
        recorded_context(
            enc.context(),
            &s.counts,
            start,
            wrist_deg,
            &rest,
            &mut self.ctx,
        );
        match augment {
            Some((p, rng)) => {
                self.raw.clear();
                self.raw.extend_from_slice(s.window(start));
                p.apply(&mut self.raw, &rest, rng, true);
                let blocks = enc.context().history.map_or(0, |h| h.blocks);
                let history = &mut self.ctx.history[..blocks.min(MAX_HISTORY_BLOCKS)];
                // Block means average the noise away: gains and offsets only.
                p.apply(history.as_flattened_mut(), &rest, rng, false);
                self.ctx.wrist_deg += p.wrist_deg;
                let mut moved = rest;
                for (m, o) in moved.iter_mut().zip(&p.offset) {
                    *m += o;
                }
                enc.encode_at(&self.raw, &moved, &self.ctx, &mut self.x[n..]);
            }
            _ => enc.encode(s.window(start), &self.ctx, &mut self.x[n..]),
        }
        self.rows.push(s.substance);
    }

    /// A prefix of `s`'s windows, all changed by one draw of `augment` (one pour: one
    /// board's gains and offsets, one fill's angle), each with its own noise.
    fn push_prefix(
        &mut self,
        trial: usize,
        s: &PourSeries,
        first_start: usize,
        windows: usize,
        enc: &InputEncoder,
        augment: Option<(&Augment, &mut Rng)>,
    ) {
        self.prefixes.push(PrefixRef {
            trial,
            first_start,
            windows,
            first_row: self.rows.len(),
        });
        let mut augment = augment
            .filter(|(a, _)| a.changes_windows())
            .map(|(a, rng)| (Perturbation::draw(a, rng), rng));
        for k in 0..windows {
            let aug = augment.as_mut().map(|(p, rng)| (&*p, &mut **rng));
            self.push_window(s, first_start + k * WINDOW_SAMPLES, enc, aug);
        }
    }

    /// A window of `s` with its own draw of `augment`.
    fn push_drawn_window(
        &mut self,
        s: &PourSeries,
        start: usize,
        enc: &InputEncoder,
        augment: Option<(&Augment, &mut Rng)>,
    ) {
        match augment.filter(|(a, _)| a.changes_windows()) {
            Some((a, rng)) => {
                let p = Perturbation::draw(a, rng);
                self.push_window(s, start, enc, Some((&p, rng)));
            }
            None => self.push_window(s, start, enc, None),
        }
    }

    fn len(&self) -> usize {
        self.rows.len()
    }
}

/// What a PWP run trains on: every trial's series and encoder, which are trained on and which
/// held out, and the random prefixes' stream.
pub(super) struct PwpObjective<'a> {
    /// Every trial, training and validation.
    pub series: &'a [PourSeries],
    /// Each trial's input encoder (its own resting level).
    pub encoders: &'a [InputEncoder],
    /// Indices of the training trials.
    pub train_idx: &'a [usize],
    /// Indices of the validation trials.
    pub val_idx: &'a [usize],
    /// Hyperparameters.
    pub cfg: &'a PwpTrainConfig,
    /// Shortest distance of a prefix end from either end of its recording, samples.
    pub margin: usize,
    /// Draws the random prefixes.
    pub prefix_rng: Rng,
    /// Draws the augmentation.
    pub augment_rng: Rng,
    batch: Batch,
}

impl<'a> PwpObjective<'a> {
    /// The objective over `series`; `margin` in samples; `(prefix_rng, augment_rng)` draw
    /// the prefixes and the augmentation.
    pub fn new(
        series: &'a [PourSeries],
        encoders: &'a [InputEncoder],
        train_idx: &'a [usize],
        val_idx: &'a [usize],
        cfg: &'a PwpTrainConfig,
        margin: usize,
        (prefix_rng, augment_rng): (Rng, Rng),
    ) -> Self {
        PwpObjective {
            series,
            encoders,
            train_idx,
            val_idx,
            cfg,
            margin,
            prefix_rng,
            augment_rng,
            batch: Batch::default(),
        }
    }
}

impl Objective for PwpObjective<'_> {
    type Item = WindowRef;
    type Terms = LossTerms;
    type Validation = LossTerms;
    type Record = EpochLog;

    fn assemble(&mut self, items: &[WindowRef]) {
        let (series, encoders) = (self.series, self.encoders);
        self.batch.clear();
        for w in items {
            self.batch.main.push(*w);
            let aug = Some((&self.cfg.augment, &mut self.augment_rng));
            self.batch
                .push_drawn_window(&series[w.trial], w.start, &encoders[w.trial], aug);
        }
        for _ in 0..self.cfg.aux_prefixes {
            let t = self.train_idx[self.prefix_rng.below(self.train_idx.len())];
            let (first_start, n) = draw_prefix(&series[t], self.margin, &mut self.prefix_rng);
            let aug = Some((&self.cfg.augment, &mut self.augment_rng));
            self.batch
                .push_prefix(t, &series[t], first_start, n, &encoders[t], aug);
        }
    }

    fn batch(&self) -> BatchInputs<'_> {
        BatchInputs {
            x: &self.batch.x,
            rows: &self.batch.rows,
        }
    }

    fn loss(&self, outputs: &[f32], doutputs: &mut [f32]) -> LossTerms {
        let b = &self.batch;
        let sums = batch_loss(
            outputs,
            &b.main,
            &b.prefixes,
            self.series,
            &self.cfg.loss,
            Some(doutputs),
        );
        sums.terms(&self.cfg.loss)
    }

    /// Running mean of per-step loss terms.
    fn add_to_mean(acc: &mut LossTerms, t: &LossTerms, k: usize) {
        let w = 1.0 / (k + 1) as f64;
        acc.weight += (t.weight - acc.weight) * w;
        acc.aux += (t.aux - acc.aux) * w;
        acc.p1 += (t.p1 - acc.p1) * w;
        acc.p2 += (t.p2 - acc.p2) * w;
        acc.track += (t.track - acc.track) * w;
        acc.total += (t.total - acc.total) * w;
    }

    fn step_message(t: &LossTerms) -> String {
        format!(
            "L {:.3} | weight {:.3} aux {:.1} p1 {:.3} p2 {:.3}",
            t.total, t.weight, t.aux, t.p1, t.p2
        )
    }

    fn validate(&self, mlp: &ResidualMlp) -> Option<LossTerms> {
        (!self.val_idx.is_empty()).then(|| {
            evaluate(
                mlp,
                self.series,
                self.val_idx,
                self.encoders,
                &self.cfg.loss,
                self.margin,
            )
        })
    }

    fn selection_loss(train: &LossTerms, val: Option<&LossTerms>) -> f64 {
        val.map_or(train.total, |v| v.total)
    }

    fn epoch_message(t: &LossTerms, val: Option<&LossTerms>) -> String {
        format!(
            "train {:.4} (weight {:.4}, aux {:.2}, p1 {:.4}, p2 {:.4}){}",
            t.total,
            t.weight,
            t.aux,
            t.p1,
            t.p2,
            val.map(|v| format!(
                " | val {:.4} (weight {:.4}, aux {:.2})",
                v.total, v.weight, v.aux
            ))
            .unwrap_or_default(),
        )
    }

    fn record(e: EpochSummary<LossTerms, LossTerms>) -> EpochLog {
        EpochLog {
            epoch: e.epoch,
            train: e.train,
            val: e.val,
            lr: e.lr,
            train_seconds: e.train_seconds,
            best: e.best,
        }
    }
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
            batch.push_window(s, start, &encoders[t], None);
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
            batch.push_prefix(t, s, 0, windows, &encoders[t], None);
            flush(&mut batch, &mut sums);
        }
    }
    sums.terms(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pwp::{InputContext, InputReference, Normalization, ScalarNorm};

    fn pour(samples: usize) -> PourSeries {
        PourSeries {
            id: "p".into(),
            substance: 0,
            counts: (0..samples * ELECTRODES)
                .map(|i| 600.0 + (i % 7) as f32)
                .collect(),
            weight: vec![0.0; samples],
            wrist_deg: (0..samples).map(|i| 0.09 * i as f32).collect(),
        }
    }

    fn encoder() -> InputEncoder {
        let norm = Normalization {
            mean: vec![0.0; ELECTRODES],
            std: vec![1.0; ELECTRODES],
        };
        let context = InputContext {
            wrist_deg: Some(ScalarNorm {
                mean: 0.0,
                std: 1.0,
            }),
            history: None,
        };
        let mut enc = InputEncoder::from_parts(
            &norm,
            &InputReference::Rest { levels: None },
            &context,
            WINDOW_SAMPLES * ELECTRODES,
        );
        enc.set_rest_level(&[600.0; ELECTRODES]);
        enc
    }

    #[test]
    fn a_prefix_is_one_pour_one_draw_and_main_windows_draw_each() {
        let s = pour(400);
        let enc = encoder();
        let augment = Augment {
            gain_std: 0.1,
            wrist_jitter_deg: 5.0,
            ..Augment::default()
        };
        let mut rng = Rng::seed_from_u64(1);
        let mut batch = Batch::default();
        batch.push_prefix(0, &s, 0, 20, &enc, Some((&augment, &mut rng)));
        let width = enc.width();
        // The wrist input less the true angle at each window's last sample: the drawn offset.
        let offset = |b: &Batch, row: usize, start: usize| {
            b.x[row * width + width - 1] - s.wrist_deg[start + WINDOW_SAMPLES - 1]
        };
        let first = offset(&batch, 0, 0);
        assert!(first.abs() > 1e-3, "an offset was drawn");
        for k in 1..20 {
            assert!((offset(&batch, k, k * WINDOW_SAMPLES) - first).abs() < 1e-4);
        }
        let mut main = Batch::default();
        for k in 0..5 {
            main.push_drawn_window(&s, 100, &enc, Some((&augment, &mut rng)));
            assert_eq!(main.len(), k + 1);
        }
        let drawn: Vec<f32> = (0..5).map(|r| offset(&main, r, 100)).collect();
        assert!(
            drawn.windows(2).all(|w| (w[0] - w[1]).abs() > 1e-4),
            "{drawn:?}"
        );
        // Without augmentation the window is read as recorded.
        let mut plain = Batch::default();
        plain.push_drawn_window(&s, 100, &enc, None);
        assert!(offset(&plain, 0, 100).abs() < 1e-4);
    }
}
