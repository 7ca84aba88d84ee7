//! Allocation-free PWP inference on one 0.1 s window: the control tick's model call.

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
    #[inline]
    pub fn predict(&mut self, window: &[f32], substance: usize) -> PwpOutput {
        let mut out = [PwpOutput {
            dw_g: 0.0,
            o_start_s: 0.0,
            o_end_s: 0.0,
        }];
        self.predict_batch(window, &[substance], &mut out);
        out[0]
    }

    /// Predicts `out.len()` windows at once (offline evaluation); `windows` holds them back to
    /// back. Allocates nothing while `out.len()` is within the capacity.
    pub fn predict_batch(&mut self, windows: &[f32], substances: &[usize], out: &mut [PwpOutput]) {
        let n = self.window_len();
        let batch = out.len();
        assert_eq!(windows.len(), batch * n, "window length");
        assert!(batch <= self.rows.len(), "batch above capacity");
        let width = self.encoder.width();
        for (dst, src) in self.encoded[..batch * width]
            .chunks_exact_mut(width)
            .zip(windows.chunks_exact(n))
        {
            self.encoder.encode(src, dst);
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
