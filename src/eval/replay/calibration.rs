//! Where the stop plans of a replay come from ([`ReplayCalibration`]): each substance's OWE
//! file, or a leave-one-pour-out fit on uncorrected replays of the other pours, so that no
//! pour is stopped by a calibration that saw it.

use super::run::{run_cases, Case, ReplayRow};
use super::ReplayConfig;
use crate::dataset::Dataset;
use crate::eval::crossval::ModelChoice;
use crate::feed::replay::StopKind;
use crate::pwp::PwpModel;
use crate::stop::owe::{self, OweCalibration};
use crate::train::owe::{compare_models, FitPoint, ModelComparison};
use anyhow::{ensure, Context, Result};
use robocap_controller::StopPlan;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Where the stop plans of a replay come from.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayCalibration {
    /// `owe-<substance>.toml` files of a folder (e.g. the authors' rig's, `calibration/`).
    Files(std::path::PathBuf),
    /// Fitted for this controller on the recordings themselves, by the paper's protocol, and
    /// judged leave-one-pour-out: every pour is first replayed without correction, stopping at
    /// each of `stops_g`, which gives one (estimate at the stop, what followed it, the
    /// controller's flow at the stop) point per pour and stop, the what-followed being the
    /// replay's measured + modelled final less the estimate. A pour's calibration then comes
    /// from the points of the *other* pours of its substance only: the quadratic and the
    /// quadratic + flow model are both fitted by ordinary least squares, and the flow model is
    /// taken only when its leave-one-pour-out RMS *within those other pours* is lower
    /// ([`compare_models`]). No pour is stopped by a calibration that saw it, nor by a model
    /// choice that looked at it.
    LeaveOnePourOut {
        /// Stop weights of the uncorrected replays, g (at least 3): each pour is replayed
        /// stopping when the estimate reaches each of them, one OWE fit point per stop.
        stops_g: Vec<f64>,
    },
}

impl ReplayCalibration {
    /// In words, for the summary.
    pub fn describe(&self) -> String {
        match self {
            ReplayCalibration::Files(dir) => dir.display().to_string(),
            ReplayCalibration::LeaveOnePourOut { stops_g } => format!(
                "leave-one-pour-out: OWE fitted on the other pours of the substance, each replayed \
                 uncorrected at stops {}; quadratic, or quadratic + flow where its \
                 leave-one-pour-out rmse within those pours is lower",
                stops_g
                    .iter()
                    .map(|g| format!("{g}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
}

/// One pour's stop plan per target, keyed by the target's bits (`f64::to_bits`); the error
/// says why a target has none.
pub(super) type TargetPlans = BTreeMap<u64, std::result::Result<StopPlan, NoPlan>>;

/// Every substance's fit points, by substance.
pub(super) type SubstancePoints = BTreeMap<String, Vec<FitPoint>>;

/// One pour's stop plans and the calibration they came from (the rule needs it for a flow
/// term; `None` when too few other pours stopped to fit one).
pub(super) struct PourPlans {
    /// The calibration that stops the pour.
    pub(super) calibration: Option<Arc<OweCalibration>>,
    /// Its plan per target.
    pub(super) targets: TargetPlans,
}

/// Why a replayed pour has no stop plan for a target.
#[derive(Debug, Clone, thiserror::Error)]
pub enum NoPlan {
    /// The calibration gives no stop weight for the target (shared: every case of the pour
    /// and target carries it).
    #[error(transparent)]
    Calibration(std::sync::Arc<owe::OweError>),
    /// Too few other pours of the substance stopped to fit a leave-one-pour-out polynomial.
    #[error(
        "only {pours} uncorrected replays of other `{substance}` pours stopped: too few to fit"
    )]
    TooFewPours {
        /// The substance.
        substance: String,
        /// Other pours of it whose uncorrected replay stopped at the stop weight.
        pours: usize,
    },
}

impl From<owe::OweError> for NoPlan {
    fn from(e: owe::OweError) -> NoPlan {
        NoPlan::Calibration(std::sync::Arc::new(e))
    }
}

/// Each pour's [`PourPlans`] (`pours[k]`'s at `k`), as `calibration` says, and, for a
/// leave-one-pour-out calibration, every substance's fit points (empty for files). A
/// leave-one-pour-out calibration first replays every pour uncorrected at each of its stops
/// (`progress` advances once per replay).
pub(super) fn plans(
    models: &[PwpModel],
    dataset: &Dataset,
    pours: &[(usize, ModelChoice)],
    calibration: &ReplayCalibration,
    cfg: &ReplayConfig,
    progress: &indicatif::ProgressBar,
) -> Result<(Vec<PourPlans>, SubstancePoints)> {
    Ok(match calibration {
        ReplayCalibration::Files(dir) => {
            let mut calibrations: BTreeMap<String, Arc<OweCalibration>> = BTreeMap::new();
            let mut plans = Vec::new();
            for &(i, _) in pours {
                let t = &dataset.trials[i];
                let substance = &t.meta.substance;
                if !calibrations.contains_key(substance) {
                    let cal = owe::load_for(dir, substance)
                        .with_context(|| format!("trial {}: the stop plan", t.id))?;
                    calibrations.insert(substance.clone(), Arc::new(cal));
                }
                let cal = &calibrations[substance];
                plans.push(PourPlans {
                    calibration: Some(cal.clone()),
                    targets: cfg
                        .targets_g
                        .iter()
                        .map(|&g| (g.to_bits(), cal.plan(g).map_err(NoPlan::from)))
                        .collect(),
                });
            }
            (plans, BTreeMap::new())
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
                            .map_err(NoPlan::from),
                        calibration: None,
                    })
                })
                .collect();
            let rows = run_cases(models, dataset, &uncorrected, cfg, progress)?;
            let points = fit_points(dataset, &uncorrected, &rows);
            (loo_plans(dataset, pours, &points, &cfg.targets_g), points)
        }
    })
}

/// The fit points of every uncorrected replay that stopped at its stop weight, by substance:
/// the pour (its trial index), `x` = the estimate at the stop, `y` = final - x, and `r` = the
/// controller's flow at the stop as its decision recorded it (`rows[k]` is `uncorrected[k]`'s).
fn fit_points(dataset: &Dataset, uncorrected: &[Case], rows: &[ReplayRow]) -> SubstancePoints {
    let mut points = SubstancePoints::new();
    for (case, row) in uncorrected.iter().zip(rows) {
        let (Some(x), Some(o)) = (row.estimate_at_stop_g, row.outcome.as_ref()) else {
            continue;
        };
        if !matches!(row.stop, StopKind::StopWeight) {
            continue;
        }
        points
            .entry(dataset.trials[case.trial].meta.substance.clone())
            .or_default()
            .push(FitPoint {
                pour: case.trial,
                x_g: x,
                overpour_g: o.final_g - x,
                flow_g_s: row.flow_at_stop_g_s,
            });
    }
    points
}

/// A substance's calibration fitted to `points`, the model chosen by leave-one-pour-out
/// within them ([`compare_models`]); `None` when fewer than [`crate::train::owe::MIN_POURS`]
/// points.
pub fn fit_calibration(
    substance: &str,
    points: &[FitPoint],
) -> Option<(OweCalibration, ModelComparison)> {
    if points.len() < crate::train::owe::MIN_POURS {
        return None;
    }
    let comparison = compare_models(points);
    Some((comparison.calibration(substance, points), comparison))
}

/// Each pour's plans per target from the calibration fitted to the uncorrected replays of the
/// *other* pours of its substance (the model chosen among those pours alone).
fn loo_plans(
    dataset: &Dataset,
    pours: &[(usize, ModelChoice)],
    points: &SubstancePoints,
    targets_g: &[f64],
) -> Vec<PourPlans> {
    pours
        .iter()
        .map(|&(trial, _)| {
            let substance = &dataset.trials[trial].meta.substance;
            let others: Vec<FitPoint> = points
                .get(substance)
                .into_iter()
                .flatten()
                .filter(|p| p.pour != trial)
                .copied()
                .collect();
            let Some((cal, _)) = fit_calibration(substance, &others) else {
                let err = NoPlan::TooFewPours {
                    substance: substance.clone(),
                    pours: others.len(),
                };
                return PourPlans {
                    calibration: None,
                    targets: targets_g
                        .iter()
                        .map(|&g| (g.to_bits(), Err(err.clone())))
                        .collect(),
                };
            };
            PourPlans {
                targets: targets_g
                    .iter()
                    .map(|&g| (g.to_bits(), cal.plan(g).map_err(NoPlan::from)))
                    .collect(),
                calibration: Some(Arc::new(cal)),
            }
        })
        .collect()
}
