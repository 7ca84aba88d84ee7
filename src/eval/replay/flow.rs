//! The measured/modelled split of a replayed pour: what a recording says before any stop
//! ([`RecordingFacts`]), what a rotate-back begun at `t_stop` would have weighed
//! ([`StopOutcome`]: the scale up to `t_stop + d`, measured; the outflow while the wrist comes
//! back, modelled) and the modelled arrivals over time, for the plots ([`modelled_curve`]).

use super::ReplayConfig;
use crate::dataset::Trial;
use crate::feed::replay::WristAngle;
use serde::Serialize;

/// What a recording says before any stop: its tare, total and flow onset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RecordingFacts {
    /// Median scale reading over the first [`ReplayConfig::tare_s`], g.
    pub tare_g: f64,
    /// Last scale reading less the tare, g.
    pub total_g: f64,
    /// First scale sample from which the scale stays more than
    /// [`ReplayConfig::onset_rise_g`] above the tare, s; `None`: it never rises for good.
    pub onset_scale_s: Option<f64>,
}

/// The facts of `trial`; `None` without a (non-empty) weight series.
pub fn recording_facts(trial: &Trial, cfg: &ReplayConfig) -> Option<RecordingFacts> {
    let w = trial.weight.as_ref().filter(|w| !w.is_empty())?;
    let t0 = w.t_s[0];
    let mut early: Vec<f64> = w
        .t_s
        .iter()
        .zip(&w.grams)
        .filter(|(t, _)| **t <= t0 + cfg.tare_s)
        .map(|(_, g)| *g)
        .collect();
    early.sort_by(f64::total_cmp);
    let tare_g = early[early.len() / 2];
    // The rise that lasts: the sample after the last one within `onset_rise_g` of the tare
    // (the scale's noise, +-0.6 g in the authors' pours, crosses a fixed level early).
    let onset_scale_s = match w.grams.iter().rposition(|g| g - tare_g <= cfg.onset_rise_g) {
        Some(last) => w.t_s.get(last + 1).copied(),
        None => Some(t0),
    };
    Some(RecordingFacts {
        tare_g,
        total_g: w.grams[w.grams.len() - 1] - tare_g,
        onset_scale_s,
    })
}

/// The pour's weight after a stop: measured part, modelled part, and the tracking view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StopOutcome {
    /// Scale at `t_stop`, less the tare, g.
    pub w_at_stop_g: f64,
    /// What the scale shows arriving within the fall delay after `t_stop`, g.
    pub in_flight_g: f64,
    /// `w_at_stop + in_flight` = `W(t_stop + d) - tare`: what had left the cup, g.
    pub measured_g: f64,
    /// The scale's slope at `t_stop + d`: the outflow rate at `t_stop`, g/s.
    pub flow_rate_g_s: f64,
    /// The wrist at `t_stop`, deg.
    pub angle_at_stop_deg: f64,
    /// The wrist when the flow began (`t_onset - d`), deg; `None`: the scale never rose.
    pub onset_angle_deg: Option<f64>,
    /// Time to rotate back from the stop angle to the onset angle, s.
    pub back_s: f64,
    /// `flow_rate * back_s / 2`, g.
    pub modelled_uncapped_g: f64,
    /// The same, at most what the recording still had to pour (`total - measured`), g.
    pub modelled_g: f64,
    /// Whether the cap applied (the cup would have emptied while coming back).
    pub capped: bool,
    /// `measured + modelled`, g.
    pub final_g: f64,
    /// `estimate at t_stop - measured`: the PWP's tracking error at the decision, g.
    pub tracking_error_g: f64,
}

/// The outcome of a rotate-back begun at `stop_s` (recording time) with the estimate at
/// `estimate_g`; see the module documentation.
pub fn stop_outcome(
    trial: &Trial,
    facts: &RecordingFacts,
    angle: &WristAngle,
    stop_s: f64,
    estimate_g: f64,
    cfg: &ReplayConfig,
) -> StopOutcome {
    let d = cfg.fall_delay_s;
    let w = |t: f64| trial.weight_at(t).unwrap_or(facts.tare_g) - facts.tare_g;
    let w_at_stop_g = w(stop_s);
    let measured_g = w(stop_s + d);
    let h = cfg.rate_half_window_s;
    let flow_rate_g_s = ((w(stop_s + d + h) - w(stop_s + d - h)) / (2.0 * h)).max(0.0);
    let angle_at_stop_deg = angle.deg(stop_s);
    let onset_angle_deg = facts.onset_scale_s.map(|t| angle.deg(t - d));
    let back_s = onset_angle_deg.map_or(0.0, |a| {
        (angle_at_stop_deg - a).max(0.0) / cfg.control.back_deg_s
    });
    let modelled_uncapped_g = 0.5 * flow_rate_g_s * back_s;
    let left_g = (facts.total_g - measured_g).max(0.0);
    let modelled_g = modelled_uncapped_g.min(left_g);
    StopOutcome {
        w_at_stop_g,
        in_flight_g: measured_g - w_at_stop_g,
        measured_g,
        flow_rate_g_s,
        angle_at_stop_deg,
        onset_angle_deg,
        back_s,
        modelled_uncapped_g,
        modelled_g,
        capped: modelled_uncapped_g > left_g,
        final_g: measured_g + modelled_g,
        tracking_error_g: estimate_g - measured_g,
    }
}

/// The cumulative modelled arrivals after the stop, `(t, grams)` from `t_stop + d` to
/// `t_stop + d + back_s`: `measured + rate (tau - tau^2 / 2 T)`, capped as the outcome is.
pub fn modelled_curve(o: &StopOutcome, stop_s: f64, fall_delay_s: f64) -> Vec<(f64, f64)> {
    let t = o.back_s;
    let steps = 20;
    (0..=steps)
        .map(|k| {
            let tau = t * k as f64 / steps as f64;
            let g = if t > 0.0 {
                o.flow_rate_g_s * (tau - tau * tau / (2.0 * t))
            } else {
                0.0
            };
            (
                stop_s + fall_delay_s + tau,
                o.measured_g + g.min(o.modelled_g),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::tests::ramp;
    use super::*;
    use crate::feed::replay::TiltProfile;

    #[test]
    fn measured_and_modelled_parts_of_a_ramp() {
        let trial = ramp();
        let cfg = ReplayConfig::default();
        let facts = recording_facts(&trial, &cfg).unwrap();
        assert!((facts.tare_g - 0.3).abs() < 1e-12);
        assert!((facts.total_g - 150.0).abs() < 1e-9);
        // The first sample more than 1 g above the tare: 5.02 s or 5.03 s (rounding).
        let onset = facts.onset_scale_s.unwrap();
        assert!((5.015..5.035).contains(&onset), "{onset}");
        let angle = WristAngle::Profile(TiltProfile::default());
        let o = stop_outcome(&trial, &facts, &angle, 6.0, 55.0, &cfg);
        assert!((o.w_at_stop_g - 50.0).abs() < 1e-9);
        assert!((o.measured_g - 60.0).abs() < 1e-9);
        assert!((o.in_flight_g - 10.0).abs() < 1e-9);
        assert!((o.flow_rate_g_s - 50.0).abs() < 1e-6);
        // From 52.65 deg back to the angle at onset - 0.2 s at 30 deg/s.
        let back = (9.0 * 5.85 - 9.0 * (onset - 0.2 - 0.15)) / 30.0;
        assert!((o.back_s - back).abs() < 1e-9, "{}", o.back_s);
        assert!((o.modelled_g - 25.0 * back).abs() < 1e-6);
        assert!((o.final_g - o.measured_g - o.modelled_g).abs() < 1e-12);
        assert!((o.tracking_error_g + 5.0).abs() < 1e-9);
        assert!(!o.capped);
        let curve = modelled_curve(&o, 6.0, 0.2);
        assert!((curve[0].1 - 60.0).abs() < 1e-9);
        assert!((curve.last().unwrap().1 - o.final_g).abs() < 1e-9);

        // Late: only 5 g left in the recording, the modelled part is capped there.
        let o = stop_outcome(&trial, &facts, &angle, 7.7, 140.0, &cfg);
        assert!(o.capped && (o.final_g - 150.0).abs() < 1e-9, "{o:?}");
    }
}
