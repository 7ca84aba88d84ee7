//! Where the stop plans of a replay come from ([`ReplayCalibration`]): each substance's OWE
//! file, or a leave-one-pour-out fit on uncorrected replays of the other pours, so that no
//! pour is stopped by a calibration that saw it.

use super::run::{run_cases, Case, ReplayRow};
use super::ReplayConfig;
use crate::dataset::Dataset;
use crate::eval::crossval::ModelChoice;
use crate::eval::fit_quadratic;
use crate::feed::replay::StopKind;
use crate::pwp::PwpModel;
use crate::stop::owe::{self, OweCalibration};
use anyhow::{ensure, Context, Result};
use robocap_controller::StopPlan;
use std::collections::BTreeMap;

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

/// One pour's stop plan per target, keyed by the target's bits (`f64::to_bits`); the error
/// says why a target has none.
pub(super) type TargetPlans = BTreeMap<u64, std::result::Result<StopPlan, NoPlan>>;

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

/// Each pour's [`TargetPlans`] (`pours[k]`'s at `k`), as `calibration` says. A
/// leave-one-pour-out calibration first replays every pour uncorrected at each of its stops
/// (`progress` advances once per replay).
pub(super) fn plans(
    models: &[PwpModel],
    dataset: &Dataset,
    pours: &[(usize, ModelChoice)],
    calibration: &ReplayCalibration,
    cfg: &ReplayConfig,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<TargetPlans>> {
    Ok(match calibration {
        ReplayCalibration::Files(dir) => {
            let mut calibrations: BTreeMap<String, OweCalibration> = BTreeMap::new();
            let mut plans = Vec::new();
            for &(i, _) in pours {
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
                        .map(|&g| (g.to_bits(), cal.plan(g).map_err(NoPlan::from)))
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
                            .map_err(NoPlan::from),
                    })
                })
                .collect();
            let rows = run_cases(models, dataset, &uncorrected, cfg, progress)?;
            loo_plans(dataset, pours, &uncorrected, &rows, &cfg.targets_g)
        }
    })
}

/// Each pour's plan per target from the OWE fitted to the uncorrected replays of the other
/// pours of its substance (`rows[k]` is `uncorrected[k]`'s).
fn loo_plans(
    dataset: &Dataset,
    pours: &[(usize, ModelChoice)],
    uncorrected: &[Case],
    rows: &[ReplayRow],
    targets_g: &[f64],
) -> Vec<TargetPlans> {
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
                    return Err(NoPlan::TooFewPours {
                        substance: substance.clone(),
                        pours: xs.len(),
                    });
                }
                let mut cal = OweCalibration::new(substance.clone(), fit_quadratic(&xs, &ys));
                let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                cal.fit_range_g = Some([lo, hi]);
                cal.plan(target_g).map_err(NoPlan::from)
            };
            targets_g
                .iter()
                .map(|&g| (g.to_bits(), plan_for(g)))
                .collect()
        })
        .collect()
}
