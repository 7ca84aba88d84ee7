//! The paper's stop rule: rotate back once the PWP's estimate reaches the overpour plan's stop
//! weight.

use super::RuleError;
use crate::pwp::{rest_level, PwpPredictor};
use robocap_controller::{
    ControlConfig, Controller, Decision, Phase, Reading, StopPlan, StopQuery, StopRule, Window,
    ELECTRODES, WINDOW_LEN,
};

/// Rotate back once the PWP's estimate, plus what a stalled delivery most likely holds,
/// reaches the plan's stop weight.
pub struct OweRule {
    predictor: PwpPredictor,
    substance_row: usize,
}

impl OweRule {
    /// The rule for the predictor's substance row `substance_row`.
    pub fn new(predictor: PwpPredictor, substance_row: usize) -> Result<OweRule, RuleError> {
        let substances = predictor.model().card.substances.len();
        if substance_row >= substances {
            return Err(RuleError::NoSuchSubstance {
                row: substance_row,
                substances,
            });
        }
        if predictor.window_len() != WINDOW_LEN {
            return Err(RuleError::WindowShape {
                model: predictor.window_len(),
                controller: WINDOW_LEN,
            });
        }
        debug_assert_eq!(WINDOW_LEN % ELECTRODES, 0);
        Ok(OweRule {
            predictor,
            substance_row,
        })
    }
}

impl StopRule for OweRule {
    fn warm(&self) -> f32 {
        self.predictor.warm()
    }

    fn begin(&mut self, rest: &Window) {
        self.predictor.set_rest_level(&rest_level(rest));
    }

    fn read(&mut self, window: &Window, _phase: Phase) -> Reading {
        let out = self.predictor.predict(window, self.substance_row);
        Reading {
            pwp: Some(out),
            not_finite: !out.is_finite(),
        }
    }

    fn decide(&mut self, q: &StopQuery) -> Decision {
        q.stop_weight_decision()
    }
}

/// A controller that pours as the paper does: `predictor` (its substance row
/// `substance_row`) estimates, `plan` says where to rotate back.
pub fn owe_controller(
    cfg: ControlConfig,
    plan: StopPlan,
    predictor: PwpPredictor,
    substance_row: usize,
) -> Result<Controller, RuleError> {
    let rule = OweRule::new(predictor, substance_row)?;
    Ok(Controller::new(cfg, plan, Box::new(rule))?)
}
