//! `robocap-train owe`: fits one substance's Overpoured Weight Estimation polynomial to
//! recorded pours.
//!
//! For each pour, `x` is the controller's estimate when rotate-back began
//! (`meta.extra["estimate_at_stop_g"]`, a key of `meta.json` beyond the standard ones, as the
//! pour recorder writes it) and `y = meta.final_g - x` the grams that followed (the scale's
//! final weight less `x`). Ordinary least squares gives
//! `overpour_g = c0 + c1 x + c2 x^2` ([`fit_quadratic`]). Pours that did not end normally
//! (`meta.extra.outcome` other than `"done"`), lack either number, or began rotate-back short
//! of their `extra.stop_weight_g` (the largest tilt or the time limit ended the forward pour)
//! are skipped, each with its reason.
//!
//! Besides the in-sample residuals the fit reports leave-one-out residuals: each pour's
//! overpour predicted by the polynomial fitted to all the others. Their RMS is the honest
//! estimate of how far a new pour's final weight lands from its target, since the in-sample
//! RMS is flattered by the three coefficients fitted to the very same points.
//!
//! **The flow model.** The overpour depends on the flow at rotate-back, not only on `x`
//! (docs/pour-eval.md). Where the pours record the controller's flow at the stop
//! (`meta.extra["flow_at_stop_g_s"]`, `r`, g/s), a second model is fitted beside the
//! quadratic, `overpour_g = c0 + c1 x + c2 x^2 + c3 r` ([`fit_quadratic_flow`]), and the two are
//! compared by their leave-one-pour-out RMS ([`compare_models`]): the flow model is chosen only
//! when its LOO RMS is lower, and only with at least [`MIN_FLOW_POURS`] pours, every one with a
//! recorded flow (older recordings lack it: then the quadratic, and the reason is said). Its
//! calibration is a `robocap-owe/2` file with `c3`, `flow_ref_g_s` (the fit's mean flow) and
//! `flow_range_g_s`.

use crate::dataset::Trial;
use crate::eval::{eval_quadratic, eval_quadratic_flow, fit_quadratic, fit_quadratic_flow};
use crate::stop::provenance::{MixedPours, Provenance};
use crate::stop::OweCalibration;
use serde::Serialize;

/// Fewest usable pours a fit accepts (a parabola has three coefficients).
pub const MIN_POURS: usize = 3;

/// Fewest pours with a recorded flow for the flow model to be tried: it has four
/// coefficients, and each leave-one-pour-out fit must still have a couple of pours to spare.
pub const MIN_FLOW_POURS: usize = 6;

/// Which overpour model a calibration uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OweModel {
    /// The paper's `c0 + c1 x + c2 x^2`.
    Quadratic,
    /// `c0 + c1 x + c2 x^2 + c3 r`, `r` the controller's flow at rotate-back.
    Flow,
}

impl OweModel {
    /// `quadratic` or `flow` (the name in files and tables).
    pub fn name(self) -> &'static str {
        match self {
            OweModel::Quadratic => "quadratic",
            OweModel::Flow => "flow",
        }
    }
}

/// One point of an overpour fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitPoint {
    /// The pour it came from: leave-one-pour-out leaves every point of a pour out together
    /// (a recorded pour replayed at several stops gives several points).
    pub pour: usize,
    /// The estimate at rotate-back, g.
    pub x_g: f64,
    /// What followed it, g.
    pub overpour_g: f64,
    /// The controller's flow at rotate-back, g/s, if recorded.
    pub flow_g_s: Option<f64>,
}

/// One model fitted to a set of points, with its in-sample and leave-one-pour-out residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFit<const N: usize> {
    /// The coefficients: `[c0, c1, c2]`, or `[c0, c1, c2, c3]` for the flow model.
    pub coefficients: [f64; N],
    /// Measured less fitted overpour, per point, g.
    pub residuals: Vec<f64>,
    /// Measured less the overpour predicted by the fit without the point's pour, g.
    pub loo_residuals: Vec<f64>,
}

impl<const N: usize> ModelFit<N> {
    /// RMS of the in-sample residuals, g.
    pub fn rmse_g(&self) -> f64 {
        rms(&self.residuals)
    }

    /// RMS of the leave-one-pour-out residuals, g.
    pub fn loo_rmse_g(&self) -> f64 {
        rms(&self.loo_residuals)
    }
}

/// The flow model, when it could be fitted, and the flows it saw.
#[derive(Debug, Clone, PartialEq)]
pub struct FlowModelFit {
    /// Coefficients and residuals.
    pub fit: ModelFit<4>,
    /// The mean flow of the points, g/s: the plan's reference flow.
    pub flow_ref_g_s: f64,
    /// Smallest and largest flow of the points, g/s.
    pub flow_range_g_s: [f64; 2],
}

/// Why the flow model was not fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowUnavailable {
    /// Some pours have no recorded flow (recorded before the controller measured it).
    #[error(
        "{missing} of {pours} pour(s) have no flow_at_stop_g_s (recorded before the controller \
         measured the flow): the flow model needs it for every pour"
    )]
    MissingFlow {
        /// Pours without a flow.
        missing: usize,
        /// Pours in the fit.
        pours: usize,
    },
    /// Too few pours for four coefficients and their leave-one-pour-out.
    #[error(
        "{pours} pour(s) with a recorded flow, the flow model needs at least {MIN_FLOW_POURS}"
    )]
    TooFewPours {
        /// Pours with a recorded flow.
        pours: usize,
    },
    /// The flows cannot determine `c3` (they never vary, or only with `x`), on all the pours
    /// or with one of them left out.
    #[error("the recorded flows do not determine a flow term (constant, or a function of x)")]
    Singular,
}

/// Both models fitted to the same points, and the one a calibration should use.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelComparison {
    /// Distinct pours among the points.
    pub pours: usize,
    /// The quadratic.
    pub quadratic: ModelFit<3>,
    /// The flow model, or why there is none.
    pub flow: Result<FlowModelFit, FlowUnavailable>,
    /// The flow model when it was fitted and its leave-one-pour-out RMS is lower than the
    /// quadratic's, else the quadratic.
    pub chosen: OweModel,
}

impl ModelComparison {
    /// The flow model's leave-one-pour-out RMS, g, when it was fitted.
    pub fn flow_loo_rmse_g(&self) -> Option<f64> {
        self.flow.as_ref().ok().map(|f| f.fit.loo_rmse_g())
    }

    /// The chosen model's residuals and leave-one-pour-out residuals.
    pub fn chosen_residuals(&self) -> (&[f64], &[f64]) {
        match (&self.flow, self.chosen) {
            (Ok(f), OweModel::Flow) => (&f.fit.residuals, &f.fit.loo_residuals),
            _ => (&self.quadratic.residuals, &self.quadratic.loo_residuals),
        }
    }

    /// The calibration of `substance` with the chosen model: `c0, c1, c2` (and `c3`,
    /// `flow_ref_g_s`, `flow_range_g_s` for the flow model), `fit_range_g` the points' `x`.
    pub fn calibration(&self, substance: &str, points: &[FitPoint]) -> OweCalibration {
        let lo = points.iter().map(|p| p.x_g).fold(f64::INFINITY, f64::min);
        let hi = points
            .iter()
            .map(|p| p.x_g)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut cal = match (&self.flow, self.chosen) {
            (Ok(f), OweModel::Flow) => {
                let [c0, c1, c2, c3] = f.fit.coefficients;
                OweCalibration::new(substance, [c0, c1, c2]).with_flow(
                    c3,
                    f.flow_ref_g_s,
                    Some(f.flow_range_g_s),
                )
            }
            _ => OweCalibration::new(substance, self.quadratic.coefficients),
        };
        cal.fit_range_g = Some([lo, hi]);
        cal
    }
}

/// Each distinct pour's points left out in turn: `fit` on the others, `predict` each left-out
/// point; the residuals in the points' order. `None` when a fit without one pour fails.
fn leave_one_pour_out<C>(
    points: &[FitPoint],
    fit: impl Fn(&[&FitPoint]) -> Option<C>,
    predict: impl Fn(&C, &FitPoint) -> f64,
) -> Option<Vec<f64>> {
    let mut loo = vec![f64::NAN; points.len()];
    let mut pours: Vec<usize> = points.iter().map(|p| p.pour).collect();
    pours.sort_unstable();
    pours.dedup();
    for pour in pours {
        let others: Vec<&FitPoint> = points.iter().filter(|p| p.pour != pour).collect();
        let c = fit(&others)?;
        for (i, p) in points.iter().enumerate().filter(|(_, p)| p.pour == pour) {
            loo[i] = p.overpour_g - predict(&c, p);
        }
    }
    Some(loo)
}

fn quadratic_of(points: &[&FitPoint]) -> [f64; 3] {
    let xs: Vec<f64> = points.iter().map(|p| p.x_g).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.overpour_g).collect();
    fit_quadratic(&xs, &ys)
}

fn flow_of(points: &[&FitPoint]) -> Option<[f64; 4]> {
    let xs: Vec<f64> = points.iter().map(|p| p.x_g).collect();
    let rs: Vec<f64> = points.iter().map(|p| p.flow_g_s).collect::<Option<_>>()?;
    let ys: Vec<f64> = points.iter().map(|p| p.overpour_g).collect();
    fit_quadratic_flow(&xs, &rs, &ys)
}

/// Fits the quadratic and, where the points allow ([`FlowUnavailable`]), the flow model to
/// `points` by ordinary least squares, computes each one's leave-one-pour-out residuals
/// (every point of a pour predicted by the fit to the other pours), and chooses the flow model
/// only when its LOO RMS is lower.
pub fn compare_models(points: &[FitPoint]) -> ModelComparison {
    let all: Vec<&FitPoint> = points.iter().collect();
    let mut pours: Vec<usize> = points.iter().map(|p| p.pour).collect();
    pours.sort_unstable();
    pours.dedup();
    let q = quadratic_of(&all);
    let quadratic = ModelFit {
        coefficients: q,
        residuals: points
            .iter()
            .map(|p| p.overpour_g - eval_quadratic(&q, p.x_g))
            .collect(),
        loo_residuals: leave_one_pour_out(
            points,
            |ps| Some(quadratic_of(ps)),
            |c, p| eval_quadratic(c, p.x_g),
        )
        .expect("a quadratic fit always gives coefficients"),
    };
    let flow = (|| {
        let mut missing: Vec<usize> = points
            .iter()
            .filter(|p| p.flow_g_s.is_none())
            .map(|p| p.pour)
            .collect();
        missing.sort_unstable();
        missing.dedup();
        if !missing.is_empty() {
            return Err(FlowUnavailable::MissingFlow {
                missing: missing.len(),
                pours: pours.len(),
            });
        }
        if pours.len() < MIN_FLOW_POURS {
            return Err(FlowUnavailable::TooFewPours { pours: pours.len() });
        }
        let c = flow_of(&all).ok_or(FlowUnavailable::Singular)?;
        let r = |p: &FitPoint| p.flow_g_s.unwrap_or(f64::NAN);
        let loo = leave_one_pour_out(points, flow_of, |c, p| eval_quadratic_flow(c, p.x_g, r(p)))
            .ok_or(FlowUnavailable::Singular)?;
        let flows: Vec<f64> = points.iter().map(r).collect();
        Ok(FlowModelFit {
            fit: ModelFit {
                coefficients: c,
                residuals: points
                    .iter()
                    .map(|p| p.overpour_g - eval_quadratic_flow(&c, p.x_g, r(p)))
                    .collect(),
                loo_residuals: loo,
            },
            flow_ref_g_s: flows.iter().sum::<f64>() / flows.len() as f64,
            flow_range_g_s: [
                flows.iter().copied().fold(f64::INFINITY, f64::min),
                flows.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ],
        })
    })();
    let chosen = match &flow {
        Ok(f) if f.fit.loo_rmse_g() < quadratic.loo_rmse_g() => OweModel::Flow,
        _ => OweModel::Quadratic,
    };
    ModelComparison {
        pours: pours.len(),
        quadratic,
        flow,
        chosen,
    }
}

/// An estimate this far below the stop weight still counts as having reached it, g.
const STOP_TOLERANCE_G: f64 = 0.05;

/// A pour left out of the fit, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// The trial's id.
    pub id: String,
    /// Why it was left out.
    pub reason: SkipReason,
}

/// Why a pour cannot be a point of the fit; the message names the key of `meta.json`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SkipReason {
    /// `extra.outcome` is not `"done"` (the pour was aborted or failed).
    #[error("outcome is {0}, not \"done\"")]
    NotDone(serde_json::Value),
    /// `meta.json` lacks a key the fit needs.
    #[error("meta.json has no {0}")]
    Missing(&'static str),
    /// A key the fit reads as a number holds something else.
    #[error("{0} is {1}, not a number")]
    NotANumber(&'static str, serde_json::Value),
    /// Rotate-back began short of `extra.stop_weight_g`.
    #[error(
        "rotate-back began at estimate {estimate_g:.1} g, short of the stop weight {stop_g:.1} g (largest tilt or time limit)"
    )]
    ShortOfStop {
        /// The estimate when rotate-back began, g.
        estimate_g: f64,
        /// The pour's stop weight, g.
        stop_g: f64,
    },
    /// The estimate or the final weight is NaN or infinite.
    #[error("estimate {estimate_g} or final_g {final_g} is not finite")]
    NotFinite {
        /// The estimate when rotate-back began, g.
        estimate_g: f64,
        /// The scale's final weight, g.
        final_g: f64,
    },
}

/// One pour in the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct OwePoint {
    /// The pour's trial id.
    pub id: String,
    /// Estimate at rotate-back, g.
    pub x_g: f64,
    /// Final weight less `x`, g.
    pub overpour_g: f64,
    /// The controller's flow at rotate-back (`flow_at_stop_g_s`), g/s, if recorded.
    pub flow_g_s: Option<f64>,
    /// Measured less fitted overpour (the chosen model), g.
    pub residual_g: f64,
    /// Measured less the overpour predicted by the fit without this pour (the chosen model),
    /// g.
    pub loo_residual_g: f64,
}

/// How well the polynomial fits (the residuals of the chosen model).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OweFitStats {
    /// Pours fitted.
    pub n: usize,
    /// RMS of the in-sample residuals, g.
    pub rmse_g: f64,
    /// Largest in-sample residual, g.
    pub max_abs_residual_g: f64,
    /// RMS of the leave-one-out residuals, g.
    pub loo_rmse_g: f64,
    /// Largest leave-one-out residual, g.
    pub loo_max_abs_residual_g: f64,
    /// Smallest `x` fitted, g.
    pub x_min_g: f64,
    /// Largest `x` fitted, g.
    pub x_max_g: f64,
    /// The model chosen.
    pub model: OweModel,
    /// The quadratic's leave-one-out RMS, g.
    pub quadratic_loo_rmse_g: f64,
    /// The flow model's leave-one-out RMS, g, when it could be fitted.
    pub flow_loo_rmse_g: Option<f64>,
    /// The mean recorded flow, g/s, when the flow model was fitted.
    pub flow_ref_g_s: Option<f64>,
    /// Smallest and largest recorded flow, g/s, when the flow model was fitted.
    pub flow_range_g_s: Option<[f64; 2]>,
}

/// A fitted calibration with what it was fitted on.
#[derive(Debug, Clone)]
pub struct OweFit {
    /// The calibration, its `extra` holding a `[fit]` table with [`OweFitStats`], the number
    /// of pours fitted and skipped, and the dataset.
    pub calibration: OweCalibration,
    /// In-sample and leave-one-out residuals, and the range of estimates fitted.
    pub stats: OweFitStats,
    /// Both models and their leave-one-out RMS: which was chosen, and why the flow model was
    /// not fitted when it was not.
    pub comparison: ModelComparison,
    /// The pours fitted, in the order given.
    pub points: Vec<OwePoint>,
    /// The substance's pours left out.
    pub skipped: Vec<Skipped>,
}

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OweFitError {
    /// Fewer usable pours of the substance than a parabola needs ([`MIN_POURS`]).
    #[error(
        "{dataset}: {usable} usable pour(s) of `{substance}` for an overpour fit, need at least \
         {MIN_POURS}{}",
        skipped_note(.skipped, *.total)
    )]
    TooFew {
        /// Where the trials came from, as given to [`fit_owe`].
        dataset: String,
        /// The substance to be fitted.
        substance: String,
        /// Its pours that could be points of the fit.
        usable: usize,
        /// Pours of the substance in the dataset.
        total: usize,
        /// Its pours left out, and why.
        skipped: Vec<Skipped>,
    },
    /// The usable pours were not all made with one setup (PWP, speeds, container, rig): one
    /// calibration cannot be for all of them.
    #[error("{dataset}: the pours of `{substance}` mix setups: {mixed}")]
    MixedSetups {
        /// Where the trials came from, as given to [`fit_owe`].
        dataset: String,
        /// The substance to be fitted.
        substance: String,
        /// The first pour that differs, and how.
        mixed: MixedPours,
    },
}

fn skipped_note(skipped: &[Skipped], total: usize) -> String {
    if total == 0 {
        return " (the dataset has no pour of it)".into();
    }
    let mut s = format!(" ({total} in the dataset; skipped: ");
    for (i, k) in skipped.iter().take(5).enumerate() {
        if i > 0 {
            s.push_str("; ");
        }
        s.push_str(&format!("{}: {}", k.id, k.reason));
    }
    if skipped.len() > 5 {
        s.push_str(&format!("; and {} more", skipped.len() - 5));
    }
    s.push(')');
    s
}

/// `x`, `y` and the recorded flow of one trial, or why it cannot be used.
fn point_of(t: &Trial) -> Result<(f64, f64, Option<f64>), SkipReason> {
    let extra = &t.meta.extra;
    match extra.get("outcome") {
        Some(serde_json::Value::String(o)) if o == "done" => {}
        Some(v) => return Err(SkipReason::NotDone(v.clone())),
        None => return Err(SkipReason::Missing("outcome")),
    }
    let x = match extra.get("estimate_at_stop_g") {
        Some(v) => v
            .as_f64()
            .ok_or_else(|| SkipReason::NotANumber("estimate_at_stop_g", v.clone()))?,
        None => return Err(SkipReason::Missing("estimate_at_stop_g")),
    };
    if let Some(stop_g) = extra.get("stop_weight_g").and_then(|v| v.as_f64()) {
        // Rotate-back that began short of the stop weight came from the largest tilt or the
        // time limit: the container was emptying differently, not a stop the controller makes.
        if x < stop_g - STOP_TOLERANCE_G {
            return Err(SkipReason::ShortOfStop {
                estimate_g: x,
                stop_g,
            });
        }
    }
    let final_g = t.meta.final_g.ok_or(SkipReason::Missing("final_g"))?;
    if !(x.is_finite() && final_g.is_finite()) {
        return Err(SkipReason::NotFinite {
            estimate_g: x,
            final_g,
        });
    }
    // Older recordings have no flow (or `null`): the flow model is then unavailable.
    let flow = match extra.get("flow_at_stop_g_s") {
        None | Some(serde_json::Value::Null) => None,
        Some(v) => Some(
            v.as_f64()
                .filter(|r| r.is_finite())
                .ok_or_else(|| SkipReason::NotANumber("flow_at_stop_g_s", v.clone()))?,
        ),
    };
    Ok((x, final_g - x, flow))
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|r| r * r).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m: f64, r| m.max(r.abs()))
}

/// Fits the overpour polynomial of `substance` to its pours among `trials` (trials of other
/// substances are ignored). `dataset` names where the trials came from (its folder's name, not
/// a machine path: it is written into the calibration's `source`, `[fit]` and
/// `[provenance]`), for the error too. The calibration's provenance is what the fitted pours
/// agree on ([`Provenance::of_pours`]); pours of mixed setups are an error.
pub fn fit_owe(trials: &[&Trial], substance: &str, dataset: &str) -> Result<OweFit, OweFitError> {
    let mut used: Vec<&Trial> = Vec::new();
    let mut ids = Vec::new();
    let mut points = Vec::new();
    let mut skipped = Vec::new();
    let mut total = 0;
    for t in trials.iter().filter(|t| t.meta.substance == substance) {
        total += 1;
        match point_of(t) {
            Ok((x, y, flow)) => {
                points.push(FitPoint {
                    pour: ids.len(),
                    x_g: x,
                    overpour_g: y,
                    flow_g_s: flow,
                });
                ids.push(t.id.clone());
                used.push(t);
            }
            Err(reason) => skipped.push(Skipped {
                id: t.id.clone(),
                reason,
            }),
        }
    }
    if points.len() < MIN_POURS {
        return Err(OweFitError::TooFew {
            dataset: dataset.into(),
            substance: substance.into(),
            usable: points.len(),
            total,
            skipped,
        });
    }
    let provenance = Provenance::of_pours(&used, Some(dataset.into())).map_err(|mixed| {
        OweFitError::MixedSetups {
            dataset: dataset.into(),
            substance: substance.into(),
            mixed,
        }
    })?;
    // One pour per point: leave-one-pour-out is leave-one-out.
    let comparison = compare_models(&points);
    let (residuals, loo) = comparison.chosen_residuals();
    let mut cal = comparison.calibration(substance, &points);
    let [x_min, x_max] = cal.fit_range_g.expect("the fit sets its range");
    let flow = comparison.flow.as_ref().ok();
    let stats = OweFitStats {
        n: points.len(),
        rmse_g: rms(residuals),
        max_abs_residual_g: max_abs(residuals),
        loo_rmse_g: rms(loo),
        loo_max_abs_residual_g: max_abs(loo),
        x_min_g: x_min,
        x_max_g: x_max,
        model: comparison.chosen,
        quadratic_loo_rmse_g: comparison.quadratic.loo_rmse_g(),
        flow_loo_rmse_g: comparison.flow_loo_rmse_g(),
        flow_ref_g_s: flow.map(|f| f.flow_ref_g_s),
        flow_range_g_s: flow.map(|f| f.flow_range_g_s),
    };
    cal.source = format!(
        "robocap-train owe on {dataset} ({} pours of {substance})",
        stats.n
    );
    cal.provenance = Some(provenance);
    let unavailable = comparison.flow.as_ref().err().map(|e| e.to_string());
    cal.extra.insert(
        "fit".into(),
        toml::Value::Table(fit_table(
            &stats,
            skipped.len(),
            dataset,
            unavailable.as_deref(),
        )),
    );
    let points = ids
        .into_iter()
        .zip(&points)
        .zip(residuals.iter().zip(loo))
        .map(|((id, p), (&r, &l))| OwePoint {
            id,
            x_g: p.x_g,
            overpour_g: p.overpour_g,
            flow_g_s: p.flow_g_s,
            residual_g: r,
            loo_residual_g: l,
        })
        .collect();
    Ok(OweFit {
        calibration: cal,
        stats,
        comparison,
        points,
        skipped,
    })
}

/// The `[fit]` table of a calibration file: the chosen model's statistics, both models'
/// leave-one-out RMS, which was chosen, the flows seen and why the flow model is missing when
/// it is (`flow_unavailable`).
pub fn fit_table(
    s: &OweFitStats,
    skipped: usize,
    dataset: &str,
    flow_unavailable: Option<&str>,
) -> toml::Table {
    // Grams to the milligram: the statistics are not more precise than that.
    let g = |v: f64| toml::Value::Float((v * 1000.0).round() / 1000.0);
    let mut t = toml::Table::new();
    t.insert("dataset".into(), toml::Value::String(dataset.into()));
    t.insert("pours".into(), toml::Value::Integer(s.n as i64));
    t.insert("skipped".into(), toml::Value::Integer(skipped as i64));
    t.insert("rmse_g".into(), g(s.rmse_g));
    t.insert("max_abs_residual_g".into(), g(s.max_abs_residual_g));
    t.insert("loo_rmse_g".into(), g(s.loo_rmse_g));
    t.insert("loo_max_abs_residual_g".into(), g(s.loo_max_abs_residual_g));
    t.insert(
        "x_range_g".into(),
        toml::Value::Array(vec![g(s.x_min_g), g(s.x_max_g)]),
    );
    t.insert("model".into(), toml::Value::String(s.model.name().into()));
    t.insert("quadratic_loo_rmse_g".into(), g(s.quadratic_loo_rmse_g));
    if let Some(v) = s.flow_loo_rmse_g {
        t.insert("flow_loo_rmse_g".into(), g(v));
    }
    if let Some(v) = s.flow_ref_g_s {
        t.insert("flow_ref_g_s".into(), g(v));
    }
    if let Some([lo, hi]) = s.flow_range_g_s {
        t.insert(
            "flow_range_g_s".into(),
            toml::Value::Array(vec![g(lo), g(hi)]),
        );
    }
    if let Some(why) = flow_unavailable {
        t.insert("flow_unavailable".into(), toml::Value::String(why.into()));
    }
    t.insert(
        "fitted_by".into(),
        toml::Value::String(format!("robocap-train {}", env!("CARGO_PKG_VERSION"))),
    );
    t
}

/// Writes `fit`'s calibration to `<dir>/owe-<substance>.toml` (creating `dir`), each line of
/// `comment` as a `#` line above the keys, and reads it back to check it loads. Returns the
/// path.
pub fn write_calibration(
    fit: &OweFit,
    dir: &std::path::Path,
    comment: &str,
) -> anyhow::Result<std::path::PathBuf> {
    write_calibration_file(&fit.calibration, dir, comment)
}

/// Writes `cal` to `<dir>/owe-<substance>.toml` (creating `dir`, format tag as
/// [`OweCalibration::to_toml`]), each line of `comment` as a `#` line above the keys, and
/// reads it back to check it loads with the same coefficients. Returns the path.
pub fn write_calibration_file(
    cal: &OweCalibration,
    dir: &std::path::Path,
    comment: &str,
) -> anyhow::Result<std::path::PathBuf> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = crate::stop::owe::calibration_path(dir, &cal.substance);
    let body = cal
        .to_toml()
        .with_context(|| format!("serializing the calibration of {}", cal.substance))?;
    let mut text = String::new();
    for line in comment.lines() {
        text.push_str(if line.is_empty() { "#" } else { "# " });
        text.push_str(line);
        text.push('\n');
    }
    text.push_str(&body);
    crate::output::write_atomic(&path, text)
        .with_context(|| format!("writing {}", path.display()))?;
    let back = crate::stop::owe::load_for(dir, &cal.substance)
        .with_context(|| format!("reading back {}", path.display()))?;
    anyhow::ensure!(
        [back.c0, back.c1, back.c2, back.c3] == [cal.c0, cal.c1, cal.c2, cal.c3],
        "{}: the coefficients read back differ from those written",
        path.display()
    );
    Ok(path)
}
