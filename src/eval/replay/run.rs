//! The replays themselves: each [`Case`] (a pour at a target with its stop plan) through the
//! real controller tick ([`replay_stop`]), on a few worker threads, into one [`ReplayRow`]
//! with the stop's outcome and whether the row counts.

use super::calibration::NoPlan;
use super::flow::{recording_facts, stop_outcome, RecordingFacts, StopOutcome};
use super::ReplayConfig;
use crate::dataset::{Dataset, Trial};
use crate::eval::crossval::ModelChoice;
use crate::feed::replay::{replay_stop, StopKind, WristAngle};
use crate::pwp::{PwpModel, PwpPredictor};
use crate::stop::OweCalibration;
use crate::train::owe::OweModel;
use anyhow::Result;
use robocap_controller::StopPlan;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// One replayed pour at one target.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayRow {
    /// The recorded trial's id in the dataset.
    pub id: String,
    /// The trial's substance (from its metadata).
    pub substance: String,
    /// Index of the judging model in the models given ([`choose_model`](crate::eval::crossval::choose_model)).
    pub model: usize,
    /// Whether the judging model trained or validated on the pour (only when every model
    /// that knows its substance did); such rows do not count unless
    /// [`ReplayConfig::include_in_sample`].
    pub in_sample: bool,
    /// The target, g (for an uncorrected replay of a leave-one-pour-out calibration, the
    /// stop weight).
    pub target_g: f64,
    /// The OWE plan's stop weight, g: rotate back once the estimate reaches it (`None` when
    /// the polynomial has no stop weight for the target).
    pub stop_weight_g: Option<f64>,
    /// What the OWE plan expects still to arrive after the stop, g (`None` without a plan).
    pub expected_overpour_g: Option<f64>,
    /// Whether the stop weight lies outside the estimates the calibration was fitted on.
    pub extrapolated: bool,
    /// The model of the calibration that stopped the pour: the quadratic, or quadratic + flow
    /// (`None` for an uncorrected replay or without a calibration).
    pub owe_model: Option<OweModel>,
    /// Where the wrist angle came from: `arm.csv` or `profile`.
    pub angle_source: &'static str,
    /// The recording's tare, total and flow onset on the scale ([`recording_facts`]).
    pub facts: RecordingFacts,
    /// `total >= target + headroom`.
    pub reachable: bool,
    /// How the replayed controller's forward pour ended: at the stop weight, the maximum
    /// angle or the time limit, or with no decision, a fault or no plan.
    pub stop: StopKind,
    /// `t_stop`: recording time of the tick at which rotate-back began, s (`None`: it did
    /// not).
    pub stop_s: Option<f64>,
    /// The PWP estimate at `t_stop`, g.
    pub estimate_at_stop_g: Option<f64>,
    /// The flow the controller saw at `t_stop`, g/s (as its decision recorded it).
    pub flow_at_stop_g_s: Option<f64>,
    /// The stop weight the estimate reached, g: the plan's, or with a flow term the one at
    /// the flow of the moment (`None` for a stop at a limit).
    pub stop_weight_at_stop_g: Option<f64>,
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

/// One case to replay: a pour, a target, its judge and its stop plan.
pub(super) struct Case {
    /// Index of the trial in the dataset.
    pub(super) trial: usize,
    /// The target (or, uncorrected, the stop weight), g.
    pub(super) target_g: f64,
    /// The model that judges the pour.
    pub(super) choice: ModelChoice,
    /// The stop plan, or why there is none.
    pub(super) plan: std::result::Result<StopPlan, NoPlan>,
    /// The calibration the plan came from, for a rule with a flow term (`None`: the plan's
    /// fixed stop weight, as the uncorrected replays stop).
    pub(super) calibration: Option<Arc<OweCalibration>>,
}

/// Replays `cases` on `cfg.threads` workers; the rows come back in the cases' order.
pub(super) fn run_cases(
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
        owe_model: case.calibration.as_ref().map(|c| {
            if c.has_flow() {
                OweModel::Flow
            } else {
                OweModel::Quadratic
            }
        }),
        angle_source: angle.source(),
        facts,
        reachable,
        stop: StopKind::NoDecision,
        stop_s: None,
        estimate_at_stop_g: None,
        flow_at_stop_g_s: None,
        stop_weight_at_stop_g: None,
        outcome: None,
        error_g: None,
        counted: false,
        status: String::new(),
        trace: Vec::new(),
    };
    let plan = match &case.plan {
        Ok(p) => *p,
        Err(e) => {
            row.stop = StopKind::NoPlan(e.to_string());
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
    let predictor = PwpPredictor::new(model.clone(), 1);
    let controller = match &case.calibration {
        Some(cal) => crate::stop::owe_controller_with(
            cfg.control.clone(),
            plan,
            cal,
            predictor,
            substance_row,
        ),
        None => crate::stop::owe_controller(cfg.control.clone(), plan, predictor, substance_row),
    }
    .map_err(|e| anyhow::anyhow!("trial {}: controller: {e}", trial.id))?;
    let replay = replay_stop(controller, trial, &angle);
    row.stop = replay.kind.clone();
    row.stop_s = replay.stop_s;
    row.estimate_at_stop_g = replay.estimate_at_stop_g;
    row.flow_at_stop_g_s = replay.flow_at_stop_g_s;
    row.stop_weight_at_stop_g = replay.stop_weight_at_stop_g;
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
