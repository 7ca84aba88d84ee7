//! Allocation-free PWP inference on one 0.1 s window: the control tick's model call.

use super::context::{PastSamples, WindowContext};
use super::input::InputEncoder;
use super::model::PwpModel;
use crate::nn::{HalfMlp, HalfWorkspace, MlpWorkspace};

pub use robocap_controller::PwpOutput;

/// Runs a [`PwpModel`] on raw capacitance windows with every buffer allocated up front.
#[derive(Debug, Clone)]
pub struct PwpPredictor {
    model: PwpModel,
    workspace: MlpWorkspace,
    /// The 16-bit matrices and their workspace, when the card's `weights_dtype` is f16 or
    /// bf16: every forward then runs on them, one window at a time, and never on faer.
    half: Option<(HalfMlp, HalfWorkspace)>,
    encoder: InputEncoder,
    /// Network inputs of the batch, `capacity x encoder.width()`.
    encoded: Vec<f32>,
    rows: Vec<usize>,
}

impl PwpPredictor {
    /// Allocates for batches of up to `capacity` windows (1 for the control loop).
    pub fn new(model: PwpModel, capacity: usize) -> Self {
        let spec = *model.mlp.spec();
        let encoder = InputEncoder::new(&model.card);
        let half = model
            .card
            .kind
            .weights_dtype
            .half()
            .map(|h| (HalfMlp::from_mlp(&model.mlp, h), HalfWorkspace::new(&spec)));
        PwpPredictor {
            half,
            workspace: MlpWorkspace::new(&spec, capacity),
            encoded: vec![0.0; capacity * encoder.width()],
            rows: vec![0; capacity],
            encoder,
            model,
        }
    }

    /// Whether the model reads counts relative to the pour's resting level, which must then be
    /// given ([`set_rest_level`](Self::set_rest_level)) before the first window of a pour.
    pub fn needs_rest_level(&self) -> bool {
        self.encoder.needs_rest_level()
    }

    /// Sets the resting level of the pour about to be predicted ([`super::rest_level`]); a
    /// model of absolute counts ignores it. Allocates nothing.
    pub fn set_rest_level(&mut self, rest: &[f32]) {
        self.encoder.set_rest_level(rest);
    }

    /// Reads every cache line of the weights once, so that a forward soon after finds them in
    /// the core's cache instead of memory (the control loop calls it just before its
    /// deadline: a cold forward takes 3-4 times a hot one). Returns a value that depends on
    /// every line read, so the reads cannot be optimized away.
    pub fn warm(&self) -> f32 {
        /// f32s, and 16-bit values, per 64-byte cache line.
        const LINE: usize = 16;
        const HALF_LINE: usize = 32;
        let mut sum = 0.0f32;
        match &self.half {
            None => {
                for chunk in self.model.mlp.params().chunks(LINE) {
                    sum += chunk[0];
                }
            }
            Some((mlp, _)) => {
                for w in mlp.matrices() {
                    for chunk in w.bits().chunks(HALF_LINE) {
                        sum += f32::from(chunk[0]);
                    }
                }
            }
        }
        std::hint::black_box(sum)
    }

    /// What runs the forward: `f32 (faer)`, or the 16-bit type and kernel, e.g.
    /// `f16 (avx2+fma+f16c)`.
    pub fn weights_path(&self) -> String {
        match &self.half {
            None => "f32 (faer)".into(),
            Some((mlp, _)) => format!(
                "{} ({})",
                self.model.card.kind.weights_dtype.name(),
                mlp.kernel_name()
            ),
        }
    }

    /// Bytes of weights one forward reads (matrices, biases, one embedding row).
    pub fn weight_bytes(&self) -> usize {
        match &self.half {
            Some((mlp, _)) => mlp.weight_bytes(),
            None => {
                let s = self.model.mlp.spec();
                let emb = s.embedding.map_or(0, |e| e.rows * e.dim);
                (self.model.mlp.params().len() - emb + s.embedding.map_or(0, |e| e.dim)) * 4
            }
        }
    }

    /// The network on one already encoded input (`x`: [`InputEncoder::width`] values, as
    /// [`predict_batch`](Self::predict_batch) writes them) for embedding row `substance`:
    /// the network outputs as they are (dw_g, offsets in samples), no unit conversion.
    /// What the peer benchmark times against other runtimes. Allocates nothing.
    pub fn forward_encoded(&mut self, x: &[f32], substance: usize) -> [f32; 3] {
        let y = match &mut self.half {
            Some((mlp, ws)) => mlp.forward(ws, x, substance),
            None => self
                .model
                .mlp
                .forward(&mut self.workspace, x, &[substance], 1),
        };
        [y[0], y[1], y[2]]
    }

    /// Encodes one window with its context into `dst` ([`InputEncoder::width`] values), as
    /// the network reads it.
    pub fn encode(&self, window: &[f32], ctx: &WindowContext, dst: &mut [f32]) {
        self.encoder.encode(window, ctx, dst);
    }

    /// Network inputs per window ([`InputEncoder::width`]).
    pub fn input_width(&self) -> usize {
        self.encoder.width()
    }

    /// The model.
    pub fn model(&self) -> &PwpModel {
        &self.model
    }

    /// Largest batch [`predict_batch`](Self::predict_batch) takes.
    pub fn capacity(&self) -> usize {
        self.rows.len()
    }

    /// Raw values per window: samples x electrodes, sample-major.
    pub fn window_len(&self) -> usize {
        self.encoder.window_len()
    }

    /// Predicts one window of raw counts (`window_samples x electrodes`, sample-major: all
    /// electrodes of the oldest sample first) for the substance in embedding row `substance`.
    /// Allocates nothing.
    ///
    /// # Panics
    /// When `window` has the wrong length or `substance` is not a row of the model.
    ///
    /// A model that reads a context ([`super::InputContext`]) sees the cup upright and at
    /// rest before the window; use [`predict_with`](Self::predict_with) to give the real one.
    #[inline]
    pub fn predict(&mut self, window: &[f32], substance: usize) -> PwpOutput {
        let ctx = WindowContext::at_rest(self.encoder.rest());
        self.predict_with(window, &ctx, substance)
    }

    /// [`predict`](Self::predict) with the window's context (wrist angle, history).
    #[inline]
    pub fn predict_with(
        &mut self,
        window: &[f32],
        ctx: &WindowContext,
        substance: usize,
    ) -> PwpOutput {
        let mut out = [PwpOutput {
            dw_g: 0.0,
            o_start_s: 0.0,
            o_end_s: 0.0,
        }];
        self.predict_batch(window, std::slice::from_ref(ctx), &[substance], &mut out);
        out[0]
    }

    /// Samples of history the model reads before a window (0 without a history).
    pub fn history_samples(&self) -> usize {
        self.encoder.context().history.map_or(0, |h| h.samples())
    }

    /// Fills `ctx.history` from the samples seen live, `past.back(0)` being the window's newest
    /// sample; what `past` no longer holds (or never held) reads as the resting level.
    #[inline]
    pub fn fill_history(&self, ctx: &mut WindowContext, past: &PastSamples, window_samples: usize) {
        if let Some(h) = self.encoder.context().history {
            h.fill(&mut ctx.history, self.encoder.rest(), |k| {
                past.back(window_samples + k)
            });
        }
    }

    /// Whether the model reads the wrist angle.
    pub fn reads_wrist(&self) -> bool {
        self.encoder.context().wrist_deg.is_some()
    }

    /// Predicts `out.len()` windows at once (offline evaluation); `windows` holds them back to
    /// back, `contexts` one per window (or one for all). Allocates nothing while `out.len()` is
    /// within the capacity.
    pub fn predict_batch(
        &mut self,
        windows: &[f32],
        contexts: &[WindowContext],
        substances: &[usize],
        out: &mut [PwpOutput],
    ) {
        let n = self.window_len();
        let batch = out.len();
        assert_eq!(windows.len(), batch * n, "window length");
        assert!(batch <= self.rows.len(), "batch above capacity");
        assert!(
            contexts.len() == batch || contexts.len() == 1,
            "one context per window, or one for all"
        );
        let width = self.encoder.width();
        for (i, (dst, src)) in self.encoded[..batch * width]
            .chunks_exact_mut(width)
            .zip(windows.chunks_exact(n))
            .enumerate()
        {
            self.encoder
                .encode(src, &contexts[i.min(contexts.len() - 1)], dst);
        }
        self.rows[..batch].copy_from_slice(substances);
        let per_s = 1.0 / self.model.card.sample_rate_hz as f32;
        let convert = |y: &[f32]| PwpOutput {
            dw_g: y[0],
            o_start_s: y[1] * per_s,
            o_end_s: y[2] * per_s,
        };
        match &mut self.half {
            // The 16-bit kernel is a matrix-vector product: one window at a time.
            Some((mlp, ws)) => {
                for ((o, x), row) in out
                    .iter_mut()
                    .zip(self.encoded.chunks_exact(width))
                    .zip(&self.rows)
                {
                    *o = convert(mlp.forward(ws, x, *row));
                }
            }
            None => {
                let y =
                    self.model
                        .mlp
                        .forward(&mut self.workspace, &self.encoded, &self.rows, batch);
                for (o, y) in out.iter_mut().zip(y.chunks_exact(3)) {
                    *o = convert(y);
                }
            }
        }
    }
}
