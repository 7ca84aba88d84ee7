//! A PWP on disk and in memory: safetensors weights plus the JSON card beside them.

use super::card::{card_path, CardKind, PwpCard, PwpKind};
use crate::nn::weights::{mlp_from_bytes_as, save_mlp_as, WeightsError};
use crate::nn::{ResidualMlp, WeightsDtype};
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
    /// Loads `<path>` (safetensors) and the card beside it (`<stem>.json`), checking both;
    /// the tensors must be of the card's `weights_dtype` (f32 when absent).
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let (card, weights) = read_model_files(path)?;
        PwpModel::from_bytes(path, &card, &weights)
    }

    /// [`PwpModel::load`] on the files already read: the card's JSON and the weight file's
    /// bytes (`path`, the weight file, and the card beside it name them in errors).
    pub fn from_bytes(path: &Path, card: &str, weights: &[u8]) -> Result<Self, ModelError> {
        let card: PwpCard = parse_card(&card_path(path), card, PwpKind::MODEL, PwpCard::validate)?;
        let mlp = mlp_from_bytes_as(path, weights, card.architecture, card.kind.weights_dtype)?;
        Ok(PwpModel { mlp, card })
    }

    /// Writes the weights to `path` (as the card's `weights_dtype`) and the card beside them.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        write_model_as(path, &self.mlp, &self.card, self.card.kind.weights_dtype)
    }

    /// This model with its weights rounded to `dtype` (nearest, ties to even) and the card
    /// saying so, so that it saves as, and predicts with, `dtype` weights. The card's
    /// `metrics` are those of the model it was converted from; `metrics.converted_from`
    /// says so.
    pub fn converted(&self, dtype: WeightsDtype) -> PwpModel {
        let params: Vec<f32> = self.mlp.params().iter().map(|v| dtype.round(*v)).collect();
        let mut card = self.card.clone();
        if card.kind.weights_dtype != dtype {
            card.metrics.insert(
                "converted_from".into(),
                serde_json::json!(format!(
                    "{} weights; the other metrics are of those",
                    card.kind.weights_dtype.name()
                )),
            );
        }
        card.kind.weights_dtype = dtype;
        PwpModel {
            mlp: ResidualMlp::from_params(*self.mlp.spec(), params),
            card,
        }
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
    write_model_as(weights, mlp, card, WeightsDtype::F32)
}

/// [`write_model`] with the tensors stored as `dtype`.
fn write_model_as<C: serde::Serialize>(
    weights: &Path,
    mlp: &ResidualMlp,
    card: &C,
    dtype: WeightsDtype,
) -> Result<(), ModelError> {
    // One key only: the header is written from a HashMap, whose iteration order differs
    // between maps, and the same model must give the same bytes.
    let meta = HashMap::from([("format".to_string(), "pt".to_string())]);
    save_mlp_as(weights, mlp, Some(meta), dtype)?;
    let cpath = card_path(weights);
    let json = serde_json::to_string_pretty(card).expect("card serializes");
    crate::output::write_atomic(&cpath, (json + "\n").as_bytes())
        .map_err(|error| ModelError::Io { path: cpath, error })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pwp::{paper_architecture, Normalization, PwpPredictor, TrainingInfo};
    use crate::rng::Rng;

    fn model() -> PwpModel {
        let spec = paper_architecture(2, 10);
        let card = PwpCard::new(
            spec,
            vec!["water".into(), "rice".into()],
            Normalization {
                mean: vec![700.0; 10],
                std: vec![20.0; 10],
            },
            TrainingInfo::untrained("test", 1),
        );
        PwpModel {
            mlp: ResidualMlp::init(spec, &mut Rng::seed_from_u64(1)),
            card,
        }
    }

    #[test]
    fn a_converted_model_saves_loads_and_predicts_with_its_dtype() {
        let dir = tempfile::tempdir().unwrap();
        let f32_model = model();
        let path = dir.path().join("f32.safetensors");
        f32_model.save(&path).unwrap();
        let text = std::fs::read_to_string(card_path(&path)).unwrap();
        assert!(
            !text.contains("weights_dtype"),
            "an f32 card reads as before"
        );
        let window: Vec<f32> = (0..100).map(|i| 690.0 + (i % 17) as f32).collect();
        let mut reference = PwpPredictor::new(PwpModel::load(&path).unwrap(), 1);
        assert_eq!(reference.weights_path(), "f32 (faer)");
        let expected = reference.predict(&window, 1);
        for dtype in [WeightsDtype::F16, WeightsDtype::Bf16] {
            let half_path = dir.path().join(format!("{}.safetensors", dtype.name()));
            f32_model.converted(dtype).save(&half_path).unwrap();
            let loaded = PwpModel::load(&half_path).unwrap();
            assert_eq!(loaded.card.kind.weights_dtype, dtype);
            assert!(loaded.card.metrics.contains_key("converted_from"));
            let mut p = PwpPredictor::new(loaded, 1);
            assert!(p.weights_path().starts_with(dtype.name()));
            let got = p.predict(&window, 1);
            let tol = if dtype == WeightsDtype::F16 {
                1e-2
            } else {
                1e-1
            };
            assert!(
                (got.dw_g - expected.dw_g).abs() <= tol * expected.dw_g.abs().max(1.0),
                "{dtype:?}: {got:?} vs {expected:?}"
            );
            // The same file read as f32 is refused, naming the dtype.
            let mut wrong = loaded_card_as_f32(&half_path);
            wrong.kind.weights_dtype = WeightsDtype::F32;
            let e = crate::nn::weights::load_mlp(&half_path, wrong.architecture)
                .unwrap_err()
                .to_string();
            assert!(e.contains("expected F32"), "{e}");
        }
    }

    fn loaded_card_as_f32(path: &Path) -> PwpCard {
        let text = std::fs::read_to_string(card_path(path)).unwrap();
        serde_json::from_str(&text).unwrap()
    }
}
