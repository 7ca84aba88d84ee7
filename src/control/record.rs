//! A pour as it is kept: every tick's record and every scale reading, turned into a trial in the
//! dataset layout (so that what a lab pours can train the next model) and a plot of the pour.
//!
//! Both runners fill a [`PourLog`]; the real-time runner from its telemetry ring on the
//! recorder thread, the lockstep runner directly.

use super::phase::Phase;
use super::tick::{Outcome, TickRecord};
use crate::dataset::{
    ArmPhase, ArmSeries, Capacitance, Trial, TrialMeta, WeightSeries, ELECTRODES,
};
use crate::plot::{save_grid_png, LinePlot, Series};
use anyhow::Result;
use serde_json::{json, Value};
use std::path::Path;

/// Everything recorded during one pour.
#[derive(Debug, Clone, Default)]
pub struct PourLog {
    /// One per tick, in order.
    pub ticks: Vec<TickRecord>,
    /// Scale readings: (seconds on the ticks' clock, grams).
    pub scale: Vec<(f64, f64)>,
}

/// What the trial's `meta.json` says about the pour beyond its records.
#[derive(Debug, Clone)]
pub struct PourFacts {
    pub substance: String,
    pub container: String,
    pub fill_g: Option<f64>,
    pub outcome: Outcome,
    /// The final weight on the scale, g (see [`PourLog::settled_scale_g`]).
    pub measured_g: Option<f64>,
    /// On the simulator: the true grams poured (landed plus in flight).
    pub true_g: Option<f64>,
    /// Anything else worth keeping (the model, the calibration, the runner, latencies).
    pub extra: serde_json::Map<String, Value>,
}

/// Readings in the last this-many seconds are averaged for the final weight.
const SETTLED_SPAN_S: f64 = 0.5;

impl PourLog {
    /// A log with room for `seconds` of ticks (so that the recorder does not reallocate
    /// during an ordinary pour).
    pub fn with_capacity_s(seconds: f64) -> PourLog {
        let ticks = (seconds * 100.0).ceil() as usize;
        PourLog {
            ticks: Vec::with_capacity(ticks),
            scale: Vec::with_capacity(ticks / 5),
        }
    }

    /// The scale's final weight: the median of the readings in the last 0.5 s; `None`
    /// without readings.
    pub fn settled_scale_g(&self) -> Option<f64> {
        let end = self.scale.last()?.0;
        let mut last: Vec<f64> = self
            .scale
            .iter()
            .filter(|(t, _)| *t >= end - SETTLED_SPAN_S)
            .map(|&(_, g)| g)
            .collect();
        last.sort_by(f64::total_cmp);
        Some(last[last.len() / 2])
    }

    /// Whether any tick carried a frame (a trial needs capacitance).
    pub fn has_frames(&self) -> bool {
        self.framed().next().is_some()
    }

    /// The ticks that carry a frame (both jaws had spoken).
    fn framed(&self) -> impl Iterator<Item = &TickRecord> {
        self.ticks.iter().filter(|r| r.newest_sample_ns != 0)
    }

    /// The pour as a trial: `capacitance.csv` from the frames the window received (with the
    /// estimate, the phase and the jaws' freshness as extra columns), `weight.csv` from the
    /// scale, `arm.csv` from the reported tilt, `meta.json` from `facts`.
    pub fn to_trial(&self, id: &str, facts: &PourFacts) -> Trial {
        let framed: Vec<&TickRecord> = self.framed().collect();
        let t0 = framed.first().map_or(0.0, |r| r.t_s);
        let t_s: Vec<f64> = framed.iter().map(|r| round_s(r.t_s - t0)).collect();
        let counts: Vec<[f32; ELECTRODES]> =
            framed.iter().map(|r| r.counts.map(f32::from)).collect();
        let mut capacitance = Capacitance::new(t_s.clone(), counts);
        let column = |f: &dyn Fn(&TickRecord) -> String| framed.iter().map(|r| f(r)).collect();
        capacitance
            .extra
            .push("estimate_g", column(&|r| format!("{:.3}", r.estimate_g)));
        capacitance.extra.push(
            "dw_g",
            column(&|r| r.pwp.map_or(String::new(), |p| format!("{:.4}", p.dw_g))),
        );
        capacitance
            .extra
            .push("phase", column(&|r| r.phase.name().to_owned()));
        for jaw in 0..2 {
            capacitance.extra.push(
                format!("fresh{jaw}"),
                column(&|r| u8::from(r.fresh[jaw]).to_string()),
            );
        }

        let weight = (!self.scale.is_empty()).then(|| {
            WeightSeries::new(
                self.scale.iter().map(|&(t, _)| round_s(t - t0)).collect(),
                self.scale.iter().map(|&(_, g)| g).collect(),
            )
        });

        let reported: Vec<&&TickRecord> =
            framed.iter().filter(|r| r.tilt_deg.is_finite()).collect();
        let arm = (!reported.is_empty()).then(|| {
            let mut arm = ArmSeries {
                t_s: reported.iter().map(|r| round_s(r.t_s - t0)).collect(),
                angle_deg: reported.iter().map(|r| r.tilt_deg).collect(),
                phase: reported
                    .iter()
                    .map(|r| match r.phase {
                        Phase::Forward => Some(ArmPhase::Forward),
                        Phase::Back | Phase::Aborting => Some(ArmPhase::Back),
                        _ => None,
                    })
                    .collect(),
                extra: Default::default(),
            };
            arm.extra.push(
                "command_deg_s",
                reported
                    .iter()
                    .map(|r| format!("{:.3}", r.command_deg_s))
                    .collect(),
            );
            arm
        });

        let o = &facts.outcome;
        let mut meta = TrialMeta::new(&facts.substance, &facts.container);
        meta.fill_g = facts.fill_g;
        meta.target_g = Some(o.plan.target_g);
        meta.stop_s = o.stop_s.map(|s| round_s(s - t0));
        meta.final_g = facts.measured_g;
        let extra = &mut meta.extra;
        extra.insert("outcome".into(), json!(o.phase.name()));
        if let Some(f) = o.fault {
            extra.insert(
                "fault".into(),
                json!({"kind": f.kind(), "message": f.to_string()}),
            );
        }
        extra.insert("stop_weight_g".into(), json!(o.plan.stop_weight_g));
        extra.insert("estimate_at_stop_g".into(), json!(o.estimate_at_stop_g));
        extra.insert("final_estimate_g".into(), json!(o.final_estimate_g));
        if let Some(g) = facts.true_g {
            extra.insert("true_g".into(), json!(g));
        }
        let transitions: Vec<Value> = self
            .ticks
            .iter()
            .filter_map(|r| r.transition)
            .map(|t| {
                json!({"t_s": round_s(t.t_s - t0), "from": t.from.name(), "to": t.to.name(),
                       "reason": t.reason.to_string()})
            })
            .collect();
        extra.insert("transitions".into(), Value::Array(transitions));
        extra.insert("jaw_frames_missed".into(), json!(o.jaw_missed));
        extra.insert("jaw_ticks_held".into(), json!(o.jaw_held));
        for (k, v) in &facts.extra {
            extra.insert(k.clone(), v.clone());
        }

        Trial {
            id: id.to_owned(),
            meta,
            capacitance,
            weight,
            arm,
        }
    }

    /// The pour at a glance: estimate, scale, stop weight and target over time; the tilt and
    /// its command below.
    pub fn save_plot(&self, path: &Path, title: &str, outcome: &Outcome) -> Result<()> {
        let est: Vec<(f64, f64)> = self.framed().map(|r| (r.t_s, r.estimate_g)).collect();
        let mut grams = LinePlot::new(title, "time (s)", "grams")
            .series(Series::line("PWP estimate", est))
            .series(Series::points("scale", self.scale.clone()))
            .hline(outcome.plan.target_g, "target")
            .hline(outcome.plan.stop_weight_g, "stop weight");
        if let Some(s) = outcome.stop_s {
            let top = outcome.plan.target_g * 1.1;
            grams = grams.series(Series::dashed("rotate-back", vec![(s, 0.0), (s, top)]));
        }
        let tilt: Vec<(f64, f64)> = self
            .framed()
            .filter(|r| r.tilt_deg.is_finite())
            .map(|r| (r.t_s, r.tilt_deg))
            .collect();
        let cmd: Vec<(f64, f64)> = self.framed().map(|r| (r.t_s, r.command_deg_s)).collect();
        let arm = LinePlot::new("wrist", "time (s)", "deg, deg/s")
            .series(Series::line("tilt (deg)", tilt))
            .series(Series::dashed("command (deg/s)", cmd));
        save_grid_png(path, &[grams, arm], 1, (1000, 900))
    }
}

/// Times to the microsecond, so the CSVs do not carry float noise.
fn round_s(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}
