//! The behaviour-cloning baseline as a stop rule: rotate back once the policy's probability
//! on the current window, for the plan's target, exceeds its threshold (0.5). It runs no PWP
//! (the estimate stays 0) and needs no overpour calibration.

use super::RuleError;
use crate::bc::{BcModel, BcPolicy};
use robocap_controller::{
    ControlConfig, Controller, Decision, Phase, Reading, Reason, StopPlan, StopQuery, StopRule,
    Window,
};

/// The policy, its substance row and the target it pours to.
pub struct BcRule {
    policy: BcPolicy,
    substance_row: usize,
    target_g: f32,
    /// The highest probability read since the last decision (a tick may complete several
    /// frames after a stalled delivery; any of them saying "back" is enough).
    pending: Option<f32>,
}

impl BcRule {
    /// The rule for one pour of `target_g` grams of `substance`.
    pub fn new(model: &BcModel, substance: &str, target_g: f64) -> Result<BcRule, RuleError> {
        if !(target_g.is_finite() && target_g > 0.0) {
            return Err(RuleError::Target(target_g));
        }
        let substance_row =
            model
                .card
                .substance_row(substance)
                .ok_or_else(|| RuleError::UnknownSubstance {
                    model: "BC model",
                    substance: substance.to_owned(),
                    known: model.card.substances.join(", "),
                })?;
        let policy = BcPolicy::new(model.clone())?;
        Ok(BcRule {
            policy,
            substance_row,
            target_g: target_g as f32,
            pending: None,
        })
    }
}

impl StopRule for BcRule {
    fn warm(&self) -> f32 {
        self.policy.warm()
    }

    fn begin(&mut self, _rest: &Window) {
        self.pending = None;
    }

    fn read(&mut self, window: &Window, phase: Phase, _tilt_deg: f32) -> Reading {
        if phase != Phase::Forward {
            return Reading::default();
        }
        let p = self
            .policy
            .rotate_back_probability(window, self.substance_row, self.target_g);
        if !p.is_finite() {
            return Reading {
                pwp: None,
                not_finite: true,
            };
        }
        self.pending = Some(self.pending.map_or(p, |q| q.max(p)));
        Reading::default()
    }

    fn decide(&mut self, q: &StopQuery) -> Decision {
        match self.pending.take() {
            Some(probability) if probability > self.policy.threshold() => Decision::RotateBack {
                reason: Reason::PolicyBack { probability },
                estimate_g: q.estimate_g,
            },
            _ => Decision::Continue,
        }
    }
}

/// A controller for one pour of `target_g` of `substance` that rotates back when `model`'s
/// policy says so ([`BcRule`]).
pub fn bc_controller(
    model: &BcModel,
    substance: &str,
    target_g: f64,
    cfg: ControlConfig,
) -> Result<Controller, RuleError> {
    let rule = BcRule::new(model, substance, target_g)?;
    Ok(Controller::new(
        cfg,
        StopPlan::at_target(target_g),
        Box::new(rule),
    )?)
}
