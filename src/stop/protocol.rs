//! The paper's training protocol as a stop rule that never stops: the wrist tilts forward at a
//! set speed to the largest angle, holds there while the rest flows out, and rotates back
//! (`ControlConfig::max_angle_deg`, `hold_at_max_s`); `robocap record` keeps each such pour
//! as a PWP training trial. Nothing is estimated: the scale is the record's truth.

use robocap_controller::{
    ControlConfig, Controller, Decision, Phase, Reading, StopPlan, StopQuery, StopRule, Window,
};

/// How a training pour moves the wrist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProtocolMotion {
    /// Forward tilt speed, deg/s (the authors' recordings: about 9).
    pub forward_deg_s: f64,
    /// The largest tilt, deg (the authors': 123.5).
    pub max_angle_deg: f64,
    /// How long the wrist holds at the largest tilt, s.
    pub hold_s: f64,
    /// Rotate-back speed, deg/s.
    pub back_deg_s: f64,
}

impl Default for ProtocolMotion {
    /// The authors' recordings: 9 deg/s to 123.5 deg, held until their 20 s recording ended
    /// (about 6 s after the largest tilt was reached), back at this controller's 30 deg/s.
    fn default() -> Self {
        ProtocolMotion {
            forward_deg_s: 9.0,
            max_angle_deg: 123.5,
            hold_s: 6.0,
            back_deg_s: 30.0,
        }
    }
}

/// Slack on the forward phase's time limit beyond the tilt and the hold, s: the wrist starts a
/// few ticks late and the arm reports its angle 10 ms behind.
const TIME_LIMIT_SLACK_S: f64 = 5.0;

impl ProtocolMotion {
    /// `base` moving as this protocol: its speeds, largest tilt and hold, and a forward time
    /// limit that the protocol itself never reaches.
    pub fn control(&self, base: &ControlConfig) -> ControlConfig {
        ControlConfig {
            forward_deg_s: self.forward_deg_s,
            max_angle_deg: self.max_angle_deg,
            hold_at_max_s: self.hold_s,
            back_deg_s: self.back_deg_s,
            pour_time_limit_s: self.max_angle_deg / self.forward_deg_s
                + self.hold_s
                + TIME_LIMIT_SLACK_S,
            ..base.clone()
        }
    }
}

/// The rule of a training pour: it never decides; the largest tilt and the hold end the
/// forward phase.
#[derive(Debug, Default)]
pub struct ProtocolRule;

impl StopRule for ProtocolRule {
    fn begin(&mut self, _rest: &Window) {}

    fn read(&mut self, _window: &Window, _phase: Phase, _tilt_deg: f32) -> Reading {
        Reading::default()
    }

    fn decide(&mut self, _query: &StopQuery) -> Decision {
        Decision::Continue
    }
}

/// A controller that pours by `motion` from `base`'s settings; its plan's target is the fill
/// (everything may flow out).
pub fn protocol_controller(
    motion: &ProtocolMotion,
    base: &ControlConfig,
    fill_g: f64,
) -> Result<Controller, robocap_controller::ConfigError> {
    Controller::new(
        motion.control(base),
        StopPlan::at_target(fill_g),
        Box::new(ProtocolRule),
    )
}
