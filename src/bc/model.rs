//! The BC network on disk and in memory: safetensors weights plus the JSON card beside them,
//! loaded with the same checks as the PWP ([`crate::pwp::PwpModel`]).

use crate::nn::weights::mlp_from_bytes;
use crate::nn::{EmbeddingSpec, MlpSpec, ResidualMlp};
use crate::pwp::card::{CardError, CardKind, ModelCard};
use crate::pwp::model::{parse_card, read_model_files, write_model};
use crate::pwp::{card_path, ModelError, Normalization, TrainingInfo, WINDOW_SAMPLES};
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

/// What only a BC card has: how the target is read and when the policy says "back".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BcKind {
    /// Per-electrode normalization of the window (fitted on the training demonstrations).
    pub normalization: Normalization,
    /// The last input is `target_g / target_scale_g`.
    pub target_scale_g: f64,
    /// Rotate back when the probability exceeds this.
    pub threshold: f32,
}

impl CardKind for BcKind {
    const MODEL: &'static str = BC_MODEL;
    const ELECTRODES: Option<usize> = None;
    const OUTPUTS: (usize, &'static str) = (1, "the rotate-back logit");
    const EXTRA_INPUTS_ARE: &'static str = "the target";

    fn extra_inputs(&self, _: usize) -> usize {
        1
    }

    fn validate(&self, architecture: &MlpSpec, electrodes: usize) -> Result<(), CardError> {
        if architecture.output_relu {
            return Err(CardError::field(
                "architecture.output_relu",
                "must be false: the output is a logit",
            ));
        }
        self.normalization.validate("normalization", electrodes)?;
        if !(self.target_scale_g.is_finite() && self.target_scale_g > 0.0) {
            return Err(CardError::field("target_scale_g", "must be positive"));
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(CardError::field(
                "threshold",
                format!("must lie in (0, 1), got {}", self.threshold),
            ));
        }
        Ok(())
    }
}

/// The model card of a behaviour-cloning stop policy.
pub type BcCard = ModelCard<BcKind>;

impl BcCard {
    /// A card for a BC policy at 100 Hz, windows of [`WINDOW_SAMPLES`], threshold 0.5, the
    /// target scaled by 100 g, no metrics yet.
    pub fn new(
        architecture: MlpSpec,
        substances: Vec<String>,
        normalization: Normalization,
        training: TrainingInfo,
    ) -> Self {
        let kind = BcKind {
            normalization,
            target_scale_g: 100.0,
            threshold: 0.5,
        };
        let outputs = vec![
            "logit of 'rotate back now' (sigmoid: its probability; 0 = keep tilting forward)"
                .into(),
        ];
        ModelCard::with_kind(
            architecture,
            architecture.inputs.saturating_sub(1) / WINDOW_SAMPLES,
            substances,
            kind,
            outputs,
            training,
        )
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
        let (card, weights) = read_model_files(path)?;
        BcModel::from_bytes(path, &card, &weights)
    }

    /// [`BcModel::load`] on the files already read: the card's JSON and the weight file's
    /// bytes (`path`, the weight file, and the card beside it name them in errors).
    pub fn from_bytes(path: &Path, card: &str, weights: &[u8]) -> Result<Self, ModelError> {
        let card: BcCard = parse_card(&card_path(path), card, BcKind::MODEL, BcCard::validate)?;
        let mlp = mlp_from_bytes(path, weights, card.architecture)?;
        Ok(BcModel { mlp, card })
    }

    /// Writes the weights to `path` and the card beside them (same bytes for the same model).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        write_model(path, &self.mlp, &self.card)
    }
}
