//! The replay's files: `replay.csv` ([`results_csv`]), `summary.json` ([`ReplaySummary`],
//! from [`ReplayEvaluation::summary`]) and one PNG per substance and target
//! ([`save_substance_png`]).

use super::flow::modelled_curve;
use super::run::ReplayRow;
use super::stats::{summarize, GroupStats};
use super::{ReplayConfig, ReplayEvaluation, PAPER_MEAN_ABS_ERROR_G};
use crate::dataset::Dataset;
use crate::eval::crossval::SkippedTrial;
use crate::feed::replay::TiltProfile;
use crate::plot::{save_grid_png, LinePlot, Series};
use anyhow::{Context, Result};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// `format` of `summary.json`.
pub const SUMMARY_FORMAT: &str = "robocap-eval-replay/1";

/// Header of `replay.csv`.
pub const CSV_HEADER: &str = "id,substance,model,in_sample,target_g,stop_weight_g,\
expected_overpour_g,extrapolated,angle_source,tare_g,total_g,onset_scale_s,reachable,stop,\
stop_s,estimate_at_stop_g,angle_at_stop_deg,w_at_stop_g,in_flight_g,measured_g,flow_rate_g_s,\
onset_angle_deg,back_s,modelled_uncapped_g,modelled_g,capped,final_g,error_g,\
tracking_error_g,owe_model,flow_at_stop_g_s,stop_weight_at_stop_g,counted,status";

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
            r.owe_model
                .map_or_else(String::new, |m| m.name().to_owned()),
            f(r.flow_at_stop_g_s),
            f(r.stop_weight_at_stop_g),
            r.counted.to_string(),
            quote(&r.status),
        ];
        let _ = writeln!(text, "{}", cells.join(","));
    }
    text
}

/// Header of `owe_points.csv` ([`owe_points_csv`]).
pub const OWE_POINTS_HEADER: &str = "substance,id,x_g,overpour_g,flow_g_s";

/// `owe_points.csv` of a leave-one-pour-out calibration: one row per uncorrected replay that
/// stopped at its stop weight, the points every fit of the substance is made of (`x` = the
/// estimate at the stop, the overpour = final - x, the controller's flow at the stop).
pub fn owe_points_csv(ev: &ReplayEvaluation, dataset: &Dataset) -> String {
    let mut text = String::from(OWE_POINTS_HEADER);
    text.push('\n');
    for (substance, points) in &ev.owe_points {
        for p in points {
            let _ = writeln!(
                text,
                "{substance},{},{:.4},{:.4},{}",
                dataset.trials[p.pour].id,
                p.x_g,
                p.overpour_g,
                p.flow_g_s.map_or_else(String::new, |r| format!("{r:.4}"))
            );
        }
    }
    text
}

/// What `summary.json` holds.
#[derive(Debug, Serialize)]
pub struct ReplaySummary<'a> {
    /// The file's format and version, [`SUMMARY_FORMAT`].
    pub format: &'static str,
    /// The dataset replayed, as the caller labels it (`robocap eval-replay`: its path).
    pub dataset: &'a str,
    /// The PWP models, as the caller labels them (their paths), in the order whose indices
    /// [`ReplayRow::model`] holds.
    pub models: &'a [String],
    /// Where the stop plans came from, in words
    /// ([`ReplayCalibration::describe`](super::ReplayCalibration::describe)).
    pub calibration: &'a str,
    /// The targets replayed, g ([`ReplayConfig::targets_g`]).
    pub targets_g: &'a [f64],
    /// The stream's fall delay `d` from the lip to the scale, s
    /// ([`ReplayConfig::fall_delay_s`]).
    pub fall_delay_s: f64,
    /// Half the window of the scale slope that gives the outflow rate, s
    /// ([`ReplayConfig::rate_half_window_s`]).
    pub rate_half_window_s: f64,
    /// Rise above the tare at which the flow counts as begun, g
    /// ([`ReplayConfig::onset_rise_g`]).
    pub onset_rise_g: f64,
    /// A target counts only in recordings whose total is at least target + this, g
    /// ([`ReplayConfig::headroom_g`]).
    pub headroom_g: f64,
    /// The controller's rotate-back speed, deg/s; also sets the flow model's rotate-back time.
    pub back_deg_s: f64,
    /// The controller's wait before pouring forward, s (0 in the replay,
    /// [`replay_control_config`](super::replay_control_config)).
    pub ready_min_s: f64,
    /// The controller's maximum tilt, deg (0.001 deg below the recordings' 123.5 deg hold by
    /// default).
    pub max_angle_deg: f64,
    /// The assumed wrist motion of recordings without `arm.csv` ([`ReplayConfig::tilt`]).
    pub tilt_profile: TiltProfile,
    /// What the measured part of the final weight is, in words ([`MEASURED_TEXT`]).
    pub measured: &'static str,
    /// What the modelled part of the final weight is, in words ([`MODELLED_TEXT`]).
    pub modelled: &'static str,
    /// The paper's mean absolute error after the OWE stop rule, g (3.2), for comparison.
    pub paper_mean_abs_error_g: f64,
    /// Trials not replayed, with why (no `weight.csv`).
    pub skipped: &'a [SkippedTrial],
    /// Statistics per substance x target, substance, target and overall ([`summarize`]).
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
