//! Where a recording's wrist was: `arm.csv`'s `angle_deg` when the trial has one, else the
//! known tilt of the recordings without it (the authors' pours). The replay feed, the PWP's
//! offline predictions and its trainer read the angle of a sample from here.

use super::{ArmSeries, Trial};
use serde::Serialize;

/// The wrist motion of a recording without `arm.csv`: still until `start_s`, then `deg_s`
/// until `max_deg`, then held.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TiltProfile {
    /// When the tilt begins, s.
    pub start_s: f64,
    /// Tilt speed, deg/s.
    pub deg_s: f64,
    /// Where the tilt holds, deg.
    pub max_deg: f64,
}

impl Default for TiltProfile {
    /// The authors' 40 pours (docs/sim.md, "Timing of a pour").
    fn default() -> Self {
        TiltProfile {
            start_s: 0.15,
            deg_s: 9.0,
            max_deg: 123.5,
        }
    }
}

impl TiltProfile {
    /// Tilt at `t_s`, deg.
    pub fn angle_deg(&self, t_s: f64) -> f64 {
        ((t_s - self.start_s).max(0.0) * self.deg_s).min(self.max_deg)
    }
}

/// Where a trial's wrist angle comes from.
#[derive(Debug, Clone, Copy)]
pub enum WristAngle<'a> {
    /// `arm.csv`'s `angle_deg`, linearly interpolated, held beyond its ends.
    Recorded(&'a ArmSeries),
    /// No `arm.csv`: the recording's known motion.
    Profile(TiltProfile),
}

impl WristAngle<'_> {
    /// The angle of `trial`: its `arm.csv` when it has a non-empty one, else `profile`.
    pub fn of(trial: &Trial, profile: TiltProfile) -> WristAngle<'_> {
        match &trial.arm {
            Some(a) if !a.is_empty() => WristAngle::Recorded(a),
            _ => WristAngle::Profile(profile),
        }
    }

    /// `arm.csv` or `profile`.
    pub fn source(&self) -> &'static str {
        match self {
            WristAngle::Recorded(_) => "arm.csv",
            WristAngle::Profile(_) => "profile",
        }
    }

    /// Tilt at `t_s`, deg.
    pub fn deg(&self, t_s: f64) -> f64 {
        match self {
            WristAngle::Profile(p) => p.angle_deg(t_s),
            WristAngle::Recorded(a) => interpolate(&a.t_s, &a.angle_deg, t_s),
        }
    }
}

/// Linear interpolation of `ys` over increasing `ts`, held beyond the ends (`ts` non-empty).
fn interpolate(ts: &[f64], ys: &[f64], t: f64) -> f64 {
    let n = ts.len().min(ys.len());
    if t <= ts[0] || n == 1 {
        return ys[0];
    }
    if t >= ts[n - 1] {
        return ys[n - 1];
    }
    let hi = ts[..n].partition_point(|&x| x <= t);
    let (t0, t1, y0, y1) = (ts[hi - 1], ts[hi], ys[hi - 1], ys[hi]);
    y0 + (y1 - y0) * (t - t0) / (t1 - t0)
}
