//! The BC network on disk and in memory: safetensors weights plus the JSON card beside them,
//! loaded with the same checks as the PWP ([`crate::pwp::PwpModel`]).

use crate::nn::bounds::{bounded, product, MAX_ROWS, MAX_WIDTH};
use crate::nn::weights::load_mlp;
use crate::nn::{EmbeddingSpec, MlpSpec, ResidualMlp};
use crate::pwp::model::{read_card, write_model};
use crate::pwp::{ModelError, Normalization, TrainingInfo, CARD_FORMAT, WINDOW_SAMPLES};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `model` field of a BC card.
pub const BC_MODEL: &str = "bc";

/// The paper's BC network: the PWP's shape (window ++ 50-d substance embedding, 256 hidden,
/// 7 residual blocks) with one more input, the target level, and one output logit.
pub fn paper_architecture(substances: usize, electrodes: usize) -> MlpSpec {
    MlpSpec {
        inputs: WINDOW_SAMPLES * electrodes + 1,
        embedding: Some(EmbeddingSpec {
            rows: substances,
            dim: 50,
        }),
        hidden: 256,
        blocks: 7,
        outputs: 1,
        output_relu: false,
        dropout: 0.05,
    }
}

/// The model card of a behaviour-cloning stop policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BcCard {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Always [`BC_MODEL`].
    pub model: String,
    /// The network: `window_samples x electrodes` normalized counts, then the target input.
    pub architecture: MlpSpec,
    /// Samples per window (10 = 0.1 s at 100 Hz).
    pub window_samples: usize,
    /// Electrodes per sample.
    pub electrodes: usize,
    /// Capacitance sample rate the model was trained at.
    pub sample_rate_hz: f64,
    /// Substance names in embedding-row order.
    pub substances: Vec<String>,
    /// Per-electrode normalization of the window (fitted on the training demonstrations).
    pub normalization: Normalization,
    /// The last input is `target_g / target_scale_g`.
    pub target_scale_g: f64,
    /// Rotate back when the probability exceeds this.
    pub threshold: f32,
    /// Meaning of the output.
    pub outputs: Vec<String>,
    /// Provenance.
    pub training: TrainingInfo,
    /// Metrics reached.
    pub metrics: serde_json::Map<String, serde_json::Value>,
    /// Version of the trainer that wrote it.
    pub trainer_version: String,
}

impl BcCard {
    /// A card for a BC policy at 100 Hz, windows of [`WINDOW_SAMPLES`], threshold 0.5, the
    /// target scaled by 100 g, no metrics yet.
    pub fn new(
        architecture: MlpSpec,
        substances: Vec<String>,
        normalization: Normalization,
        training: TrainingInfo,
    ) -> Self {
        BcCard {
            format: CARD_FORMAT.into(),
            model: BC_MODEL.into(),
            architecture,
            window_samples: WINDOW_SAMPLES,
            electrodes: architecture.inputs.saturating_sub(1) / WINDOW_SAMPLES,
            sample_rate_hz: 100.0,
            substances,
            normalization,
            target_scale_g: 100.0,
            threshold: 0.5,
            outputs: vec![
                "logit of 'rotate back now' (sigmoid: its probability; 0 = keep tilting forward)"
                    .into(),
            ],
            training,
            metrics: serde_json::Map::new(),
            trainer_version: env!("CARGO_PKG_VERSION").into(),
        }
    }

    /// Embedding row of a substance, if the model knows it.
    pub fn substance_row(&self, name: &str) -> Option<usize> {
        self.substances.iter().position(|s| s == name)
    }

    /// Values per window (without the target input).
    pub fn window_len(&self) -> usize {
        self.window_samples * self.electrodes
    }

    /// Checks the card's internal consistency; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != CARD_FORMAT {
            return Err(format!(
                "format is `{}`, expected `{CARD_FORMAT}`",
                self.format
            ));
        }
        if self.model != BC_MODEL {
            return Err(format!("model is `{}`, expected `{BC_MODEL}`", self.model));
        }
        let a = &self.architecture;
        // Sizes first, before any product of them is formed (crate::nn::bounds).
        a.check_bounds("architecture")?;
        bounded("window_samples", self.window_samples, MAX_WIDTH)?;
        bounded("electrodes", self.electrodes, MAX_WIDTH)?;
        bounded("substances", self.substances.len(), MAX_ROWS)?;
        product(
            "window_samples x electrodes",
            self.window_samples,
            self.electrodes,
        )?;
        if a.inputs != self.window_len() + 1 {
            return Err(format!(
                "architecture.inputs is {}, but window_samples x electrodes + 1 (the target) is {}",
                a.inputs,
                self.window_len() + 1
            ));
        }
        if a.outputs != 1 {
            return Err(format!(
                "architecture.outputs is {}, expected 1 (the rotate-back logit)",
                a.outputs
            ));
        }
        if a.output_relu {
            return Err("architecture.output_relu must be false: the output is a logit".into());
        }
        match a.embedding {
            Some(e) if e.rows == self.substances.len() => {}
            Some(e) => {
                return Err(format!(
                    "architecture.embedding.rows is {}, but {} substances are listed",
                    e.rows,
                    self.substances.len()
                ))
            }
            None => return Err("architecture.embedding is missing".into()),
        }
        self.normalization
            .validate("normalization", self.electrodes)?;
        if !(self.target_scale_g.is_finite() && self.target_scale_g > 0.0) {
            return Err("target_scale_g must be positive".into());
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(format!(
                "threshold must lie in (0, 1), got {}",
                self.threshold
            ));
        }
        if !(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0) {
            return Err("sample_rate_hz must be positive".into());
        }
        Ok(())
    }
}

/// Weights and card of one BC stop policy.
#[derive(Debug, Clone)]
pub struct BcModel {
    /// The network with its parameters.
    pub mlp: ResidualMlp,
    /// Its card.
    pub card: BcCard,
}

impl BcModel {
    /// Loads `<path>` (safetensors) and the card beside it (`<stem>.json`), checking both: the
    /// card's own consistency, then every tensor's name, shape, dtype and finiteness against
    /// the card's architecture.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let card: BcCard = read_card(path, BC_MODEL, BcCard::validate)?;
        let mlp = load_mlp(path, card.architecture)?;
        Ok(BcModel { mlp, card })
    }

    /// Writes the weights to `path` and the card beside them (same bytes for the same model).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        write_model(path, &self.mlp, &self.card)
    }
}
