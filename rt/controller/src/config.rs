//! The settings of a pour: motion, limits and fault thresholds. Every field has the default a
//! lab would start from; a `[control]` table in robocap.toml overrides any of them.

use serde::{Deserialize, Serialize};

/// A `[control]` setting that makes no sense; the message names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A number outside the interval it must lie in.
    #[error("control.{field} must be a number in {interval}, got {value}")]
    OutOfRange {
        /// The field, as in robocap.toml.
        field: &'static str,
        /// The interval, written out (`(0, 360]`).
        interval: String,
        /// What was given.
        value: f64,
    },
    /// Two settings that contradict each other.
    #[error("control.{field} {value} must be below {other} ({limit})")]
    NotBelow {
        /// The field that must be smaller.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The field it must be below.
        other: &'static str,
        /// That field's value.
        limit: f64,
    },
}

/// Longest time any `control` duration may be, s (a day: far above any pour or
/// `bench-loop` run, far below what overflows a tick count or a `Duration`).
pub const MAX_SECONDS: f64 = 86_400.0;

/// How the controller pours and when it gives up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Forward tilt speed of the wrist, deg/s (the paper: 9).
    pub forward_deg_s: f64,
    /// Rotate-back speed, deg/s. The overpour calibration holds for this speed only.
    pub back_deg_s: f64,
    /// Largest tilt from the starting angle, deg; reaching it starts rotate-back (after
    /// `hold_at_max_s`).
    pub max_angle_deg: f64,
    /// How long the wrist holds still at `max_angle_deg` before rotating back, s: 0 for a pour
    /// (the largest tilt is a limit), a few seconds for recording the paper's training pours
    /// (tilt to 123.5 deg, hold while the rest flows out; `robocap record`).
    pub hold_at_max_s: f64,
    /// Longest forward pour, s; reaching it starts rotate-back.
    pub pour_time_limit_s: f64,
    /// After rotate-back, how long to wait for the last drops before the pour is done, s.
    pub settle_s: f64,
    /// How long each velocity command stays in force, s: if robocap stalls, the arm stops by
    /// itself this long after the last command.
    pub command_duration_s: f64,
    /// Rotate-back is complete within this angle of the start, deg.
    pub back_tolerance_deg: f64,
    /// Shortest wait before pouring, s: the sensors settle, and the real-time runner locks its
    /// tick grid onto the sensors' phase meanwhile.
    pub ready_min_s: f64,
    /// Longest wait for both jaws, a full window and an arm report before pouring, s.
    pub start_timeout_s: f64,
    /// A jaw that delivers no frame for this long is a fault, s. Late but complete
    /// deliveries are caught up from their stamps and, while one is stalled, the stop decision
    /// extrapolates at the flow last seen; so this bounds the grams that flow unseen. In the
    /// authors' 40 real pours, 0.4 s at the fastest flow is at most 47 g, extrapolated with a
    /// median error of 3.8 g (p99 15.5 g) should the stop fall inside the silence
    /// (docs/control.md); host stalls of 50-300 ms are what a loaded PC's tty path produces.
    pub jaw_timeout_s: f64,
    /// A jaw's stream may have a hole (frames lost on the way, or rejected as implausible) of
    /// at most this long, s; it is bridged by interpolation. Longer is a fault. One window
    /// (0.1 s): a bridged window still has real samples at both ends. Two garbage bursts close
    /// together cost up to six frames (seen with 2 % of frames hit).
    pub max_gap_s: f64,
    /// Largest change of one electrode in one 10 ms frame, counts; a sample that moves more
    /// (and is not confirmed by the next) is rejected as garbage. The 40 real pours never
    /// exceed 64.
    pub max_step_counts: u16,
    /// An arm that reports nothing for this long is a fault, s: while pouring it is rotated
    /// back by dead reckoning (it still acknowledges commands), afterwards it is noted.
    pub arm_timeout_s: f64,
    /// While moving, an arm that acknowledges no command issued in this long is stalled, s
    /// (it stops by itself once the last command's duration runs out).
    pub arm_ack_timeout_s: f64,
    /// Counts below are implausible (0 is a broken read): such a sample is a gap, a run of
    /// them longer than `max_gap_s` a fault.
    pub counts_min: u16,
    /// Counts above are implausible (65535 is touchRead's overflow).
    pub counts_max: u16,
    /// An electrode whose fresh samples repeat one count this long is stuck, s (the 40 real
    /// pours never repeat a count for more than 0.34 s).
    pub stuck_s: f64,
    /// Longest rotate-back after a fault before the arm is stopped where it is, s.
    pub abort_back_limit_s: f64,
    /// Joint 7's angle with the container upright, deg (as the arm reports it). Tilts are
    /// measured from it, and a pour starts only within `start_tolerance_deg` of it.
    pub upright_deg: f64,
    /// How far from upright the wrist may be for a pour to start, deg.
    pub start_tolerance_deg: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            forward_deg_s: 9.0,
            back_deg_s: 30.0,
            max_angle_deg: 123.5,
            hold_at_max_s: 0.0,
            pour_time_limit_s: 30.0,
            settle_s: 3.0,
            command_duration_s: 0.1,
            back_tolerance_deg: 1.0,
            ready_min_s: 0.5,
            start_timeout_s: 3.0,
            jaw_timeout_s: 0.4,
            max_gap_s: 0.1,
            max_step_counts: 120,
            arm_timeout_s: 0.3,
            arm_ack_timeout_s: 0.25,
            counts_min: 1,
            counts_max: 65_000,
            stuck_s: 1.5,
            abort_back_limit_s: 10.0,
            upright_deg: 0.0,
            start_tolerance_deg: 2.0,
        }
    }
}

impl ControlConfig {
    /// Checks that every setting makes sense; the message names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        // (field, value, largest accepted). Every number is bounded above as well, so that
        // what validation accepts cannot overflow a tick count or a `Duration` later.
        let positive = [
            ("forward_deg_s", self.forward_deg_s, 360.0),
            ("back_deg_s", self.back_deg_s, 360.0),
            ("max_angle_deg", self.max_angle_deg, 180.0),
            ("pour_time_limit_s", self.pour_time_limit_s, MAX_SECONDS),
            ("command_duration_s", self.command_duration_s, 1.0),
            ("back_tolerance_deg", self.back_tolerance_deg, 90.0),
            ("start_timeout_s", self.start_timeout_s, MAX_SECONDS),
            ("jaw_timeout_s", self.jaw_timeout_s, MAX_SECONDS),
            ("arm_timeout_s", self.arm_timeout_s, MAX_SECONDS),
            ("arm_ack_timeout_s", self.arm_ack_timeout_s, MAX_SECONDS),
            ("stuck_s", self.stuck_s, MAX_SECONDS),
            ("abort_back_limit_s", self.abort_back_limit_s, MAX_SECONDS),
            ("max_gap_s", self.max_gap_s, MAX_SECONDS),
            ("start_tolerance_deg", self.start_tolerance_deg, 90.0),
        ];
        for (name, v, max) in positive {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(out_of_range(name, format!("(0, {max}]"), v));
            }
        }
        if !(self.settle_s.is_finite() && (0.0..=MAX_SECONDS).contains(&self.settle_s)) {
            return Err(out_of_range(
                "settle_s",
                format!("[0, {MAX_SECONDS}]"),
                self.settle_s,
            ));
        }
        if !(self.hold_at_max_s.is_finite() && (0.0..=MAX_SECONDS).contains(&self.hold_at_max_s)) {
            return Err(out_of_range(
                "hold_at_max_s",
                format!("[0, {MAX_SECONDS}]"),
                self.hold_at_max_s,
            ));
        }
        if !(self.ready_min_s.is_finite() && self.ready_min_s >= 0.0) {
            return Err(out_of_range(
                "ready_min_s",
                "[0, start_timeout_s)".into(),
                self.ready_min_s,
            ));
        }
        if self.ready_min_s >= self.start_timeout_s {
            return Err(ConfigError::NotBelow {
                field: "ready_min_s",
                value: self.ready_min_s,
                other: "start_timeout_s",
                limit: self.start_timeout_s,
            });
        }
        if !(self.upright_deg.is_finite() && self.upright_deg.abs() <= 360.0) {
            return Err(out_of_range(
                "upright_deg",
                "[-360, 360] deg".into(),
                self.upright_deg,
            ));
        }
        if self.max_step_counts == 0 {
            return Err(out_of_range(
                "max_step_counts",
                "[1, 65535]".into(),
                f64::from(self.max_step_counts),
            ));
        }
        if self.counts_min >= self.counts_max {
            return Err(ConfigError::NotBelow {
                field: "counts_min",
                value: f64::from(self.counts_min),
                other: "counts_max",
                limit: f64::from(self.counts_max),
            });
        }
        Ok(())
    }
}

fn out_of_range(field: &'static str, interval: String, value: f64) -> ConfigError {
    ConfigError::OutOfRange {
        field,
        interval,
        value,
    }
}
