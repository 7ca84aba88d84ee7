//! Allocation-free BC inference on one 0.1 s window: the control tick's stop decision.

use super::model::BcModel;
use crate::nn::MlpWorkspace;
use crate::pwp::card::CardError;
use robocap_controller::{ELECTRODES, WINDOW_LEN, WINDOW_SAMPLES};

/// `1 / (1 + e^-z)` without overflow for either sign; NaN stays NaN (so a broken weight is a
/// model fault, not a silent "keep pouring").
#[inline]
pub fn sigmoid(z: f32) -> f32 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// Runs a [`BcModel`] on raw capacitance windows with every buffer allocated up front.
#[derive(Debug, Clone)]
pub struct BcPolicy {
    model: BcModel,
    workspace: MlpWorkspace,
    input: [f32; WINDOW_LEN + 1],
    inv_std: [f32; ELECTRODES],
    mean: [f32; ELECTRODES],
    inv_target_scale: f32,
}

/// Why a [`BcModel`] cannot run as the controller's policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// The card itself is invalid.
    #[error(transparent)]
    Card(#[from] CardError),
    /// The model reads windows of another shape than the controller makes.
    #[error(
        "the BC model reads windows of {samples} samples x {electrodes} electrodes; the \
         controller makes {WINDOW_SAMPLES} x {ELECTRODES}"
    )]
    WindowShape {
        /// Samples per window the model reads.
        samples: usize,
        /// Electrodes per sample the model reads.
        electrodes: usize,
    },
    /// The network loaded is not the one its card describes.
    #[error("the BC network's architecture differs from its card's")]
    Architecture,
}

impl BcPolicy {
    /// Wraps a loaded model. Fails when the model reads windows of another shape than the
    /// controller makes (10 samples x 10 electrodes, plus the target).
    pub fn new(model: BcModel) -> Result<Self, PolicyError> {
        let card = &model.card;
        card.validate()?;
        if card.electrodes != ELECTRODES || card.window_samples != WINDOW_SAMPLES {
            return Err(PolicyError::WindowShape {
                samples: card.window_samples,
                electrodes: card.electrodes,
            });
        }
        if model.mlp.spec() != &card.architecture {
            return Err(PolicyError::Architecture);
        }
        let mut inv_std = [0.0; ELECTRODES];
        let mut mean = [0.0; ELECTRODES];
        for e in 0..ELECTRODES {
            inv_std[e] = 1.0 / card.kind.normalization.std[e];
            mean[e] = card.kind.normalization.mean[e];
        }
        Ok(BcPolicy {
            workspace: MlpWorkspace::new(&card.architecture, 1),
            input: [0.0; WINDOW_LEN + 1],
            inv_std,
            mean,
            inv_target_scale: (1.0 / card.kind.target_scale_g) as f32,
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &BcModel {
        &self.model
    }

    /// Probability above which the policy rotates back (the card's, 0.5).
    pub fn threshold(&self) -> f32 {
        self.model.card.kind.threshold
    }

    /// Embedding row of a substance, if the model knows it.
    pub fn substance_row(&self, name: &str) -> Option<usize> {
        self.model.card.substance_row(name)
    }

    /// Number of substances (embedding rows).
    pub fn substances(&self) -> usize {
        self.model.card.substances.len()
    }

    /// Reads every cache line of the weights once (see [`crate::pwp::PwpPredictor::warm`]).
    pub fn warm(&self) -> f32 {
        const LINE: usize = 16;
        let mut sum = 0.0f32;
        for chunk in self.model.mlp.params().chunks(LINE) {
            sum += chunk[0];
        }
        std::hint::black_box(sum)
    }

    /// The network's logit for one window of raw counts (sample-major, oldest sample first),
    /// the substance's embedding row and the target. Allocates nothing.
    ///
    /// # Panics
    /// When `substance_row` is not a row of the model.
    #[inline]
    pub fn logit(
        &mut self,
        window: &[f32; WINDOW_LEN],
        substance_row: usize,
        target_g: f32,
    ) -> f32 {
        for (dst, src) in self.input[..WINDOW_LEN]
            .chunks_exact_mut(ELECTRODES)
            .zip(window.chunks_exact(ELECTRODES))
        {
            for e in 0..ELECTRODES {
                dst[e] = (src[e] - self.mean[e]) * self.inv_std[e];
            }
        }
        self.input[WINDOW_LEN] = target_g * self.inv_target_scale;
        let rows = [substance_row];
        self.model
            .mlp
            .forward(&mut self.workspace, &self.input, &rows, 1)[0]
    }

    /// Probability that now is the moment to rotate back (sigmoid of [`logit`](Self::logit)).
    /// Allocates nothing; NaN when the network produced NaN.
    #[inline]
    pub fn rotate_back_probability(
        &mut self,
        window: &[f32; WINDOW_LEN],
        substance_row: usize,
        target_g: f32,
    ) -> f32 {
        sigmoid(self.logit(window, substance_row, target_g))
    }
}

#[cfg(test)]
mod tests {
    use super::sigmoid;

    #[test]
    fn sigmoid_is_stable_at_both_ends() {
        assert_eq!(sigmoid(0.0), 0.5);
        assert!(sigmoid(-200.0) >= 0.0 && sigmoid(-200.0) < 1e-30);
        assert_eq!(sigmoid(200.0), 1.0);
        assert!((sigmoid(2.0) + sigmoid(-2.0) - 1.0).abs() < 1e-7);
        assert!(sigmoid(f32::NAN).is_nan());
    }
}
