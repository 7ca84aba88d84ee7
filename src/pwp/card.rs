//! The JSON model card written beside every PWP weight file.

use crate::nn::bounds::{bounded, MAX_ROWS, MAX_WIDTH};
use crate::nn::MlpSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format tag of the card.
pub const CARD_FORMAT: &str = "robocap-model-card/1";

/// Per-electrode normalization: `(count - mean[e]) / std[e]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Mean count per electrode, e0..e9.
    pub mean: Vec<f32>,
    /// Standard deviation per electrode, e0..e9 (never zero).
    pub std: Vec<f32>,
}

impl Normalization {
    /// Checks `electrodes` finite means and positive stds; the message names `field`.
    pub fn validate(&self, field: &str, electrodes: usize) -> Result<(), String> {
        if self.mean.len() != electrodes || self.std.len() != electrodes {
            return Err(format!(
                "{field} has {} means and {} stds, expected {electrodes} each",
                self.mean.len(),
                self.std.len(),
            ));
        }
        if let Some(i) = self.mean.iter().position(|v| !v.is_finite()) {
            return Err(format!("{field}.mean[{i}] is not finite"));
        }
        if let Some(i) = self.std.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(format!("{field}.std[{i}] must be finite and positive"));
        }
        Ok(())
    }
}

/// What the counts of a window are taken relative to, and what else the network reads
/// ([`super::input`] encodes it).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum InputReference {
    /// Raw counts (the paper's PWP): a model for one rig, fill and day.
    #[default]
    Absolute,
    /// Counts less the pour's resting level ([`super::rest_level`]: each electrode's mean over
    /// the window before the tilt begins), plus that level itself as ten more inputs,
    /// standardized with `levels` (the training pours' resting levels). The electrodes' offsets
    /// cancel from the counts, and the level tells the network how full the cup was.
    Rest { levels: Normalization },
}

impl InputReference {
    /// Inputs the network reads besides the window's counts.
    pub fn extra_inputs(&self, electrodes: usize) -> usize {
        match self {
            InputReference::Absolute => 0,
            InputReference::Rest { .. } => electrodes,
        }
    }
}

/// Where and how a model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// Dataset folder as given to the trainer.
    pub dataset: String,
    /// SHA-256 of the training trials' contents (ids, labels, counts, weights).
    pub dataset_sha256: String,
    /// Ids of the trials the weights were fitted on (the evaluator never judges a model on these).
    pub train_trials: Vec<String>,
    /// Ids of the trials used to pick the best epoch.
    pub validation_trials: Vec<String>,
    /// Seed of the run.
    pub seed: u64,
    /// Epochs run.
    pub epochs: usize,
    /// Epoch whose weights were kept (1-based).
    pub best_epoch: usize,
    /// Every hyperparameter of the run.
    pub hyperparameters: serde_json::Value,
    /// Model this one was fine-tuned from, if any.
    pub fine_tuned_from: Option<String>,
}

/// The model card of a Poured Weight Predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PwpCard {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Always `"pwp"`.
    pub model: String,
    /// The network.
    pub architecture: MlpSpec,
    /// Samples per window (10 = 0.1 s at 100 Hz).
    pub window_samples: usize,
    /// Electrodes per sample.
    pub electrodes: usize,
    /// Capacitance sample rate the model was trained at.
    pub sample_rate_hz: f64,
    /// Substance names in embedding-row order.
    pub substances: Vec<String>,
    /// What counts are taken relative to (absent in cards written before it existed:
    /// [`InputReference::Absolute`]).
    #[serde(default)]
    pub input_reference: InputReference,
    /// Input normalization, of counts taken relative to `input_reference`.
    pub normalization: Normalization,
    /// Meaning of the three outputs.
    pub outputs: Vec<String>,
    /// Provenance.
    pub training: TrainingInfo,
    /// Metrics reached (validation loss, cross-validated errors, ...).
    pub metrics: serde_json::Map<String, serde_json::Value>,
    /// Version of the trainer that wrote it.
    pub trainer_version: String,
}

/// Path of the card that belongs to a weight file: same stem, `.json`.
pub fn card_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

impl TrainingInfo {
    /// Provenance of a model that was not trained (tests, benchmarks, synthetic examples).
    pub fn untrained(dataset: impl Into<String>, seed: u64) -> Self {
        TrainingInfo {
            dataset: dataset.into(),
            dataset_sha256: "0".repeat(64),
            train_trials: Vec::new(),
            validation_trials: Vec::new(),
            seed,
            epochs: 0,
            best_epoch: 0,
            hyperparameters: serde_json::Value::Null,
            fine_tuned_from: None,
        }
    }
}

impl PwpCard {
    /// A card for a PWP at 100 Hz with windows of [`WINDOW_SAMPLES`](super::WINDOW_SAMPLES) of
    /// the ten electrodes, absolute counts (set `input_reference` for others) and no metrics
    /// yet.
    pub fn new(
        architecture: MlpSpec,
        substances: Vec<String>,
        normalization: Normalization,
        training: TrainingInfo,
    ) -> Self {
        let window_samples = super::WINDOW_SAMPLES;
        PwpCard {
            format: CARD_FORMAT.into(),
            model: "pwp".into(),
            architecture,
            window_samples,
            electrodes: crate::dataset::ELECTRODES,
            sample_rate_hz: 100.0,
            substances,
            input_reference: InputReference::Absolute,
            normalization,
            outputs: Self::output_names(),
            training,
            metrics: serde_json::Map::new(),
            trainer_version: env!("CARGO_PKG_VERSION").into(),
        }
    }

    /// Output names, in order.
    pub fn output_names() -> Vec<String> {
        vec![
            "dw_g: grams leaving the container during the window".into(),
            "o_start: delay of the window's start to the scale, in samples".into(),
            "o_end: delay of the window's end to the scale, in samples".into(),
        ]
    }

    /// Embedding row of a substance, if the model knows it.
    pub fn substance_row(&self, name: &str) -> Option<usize> {
        self.substances.iter().position(|s| s == name)
    }

    /// Checks the card's internal consistency; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != CARD_FORMAT {
            return Err(format!(
                "format is `{}`, expected `{CARD_FORMAT}`",
                self.format
            ));
        }
        if self.model != "pwp" {
            return Err(format!("model is `{}`, expected `pwp`", self.model));
        }
        let a = &self.architecture;
        // Sizes first, before any product of them is formed (crate::nn::bounds).
        a.check_bounds("architecture")?;
        bounded("window_samples", self.window_samples, MAX_WIDTH)?;
        bounded("substances", self.substances.len(), MAX_ROWS)?;
        if self.electrodes != crate::dataset::ELECTRODES {
            return Err(format!(
                "electrodes is {}, but the jaws have {}",
                self.electrodes,
                crate::dataset::ELECTRODES
            ));
        }
        let extra = self.input_reference.extra_inputs(self.electrodes);
        if a.inputs != self.window_samples * self.electrodes + extra {
            return Err(format!(
                "architecture.inputs is {}, but window_samples x electrodes + {extra} (input_reference) is {}",
                a.inputs,
                self.window_samples * self.electrodes + extra
            ));
        }
        if let InputReference::Rest { levels } = &self.input_reference {
            levels.validate("input_reference.levels", self.electrodes)?;
        }
        if a.outputs != 3 {
            return Err(format!("architecture.outputs is {}, expected 3", a.outputs));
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
        if !(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0) {
            return Err("sample_rate_hz must be positive".into());
        }
        Ok(())
    }
}
