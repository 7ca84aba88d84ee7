//! The paper's stop rule: rotate back once the PWP's estimate reaches the overpour plan's stop
//! weight.

use super::RuleError;
use crate::pwp::{rest_level, PastSamples, PwpPredictor, WindowContext};
use robocap_controller::{
    ControlConfig, Controller, Decision, Phase, Reading, StopPlan, StopQuery, StopRule, Window,
    ELECTRODES, WINDOW_LEN, WINDOW_SAMPLES,
};

/// Rotate back once the PWP's estimate, plus what a stalled delivery most likely holds,
/// reaches the plan's stop weight.
pub struct OweRule {
    predictor: PwpPredictor,
    substance_row: usize,
    /// The samples of this pour so far (the resting window, then each frame read), for a
    /// model that reads the history before its window; sized at construction.
    past: PastSamples,
    /// The context handed to the model, rebuilt in place each frame.
    context: WindowContext,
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
        let past = PastSamples::new(predictor.history_samples() + WINDOW_SAMPLES);
        let context = WindowContext::at_rest(&[0.0; ELECTRODES]);
        Ok(OweRule {
            predictor,
            substance_row,
            past,
            context,
        })
    }
}

impl StopRule for OweRule {
    fn warm(&self) -> f32 {
        self.predictor.warm()
    }

    fn begin(&mut self, rest: &Window) {
        let level = rest_level(rest);
        self.predictor.set_rest_level(&level);
        self.context = WindowContext::at_rest(&level);
        self.past.clear();
        for sample in rest.chunks_exact(ELECTRODES) {
            self.past.push(sample);
        }
    }

    fn read(&mut self, window: &Window, _phase: Phase, tilt_deg: f32) -> Reading {
        // One read per frame: the window's newest sample is the frame just completed.
        self.past.push(&window[WINDOW_LEN - ELECTRODES..]);
        self.predictor
            .fill_history(&mut self.context, &self.past, WINDOW_SAMPLES);
        self.context.wrist_deg = tilt_deg;
        let out = self
            .predictor
            .predict_with(window, &self.context, self.substance_row);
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
