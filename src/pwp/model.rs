//! A PWP on disk and in memory: safetensors weights plus the JSON card beside them.

use super::card::{card_path, CardKind, PwpCard, PwpKind};
use crate::nn::weights::{mlp_from_bytes, save_mlp, WeightsError};
use crate::nn::ResidualMlp;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Why a model could not be loaded or saved.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The weight file.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// The card could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The card.
        path: PathBuf,
        /// The cause (in the message, not a separate source, so it is printed once).
        error: std::io::Error,
    },
    /// The card is not valid JSON of the expected shape.
    #[error("{path}:{line}:{column}: {message}")]
    CardSyntax {
        /// The card.
        path: PathBuf,
        /// Line of the error.
        line: usize,
        /// Column of the error.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// The card parses but contradicts itself.
    #[error("{path}: {message}")]
    CardInvalid {
        /// The card.
        path: PathBuf,
        /// What is wrong, naming the field.
        message: String,
    },
}

/// Weights and card of one Poured Weight Predictor.
#[derive(Debug, Clone)]
pub struct PwpModel {
    /// The network with its parameters.
    pub mlp: ResidualMlp,
    /// Its card.
    pub card: PwpCard,
}

impl PwpModel {
    /// Loads `<path>` (safetensors) and the card beside it (`<stem>.json`), checking both.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let (card, weights) = read_model_files(path)?;
        PwpModel::from_bytes(path, &card, &weights)
    }

    /// [`PwpModel::load`] on the files already read: the card's JSON and the weight file's
    /// bytes (`path`, the weight file, and the card beside it name them in errors).
    pub fn from_bytes(path: &Path, card: &str, weights: &[u8]) -> Result<Self, ModelError> {
        let card: PwpCard = parse_card(&card_path(path), card, PwpKind::MODEL, PwpCard::validate)?;
        let mlp = mlp_from_bytes(path, weights, card.architecture)?;
        Ok(PwpModel { mlp, card })
    }

    /// Writes the weights to `path` and the card beside them.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        write_model(path, &self.mlp, &self.card)
    }
}

/// Reads the weight file `weights` and the model card beside it (`<stem>.json`): what every
/// model's `load` reads before its `from_bytes` checks it.
pub(crate) fn read_model_files(weights: &Path) -> Result<(String, Vec<u8>), ModelError> {
    let cpath = card_path(weights);
    let card = std::fs::read_to_string(&cpath).map_err(|error| ModelError::Io {
        path: cpath.clone(),
        error,
    })?;
    let bytes = std::fs::read(weights).map_err(|error| WeightsError::Io {
        path: weights.to_owned(),
        error,
    })?;
    Ok((card, bytes))
}

/// Parses a model card's text (`cpath` names it in errors) and checks it with `validate`. A
/// card of another kind of model (its `model` key is not `kind`) is named as such, not
/// reported as a missing field. One definition for every model robocap loads (PWP, BC,
/// classifiers).
pub(crate) fn parse_card<C: serde::de::DeserializeOwned, E: std::fmt::Display>(
    cpath: &Path,
    text: &str,
    kind: &str,
    validate: impl FnOnce(&C) -> Result<(), E>,
) -> Result<C, ModelError> {
    let syntax = |e: serde_json::Error| ModelError::CardSyntax {
        path: cpath.to_owned(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    };
    let value: serde_json::Value = serde_json::from_str(text).map_err(syntax)?;
    if let Some(found) = value.get("model").and_then(|m| m.as_str()) {
        if found != kind {
            return Err(ModelError::CardInvalid {
                path: cpath.to_owned(),
                message: format!("model is `{found}`, expected `{kind}`"),
            });
        }
    }
    let card: C = serde_json::from_str(text).map_err(syntax)?;
    validate(&card).map_err(|e| ModelError::CardInvalid {
        path: cpath.to_owned(),
        message: e.to_string(),
    })?;
    Ok(card)
}

/// Writes `mlp` to `weights` and `card` beside it; the same model gives the same bytes.
pub(crate) fn write_model<C: serde::Serialize>(
    weights: &Path,
    mlp: &ResidualMlp,
    card: &C,
) -> Result<(), ModelError> {
    // One key only: the header is written from a HashMap, whose iteration order differs
    // between maps, and the same model must give the same bytes.
    let meta = HashMap::from([("format".to_string(), "pt".to_string())]);
    save_mlp(weights, mlp, Some(meta))?;
    let cpath = card_path(weights);
    let json = serde_json::to_string_pretty(card).expect("card serializes");
    crate::output::write_atomic(&cpath, (json + "\n").as_bytes())
        .map_err(|error| ModelError::Io { path: cpath, error })
}
