//! Why a pour would not start: requests robocap refuses before anything moves, as one typed
//! error, so that a command line can tell a refusal (fix the request) from a set-up error
//! (fix the devices, files or configuration) without reading messages.
//!
//! A refusal travels inside `anyhow::Error` like any other error; [`is_refusal`] finds it in
//! the chain, under any context added on the way. The grasp's refusal to pour on an unsure or
//! unknown classification ([`super::grasp::Refusal`]) counts too, and so does a pour that the
//! controller refused before the wrist moved ([`Fault::is_refusal`](robocap_controller::Fault::is_refusal): not upright, not
//! ready), which ends as a pour report rather than an error.

use crate::stop::owe::OweError;
use std::path::PathBuf;

/// A pour robocap will not start, and why. Nothing has moved when this is returned.
#[derive(Debug, thiserror::Error)]
pub enum Refused {
    /// The requested target is not a weight robocap can pour.
    #[error("{0}")]
    Target(String),
    /// The stop rule's model was not trained on the substance.
    #[error("the {what} {} knows no substance `{substance}` (it knows: {})", model.display(), known.join(", "))]
    UnknownSubstance {
        /// `PWP` or `BC model`.
        what: &'static str,
        /// Its weight file.
        model: PathBuf,
        /// The substance asked for.
        substance: String,
        /// The substances it knows.
        known: Vec<String>,
    },
    /// The substance has no overpour calibration, or the calibration gives no stop weight for
    /// the target (none in range, or too far outside the estimates it was fitted on).
    #[error(transparent)]
    Calibration(OweError),
    /// The trial id is taken in the output dataset.
    #[error("{} already holds a trial `{id}`; choose another id", dir.display())]
    IdTaken {
        /// The output dataset.
        dir: PathBuf,
        /// The id asked for.
        id: String,
    },
    /// The arm is not where a pour starts (a start-pose check before moving).
    #[error("{0}")]
    NotAtStart(String),
    /// The substance's overpour calibration was fitted for another setup (or says nothing of
    /// what it was fitted for).
    #[error(
        "{} was not fitted for this setup: {}. Collect pours with this setup and fit them \
         (robocap collect-owe --config ..., robocap-train owe; docs/deployment.md), point \
         [model] calibration at a calibration fitted for it, or pour anyway with \
         --override-calibration (the trial records what differed)",
        path.display(),
        differences.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")
    )]
    CalibrationMismatch {
        /// The calibration file.
        path: PathBuf,
        /// What differs.
        differences: Vec<crate::stop::Difference>,
    },
}

impl Refused {
    /// `Calibration` for the calibration errors that are refusals of the request (no file for
    /// the substance, no stop weight for the target); `None` for a damaged calibration file,
    /// which is a set-up error.
    pub fn calibration(e: OweError) -> Result<Refused, OweError> {
        match e {
            OweError::Missing { .. }
            | OweError::NoStopWeight { .. }
            | OweError::OutsideFitRange { .. } => Ok(Refused::Calibration(e)),
            other => Err(other),
        }
    }
}

/// Whether `e` (or anything in its chain) is a refusal: [`Refused`] or the grasp's
/// [`super::grasp::Refusal`].
pub fn is_refusal(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<Refused>().is_some() || c.downcast_ref::<super::grasp::Refusal>().is_some()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context as _;

    #[test]
    fn a_refusal_is_found_under_context_and_a_set_up_error_is_not() {
        let e = anyhow::Error::new(Refused::Target("--target must be positive".into()))
            .context("pour p1");
        assert!(is_refusal(&e));
        let e: anyhow::Result<()> = Err(Refused::NotAtStart("tilted".into()))
            .context("a")
            .context("b");
        assert!(is_refusal(&e.unwrap_err()));
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no /dev/ttyACM0");
        assert!(!is_refusal(&anyhow::Error::new(io).context("teensy0")));
        let missing = OweError::Missing {
            substance: "honey".into(),
            looked: "calibration/owe-honey.toml".into(),
        };
        assert!(Refused::calibration(missing).is_ok());
        let parse = OweError::Parse {
            path: "calibration/owe-water.toml".into(),
            message: "bad".into(),
        };
        assert!(Refused::calibration(parse).is_err());
    }
}
