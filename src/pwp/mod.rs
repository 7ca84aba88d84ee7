//! The Poured Weight Predictor (PWP): a residual MLP that reads one 0.1 s window of the 10
//! capacitance signals plus a substance embedding and predicts the grams leaving the container
//! in that window, with the two delays (start, end) until that flow lands on the scale.
//!
//! The network outputs its offsets in samples (the unit the paper's losses are written in,
//! with `O_min` = 15 samples); [`PwpPredictor`] converts them to seconds.

pub mod card;
pub mod context;
pub mod input;
pub mod model;
pub mod predictor;

pub use card::{
    card_path, CardError, CardKind, InputReference, ModelCard, Normalization, PwpCard, PwpKind,
    TrainingInfo, CARD_FORMAT,
};
pub use context::{HistorySpec, InputContext, PastSamples, ScalarNorm, WindowContext};
pub use input::InputEncoder;
pub use model::{ModelError, PwpModel};
pub use predictor::{PwpOutput, PwpPredictor};

use crate::dataset::ELECTRODES;
use crate::nn::{EmbeddingSpec, MlpSpec};

/// Samples per PWP window (0.1 s at 100 Hz): the controller's window
/// ([`robocap_controller::WINDOW_SAMPLES`], the one definition).
pub use robocap_controller::WINDOW_SAMPLES;

/// The resting level of a pour: each electrode's mean over one window of raw counts taken
/// while the cup stands still before the tilt (`window` sample-major, `WINDOW_SAMPLES x
/// ELECTRODES`). A recording's first window (the real and simulated pours begin to tilt
/// 0.15 s in) and the controller's last window before it commands the tilt are both this.
pub fn rest_level(window: &[f32]) -> [f32; ELECTRODES] {
    debug_assert_eq!(window.len(), WINDOW_SAMPLES * ELECTRODES);
    let mut sum = [0.0f32; ELECTRODES];
    for sample in window.chunks_exact(ELECTRODES) {
        for (s, v) in sum.iter_mut().zip(sample) {
            *s += v;
        }
    }
    sum.map(|s| s / WINDOW_SAMPLES as f32)
}

/// The paper's PWP architecture for `substances` embedding rows.
pub fn paper_architecture(substances: usize, electrodes: usize) -> MlpSpec {
    MlpSpec {
        inputs: WINDOW_SAMPLES * electrodes,
        embedding: Some(EmbeddingSpec {
            rows: substances,
            dim: 50,
        }),
        hidden: 256,
        blocks: 7,
        outputs: 3,
        output_relu: true,
        dropout: 0.05,
    }
}
