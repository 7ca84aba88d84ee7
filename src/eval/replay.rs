//! The stop decision replayed on recorded pours (`robocap eval-replay`).
//!
//! A closed-loop pour cannot be re-run on a recording: the recorded wrist kept tilting where a
//! controller would have rotated back. The stop decision can: every recorded capacitance
//! sample goes through the real [`Controller::tick`] in virtual time, exactly as the live loop
//! would see it, and the tick at which the controller begins rotating back (Forward -> Back)
//! is the stop moment `t_stop`. What the pour would then have weighed has two parts:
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

use super::crossval::{choose_model, ModelChoice, SkippedTrial};
use super::pwp::mean;
use super::table::{grams, TextTable};
use crate::dataset::{Dataset, Trial};
use crate::feed::replay::{replay_stop, StopKind, TiltProfile, WristAngle, MAX_ANGLE_SLACK_DEG};
use crate::plot::{save_grid_png, LinePlot, Series};
use crate::pwp::{PwpCard, PwpModel, PwpPredictor};
use crate::stop::owe::{self, OweCalibration};
use anyhow::{ensure, Context, Result};
use robocap_controller::{ControlConfig, StopPlan};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The paper's mean absolute error of closed-loop pours after the OWE stop rule, grams.
pub const PAPER_MEAN_ABS_ERROR_G: f64 = 3.2;

/// The paper's targets, grams.
pub const DEFAULT_TARGETS_G: [f64; 4] = [50.0, 75.0, 100.0, 125.0];

/// `format` of `summary.json`.
pub const SUMMARY_FORMAT: &str = "robocap-eval-replay/1";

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

/// How the replayed controller left Forward (or did not).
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

/// One replayed pour at one target.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayRow {
    pub id: String,
    pub substance: String,
    /// Index of the judging model, and whether every model had seen the pour.
    pub model: usize,
    pub in_sample: bool,
    pub target_g: f64,
    /// The OWE plan (`None` when the polynomial has no stop weight for the target).
    pub stop_weight_g: Option<f64>,
    pub expected_overpour_g: Option<f64>,
    pub extrapolated: bool,
    /// Where the wrist angle came from: `arm.csv` or `profile`.
    pub angle_source: &'static str,
    pub facts: RecordingFacts,
    /// `total >= target + headroom`.
    pub reachable: bool,
    pub stop: StopKind,
    pub stop_s: Option<f64>,
    pub estimate_at_stop_g: Option<f64>,
    /// Present when the controller stopped (any [`StopKind::is_stop`]).
    pub outcome: Option<StopOutcome>,
    /// `final - target`, g.
    pub error_g: Option<f64>,
    /// Whether the row counts in the summary.
    pub counted: bool,
    /// Why it does not (empty when counted).
    pub status: String,
    /// The Forward estimate, for the plots.
    #[serde(skip)]
    pub trace: Vec<(f64, f64)>,
}

/// Everything a replay found.
#[derive(Debug, Clone)]
pub struct ReplayEvaluation {
    /// One row per (pour, target), pours in dataset order, targets in the order given.
    pub rows: Vec<ReplayRow>,
    /// Trials left out (no weight.csv).
    pub skipped: Vec<SkippedTrial>,
}

/// One case to replay.
struct Case {
    trial: usize,
    target_g: f64,
    choice: ModelChoice,
    plan: std::result::Result<StopPlan, String>,
}

/// Where the stop plans of a replay come from.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayCalibration {
    /// `owe-<substance>.toml` files of a folder (e.g. the authors' rig's, `calibration/`).
    Files(std::path::PathBuf),
    /// Fitted for this controller on the recordings themselves, by the paper's protocol, and
    /// judged leave-one-pour-out: every pour is first replayed without correction, stopping at
    /// each of `stops_g`, which gives one (estimate at the stop, what followed it) point per
    /// pour and stop, the what-followed being the replay's measured + modelled final less the
    /// estimate. A pour's plan for each target then comes from the OWE polynomial fitted by
    /// ordinary least squares to the points of the *other* pours of its substance, so no pour
    /// is stopped by a calibration that saw it.
    LeaveOnePourOut { stops_g: Vec<f64> },
}

impl ReplayCalibration {
    /// In words, for the summary.
    pub fn describe(&self) -> String {
        match self {
            ReplayCalibration::Files(dir) => dir.display().to_string(),
            ReplayCalibration::LeaveOnePourOut { stops_g } => format!(
                "leave-one-pour-out: OWE fitted on the other pours of the substance, each replayed \
                 uncorrected at stops {}",
                stops_g
                    .iter()
                    .map(|g| format!("{g}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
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
        pours.push((i, choose_model(&cards, &t.id, &t.meta.substance)?));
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

    let plans: Vec<BTreeMap<u64, std::result::Result<StopPlan, String>>> = match calibration {
        ReplayCalibration::Files(dir) => {
            let mut calibrations: BTreeMap<String, OweCalibration> = BTreeMap::new();
            let mut plans = Vec::new();
            for &(i, _) in &pours {
                let t = &dataset.trials[i];
                let substance = &t.meta.substance;
                if !calibrations.contains_key(substance) {
                    let cal = owe::load_for(dir, substance)
                        .with_context(|| format!("trial {}: the stop plan", t.id))?;
                    calibrations.insert(substance.clone(), cal);
                }
                let cal = &calibrations[substance];
                plans.push(
                    cfg.targets_g
                        .iter()
                        .map(|&g| (g.to_bits(), cal.plan(g).map_err(|e| e.to_string())))
                        .collect(),
                );
            }
            plans
        }
        ReplayCalibration::LeaveOnePourOut { stops_g } => {
            ensure!(
                stops_g.len() >= 3,
                "a leave-one-pour-out calibration needs at least 3 stop values"
            );
            let uncorrected: Vec<Case> = pours
                .iter()
                .flat_map(|&(trial, choice)| {
                    let substance = dataset.trials[trial].meta.substance.clone();
                    stops_g.iter().map(move |&stop_g| Case {
                        trial,
                        target_g: stop_g,
                        choice,
                        plan: OweCalibration::new(substance.clone(), [0.0; 3])
                            .plan(stop_g)
                            .map_err(|e| e.to_string()),
                    })
                })
                .collect();
            let rows = run_cases(models, dataset, &uncorrected, cfg, progress)?;
            loo_plans(dataset, &pours, &uncorrected, &rows, &cfg.targets_g)
        }
    };
    let cases: Vec<Case> = pours
        .iter()
        .zip(&plans)
        .flat_map(|(&(trial, choice), plans)| {
            cfg.targets_g.iter().map(move |&target_g| Case {
                trial,
                target_g,
                choice,
                plan: plans[&target_g.to_bits()].clone(),
            })
        })
        .collect();
    let rows = run_cases(models, dataset, &cases, cfg, progress)?;
    Ok(ReplayEvaluation { rows, skipped })
}

/// Each pour's plan per target from the OWE fitted to the uncorrected replays of the other
/// pours of its substance (`rows[k]` is `uncorrected[k]`'s).
fn loo_plans(
    dataset: &Dataset,
    pours: &[(usize, ModelChoice)],
    uncorrected: &[Case],
    rows: &[ReplayRow],
    targets_g: &[f64],
) -> Vec<BTreeMap<u64, std::result::Result<StopPlan, String>>> {
    // (trial, estimate at the stop, what followed it) of every replay that stopped.
    let points: Vec<(usize, f64, f64)> = uncorrected
        .iter()
        .zip(rows)
        .filter_map(|(case, row)| {
            let (x, o) = (row.estimate_at_stop_g?, row.outcome.as_ref()?);
            matches!(row.stop, StopKind::StopWeight).then_some((case.trial, x, o.final_g - x))
        })
        .collect();
    pours
        .iter()
        .map(|&(trial, _)| {
            let substance = &dataset.trials[trial].meta.substance;
            let (xs, ys): (Vec<f64>, Vec<f64>) = points
                .iter()
                .filter(|(t, ..)| *t != trial && dataset.trials[*t].meta.substance == *substance)
                .map(|&(_, x, y)| (x, y))
                .unzip();
            let plan_for = |target_g: f64| {
                if xs.len() < crate::train::owe::MIN_POURS {
                    return Err(format!(
                        "only {} uncorrected replays of other `{substance}` pours stopped: too few to fit",
                        xs.len()
                    ));
                }
                let mut cal = OweCalibration::new(substance.clone(), super::fit_quadratic(&xs, &ys));
                let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                cal.fit_range_g = Some([lo, hi]);
                cal.plan(target_g).map_err(|e| e.to_string())
            };
            targets_g
                .iter()
                .map(|&g| (g.to_bits(), plan_for(g)))
                .collect()
        })
        .collect()
}

/// Replays `cases` on `cfg.threads` workers; the rows come back in the cases' order.
fn run_cases(
    models: &[PwpModel],
    dataset: &Dataset,
    cases: &[Case],
    cfg: &ReplayConfig,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<ReplayRow>> {
    let next = AtomicUsize::new(0);
    let worker = || -> Result<Vec<(usize, ReplayRow)>> {
        // As the control thread does, so that the tick's predictions are the live loop's.
        robocap_rt::flush_denormals();
        let mut done = Vec::new();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(case) = cases.get(k) else {
                return Ok(done);
            };
            let trial = &dataset.trials[case.trial];
            progress.set_message(trial.id.clone());
            done.push((k, replay_case(models, trial, case, cfg)?));
            progress.inc(1);
        }
    };
    let threads = cfg.threads.clamp(1, cases.len().max(1));
    // Always on spawned threads: flush-to-zero must not leak into the caller's thread.
    let parts: Vec<Result<Vec<(usize, ReplayRow)>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(worker)).collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("replay worker panicked"))
            .collect()
    });
    let mut rows: Vec<Option<ReplayRow>> = vec![None; cases.len()];
    for part in parts {
        for (k, row) in part? {
            rows[k] = Some(row);
        }
    }
    Ok(rows
        .into_iter()
        .map(|r| r.expect("every case was replayed"))
        .collect())
}

fn replay_case(
    models: &[PwpModel],
    trial: &Trial,
    case: &Case,
    cfg: &ReplayConfig,
) -> Result<ReplayRow> {
    let facts = recording_facts(trial, cfg).expect("cases have a weight series");
    let angle = WristAngle::of(trial, cfg.tilt);
    let reachable = facts.total_g >= case.target_g + cfg.headroom_g;
    let mut row = ReplayRow {
        id: trial.id.clone(),
        substance: trial.meta.substance.clone(),
        model: case.choice.model,
        in_sample: case.choice.in_sample,
        target_g: case.target_g,
        stop_weight_g: None,
        expected_overpour_g: None,
        extrapolated: false,
        angle_source: angle.source(),
        facts,
        reachable,
        stop: StopKind::NoDecision,
        stop_s: None,
        estimate_at_stop_g: None,
        outcome: None,
        error_g: None,
        counted: false,
        status: String::new(),
        trace: Vec::new(),
    };
    let plan = match &case.plan {
        Ok(p) => *p,
        Err(e) => {
            row.stop = StopKind::NoPlan(e.clone());
            row.status = if reachable {
                "no stop weight".into()
            } else {
                "not reachable".into()
            };
            return Ok(row);
        }
    };
    row.stop_weight_g = Some(plan.stop_weight_g);
    row.expected_overpour_g = Some(plan.expected_overpour_g);
    row.extrapolated = plan.extrapolated;

    let model = &models[case.choice.model];
    let substance_row = model
        .card
        .substance_row(&trial.meta.substance)
        .expect("choose_model picks a model that knows the substance");
    let controller = crate::stop::owe_controller(
        cfg.control.clone(),
        plan,
        PwpPredictor::new(model.clone(), 1),
        substance_row,
    )
    .map_err(|e| anyhow::anyhow!("trial {}: controller: {e}", trial.id))?;
    let replay = replay_stop(controller, trial, &angle);
    row.stop = replay.kind.clone();
    row.stop_s = replay.stop_s;
    row.estimate_at_stop_g = replay.estimate_at_stop_g;
    row.trace = replay.trace;
    if let (true, Some(stop_s), Some(est)) = (
        replay.kind.is_stop(),
        replay.stop_s,
        replay.estimate_at_stop_g,
    ) {
        let o = stop_outcome(trial, &facts, &angle, stop_s, est, cfg);
        row.error_g = Some(o.final_g - case.target_g);
        row.outcome = Some(o);
    }
    row.status = if !reachable {
        "not reachable".into()
    } else if row.outcome.is_none() {
        row.stop.label()
    } else if row.in_sample && !cfg.include_in_sample {
        "in-sample".into()
    } else {
        String::new()
    };
    row.counted = row.status.is_empty();
    Ok(row)
}

/// Statistics of one group of rows (a substance and/or a target, or all).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupStats {
    /// A substance or `overall`.
    pub substance: String,
    /// A target, or `None` for all targets.
    pub target_g: Option<f64>,
    /// Rows in the group.
    pub pours: usize,
    /// Rows counted in the statistics below.
    pub counted: usize,
    /// Rows whose target the recording could not reach.
    pub not_reachable: usize,
    /// Rows without a stop (no decision in the recording, a fault, no stop weight).
    pub no_stop: usize,
    /// Rows left out as in-sample.
    pub in_sample: usize,
    /// Counted rows stopped by the maximum angle or the time limit, not the stop weight.
    pub limit_stops: usize,
    /// Counted rows whose modelled part was capped by the content left.
    pub capped: usize,
    pub mean_abs_error_g: Option<f64>,
    pub max_abs_error_g: Option<f64>,
    pub mean_error_g: Option<f64>,
    pub mean_measured_g: Option<f64>,
    pub mean_modelled_g: Option<f64>,
    /// Mean `|estimate - measured|` at the decision.
    pub mean_abs_tracking_g: Option<f64>,
    /// Mean signed `estimate - measured` at the decision.
    pub mean_tracking_g: Option<f64>,
    /// Mean `target - estimate at the stop`: what the OWE stop rule expects still to come
    /// after the decision (its overpour plus margin).
    pub mean_owe_after_g: Option<f64>,
    /// Mean `final - estimate at the stop`: what the replay finds came after it.
    pub mean_replay_after_g: Option<f64>,
}

fn group_stats(substance: &str, target_g: Option<f64>, rows: &[&ReplayRow]) -> GroupStats {
    let counted: Vec<(&ReplayRow, &StopOutcome, f64)> = rows
        .iter()
        .filter(|r| r.counted)
        .filter_map(|r| Some((*r, r.outcome.as_ref()?, r.error_g?)))
        .collect();
    let of = |f: &dyn Fn(&(&ReplayRow, &StopOutcome, f64)) -> f64| mean(counted.iter().map(f));
    GroupStats {
        substance: substance.into(),
        target_g,
        pours: rows.len(),
        counted: counted.len(),
        not_reachable: rows.iter().filter(|r| !r.reachable).count(),
        no_stop: rows
            .iter()
            .filter(|r| r.reachable && r.outcome.is_none())
            .count(),
        in_sample: rows.iter().filter(|r| r.status == "in-sample").count(),
        limit_stops: counted
            .iter()
            .filter(|(r, _, _)| r.stop != StopKind::StopWeight)
            .count(),
        capped: counted.iter().filter(|(_, o, _)| o.capped).count(),
        mean_abs_error_g: of(&|c| c.2.abs()),
        max_abs_error_g: counted.iter().map(|c| c.2.abs()).reduce(f64::max),
        mean_error_g: of(&|c| c.2),
        mean_measured_g: of(&|c| c.1.measured_g),
        mean_modelled_g: of(&|c| c.1.modelled_g),
        mean_abs_tracking_g: of(&|c| c.1.tracking_error_g.abs()),
        mean_tracking_g: of(&|c| c.1.tracking_error_g),
        mean_owe_after_g: of(&|c| c.0.target_g - c.0.estimate_at_stop_g.unwrap_or(f64::NAN)),
        mean_replay_after_g: of(&|c| c.1.final_g - c.0.estimate_at_stop_g.unwrap_or(f64::NAN)),
    }
}

/// Statistics per substance x target, per substance over all targets, per target over all
/// substances, and overall, in that order (substances alphabetical, targets ascending).
pub fn summarize(rows: &[ReplayRow]) -> Vec<GroupStats> {
    let mut substances: Vec<&str> = rows.iter().map(|r| r.substance.as_str()).collect();
    substances.sort_unstable();
    substances.dedup();
    let mut targets: Vec<f64> = rows.iter().map(|r| r.target_g).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    let pick = |s: Option<&str>, t: Option<f64>| -> Vec<&ReplayRow> {
        rows.iter()
            .filter(|r| s.is_none_or(|s| r.substance == s) && t.is_none_or(|t| r.target_g == t))
            .collect()
    };
    let mut out = Vec::new();
    for &s in &substances {
        for &t in &targets {
            out.push(group_stats(s, Some(t), &pick(Some(s), Some(t))));
        }
        out.push(group_stats(s, None, &pick(Some(s), None)));
    }
    for &t in &targets {
        out.push(group_stats("overall", Some(t), &pick(None, Some(t))));
    }
    out.push(group_stats("overall", None, &pick(None, None)));
    out
}

/// The summary as a text table: one line per group of [`summarize`], the paper's 3.2 g beside
/// the overall line. `n` is counted/pours; `measured`, `modelled` the mean parts of the final
/// weight; `|track|` the mean |estimate - measured| at the decision; `OWE after` the mean
/// grams the stop rule expected after the decision (target - estimate), `replay after` what
/// the replay found (final - estimate): their difference is the mean error.
pub fn summary_table(groups: &[GroupStats]) -> String {
    let mut table = TextTable::new([
        "substance",
        "target",
        "n",
        "mean|err|",
        "max|err|",
        "mean err",
        "measured",
        "modelled",
        "|track|",
        "OWE after",
        "replay after",
        "notes",
        "paper",
    ]);
    for g in groups {
        let mut notes = Vec::new();
        if g.not_reachable > 0 {
            notes.push(format!("{} not reachable", g.not_reachable));
        }
        if g.no_stop > 0 {
            notes.push(format!("{} no stop", g.no_stop));
        }
        if g.in_sample > 0 {
            notes.push(format!("{} in-sample", g.in_sample));
        }
        if g.limit_stops > 0 {
            notes.push(format!("{} max-angle", g.limit_stops));
        }
        if g.capped > 0 {
            notes.push(format!("{} capped", g.capped));
        }
        let overall = g.substance == "overall" && g.target_g.is_none();
        table.row([
            g.substance.clone(),
            g.target_g.map_or_else(|| "all".into(), |t| format!("{t}")),
            format!("{}/{}", g.counted, g.pours),
            grams(g.mean_abs_error_g),
            grams(g.max_abs_error_g),
            grams(g.mean_error_g),
            grams(g.mean_measured_g),
            grams(g.mean_modelled_g),
            grams(g.mean_abs_tracking_g),
            grams(g.mean_owe_after_g),
            grams(g.mean_replay_after_g),
            notes.join(", "),
            if overall {
                format!("{PAPER_MEAN_ABS_ERROR_G}")
            } else {
                String::new()
            },
        ]);
    }
    table.render()
}

/// Header of `replay.csv`.
pub const CSV_HEADER: &str = "id,substance,model,in_sample,target_g,stop_weight_g,\
expected_overpour_g,extrapolated,angle_source,tare_g,total_g,onset_scale_s,reachable,stop,\
stop_s,estimate_at_stop_g,angle_at_stop_deg,w_at_stop_g,in_flight_g,measured_g,flow_rate_g_s,\
onset_angle_deg,back_s,modelled_uncapped_g,modelled_g,capped,final_g,error_g,\
tracking_error_g,counted,status";

/// `replay.csv`: one row per (pour, target), header [`CSV_HEADER`]; empty cells where a value
/// does not exist (no stop, no plan).
pub fn results_csv(rows: &[ReplayRow]) -> String {
    let f = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.4}"));
    let quote = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    };
    let mut text = String::with_capacity(300 * (rows.len() + 1));
    text.push_str(CSV_HEADER);
    text.push('\n');
    for r in rows {
        let o = r.outcome.as_ref();
        let cells = [
            quote(&r.id),
            quote(&r.substance),
            r.model.to_string(),
            r.in_sample.to_string(),
            format!("{}", r.target_g),
            f(r.stop_weight_g),
            f(r.expected_overpour_g),
            r.extrapolated.to_string(),
            r.angle_source.to_string(),
            f(Some(r.facts.tare_g)),
            f(Some(r.facts.total_g)),
            f(r.facts.onset_scale_s),
            r.reachable.to_string(),
            quote(&r.stop.label()),
            f(r.stop_s),
            f(r.estimate_at_stop_g),
            f(o.map(|o| o.angle_at_stop_deg)),
            f(o.map(|o| o.w_at_stop_g)),
            f(o.map(|o| o.in_flight_g)),
            f(o.map(|o| o.measured_g)),
            f(o.map(|o| o.flow_rate_g_s)),
            f(o.and_then(|o| o.onset_angle_deg)),
            f(o.map(|o| o.back_s)),
            f(o.map(|o| o.modelled_uncapped_g)),
            f(o.map(|o| o.modelled_g)),
            o.map_or_else(String::new, |o| o.capped.to_string()),
            f(o.map(|o| o.final_g)),
            f(r.error_g),
            f(o.map(|o| o.tracking_error_g)),
            r.counted.to_string(),
            quote(&r.status),
        ];
        let _ = writeln!(text, "{}", cells.join(","));
    }
    text
}

/// What `summary.json` holds.
#[derive(Debug, Serialize)]
pub struct ReplaySummary<'a> {
    pub format: &'static str,
    pub dataset: &'a str,
    pub models: &'a [String],
    pub calibration: &'a str,
    pub targets_g: &'a [f64],
    pub fall_delay_s: f64,
    pub rate_half_window_s: f64,
    pub onset_rise_g: f64,
    pub headroom_g: f64,
    pub back_deg_s: f64,
    pub ready_min_s: f64,
    pub max_angle_deg: f64,
    pub tilt_profile: TiltProfile,
    pub measured: &'static str,
    pub modelled: &'static str,
    pub paper_mean_abs_error_g: f64,
    pub skipped: &'a [SkippedTrial],
    pub groups: Vec<GroupStats>,
}

/// What the measured part is, in words (for `summary.json`).
pub const MEASURED_TEXT: &str = "W(t_stop + fall_delay) - tare from weight.csv: the scale at \
the rotate-back moment plus what it shows arriving within the fall delay";

/// What the modelled part is, in words (for `summary.json`).
pub const MODELLED_TEXT: &str = "what still flows out while the wrist rotates back, which the \
recording cannot show: the outflow rate (dW/dt at t_stop + fall_delay) falling linearly to 0 \
over (angle at t_stop - flow onset angle) / back_deg_s, capped at what the recording had left";

impl ReplayEvaluation {
    /// The summary to write as `summary.json`.
    pub fn summary<'a>(
        &'a self,
        cfg: &'a ReplayConfig,
        dataset_label: &'a str,
        model_labels: &'a [String],
        calibration_label: &'a str,
    ) -> ReplaySummary<'a> {
        ReplaySummary {
            format: SUMMARY_FORMAT,
            dataset: dataset_label,
            models: model_labels,
            calibration: calibration_label,
            targets_g: &cfg.targets_g,
            fall_delay_s: cfg.fall_delay_s,
            rate_half_window_s: cfg.rate_half_window_s,
            onset_rise_g: cfg.onset_rise_g,
            headroom_g: cfg.headroom_g,
            back_deg_s: cfg.control.back_deg_s,
            ready_min_s: cfg.control.ready_min_s,
            max_angle_deg: cfg.control.max_angle_deg,
            tilt_profile: cfg.tilt,
            measured: MEASURED_TEXT,
            modelled: MODELLED_TEXT,
            paper_mean_abs_error_g: PAPER_MEAN_ABS_ERROR_G,
            skipped: &self.skipped,
            groups: summarize(&self.rows),
        }
    }
}

/// One substance's pours at `target_g` in one PNG, a panel per pour: the scale (less its
/// tare), the estimate drawn at `t + fall_delay` (when its grams reach the scale), the stop
/// moment, the modelled arrivals after it and the final prediction, and the target.
pub fn save_substance_png(
    path: &Path,
    substance: &str,
    target_g: f64,
    rows: &[ReplayRow],
    dataset: &Dataset,
    fall_delay_s: f64,
) -> Result<()> {
    let mut panels = Vec::new();
    for r in rows
        .iter()
        .filter(|r| r.substance == substance && r.target_g == target_g)
    {
        let Some(trial) = dataset.trial(&r.id) else {
            continue;
        };
        let (from, to) = match (r.facts.onset_scale_s, r.stop_s) {
            (Some(on), Some(stop)) => (on - 1.5, stop + 3.0),
            (Some(on), None) => (on - 1.5, on + 6.0),
            _ => (0.0, trial.duration_s()),
        };
        let status = if r.counted {
            r.error_g
                .map_or_else(String::new, |e| format!("err {e:+.1} g"))
        } else {
            r.status.clone()
        };
        let mut plot = LinePlot::new(
            format!("{} -> {} g: {status}", r.id, target_g),
            "time (s)",
            "grams",
        );
        if let Some(w) = &trial.weight {
            let pts = w
                .t_s
                .iter()
                .zip(&w.grams)
                .filter(|(t, _)| (from..=to).contains(*t))
                .map(|(t, g)| (*t, g - r.facts.tare_g))
                .collect();
            plot = plot.series(Series::line("scale (kept tilting)", pts));
        }
        let est = r
            .trace
            .iter()
            .filter(|(t, _)| (from..=to).contains(t))
            .map(|(t, g)| (t + fall_delay_s, *g))
            .collect();
        plot = plot.series(Series::dashed("estimate at t + d", est));
        if let (Some(stop), Some(o)) = (r.stop_s, &r.outcome) {
            let top = o.final_g.max(target_g).max(r.facts.total_g);
            plot = plot
                .series(Series::line("stop", vec![(stop, 0.0), (stop, top)]))
                .series(Series::dashed(
                    "modelled after stop",
                    modelled_curve(o, stop, fall_delay_s),
                ))
                .series(Series::points(
                    format!("final {:.1} g", o.final_g),
                    vec![(stop + fall_delay_s + o.back_s, o.final_g)],
                ));
        }
        plot = plot.hline(target_g, format!("target {target_g} g"));
        panels.push(plot);
    }
    let columns = 4;
    let rows_n = panels.len().div_ceil(columns).max(1) as u32;
    save_grid_png(path, &panels, columns, (1800, 450 * rows_n))
        .with_context(|| format!("plotting {substance}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{ArmSeries, Capacitance, TrialMeta, WeightSeries};
    use robocap_controller::Controller;

    /// A scale that is still until 5 s, then rises at 50 g/s to 150 g.
    fn ramp() -> Trial {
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
