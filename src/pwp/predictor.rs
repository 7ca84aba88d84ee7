//! Allocation-free PWP inference on one 0.1 s window: the control tick's model call.

use super::context::{PastSamples, WindowContext};
use super::input::InputEncoder;
use super::model::PwpModel;
use crate::nn::MlpWorkspace;

pub use robocap_controller::PwpOutput;

/// Runs a [`PwpModel`] on raw capacitance windows with every buffer allocated up front.
#[derive(Debug, Clone)]
pub struct PwpPredictor {
    model: PwpModel,
    workspace: MlpWorkspace,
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
        PwpPredictor {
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
        /// f32s per 64-byte cache line.
        const LINE: usize = 16;
        let mut sum = 0.0f32;
        for chunk in self.model.mlp.params().chunks(LINE) {
            sum += chunk[0];
        }
        std::hint::black_box(sum)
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
        let y = self
            .model
            .mlp
            .forward(&mut self.workspace, &self.encoded, &self.rows, batch);
        for (o, y) in out.iter_mut().zip(y.chunks_exact(3)) {
            *o = PwpOutput {
                dw_g: y[0],
                o_start_s: y[1] * per_s,
                o_end_s: y[2] * per_s,
            };
        }
    }
}
