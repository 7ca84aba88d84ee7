//! The JSON model card beside every classifier's weights: the network, what it reads, the
//! class lists in order, the standardization, the split and provenance, the metrics reached.

use super::classes::{ClassList, ClassListError};
use super::input::{InputFeatures, Standardization, StandardizationError};
use super::slurp::SlurpSpec;
use super::split::SplitKind;
use super::CLOSING_SAMPLES;
use crate::dataset::ELECTRODES;
use crate::nn::bounds::{bounded, BoundsError, MAX_ROWS, MAX_WIDTH};
use crate::nn::MlpSpec;
use crate::pwp::{TrainingInfo, CARD_FORMAT};
use serde::{Deserialize, Serialize};

/// `model` field of a classifier card (RoboCAP and SLURP alike; `network.kind` tells them apart).
pub const CLASSIFIER_MODEL: &str = "classifier";

/// The network of a classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ClassifierNetwork {
    /// RoboCAP: the residual MLP on the counts, one logit per container x substance.
    Robocap {
        /// The residual MLP.
        architecture: MlpSpec,
    },
    /// The SLURP baseline: a container MLP and a substance MLP on `[f, f']`.
    Slurp(SlurpSpec),
}

impl ClassifierNetwork {
    /// What the network reads.
    pub fn input(&self) -> InputFeatures {
        match self {
            ClassifierNetwork::Robocap { .. } => InputFeatures::Values,
            ClassifierNetwork::Slurp(_) => InputFeatures::ValuesAndGradient,
        }
    }

    /// Name in tables and on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            ClassifierNetwork::Robocap { .. } => "RoboCAP",
            ClassifierNetwork::Slurp(_) => "SLURP",
        }
    }
}

/// Which closings were held out for testing, and how they were chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitInfo {
    /// The kind of split.
    pub kind: SplitKind,
    /// Seed the split was drawn with.
    pub seed: u64,
    /// Share of every combination held out ([`SplitKind::Random`]).
    pub test_fraction: Option<f64>,
    /// The day held out ([`SplitKind::Day`]).
    pub held_out_day: Option<u32>,
    /// Ids of the test closings (`robocap eval-classify` judges the model on these only).
    pub test_trials: Vec<String>,
}

/// The model card of a container and substance classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierCard {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Always [`CLASSIFIER_MODEL`].
    pub model: String,
    /// The network.
    pub network: ClassifierNetwork,
    /// Samples per closing (200 = 2 s at 100 Hz).
    pub samples: usize,
    /// Electrodes per sample.
    pub electrodes: usize,
    /// Capacitance sample rate the model was trained at.
    pub sample_rate_hz: f64,
    /// How the input is laid out (documentation for other tools).
    pub input_layout: String,
    /// Container and substance names in class order.
    pub classes: ClassList,
    /// Standardization of every input feature, fitted on the training split.
    pub normalization: Standardization,
    /// The test closings.
    pub split: SplitInfo,
    /// Provenance.
    pub training: TrainingInfo,
    /// Metrics reached.
    pub metrics: serde_json::Map<String, serde_json::Value>,
    /// Version of the trainer that wrote it.
    pub trainer_version: String,
}

impl ClassifierCard {
    /// A card for closings of [`CLOSING_SAMPLES`] x 10 electrodes at 100 Hz, no metrics yet.
    pub fn new(
        network: ClassifierNetwork,
        classes: ClassList,
        normalization: Standardization,
        split: SplitInfo,
        training: TrainingInfo,
    ) -> Self {
        let input_layout = match network.input() {
            InputFeatures::Values => {
                "counts, sample-major: feature k*10+e is electrode e at sample k (capacitance.csv rows)"
            }
            InputFeatures::ValuesAndGradient => {
                "[f, f']: the counts sample-major (feature k*10+e), then their time gradient per electrode (numpy.gradient, counts per sample) in the same layout"
            }
        };
        ClassifierCard {
            format: CARD_FORMAT.into(),
            model: CLASSIFIER_MODEL.into(),
            network,
            samples: CLOSING_SAMPLES,
            electrodes: ELECTRODES,
            sample_rate_hz: 100.0,
            input_layout: input_layout.into(),
            classes,
            normalization,
            split,
            training,
            metrics: serde_json::Map::new(),
            trainer_version: env!("CARGO_PKG_VERSION").into(),
        }
    }

    /// Number of input features.
    pub fn input_len(&self) -> usize {
        match self.network.input() {
            InputFeatures::Values => self.samples * self.electrodes,
            InputFeatures::ValuesAndGradient => 2 * self.samples * self.electrodes,
        }
    }

    /// Checks the card's internal consistency; the error names the field.
    pub fn validate(&self) -> Result<(), CardError> {
        for (field, found, expected) in [
            ("format", &self.format, CARD_FORMAT),
            ("model", &self.model, CLASSIFIER_MODEL),
        ] {
            if found != expected {
                return Err(CardError::Mismatch {
                    field,
                    found: found.clone(),
                    expected: expected.to_owned(),
                });
            }
        }
        if self.electrodes != ELECTRODES {
            return Err(CardError::Electrodes {
                found: self.electrodes,
            });
        }
        // Sizes first, before any product of them is formed (crate::nn::bounds).
        bounded("samples", self.samples, MAX_WIDTH)?;
        bounded(
            "classes.containers",
            self.classes.containers.len(),
            MAX_ROWS,
        )?;
        bounded(
            "classes.substances",
            self.classes.substances.len(),
            MAX_ROWS,
        )?;
        match &self.network {
            ClassifierNetwork::Robocap { architecture } => {
                architecture.check_bounds("network.architecture")?;
            }
            ClassifierNetwork::Slurp(s) => {
                s.check_bounds("network")?;
            }
        }
        if !(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0) {
            return Err(CardError::SampleRate {
                found: self.sample_rate_hz,
            });
        }
        self.classes.validate().map_err(CardError::Classes)?;
        let (nc, ns) = (self.classes.containers.len(), self.classes.substances.len());
        let inputs = self.input_len();
        match &self.network {
            ClassifierNetwork::Robocap { architecture: a } => {
                if a.inputs != inputs {
                    return Err(CardError::Inputs {
                        field: "network.architecture.inputs",
                        found: a.inputs,
                        of: "samples x electrodes",
                        expected: inputs,
                    });
                }
                if a.embedding.is_some() {
                    return Err(CardError::Embedding);
                }
                if a.outputs != nc * ns {
                    return Err(CardError::Outputs {
                        found: a.outputs,
                        containers: nc,
                        substances: ns,
                    });
                }
                if a.output_relu {
                    return Err(CardError::OutputRelu);
                }
            }
            ClassifierNetwork::Slurp(s) => {
                if s.inputs != inputs {
                    return Err(CardError::Inputs {
                        field: "network.inputs",
                        found: s.inputs,
                        of: "[f, f'] of samples x electrodes",
                        expected: inputs,
                    });
                }
                if s.containers != nc || s.substances != ns {
                    return Err(CardError::SlurpClasses {
                        containers: s.containers,
                        substances: s.substances,
                        listed_containers: nc,
                        listed_substances: ns,
                    });
                }
                if s.hidden.contains(&0) {
                    return Err(CardError::ZeroWidth);
                }
            }
        }
        Ok(self.normalization.validate(inputs)?)
    }
}

/// What is wrong with a classifier's card, or between the card and its network; every
/// message names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CardError {
    /// `format` or `model` is not the value a classifier card has.
    #[error("{field} is `{found}`, expected `{expected}`")]
    Mismatch {
        /// `format` or `model`.
        field: &'static str,
        /// The card's value.
        found: String,
        /// A classifier card's value.
        expected: String,
    },
    /// A card for another number of electrodes than the gripper's.
    #[error("electrodes is {found}, the gripper has {ELECTRODES}")]
    Electrodes {
        /// The card's count.
        found: usize,
    },
    /// A size outside [`crate::nn::bounds`].
    #[error(transparent)]
    Bounds(#[from] BoundsError),
    /// `sample_rate_hz` is not a positive number.
    #[error("sample_rate_hz is {found}, must be positive")]
    SampleRate {
        /// The card's rate.
        found: f64,
    },
    /// The class lists.
    #[error("classes.{0}")]
    Classes(ClassListError),
    /// The network reads another number of features than the input gives.
    #[error("{field} is {found}, but {of} is {expected}")]
    Inputs {
        /// `network.architecture.inputs` or `network.inputs`.
        field: &'static str,
        /// The network's input width.
        found: usize,
        /// What the input is made of.
        of: &'static str,
        /// Features of the input.
        expected: usize,
    },
    /// A RoboCAP classifier with a substance embedding.
    #[error("network.architecture.embedding must be null")]
    Embedding,
    /// A RoboCAP classifier without one logit per container x substance.
    #[error(
        "network.architecture.outputs is {found}, but {containers} containers x {substances} substances is {}",
        .containers * .substances
    )]
    Outputs {
        /// The network's outputs.
        found: usize,
        /// Containers listed.
        containers: usize,
        /// Substances listed.
        substances: usize,
    },
    /// A RoboCAP classifier whose outputs pass a ReLU.
    #[error("network.architecture.output_relu must be false: the outputs are logits")]
    OutputRelu,
    /// A SLURP network for other class counts than the lists'.
    #[error(
        "network has {containers} containers and {substances} substances, the class lists {listed_containers} and {listed_substances}"
    )]
    SlurpClasses {
        /// The network's container classes.
        containers: usize,
        /// The network's substance classes.
        substances: usize,
        /// Containers listed.
        listed_containers: usize,
        /// Substances listed.
        listed_substances: usize,
    },
    /// A SLURP hidden layer of width 0.
    #[error("network.hidden holds a zero width")]
    ZeroWidth,
    /// The standardization.
    #[error(transparent)]
    Normalization(#[from] StandardizationError),
    /// The card describes another network than the weights ([`super::ClassifierModel::check`]).
    #[error("network: the card describes another network than the weights")]
    WrongNetwork,
}
