//! The rules that decide rotate-back, each a [`robocap_controller::StopRule`]:
//!
//! - [`OweRule`]: the paper's rule. The PWP's estimate of grams poured reaches the stop weight
//!   that the substance's overpour polynomial ([`owe`], `calibration/owe-<substance>.toml`)
//!   gives for the target; with a flow term in the calibration (`robocap-owe/2`), the stop
//!   weight at the flow the controller sees.
//! - [`BcRule`]: the behaviour-cloning baseline. The policy's probability of "rotate back" on
//!   the current window, for the target, exceeds its threshold.
//!
//! - [`protocol::ProtocolRule`]: never; the training protocol's largest tilt and hold end the
//!   forward phase (`robocap record`).
//!
//! A new rule is a new type implementing the trait; the tick does not change.

pub mod bc;
pub mod owe;
pub mod owe_rule;
pub mod protocol;
pub mod provenance;

pub use bc::{bc_controller, BcRule};
pub use owe::{OweCalibration, OweCoefficients, OweError};
pub use owe_rule::{owe_controller, owe_controller_with, OweRule};
pub use provenance::{Difference, PourConditions, Provenance};

use robocap_controller::ConfigError;

/// Why a rule (or the controller around it) cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RuleError {
    /// The model does not know the substance.
    #[error("the {model} knows no substance `{substance}` (it knows: {known})")]
    UnknownSubstance {
        /// Which model: "PWP", "BC model".
        model: &'static str,
        /// The substance asked for.
        substance: String,
        /// The substances it knows, comma-separated.
        known: String,
    },
    /// The substance's row is not in the model.
    #[error("substance row {row} is not in the model's {substances} substances")]
    NoSuchSubstance {
        /// The row asked for.
        row: usize,
        /// Rows the model has.
        substances: usize,
    },
    /// The model reads windows of another shape than the controller makes.
    #[error("the model reads windows of {model} values; the controller makes {controller}")]
    WindowShape {
        /// Values per window the model reads.
        model: usize,
        /// Values per window the controller makes.
        controller: usize,
    },
    /// A target that is not a positive number of grams.
    #[error("the target must be a positive number of grams, got {0}")]
    Target(f64),
    /// The BC model cannot run as the policy.
    #[error("BC model: {0}")]
    BcPolicy(#[from] crate::bc::policy::PolicyError),
    /// The controller's settings.
    #[error(transparent)]
    Config(#[from] ConfigError),
}
