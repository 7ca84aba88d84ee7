//! Each pour's controller: [`ControllerFactory`] holds the PWP, every substance's overpour
//! calibration and the control settings, checks them before any pour, and makes the
//! controller of one [`PourCase`].

use super::grid::PourCase;
use crate::pwp::{PwpModel, PwpPredictor};
use crate::sim::Substance;
use crate::stop::owe::{self, OweCalibration};
use anyhow::{anyhow, bail, Context, Result};
use robocap_controller::{ControlConfig, Controller, StopPlan};
use std::collections::BTreeMap;
use std::path::Path;

/// Makes each pour's controller: the PWP, each substance's overpour calibration, the control
/// settings. Everything that can be checked before pouring is checked when it is made.
#[derive(Debug, Clone)]
pub struct ControllerFactory {
    /// The PWP (Poured Weight Predictor) every pour's controller estimates with; its card must
    /// have a row for each substance poured ([`ControllerFactory::check`]).
    pub model: PwpModel,
    /// Each substance's overpour (OWE) calibration, by substance name (loaded from
    /// `owe-<substance>.toml`); it turns a target into the pour's stop plan.
    pub calibrations: BTreeMap<String, OweCalibration>,
    /// The control settings every pour's controller gets (validated by
    /// [`ControllerFactory::check`]).
    pub control: ControlConfig,
}

impl ControllerFactory {
    /// Loads the PWP at `model` and `<calibration_dir>/owe-<substance>.toml` for each
    /// substance; fails when the model does not know one or its calibration is missing or
    /// malformed.
    pub fn load(
        model: &Path,
        calibration_dir: &Path,
        substances: &[Substance],
        control: ControlConfig,
    ) -> Result<ControllerFactory> {
        let model = PwpModel::load(model)
            .with_context(|| format!("loading the PWP {}", model.display()))?;
        let mut calibrations = BTreeMap::new();
        for s in substances {
            let cal = owe::load_for(calibration_dir, s.name()).with_context(|| {
                format!(
                    "the overpour calibration of {s} in {}",
                    calibration_dir.display()
                )
            })?;
            calibrations.insert(s.name().to_owned(), cal);
        }
        let f = ControllerFactory {
            model,
            calibrations,
            control,
        };
        f.check(substances)?;
        Ok(f)
    }

    /// Checks that the model knows every substance and the settings are valid.
    pub fn check(&self, substances: &[Substance]) -> Result<()> {
        self.control
            .validate()
            .map_err(|e| anyhow!("control settings: {e}"))?;
        for s in substances {
            if self.model.card.substance_row(s.name()).is_none() {
                bail!(
                    "the PWP knows no substance `{s}` (it knows: {})",
                    self.model.card.substances.join(", ")
                );
            }
            if !self.calibrations.contains_key(s.name()) {
                bail!("no overpour calibration for `{s}`");
            }
        }
        Ok(())
    }

    /// The stop plan for `target_g` of `substance` (fails when the calibration has no stop
    /// weight for it, e.g. far outside the estimates it was fitted on).
    pub fn plan(&self, substance: Substance, target_g: f64) -> Result<StopPlan> {
        let cal = self
            .calibrations
            .get(substance.name())
            .ok_or_else(|| anyhow!("no overpour calibration for `{substance}`"))?;
        Ok(cal.plan(target_g)?)
    }

    /// The controller of one pour (flow-aware when the substance's calibration has a flow
    /// term).
    pub fn make(&self, case: &PourCase) -> Result<Controller> {
        let name = case.substance.name();
        let row = self
            .model
            .card
            .substance_row(name)
            .ok_or_else(|| anyhow!("the PWP knows no substance `{name}`"))?;
        let plan = self.plan(case.substance, case.target_g)?;
        let cal = &self.calibrations[name];
        crate::stop::owe_controller_with(
            self.control.clone(),
            plan,
            cal,
            PwpPredictor::new(self.model.clone(), 1),
            row,
        )
        .map_err(|e| anyhow!("controller: {e}"))
    }
}
