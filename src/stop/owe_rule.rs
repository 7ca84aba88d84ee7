//! The paper's stop rule: rotate back once the PWP's estimate reaches the overpour plan's stop
//! weight; with a flow-aware calibration (`c3 != 0`, [`OweRule::with_flow`]), the stop weight
//! at the flow the controller sees at that tick.

use super::owe::{OweCalibration, OweCoefficients};
use super::RuleError;
use crate::pwp::{rest_level, PastSamples, PwpPredictor, WindowContext};
use robocap_controller::{
    ControlConfig, Controller, Decision, Phase, Reading, StopPlan, StopQuery, StopRule, Window,
    ELECTRODES, WINDOW_LEN, WINDOW_SAMPLES,
};

/// Rotate back once the PWP's estimate, plus what a stalled delivery most likely holds,
/// reaches the plan's stop weight (or, with a flow term, the stop weight at the current flow).
pub struct OweRule {
    predictor: PwpPredictor,
    substance_row: usize,
    /// The samples of this pour so far (the resting window, then each frame read), for a
    /// model that reads the history before its window; sized at construction.
    past: PastSamples,
    /// The context handed to the model, rebuilt in place each frame.
    context: WindowContext,
    /// The calibration's flow term, when it has one: the stop weight follows the flow.
    flow: Option<FlowStop>,
}

/// What a flow-aware decision needs, copied out of the calibration at construction.
#[derive(Debug, Clone, Copy)]
struct FlowStop {
    coefficients: OweCoefficients,
    /// The flows the fit saw, g/s: the flow is read within them.
    range_g_s: Option<[f64; 2]>,
    /// The smallest estimate the fit saw (`fit_range_g`'s lower end), g: the least stop
    /// weight the rule acts on, or the plan's where that is lower.
    fit_lo_g: Option<f64>,
}

impl FlowStop {
    /// The stop weight for the query's target at its flow; the plan's when the polynomial has
    /// no root there; never below the smallest estimate the fit saw (or the plan's stop
    /// weight, if lower). Early in every pour the estimate is small while the flow still
    /// rises, a corner of (x, r) no fit point came from, and the rule asks the polynomial
    /// there on every tick: with a negative `c3` it would put the stop weight near 0 and
    /// rotate back at once, which cannot be undone. Above, the stop weight is left free: an
    /// estimate only gets there by pouring on, and the plan already accepts stop weights past
    /// the fitted range.
    fn stop_weight_g(&self, q: &StopQuery) -> f64 {
        // max/min, not clamp: a calibration built in code may hold any range, and the
        // control thread must not panic on it.
        let flow = match self.range_g_s {
            Some([lo, hi]) => q.flow_g_s.max(lo).min(hi),
            None => q.flow_g_s,
        };
        let stop = self
            .coefficients
            .stop_weight_g(q.plan.target_g, flow)
            .unwrap_or(q.plan.stop_weight_g);
        match self.fit_lo_g {
            Some(lo) => stop.max(lo.min(q.plan.stop_weight_g)),
            None => stop,
        }
    }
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
            flow: None,
        })
    }

    /// The rule for a pour planned with `calibration` (its plan `calibration.plan(target)`):
    /// with a flow term (`c3 != 0`) it rotates back once the estimate reaches the stop weight
    /// for the plan's target at the flow of the moment ([`StopQuery::flow_g_s`], read within
    /// the calibration's `flow_range_g_s`; the plan's stop weight where the polynomial has no
    /// root; never below the smallest estimate of `fit_range_g`, or the plan's stop weight if
    /// lower); without one it decides exactly as [`OweRule::new`]'s rule does.
    pub fn with_flow(mut self, calibration: &OweCalibration) -> OweRule {
        self.flow = calibration.has_flow().then(|| FlowStop {
            coefficients: calibration.coefficients(),
            range_g_s: calibration.flow_range_g_s,
            fit_lo_g: calibration.fit_range_g.map(|[lo, _]| lo),
        });
        self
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
        match &self.flow {
            None => q.stop_weight_decision(),
            Some(flow) => q.decision_at(flow.stop_weight_g(q)),
        }
    }
}

/// A controller that pours as the paper does: `predictor` (its substance row
/// `substance_row`) estimates, `plan` says where to rotate back (a fixed stop weight: what
/// `robocap collect-owe`'s uncorrected pours need). A pour planned with a calibration uses
/// [`owe_controller_with`].
pub fn owe_controller(
    cfg: ControlConfig,
    plan: StopPlan,
    predictor: PwpPredictor,
    substance_row: usize,
) -> Result<Controller, RuleError> {
    let rule = OweRule::new(predictor, substance_row)?;
    Ok(Controller::new(cfg, plan, Box::new(rule))?)
}

/// The controller of a pour planned with `calibration` (`plan` being
/// `calibration.plan(target)`): the paper's rule on `plan` when the calibration has no flow
/// term, the flow-aware rule ([`OweRule::with_flow`]) when it has one.
pub fn owe_controller_with(
    cfg: ControlConfig,
    plan: StopPlan,
    calibration: &OweCalibration,
    predictor: PwpPredictor,
    substance_row: usize,
) -> Result<Controller, RuleError> {
    let rule = OweRule::new(predictor, substance_row)?.with_flow(calibration);
    Ok(Controller::new(cfg, plan, Box::new(rule))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Capacitance, Trial, TrialMeta};
    use crate::eval::crossval::tests::{card, constant_model};
    use crate::eval::replay::replay_control_config;
    use crate::feed::replay::{ReplayFeed, StopKind, StopReplay, TiltProfile, WristAngle};
    use robocap_controller::Reason;

    /// 10 s of resting counts with a little noise (constant ones would be a stuck electrode).
    fn still_cup() -> Trial {
        let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.01).collect();
        Trial {
            id: "w".into(),
            meta: TrialMeta::new("water", "pp"),
            capacitance: Capacitance::new(
                t.clone(),
                (0..t.len())
                    .map(|i| core::array::from_fn(|e| (600 + (i * 7 + e * 3) % 5) as f32))
                    .collect(),
            ),
            weight: None,
            arm: None,
        }
    }

    /// A pour to 20 g by a PWP that reads `dw_g` in every window (a flow of 10 `dw_g` g/s),
    /// stopped as `cal` says, through the controller's replay feed; and the stop's reason.
    fn pour(dw_g: f32, cal: &OweCalibration) -> (StopReplay, Reason) {
        let model = constant_model(card(&["water"], &[], &[]), [dw_g, 30.0, 30.0]);
        let mut controller = owe_controller_with(
            replay_control_config(),
            cal.plan(20.0).unwrap(),
            cal,
            PwpPredictor::new(model, 1),
            0,
        )
        .unwrap();
        let trial = still_cup();
        let angle = WristAngle::of(&trial, TiltProfile::default());
        let mut feed = ReplayFeed::new(&trial, &angle);
        robocap_controller::run(&mut controller, &mut feed);
        let reason = controller
            .transitions()
            .iter()
            .find(|t| t.from == Phase::Forward)
            .expect("the pour rotated back")
            .reason;
        let r = feed.finish(&controller);
        assert_eq!(r.kind, StopKind::StopWeight, "{r:?}");
        assert_eq!(controller.outcome().flow_at_stop_g_s, r.flow_at_stop_g_s);
        (r, reason)
    }

    #[test]
    fn a_flow_term_rotates_back_earlier_at_a_higher_flow() {
        let plain = OweCalibration::new("water", [0.0; 3]);
        // 0.25 g more overpour per g/s of flow, planned at 10 g/s: 17.5 g at 10 g/s, 15 g at
        // 20 g/s.
        let flow = OweCalibration::new("water", [0.0; 3]).with_flow(0.25, 10.0, None);
        assert!((flow.plan(20.0).unwrap().stop_weight_g - 17.5).abs() < 1e-9);

        let (slow, why) = pour(1.0, &flow);
        let Reason::StopWeight {
            stop_weight_g,
            flow_g_s,
            ..
        } = why
        else {
            panic!("{why:?}")
        };
        assert!((flow_g_s - 10.0).abs() < 1e-3, "{flow_g_s}");
        assert!((stop_weight_g - 17.5).abs() < 1e-3, "{stop_weight_g}");
        assert!((slow.flow_at_stop_g_s.unwrap() - flow_g_s).abs() < 1e-12);

        let (fast, why) = pour(2.0, &flow);
        let Reason::StopWeight {
            stop_weight_g,
            flow_g_s,
            ..
        } = why
        else {
            panic!("{why:?}")
        };
        assert!((flow_g_s - 20.0).abs() < 1e-3, "{flow_g_s}");
        assert!((stop_weight_g - 15.0).abs() < 1e-3, "{stop_weight_g}");
        assert_eq!(fast.stop_weight_at_stop_g, Some(stop_weight_g));
        // At the higher flow it rotates back at a lower estimate...
        let (x_slow, x_fast) = (
            slow.estimate_at_stop_g.unwrap(),
            fast.estimate_at_stop_g.unwrap(),
        );
        assert!(
            (14.99..15.3).contains(&x_fast) && (17.49..17.7).contains(&x_slow),
            "{x_fast} {x_slow}"
        );
        // ... and earlier than the same flow without the flow term, which waits for 20 g.
        let (plain_fast, why) = pour(2.0, &plain);
        assert!(matches!(why, Reason::StopWeight { stop_weight_g, .. } if stop_weight_g == 20.0));
        assert!(fast.stop_s.unwrap() < plain_fast.stop_s.unwrap() - 0.2);
        assert!(plain_fast.estimate_at_stop_g.unwrap() >= 20.0);
        // Without a flow term the flow is still measured and recorded.
        assert!((plain_fast.flow_at_stop_g_s.unwrap() - 20.0).abs() < 1e-3);
    }

    #[test]
    fn the_flow_aware_stop_weight_never_falls_below_what_the_fit_saw() {
        // 40 g - 2 g per g/s: at the 10 g/s this PWP reads, 20 g would follow, so a 20 g
        // target's stop weight at that flow is 0; the plan (at 15 g/s) says 10 g.
        let bare = OweCalibration::new("water", [40.0, 0.0, 0.0]).with_flow(-2.0, 15.0, None);
        assert!((bare.plan(20.0).unwrap().stop_weight_g - 10.0).abs() < 1e-9);
        assert_eq!(bare.stop_weight_at(20.0, 10.0), Some(0.0));
        let (at_once, why) = pour(1.0, &bare);
        assert!(at_once.estimate_at_stop_g.unwrap() < 0.5, "{at_once:?}");
        assert!(matches!(why, Reason::StopWeight { stop_weight_g, .. } if stop_weight_g == 0.0));
        // Fitted on estimates from 8 g: it waits for them.
        let mut fitted = bare.clone();
        fitted.fit_range_g = Some([8.0, 30.0]);
        let (floor, why) = pour(1.0, &fitted);
        assert!(matches!(why, Reason::StopWeight { stop_weight_g, .. } if stop_weight_g == 8.0));
        assert!(
            (8.0..8.2).contains(&floor.estimate_at_stop_g.unwrap()),
            "{floor:?}"
        );
        // A plan below the fitted range lowers the floor to itself.
        fitted.fit_range_g = Some([12.0, 30.0]);
        let (plan_floor, why) = pour(1.0, &fitted);
        assert!(matches!(why, Reason::StopWeight { stop_weight_g, .. } if stop_weight_g == 10.0));
        assert!((10.0..10.2).contains(&plan_floor.estimate_at_stop_g.unwrap()));
    }
}
