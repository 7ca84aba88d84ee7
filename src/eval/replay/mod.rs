//! The stop decision replayed on recorded pours (`robocap eval-replay`).
//!
//! A closed-loop pour cannot be re-run on a recording: the recorded wrist kept tilting where a
//! controller would have rotated back. The stop decision can: every recorded capacitance
//! sample goes through the real [`Controller::tick`](robocap_controller::Controller::tick) in
//! virtual time, exactly as the live loop would see it, and the tick at which the controller
//! begins rotating back (Forward -> Back) is the stop moment `t_stop`. What the pour would then
//! have weighed has two parts:
//!
//! - **measured** (from `weight.csv`): the scale at `t_stop` plus what it shows arriving
//!   within the stream's fall delay `d` after it, `W(t_stop + d)` less the tare. That is what
//!   had left the cup when rotate-back began, landed or in the air.
//! - **modelled** (the recording cannot show it): what still leaves the cup while the wrist
//!   comes back. The outflow rate at `t_stop` is the scale's slope at `t_stop + d`
//!   (`dW/dt` over +-[`ReplayConfig::rate_half_window_s`]); it is taken to fall linearly to 0
//!   over the time the wrist needs at `back_deg_s` to return from its angle at `t_stop` to
//!   the angle at which this pour's flow began (the angle at `t_onset - d`, `t_onset` the
//!   first scale sample from which it stays more than [`ReplayConfig::onset_rise_g`] above
//!   the tare):
//!   `modelled = rate * T_back / 2`, and never more than the recording still had to pour.
//!
//! `final = measured + modelled`, `error = final - target`. A second view needs no flow model:
//! the PWP's tracking error at the decision moment, `estimate(t_stop) - (W(t_stop + d) - tare)`.
//!
//! The replay's choices (docs/replay.md says why):
//! - [`replay_control_config`]: the controller's defaults but `ready_min_s = 0` (the recordings
//!   start tilting at about 0.15 s; a zero wait puts Forward on the tick whose window is the
//!   first full one, t = 0.09 s, so every window the PWP sees is one `robocap predict` sees)
//!   and a maximum angle 0.001 deg below 123.5 deg (the recordings hold at exactly the limit,
//!   and the f32 joint angle of a report lands 3e-6 deg short of it).
//! - The wrist angle: `arm.csv` when the trial has one, else [`TiltProfile`] (the authors'
//!   recordings have no arm.csv: 9 deg/s from t = 0.15 s to 123.5 deg, docs/sim.md).
//! - The PWP judging a pour is the fold model that did not train on it
//!   ([`super::crossval::choose_model`]).
//!
//! The files, one job each:
//! - `mod.rs`: the entry point, [`evaluate_replay`], and its settings, [`ReplayConfig`].
//! - `flow.rs`: the measured/modelled split: [`recording_facts`], [`stop_outcome`] and the
//!   [`modelled_curve`] after the stop.
//! - `calibration.rs`: where the stop plans come from, [`ReplayCalibration`] (the OWE files
//!   or the leave-one-pour-out fit on uncorrected replays).
//! - `run.rs`: one replay per (pour, target) on a few threads, each a [`ReplayRow`].
//! - `stats.rs`: [`GroupStats`] per substance and target, and the [`summary_table`].
//! - `output.rs`: the files: `replay.csv` ([`results_csv`]), `owe_points.csv` of a
//!   leave-one-pour-out calibration ([`owe_points_csv`]), `summary.json`
//!   ([`ReplaySummary`]) and the plots ([`save_substance_png`]).

mod calibration;
mod flow;
mod output;
mod run;
mod stats;

pub use calibration::{fit_calibration, ReplayCalibration};
pub use flow::{modelled_curve, recording_facts, stop_outcome, RecordingFacts, StopOutcome};
pub use output::{
    owe_points_csv, results_csv, save_substance_png, ReplaySummary, CSV_HEADER, MEASURED_TEXT,
    MODELLED_TEXT, OWE_POINTS_HEADER, SUMMARY_FORMAT,
};
pub use run::ReplayRow;
pub use stats::{summarize, summary_table, GroupStats};

use super::crossval::{choose_model, SkippedTrial};
use crate::dataset::Dataset;
use crate::feed::replay::{TiltProfile, MAX_ANGLE_SLACK_DEG};
use crate::pwp::{PwpCard, PwpModel};
use crate::stop::OweCalibration;
use crate::train::owe::{FitPoint, ModelComparison};
use anyhow::{ensure, Result};
use robocap_controller::ControlConfig;
use run::{run_cases, Case};
use std::collections::BTreeMap;

/// The paper's mean absolute error of closed-loop pours after the OWE stop rule, grams.
pub const PAPER_MEAN_ABS_ERROR_G: f64 = 3.2;

/// The paper's targets, grams.
pub const DEFAULT_TARGETS_G: [f64; 4] = [50.0, 75.0, 100.0, 125.0];

/// The controller settings of the replay: see the module documentation.
pub fn replay_control_config() -> ControlConfig {
    let d = ControlConfig::default();
    ControlConfig {
        ready_min_s: 0.0,
        max_angle_deg: d.max_angle_deg - MAX_ANGLE_SLACK_DEG,
        ..d
    }
}

/// How the replay runs and how the outcome is modelled.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayConfig {
    /// Targets, grams.
    pub targets_g: Vec<f64>,
    /// The controller's settings ([`replay_control_config`]); `back_deg_s` also sets the
    /// rotate-back time of the flow model.
    pub control: ControlConfig,
    /// From leaving the lip to showing on the scale, s.
    pub fall_delay_s: f64,
    /// The flow rate is the scale's slope over +- this around `t_stop + fall_delay`, s.
    pub rate_half_window_s: f64,
    /// The flow began where the scale rose for good this far above the tare, g.
    pub onset_rise_g: f64,
    /// The tare is the median scale reading over the recording's first this many seconds.
    pub tare_s: f64,
    /// A target is reachable in a recording whose total is at least target + this, g.
    pub headroom_g: f64,
    /// The wrist of recordings without `arm.csv`.
    pub tilt: TiltProfile,
    /// Count pours every model trained on in the summary.
    pub include_in_sample: bool,
    /// Worker threads (at least 1).
    pub threads: usize,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            targets_g: DEFAULT_TARGETS_G.to_vec(),
            control: replay_control_config(),
            fall_delay_s: 0.2,
            rate_half_window_s: 0.05,
            onset_rise_g: 1.0,
            tare_s: 0.5,
            headroom_g: 5.0,
            tilt: TiltProfile::default(),
            include_in_sample: false,
            threads: 1,
        }
    }
}

impl ReplayConfig {
    /// Checks the settings; the message names the field.
    pub fn validate(&self) -> Result<()> {
        ensure!(!self.targets_g.is_empty(), "no target given");
        for &t in &self.targets_g {
            ensure!(
                t.is_finite() && t > 0.0,
                "target {t} g is not a positive number"
            );
        }
        for (name, v) in [
            ("fall_delay_s", self.fall_delay_s),
            ("onset_rise_g", self.onset_rise_g),
            ("tare_s", self.tare_s),
            ("headroom_g", self.headroom_g),
        ] {
            ensure!(v.is_finite() && v >= 0.0, "{name} must be >= 0, got {v}");
        }
        ensure!(
            self.rate_half_window_s.is_finite() && self.rate_half_window_s > 0.0,
            "rate_half_window_s must be > 0, got {}",
            self.rate_half_window_s
        );
        self.control
            .validate()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }
}

/// Everything a replay found.
#[derive(Debug, Clone)]
pub struct ReplayEvaluation {
    /// One row per (pour, target), pours in dataset order, targets in the order given.
    pub rows: Vec<ReplayRow>,
    /// Trials left out (no weight.csv).
    pub skipped: Vec<SkippedTrial>,
    /// With a leave-one-pour-out calibration: every substance's fit points from the
    /// uncorrected replays (`pour` = the trial's index in the dataset); empty otherwise.
    pub owe_points: BTreeMap<String, Vec<FitPoint>>,
}

impl ReplayEvaluation {
    /// With a leave-one-pour-out calibration: each substance's calibration fitted on *all* its
    /// pours' uncorrected replays, the model chosen by leave-one-pour-out as for each judged
    /// pour ([`fit_calibration`]), with the comparison; substances with too few points are
    /// left out. Empty for a calibration from files.
    pub fn full_calibrations(&self) -> Vec<(OweCalibration, ModelComparison, usize)> {
        self.owe_points
            .iter()
            .filter_map(|(substance, points)| {
                let (cal, cmp) = fit_calibration(substance, points)?;
                Some((cal, cmp, points.len()))
            })
            .collect()
    }
}

/// Replays every pour of `dataset` with a weight series at every target of `cfg`, judged by
/// the model of `models` that did not train on it, stopping as `calibration` says.
/// `progress` advances once per replay; its length is set here.
pub fn evaluate_replay(
    models: &[PwpModel],
    dataset: &Dataset,
    calibration: &ReplayCalibration,
    cfg: &ReplayConfig,
    progress: &indicatif::ProgressBar,
) -> Result<ReplayEvaluation> {
    cfg.validate()?;
    ensure!(!models.is_empty(), "no model given");
    let cards: Vec<&PwpCard> = models.iter().map(|m| &m.card).collect();
    let mut skipped = Vec::new();
    // The pours to replay, with the model that judges each.
    let mut pours = Vec::new();
    for (i, t) in dataset.trials.iter().enumerate() {
        if recording_facts(t, cfg).is_none() {
            skipped.push(SkippedTrial {
                id: t.id.clone(),
                reason: "no weight.csv".into(),
            });
            continue;
        }
        pours.push((i, choose_model(&cards, t)?));
    }
    ensure!(
        !pours.is_empty(),
        "none of the dataset's {} trials has a weight.csv: nothing to replay",
        dataset.trials.len()
    );
    let per_pour = cfg.targets_g.len()
        + match calibration {
            ReplayCalibration::Files(_) => 0,
            ReplayCalibration::LeaveOnePourOut { stops_g } => stops_g.len(),
        };
    progress.set_length((pours.len() * per_pour) as u64);

    let (plans, owe_points) =
        calibration::plans(models, dataset, &pours, calibration, cfg, progress)?;
    let cases: Vec<Case> = pours
        .iter()
        .zip(&plans)
        .flat_map(|(&(trial, choice), plans)| {
            cfg.targets_g.iter().map(move |&target_g| Case {
                trial,
                target_g,
                choice,
                plan: plans.targets[&target_g.to_bits()].clone(),
                calibration: plans.calibration.clone(),
            })
        })
        .collect();
    let rows = run_cases(models, dataset, &cases, cfg, progress)?;
    Ok(ReplayEvaluation {
        rows,
        skipped,
        owe_points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{ArmSeries, Capacitance, Trial, TrialMeta, WeightSeries};
    use crate::feed::replay::{replay_stop, StopKind, WristAngle};
    use crate::pwp::PwpPredictor;
    use robocap_controller::{Controller, StopPlan};

    /// A scale that is still until 5 s, then rises at 50 g/s to 150 g.
    pub(super) fn ramp() -> Trial {
        let t: Vec<f64> = (0..2001).map(|i| i as f64 * 0.01).collect();
        let g = t
            .iter()
            .map(|&t| 0.3 + ((t - 5.0).max(0.0) * 50.0).min(150.0))
            .collect();
        Trial {
            id: "w".into(),
            meta: TrialMeta::new("water", "pp"),
            // Resting counts with a little noise (constant ones would be a stuck electrode).
            capacitance: Capacitance::new(
                t.clone(),
                (0..t.len())
                    .map(|i| core::array::from_fn(|e| (600 + (i * 7 + e * 3) % 5) as f32))
                    .collect(),
            ),
            weight: Some(WeightSeries::new(t, g)),
            arm: None,
        }
    }

    fn constant_controller(dw_g: f32, stop_weight_g: f64) -> Controller {
        use crate::eval::crossval::tests::{card, constant_model};
        let model = constant_model(card(&["water"], &[], &[]), [dw_g, 30.0, 30.0]);
        let plan = StopPlan {
            target_g: stop_weight_g,
            stop_weight_g,
            expected_overpour_g: 0.0,
            extrapolated: false,
        };
        crate::stop::owe_controller(
            replay_control_config(),
            plan,
            PwpPredictor::new(model, 1),
            0,
        )
        .unwrap()
    }

    #[test]
    fn the_tick_stops_at_the_stop_weight_with_every_command_acknowledged() {
        let trial = ramp();
        let angle = WristAngle::of(&trial, TiltProfile::default());
        // 1 g per window, 0.1 g per tick from the tick after Forward began (sample 9): the
        // estimate reaches 4.95 g at sample 59 (5.0 g).
        let r = replay_stop(constant_controller(1.0, 4.95), &trial, &angle);
        assert_eq!(r.kind, StopKind::StopWeight, "{r:?}");
        assert_eq!(r.stop_sample, Some(59));
        assert!((r.stop_s.unwrap() - 0.59).abs() < 1e-9);
        assert!((r.estimate_at_stop_g.unwrap() - 5.0).abs() < 1e-6);
        assert_eq!(r.trace.first().unwrap().0, 0.09);
        assert_eq!(r.trace.len(), 51);
        assert_eq!(r.ticks, 60);
    }

    #[test]
    fn an_estimate_that_never_arrives_stops_at_the_recorded_maximum_angle() {
        let trial = ramp();
        let angle = WristAngle::of(&trial, TiltProfile::default());
        let r = replay_stop(constant_controller(0.0, 5.0), &trial, &angle);
        assert_eq!(r.kind, StopKind::MaxAngle, "{r:?}");
        // 123.5 deg at 0.15 + 123.5 / 9 = 13.872 s: the first sample at the hold.
        assert!((r.stop_s.unwrap() - 13.88).abs() < 1e-9, "{:?}", r.stop_s);
        // A recording shorter than that: no decision.
        let mut short = trial.clone();
        short.capacitance.t_s.truncate(500);
        short.capacitance.counts.truncate(500);
        let r = replay_stop(constant_controller(0.0, 5.0), &short, &angle);
        assert_eq!(r.kind, StopKind::NoDecision);
        assert_eq!(r.stop_s, None);
    }

    #[test]
    fn the_profile_tilts_and_holds() {
        let p = TiltProfile::default();
        assert_eq!(p.angle_deg(0.1), 0.0);
        assert!((p.angle_deg(1.15) - 9.0).abs() < 1e-12);
        assert_eq!(p.angle_deg(19.0), 123.5);
        let arm = ArmSeries {
            t_s: vec![0.0, 1.0],
            angle_deg: vec![0.0, 10.0],
            ..Default::default()
        };
        let a = WristAngle::Recorded(&arm);
        assert_eq!((a.deg(-1.0), a.deg(0.25), a.deg(3.0)), (0.0, 2.5, 10.0));
    }
}
