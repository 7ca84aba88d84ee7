//! The JSON model card written beside every PWP weight file.

use super::context::InputContext;
use crate::nn::bounds::{bounded, product, MAX_ROWS, MAX_WIDTH};
use crate::nn::{MlpSpec, WeightsDtype};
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
    /// Checks `electrodes` finite means and positive stds; the error names `field`.
    pub fn validate(&self, field: &str, electrodes: usize) -> Result<(), CardError> {
        if self.mean.len() != electrodes || self.std.len() != electrodes {
            return Err(CardError::field(
                field,
                format!(
                    "has {} means and {} stds, expected {electrodes} each",
                    self.mean.len(),
                    self.std.len(),
                ),
            ));
        }
        if let Some(i) = self.mean.iter().position(|v| !v.is_finite()) {
            return Err(CardError::field(
                format!("{field}.mean[{i}]"),
                "is not finite",
            ));
        }
        if let Some(i) = self.std.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(CardError::field(
                format!("{field}.std[{i}]"),
                "must be finite and positive",
            ));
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
    /// the window before the tilt begins), plus, with `levels`, that level itself as ten more
    /// inputs, standardized with `levels` (the training pours' resting levels). The
    /// electrodes' offsets cancel from the counts, and the level tells the network how full
    /// the cup was; without `levels` the network reads only how the content moved since rest
    /// (one fill, or a grasp that moves the levels: the real pours' vinegar-01).
    Rest {
        /// How the resting levels themselves (10 more inputs) are standardized; `None`: the
        /// levels are not inputs.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        levels: Option<Normalization>,
    },
}

impl InputReference {
    /// Inputs the network reads besides the window's counts.
    pub fn extra_inputs(&self, electrodes: usize) -> usize {
        match self {
            InputReference::Absolute => 0,
            InputReference::Rest { levels: Some(_) } => electrodes,
            InputReference::Rest { levels: None } => 0,
        }
    }
}

/// Where and how a model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// The dataset's name: its folder's own name (never a machine path; older cards hold the
    /// folder as given to the trainer).
    pub dataset: String,
    /// SHA-256 of the training trials' contents (ids, labels, counts, weights).
    pub dataset_sha256: String,
    /// Ids of the trials the weights were fitted on (the evaluator never judges a model on these).
    pub train_trials: Vec<String>,
    /// Ids of the trials used to pick the best epoch.
    pub validation_trials: Vec<String>,
    /// [`crate::dataset::Trial::fingerprint`] of every training and validation trial, by id
    /// (absent in cards written before it existed: then only the ids are compared).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub trial_sha256: std::collections::BTreeMap<String, String>,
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
    /// The containers of the training pours (absent in older cards).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub containers: Vec<String>,
    /// Least and greatest fill of the training pours that say theirs, grams (absent in older
    /// cards).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fill_g: Option<[f64; 2]>,
}

/// Why a model card contradicts itself; every message names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CardError {
    /// Not a card of this format.
    #[error("format is `{found}`, expected `{CARD_FORMAT}`")]
    Format {
        /// The card's `format`.
        found: String,
    },
    /// A card of another kind of model.
    #[error("model is `{found}`, expected `{expected}`")]
    Model {
        /// The card's `model`.
        found: String,
        /// The kind asked for.
        expected: &'static str,
    },
    /// A size outside the limits of [`crate::nn::bounds`] (its message names the field).
    #[error(transparent)]
    Bounds(#[from] crate::nn::bounds::BoundsError),
    /// A size that disagrees with the rest of the card.
    #[error("{field} is {found}, but {expected}")]
    Mismatch {
        /// The field, e.g. `architecture.inputs`.
        field: String,
        /// Its value.
        found: usize,
        /// What the rest of the card (or the rig) requires.
        expected: String,
    },
    /// A field that must be present is not.
    #[error("{field} is missing")]
    Missing {
        /// The field.
        field: String,
    },
    /// A value outside its range.
    #[error("{field} {problem}")]
    Value {
        /// The field.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
}

impl CardError {
    /// A [`CardError::Value`] of `field`.
    pub fn field(field: impl Into<String>, problem: impl Into<String>) -> Self {
        CardError::Value {
            field: field.into(),
            problem: problem.into(),
        }
    }
}

/// What one kind of model adds to the shared card ([`ModelCard`]): its own fields, flattened
/// into the card's JSON between `substances` and `outputs`, and what it requires of the
/// shared ones.
pub trait CardKind {
    /// The card's `model` field.
    const MODEL: &'static str;
    /// Electrodes the model must read, when the kind fixes them.
    const ELECTRODES: Option<usize>;
    /// Outputs of the network, and what they are (for the error message).
    const OUTPUTS: (usize, &'static str);
    /// What the inputs after the window's counts are (for the error message).
    const EXTRA_INPUTS_ARE: &'static str;

    /// Inputs the network reads besides the window's counts.
    fn extra_inputs(&self, electrodes: usize) -> usize;

    /// Checks the kind's own fields, after the shared ones passed; the error names the field.
    fn validate(&self, architecture: &MlpSpec, electrodes: usize) -> Result<(), CardError>;
}

/// The model card written beside every weight file (PWP, BC): what the network reads and
/// says, and where it comes from. The fields of the kind `K` sit between `substances` and
/// `outputs` in the JSON, so a card file reads as one flat object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard<K> {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Always `K::MODEL` ([`CardKind::MODEL`]).
    pub model: String,
    /// The network: `window_samples x electrodes` counts, then the kind's extra inputs.
    pub architecture: MlpSpec,
    /// Samples per window (10 = 0.1 s at 100 Hz).
    pub window_samples: usize,
    /// Electrodes per sample.
    pub electrodes: usize,
    /// Capacitance sample rate the model was trained at.
    pub sample_rate_hz: f64,
    /// Substance names in embedding-row order.
    pub substances: Vec<String>,
    /// The fields only this kind of model has.
    #[serde(flatten)]
    pub kind: K,
    /// Meaning of the outputs.
    pub outputs: Vec<String>,
    /// Provenance.
    pub training: TrainingInfo,
    /// Metrics reached (validation loss, cross-validated errors, ...).
    pub metrics: serde_json::Map<String, serde_json::Value>,
    /// Version of the trainer that wrote it.
    pub trainer_version: String,
}

impl<K: CardKind> ModelCard<K> {
    /// A card at 100 Hz with windows of [`WINDOW_SAMPLES`](super::WINDOW_SAMPLES), no metrics
    /// yet, written by this version.
    pub fn with_kind(
        architecture: MlpSpec,
        electrodes: usize,
        substances: Vec<String>,
        kind: K,
        outputs: Vec<String>,
        training: TrainingInfo,
    ) -> Self {
        ModelCard {
            format: CARD_FORMAT.into(),
            model: K::MODEL.into(),
            architecture,
            window_samples: super::WINDOW_SAMPLES,
            electrodes,
            sample_rate_hz: 100.0,
            substances,
            kind,
            outputs,
            training,
            metrics: serde_json::Map::new(),
            trainer_version: env!("CARGO_PKG_VERSION").into(),
        }
    }

    /// Embedding row of a substance, if the model knows it.
    pub fn substance_row(&self, name: &str) -> Option<usize> {
        self.substances.iter().position(|s| s == name)
    }

    /// Values per window (without the kind's extra inputs).
    pub fn window_len(&self) -> usize {
        self.window_samples * self.electrodes
    }

    /// Checks the card's internal consistency, the shared fields first (every size against
    /// [`crate::nn::bounds`] before any product of them is formed), then the kind's; the
    /// error names the field.
    pub fn validate(&self) -> Result<(), CardError> {
        if self.format != CARD_FORMAT {
            return Err(CardError::Format {
                found: self.format.clone(),
            });
        }
        if self.model != K::MODEL {
            return Err(CardError::Model {
                found: self.model.clone(),
                expected: K::MODEL,
            });
        }
        let a = &self.architecture;
        a.check_bounds("architecture")?;
        bounded("window_samples", self.window_samples, MAX_WIDTH)?;
        bounded("electrodes", self.electrodes, MAX_WIDTH)?;
        bounded("substances", self.substances.len(), MAX_ROWS)?;
        product(
            "window_samples x electrodes",
            self.window_samples,
            self.electrodes,
        )?;
        if let Some(n) = K::ELECTRODES.filter(|n| *n != self.electrodes) {
            return Err(CardError::Mismatch {
                field: "electrodes".into(),
                found: self.electrodes,
                expected: format!("the jaws have {n}"),
            });
        }
        let extra = self.kind.extra_inputs(self.electrodes);
        if a.inputs != self.window_len() + extra {
            return Err(CardError::Mismatch {
                field: "architecture.inputs".into(),
                found: a.inputs,
                expected: format!(
                    "window_samples x electrodes + {extra} ({}) is {}",
                    K::EXTRA_INPUTS_ARE,
                    self.window_len() + extra
                ),
            });
        }
        let (outputs, meaning) = K::OUTPUTS;
        if a.outputs != outputs {
            return Err(CardError::Mismatch {
                field: "architecture.outputs".into(),
                found: a.outputs,
                expected: format!("a {} has {outputs} ({meaning})", K::MODEL),
            });
        }
        match a.embedding {
            Some(e) if e.rows == self.substances.len() => {}
            Some(e) => {
                return Err(CardError::Mismatch {
                    field: "architecture.embedding.rows".into(),
                    found: e.rows,
                    expected: format!("{} substances are listed", self.substances.len()),
                })
            }
            None => {
                return Err(CardError::Missing {
                    field: "architecture.embedding".into(),
                })
            }
        }
        if !(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0) {
            return Err(CardError::field("sample_rate_hz", "must be positive"));
        }
        self.kind.validate(a, self.electrodes)
    }
}

/// What only a PWP card has: how its window is read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PwpKind {
    /// What counts are taken relative to (absent in cards written before it existed:
    /// [`InputReference::Absolute`]).
    #[serde(default)]
    pub input_reference: InputReference,
    /// Input normalization, of counts taken relative to `input_reference`.
    pub normalization: Normalization,
    /// What the network reads beyond the window (absent: nothing; [`InputContext`]).
    #[serde(default, skip_serializing_if = "InputContext::is_empty")]
    pub context: InputContext,
    /// Element type of the weight file's tensors, and of the matrices the predictor runs
    /// (absent: f32, faer; `f16`/`bf16`: [`crate::nn::half`], half the bytes).
    #[serde(default, skip_serializing_if = "WeightsDtype::is_f32")]
    pub weights_dtype: WeightsDtype,
}

impl CardKind for PwpKind {
    const MODEL: &'static str = "pwp";
    const ELECTRODES: Option<usize> = Some(crate::dataset::ELECTRODES);
    const OUTPUTS: (usize, &'static str) = (3, "dw_g, o_start, o_end");
    const EXTRA_INPUTS_ARE: &'static str = "input_reference and context";

    fn extra_inputs(&self, electrodes: usize) -> usize {
        self.input_reference.extra_inputs(electrodes) + self.context.extra_inputs()
    }

    fn validate(&self, _: &MlpSpec, electrodes: usize) -> Result<(), CardError> {
        if let InputReference::Rest {
            levels: Some(levels),
        } = &self.input_reference
        {
            levels.validate("input_reference.levels", electrodes)?;
        }
        self.context.validate()?;
        self.normalization.validate("normalization", electrodes)
    }
}

/// The model card of a Poured Weight Predictor.
pub type PwpCard = ModelCard<PwpKind>;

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
            trial_sha256: Default::default(),
            seed,
            epochs: 0,
            best_epoch: 0,
            hyperparameters: serde_json::Value::Null,
            fine_tuned_from: None,
            containers: Vec::new(),
            fill_g: None,
        }
    }
}

impl PwpCard {
    /// A card for a PWP at 100 Hz with windows of [`WINDOW_SAMPLES`](super::WINDOW_SAMPLES) of
    /// the ten electrodes, absolute counts (set `kind.input_reference` for others) and no
    /// metrics yet.
    pub fn new(
        architecture: MlpSpec,
        substances: Vec<String>,
        normalization: Normalization,
        training: TrainingInfo,
    ) -> Self {
        let kind = PwpKind {
            input_reference: InputReference::Absolute,
            normalization,
            context: InputContext::default(),
            weights_dtype: WeightsDtype::F32,
        };
        ModelCard::with_kind(
            architecture,
            crate::dataset::ELECTRODES,
            substances,
            kind,
            Self::output_names(),
            training,
        )
    }

    /// Output names, in order.
    pub fn output_names() -> Vec<String> {
        vec![
            "dw_g: grams leaving the container during the window".into(),
            "o_start: delay of the window's start to the scale, in samples".into(),
            "o_end: delay of the window's end to the scale, in samples".into(),
        ]
    }
}
