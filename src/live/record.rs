//! A pour as it is kept: every tick's record and every scale reading, turned into a trial in the
//! dataset layout (so that what a lab pours can train the next model) and a plot of the pour.
//!
//! Both runners fill a [`PourLog`]; the real-time runner from its telemetry ring on the
//! recorder thread, the lockstep runner directly.

use crate::dataset::{
    ArmPhase, ArmSeries, Capacitance, DatasetError, DatasetWriter, Trial, TrialMeta, WeightSeries,
    ELECTRODES,
};
use crate::feed::log::PourLog;
use crate::plot::{save_grid_png, LinePlot, Series};
use anyhow::Result;
use robocap_controller::Phase;
use robocap_controller::SAMPLE_PERIOD_NS;
use robocap_controller::{FrameRecord, Outcome, TickRecord};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// What the trial's `meta.json` says about the pour beyond its records.
#[derive(Debug, Clone)]
pub struct PourFacts {
    /// The substance poured.
    pub substance: String,
    /// The container poured from.
    pub container: String,
    /// Grams in the container before the pour, if known.
    pub fill_g: Option<f64>,
    /// The controller's outcome: phase, fault, stop plan, estimate at stop, jaw counts.
    pub outcome: Outcome,
    /// The final weight on the scale, g (see [`PourLog::settled_scale_g`]).
    pub measured_g: Option<f64>,
    /// On the simulator: the true grams poured (landed plus in flight).
    pub true_g: Option<f64>,
    /// Anything else worth keeping (the model, the calibration, the runner, latencies).
    pub extra: serde_json::Map<String, Value>,
}

impl PourLog {
    /// The ticks from the first that carried a frame (both jaws had spoken) on.
    fn framed(&self) -> impl Iterator<Item = &TickRecord> {
        self.ticks
            .iter()
            .skip_while(|r| r.frames.as_slice().is_empty())
    }

    /// The pour as a trial: `capacitance.csv` from every frame the window received, on the
    /// boards' 10 ms grid (with the estimate, the phase of the tick that made it and the jaws'
    /// freshness as extra columns: a stalled delivery caught up later keeps its sample times),
    /// `weight.csv` from the scale, `arm.csv` from the reported tilt per tick, `meta.json` from
    /// `facts`.
    pub fn to_trial(&self, id: &str, facts: &PourFacts) -> Trial {
        let framed: Vec<&TickRecord> = self.framed().collect();
        let t0 = framed.first().map_or(0.0, |r| r.t_s);
        let frames: Vec<(&TickRecord, &FrameRecord)> = framed
            .iter()
            .flat_map(|r| r.frames.as_slice().iter().map(move |f| (*r, f)))
            .collect();
        let slot0 = frames.first().map_or(0, |(_, f)| f.slot);
        let period_s = SAMPLE_PERIOD_NS as f64 * 1e-9;
        let t_s: Vec<f64> = frames
            .iter()
            .map(|(_, f)| round_s((f.slot - slot0) as f64 * period_s))
            .collect();
        let counts: Vec<[f32; ELECTRODES]> = frames
            .iter()
            .map(|(_, f)| f.counts.map(f32::from))
            .collect();
        let mut capacitance = Capacitance::new(t_s, counts);
        let column = |f: &dyn Fn(&TickRecord, &FrameRecord) -> String| {
            frames.iter().map(|(r, fr)| f(r, fr)).collect()
        };
        capacitance
            .extra
            .push("estimate_g", column(&|_, f| format!("{:.3}", f.estimate_g)));
        capacitance.extra.push(
            "dw_g",
            column(&|_, f| f.pwp.map_or(String::new(), |p| format!("{:.4}", p.dw_g))),
        );
        capacitance
            .extra
            .push("phase", column(&|r, _| r.phase.name().to_owned()));
        for jaw in 0..2 {
            capacitance.extra.push(
                format!("fresh{jaw}"),
                column(&|_, f| u8::from(f.fresh[jaw]).to_string()),
            );
        }

        let (weight, stamp_repairs) = weight_series(&self.scale, t0);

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
        extra.insert("flow_at_stop_g_s".into(), json!(o.flow_at_stop_g_s));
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
        extra.insert("jaws".into(), json!(o.jaws));
        extra.insert("lagging_ticks".into(), json!(o.lagging_ticks));
        extra.insert("max_lag_ms".into(), json!(o.max_lag_ms));
        if let Some(f) = o.late_fault {
            extra.insert(
                "late_fault".into(),
                json!({"kind": f.kind(), "message": f.to_string()}),
            );
        }
        if let Some(r) = stamp_repairs {
            extra.insert("weight_stamps".into(), r);
        }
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

/// The scale's readings as `weight.csv`, every one of them kept: in time order (a stable sort,
/// so readings with equal stamps keep their arrival order), each stamp to the microsecond and
/// at least 1 us after the one before (equal stamps are nudged forward, never merged or
/// dropped). The second value, when anything had to be repaired, says what for `meta.json`.
fn weight_series(scale: &[(f64, f64)], t0: f64) -> (Option<WeightSeries>, Option<Value>) {
    if scale.is_empty() {
        return (None, None);
    }
    let out_of_order = scale.windows(2).filter(|w| w[1].0 < w[0].0).count();
    let mut sorted = scale.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut nudged = 0usize;
    let mut t_s: Vec<f64> = Vec::with_capacity(sorted.len());
    for &(t, _) in &sorted {
        let mut t = round_s(t - t0);
        if let Some(&prev) = t_s.last() {
            if t <= prev {
                t = round_s(prev + 1e-6);
                nudged += 1;
            }
        }
        t_s.push(t);
    }
    let grams = sorted.iter().map(|&(_, g)| g).collect();
    let repairs = (out_of_order + nudged > 0).then(|| {
        json!({
            "readings": scale.len(),
            "out_of_order": out_of_order,
            "nudged_1us": nudged,
            "note": "the scale's stamps did not strictly increase: its readings were put in time \
                     order and each stamp equal to or before the previous one was moved 1 us \
                     after it; no reading was dropped",
        })
    });
    (Some(WeightSeries::new(t_s, grams)), repairs)
}

/// What [`write_keeping_what_it_can`] kept.
#[derive(Debug, Clone, Default)]
pub struct Kept {
    /// The trial's folder, if the trial was written (perhaps without a series).
    pub dir: Option<PathBuf>,
    /// What could not be kept, and why (also in the trial's `meta.json` as `save_problems`).
    pub problems: Vec<String>,
}

/// Writes `trial`, and if the writer refuses one of its optional series (`weight.csv`,
/// `arm.csv`), writes it without that series, with the refusal in `meta.json`'s
/// `save_problems`. Only what the writer refused is left out; anything else it refuses
/// (the capacitance, the meta, the file system) leaves the trial unwritten and says why.
pub fn write_keeping_what_it_can(writer: &mut DatasetWriter, mut trial: Trial) -> Kept {
    let mut problems = Vec::new();
    loop {
        let e = match writer.write_trial(&trial) {
            Ok(()) => {
                return Kept {
                    dir: Some(writer.root().join("trials").join(&trial.id)),
                    problems,
                }
            }
            Err(e) => e,
        };
        let file = match &e {
            DatasetError::Invalid { path, .. } => path.file_name().and_then(|f| f.to_str()),
            _ => None,
        };
        let dropped = match file {
            Some("weight.csv") if trial.weight.is_some() => trial.weight.take().map(|_| "weight"),
            Some("arm.csv") if trial.arm.is_some() => trial.arm.take().map(|_| "arm"),
            _ => None,
        };
        match dropped {
            Some(series) => {
                problems.push(format!(
                    "{e}; the trial is kept without its {series} series"
                ));
                trial
                    .meta
                    .extra
                    .insert("save_problems".into(), json!(problems));
            }
            None => {
                problems.push(format!("the trial {} was not written: {e}", trial.id));
                return Kept {
                    dir: None,
                    problems,
                };
            }
        }
    }
}

/// Times to the microsecond, so the CSVs do not carry float noise.
fn round_s(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{DatasetInfo, TrialKind};

    fn trial(id: &str, weight: Option<WeightSeries>, cap_t: Vec<f64>) -> Trial {
        let n = cap_t.len();
        Trial {
            id: id.into(),
            meta: TrialMeta::new("water", "pp"),
            capacitance: Capacitance::new(cap_t, vec![[500.0; ELECTRODES]; n]),
            weight,
            arm: None,
        }
    }

    #[test]
    fn equal_and_out_of_order_stamps_are_ordered_nudged_and_all_written() {
        // Two readings of one read on one stamp, one that came late, two 0.1 us apart.
        let scale = [
            (1.0, 0.0),
            (1.0, 0.5),
            (0.9, 0.2),
            (1.2, 1.0),
            (1.200_000_1, 1.1),
        ];
        let (weight, repairs) = weight_series(&scale, 0.5);
        let weight = weight.unwrap();
        assert_eq!(weight.t_s, [0.4, 0.5, 0.500_001, 0.7, 0.700_001]);
        assert_eq!(
            weight.grams,
            [0.2, 0.0, 0.5, 1.0, 1.1],
            "every reading kept"
        );
        let r = repairs.unwrap();
        assert_eq!(
            (r["out_of_order"].as_u64(), r["nudged_1us"].as_u64()),
            (Some(1), Some(2))
        );
        let dir = tempfile::tempdir().unwrap();
        let mut w = DatasetWriter::create(dir.path(), &DatasetInfo::new(TrialKind::Pour)).unwrap();
        let kept = write_keeping_what_it_can(&mut w, trial("p", Some(weight), vec![0.0, 0.01]));
        assert!(kept.problems.is_empty(), "{:?}", kept.problems);
        let back = Trial::load(&kept.dir.unwrap()).unwrap();
        assert_eq!(back.weight.unwrap().len(), 5);
        // Stamps that strictly increase need no repair and say nothing.
        let (_, repairs) = weight_series(&[(0.0, 1.0), (0.1, 2.0)], 0.0);
        assert!(repairs.is_none());
        assert_eq!(weight_series(&[], 0.0), (None, None));
    }

    #[test]
    fn a_series_the_writer_refuses_is_left_out_and_said_and_the_rest_kept() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = DatasetWriter::create(dir.path(), &DatasetInfo::new(TrialKind::Pour)).unwrap();
        let bad = WeightSeries::new(vec![0.0, 0.1], vec![1.0, f64::NAN]);
        let kept = write_keeping_what_it_can(&mut w, trial("p", Some(bad), vec![0.0, 0.01]));
        assert_eq!(kept.problems.len(), 1, "{:?}", kept.problems);
        assert!(
            kept.problems[0].contains("weight.csv"),
            "{:?}",
            kept.problems
        );
        let back = Trial::load(&kept.dir.unwrap()).unwrap();
        assert!(back.weight.is_none());
        assert_eq!(back.capacitance.len(), 2);
        assert_eq!(back.meta.extra["save_problems"][0], json!(kept.problems[0]));
        // Capacitance is what a trial is: refused, nothing is written, and that is said.
        let kept = write_keeping_what_it_can(&mut w, trial("q", None, vec![0.0, 0.0]));
        assert!(kept.dir.is_none());
        assert!(
            kept.problems[0].contains("the trial q was not written"),
            "{:?}",
            kept.problems
        );
    }
}
