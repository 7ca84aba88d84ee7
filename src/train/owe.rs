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

use crate::dataset::Trial;
use crate::eval::{eval_quadratic, fit_quadratic};
use crate::stop::OweCalibration;

/// Fewest usable pours a fit accepts (a parabola has three coefficients).
pub const MIN_POURS: usize = 3;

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
    /// Measured less fitted overpour, g.
    pub residual_g: f64,
    /// Measured less the overpour predicted by the fit without this pour, g.
    pub loo_residual_g: f64,
}

/// How well the polynomial fits.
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
}

/// A fitted calibration with what it was fitted on.
#[derive(Debug, Clone)]
pub struct OweFit {
    /// The calibration, its `extra` holding a `[fit]` table with [`OweFitStats`], the number
    /// of pours fitted and skipped, and the dataset.
    pub calibration: OweCalibration,
    /// In-sample and leave-one-out residuals, and the range of estimates fitted.
    pub stats: OweFitStats,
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

/// `x` and `y` of one trial, or why it cannot be used.
fn point_of(t: &Trial) -> Result<(f64, f64), SkipReason> {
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
    Ok((x, final_g - x))
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|r| r * r).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m: f64, r| m.max(r.abs()))
}

/// Fits the overpour polynomial of `substance` to its pours among `trials` (trials of other
/// substances are ignored). `dataset` names where the trials came from, for the calibration's
/// `source` and the error.
pub fn fit_owe(trials: &[&Trial], substance: &str, dataset: &str) -> Result<OweFit, OweFitError> {
    let mut ids = Vec::new();
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    let mut skipped = Vec::new();
    let mut total = 0;
    for t in trials.iter().filter(|t| t.meta.substance == substance) {
        total += 1;
        match point_of(t) {
            Ok((x, y)) => {
                ids.push(t.id.clone());
                xs.push(x);
                ys.push(y);
            }
            Err(reason) => skipped.push(Skipped {
                id: t.id.clone(),
                reason,
            }),
        }
    }
    if xs.len() < MIN_POURS {
        return Err(OweFitError::TooFew {
            dataset: dataset.into(),
            substance: substance.into(),
            usable: xs.len(),
            total,
            skipped,
        });
    }
    let coef = fit_quadratic(&xs, &ys);
    let residuals: Vec<f64> = xs
        .iter()
        .zip(&ys)
        .map(|(&x, &y)| y - eval_quadratic(&coef, x))
        .collect();
    let loo: Vec<f64> = (0..xs.len())
        .map(|i| {
            let keep = |v: &[f64]| -> Vec<f64> {
                v.iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(_, &a)| a)
                    .collect()
            };
            let c = fit_quadratic(&keep(&xs), &keep(&ys));
            ys[i] - eval_quadratic(&c, xs[i])
        })
        .collect();
    let x_min = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let x_max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let stats = OweFitStats {
        n: xs.len(),
        rmse_g: rms(&residuals),
        max_abs_residual_g: max_abs(&residuals),
        loo_rmse_g: rms(&loo),
        loo_max_abs_residual_g: max_abs(&loo),
        x_min_g: x_min,
        x_max_g: x_max,
    };
    let mut cal = OweCalibration::new(substance, coef);
    cal.fit_range_g = Some([x_min, x_max]);
    cal.source = format!(
        "robocap-train owe on {dataset} ({} pours of {substance})",
        stats.n
    );
    cal.extra.insert(
        "fit".into(),
        toml::Value::Table(fit_table(&stats, skipped.len(), dataset)),
    );
    let points = ids
        .into_iter()
        .zip(xs.iter().zip(&ys))
        .zip(residuals.iter().zip(&loo))
        .map(|((id, (&x, &y)), (&r, &l))| OwePoint {
            id,
            x_g: x,
            overpour_g: y,
            residual_g: r,
            loo_residual_g: l,
        })
        .collect();
    Ok(OweFit {
        calibration: cal,
        stats,
        points,
        skipped,
    })
}

/// The `[fit]` table of a calibration file.
fn fit_table(s: &OweFitStats, skipped: usize, dataset: &str) -> toml::Table {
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
    use anyhow::Context;
    let cal = &fit.calibration;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = crate::stop::owe::calibration_path(dir, &cal.substance);
    let body = toml::to_string(cal)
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
        [back.c0, back.c1, back.c2] == [cal.c0, cal.c1, cal.c2],
        "{}: the coefficients read back differ from those written",
        path.display()
    );
    Ok(path)
}
