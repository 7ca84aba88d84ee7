//! Container and substance classification from one closing of the gripper (issue 6): the
//! RoboCAP classifier, the SLURP baseline, and the allocation-free predictor for live use.
//!
//! - [`closing`]: labeled closings (200 x 10 counts) from a grasp dataset, checked;
//! - [`classes`]: the container and substance lists and their combined classes;
//! - [`input`]: the features a network reads (`f`, or `[f, f']` for SLURP) and their
//!   standardization, one definition for training, evaluation and inference;
//! - [`split`]: random 75/25 stratified by combination, leave-the-last-day-out, or all;
//! - [`slurp`]: the SLURP network (two plain MLPs, trained jointly);
//! - [`card`], [`model`]: the model card and checked loading and saving;
//! - [`predictor`]: [`ClassifierPredictor::classify`], top-k with probabilities, no allocation;
//! - [`metrics`]: accuracies read off the combined prediction, confusion matrices.
//!
//! The trainer is [`crate::train::classify`] (`robocap-train classify`), the evaluation
//! [`crate::eval::classify`] (`robocap eval-classify`). What was measured: `docs/classify.md`.

pub mod card;
pub mod classes;
pub mod closing;
pub mod input;
pub mod metrics;
pub mod model;
pub mod predictor;
pub mod slurp;
pub mod split;

pub use card::{CardError, ClassifierCard, ClassifierNetwork, SplitInfo, CLASSIFIER_MODEL};
pub use classes::{ClassList, ClassListError};
pub use closing::{load_closings, LabeledClosing};
pub use input::{InputFeatures, Standardization, StandardizationError, StandardizationScope};
pub use metrics::{ClassifierScores, Confusion};
pub use model::{ClassifierModel, ClassifierNet};
pub use predictor::{Candidate, Classification, ClassifierPredictor, ClosingError};
pub use slurp::{SlurpNet, SlurpSpec};
pub use split::{Split, SplitKind};

use crate::nn::MlpSpec;

/// Samples in one closing: 2 s at 100 Hz, the gripper closing from fully open.
pub const CLOSING_SAMPLES: usize = 200;

/// The paper's RoboCAP classifier for `classes` combined classes: the closing's
/// 200 x 10 = 2000 standardized counts -> Linear 256 + ReLU -> 4 residual blocks -> one logit
/// per container x substance.
pub fn robocap_architecture(inputs: usize, classes: usize, dropout: f32) -> MlpSpec {
    MlpSpec {
        inputs,
        embedding: None,
        hidden: 256,
        blocks: 4,
        outputs: classes,
        output_relu: false,
        dropout,
    }
}
