//! A classifier on disk and in memory: safetensors weights plus the JSON card beside them,
//! read with the checks every robocap model gets (the shared card reader, then every tensor's
//! name, shape, dtype and finiteness against the card's network).

use super::card::{CardError, ClassifierCard, ClassifierNetwork, CLASSIFIER_MODEL};
use super::slurp::{SlurpNet, SlurpSpec};
use crate::nn::mlp::TensorSlot;
use crate::nn::weights::{save_tensors, tensors_from_bytes};
use crate::nn::ResidualMlp;
use crate::pwp::model::{parse_card, read_model_files};
use crate::pwp::{card_path, ModelError};
use std::collections::HashMap;
use std::path::Path;

/// The trained parameters, of whichever network the card names.
#[derive(Debug, Clone)]
pub enum ClassifierNet {
    /// RoboCAP's residual MLP.
    Robocap(ResidualMlp),
    /// The SLURP baseline.
    Slurp(SlurpNet),
}

impl ClassifierNet {
    /// The flat parameter buffer.
    pub fn params(&self) -> &[f32] {
        match self {
            ClassifierNet::Robocap(m) => m.params(),
            ClassifierNet::Slurp(s) => s.params(),
        }
    }

    /// Tensor layout of the buffer.
    fn tensors(&self) -> Vec<TensorSlot> {
        match self {
            ClassifierNet::Robocap(m) => m.spec().tensors(),
            ClassifierNet::Slurp(s) => s.spec().tensors(),
        }
    }
}

/// Weights and card of one classifier.
#[derive(Debug, Clone)]
pub struct ClassifierModel {
    /// The network with its parameters.
    pub net: ClassifierNet,
    /// Its card.
    pub card: ClassifierCard,
}

impl ClassifierModel {
    /// Loads `<path>` (safetensors) and the card beside it (`<stem>.json`), checking both.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let (card, weights) = read_model_files(path)?;
        ClassifierModel::from_bytes(path, &card, &weights)
    }

    /// [`ClassifierModel::load`] on the files already read: the card's JSON and the weight
    /// file's bytes (`path`, the weight file, and the card beside it name them in errors).
    pub fn from_bytes(path: &Path, card: &str, weights: &[u8]) -> Result<Self, ModelError> {
        let card: ClassifierCard = parse_card(
            &card_path(path),
            card,
            CLASSIFIER_MODEL,
            |c: &ClassifierCard| c.validate().map_err(|e| e.to_string()),
        )?;
        let net = match &card.network {
            ClassifierNetwork::Robocap { architecture } => {
                let spec = *architecture;
                let params =
                    tensors_from_bytes(path, weights, &spec.tensors(), spec.param_count())?;
                ClassifierNet::Robocap(ResidualMlp::from_params(spec, params))
            }
            ClassifierNetwork::Slurp(spec) => {
                let spec: SlurpSpec = spec.clone();
                let params =
                    tensors_from_bytes(path, weights, &spec.tensors(), spec.param_count())?;
                ClassifierNet::Slurp(SlurpNet::from_params(spec, params))
            }
        };
        Ok(ClassifierModel { net, card })
    }

    /// Checks that the card is consistent and describes this network (the predictor relies on
    /// it); the message names the field.
    pub fn check(&self) -> Result<(), CardError> {
        self.card.validate()?;
        let agrees = match (&self.net, &self.card.network) {
            (ClassifierNet::Robocap(m), ClassifierNetwork::Robocap { architecture }) => {
                m.spec() == architecture
            }
            (ClassifierNet::Slurp(s), ClassifierNetwork::Slurp(spec)) => s.spec() == spec,
            _ => false,
        };
        if agrees {
            Ok(())
        } else {
            Err(CardError::WrongNetwork)
        }
    }

    /// Writes the weights to `path` and the card beside them; the same model gives the same
    /// bytes (one metadata key only: safetensors writes its header from a HashMap).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let meta = HashMap::from([("format".to_string(), "pt".to_string())]);
        save_tensors(path, &self.net.tensors(), self.net.params(), Some(meta))?;
        let cpath = card_path(path);
        let json = serde_json::to_string_pretty(&self.card).expect("card serializes");
        crate::output::write_atomic(&cpath, json + "\n")
            .map_err(|error| ModelError::Io { path: cpath, error })
    }
}
