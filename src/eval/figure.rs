//! The per-trial figure of an evaluation, like Fig. 7 of the RoboCAP paper: measured weight
//! against time, the PWP's estimate drawn at the time it refers to, and the stop levels.

use super::fit::eval_quadratic;
use super::pwp::{aligned_time, LEVELS_G};
use crate::dataset::Trial;
use crate::plot::{LinePlot, Series, SeriesStyle};
use crate::predict::PredictionRow;

/// Builds the figure of one trial: `weight.csv` as a solid line, the estimate `w_hat` at
/// `t + window + o_end` dashed, the calibrated estimate (when `calibration` is given) dashed,
/// and a horizontal line at each level of [`LEVELS_G`].
pub fn trial_figure(
    trial: &Trial,
    rows: &[PredictionRow],
    window_s: f64,
    calibration: Option<[f64; 3]>,
    title: &str,
) -> LinePlot {
    let mut plot = LinePlot::new(title, "time (s)", "grams poured");
    if let Some(w) = &trial.weight {
        let points = w.t_s.iter().copied().zip(w.grams.iter().copied()).collect();
        plot = plot.series(Series::new("measured", points, SeriesStyle::Line));
    }
    let shifted = |f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
        rows.iter()
            .map(|r| (aligned_time(r, window_s), f(r.w_hat_g)))
            .collect()
    };
    plot = plot.series(Series::new(
        format!("estimate at t + {window_s} s + o_end"),
        shifted(&|w| w),
        SeriesStyle::DashedLine,
    ));
    if let Some(c) = calibration {
        plot = plot.series(Series::new(
            "calibrated estimate",
            shifted(&|w| eval_quadratic(&c, w)),
            SeriesStyle::DashedLine,
        ));
    }
    for level in LEVELS_G {
        plot = plot.hline(level, format!("{level} g"));
    }
    plot
}
