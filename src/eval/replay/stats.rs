//! The replay's statistics: [`GroupStats`] per substance x target, per substance, per target
//! and overall ([`summarize`]), and the same as a text table beside the paper's number
//! ([`summary_table`]).

use super::flow::StopOutcome;
use super::run::ReplayRow;
use super::PAPER_MEAN_ABS_ERROR_G;
use crate::eval::pwp::mean;
use crate::eval::table::{grams, TextTable};
use crate::feed::replay::StopKind;
use crate::train::owe::OweModel;
use serde::Serialize;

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
    /// Pours (distinct ids) among the counted rows whose calibration has a flow term
    /// (quadratic + flow).
    pub flow_model_pours: usize,
    /// Mean |final - target| over the counted rows, g (final = measured + modelled).
    pub mean_abs_error_g: Option<f64>,
    /// Largest |final - target| over the counted rows, g.
    pub max_abs_error_g: Option<f64>,
    /// Mean signed final - target over the counted rows, g (over- is positive).
    pub mean_error_g: Option<f64>,
    /// Mean measured part of the final weight over the counted rows, g
    /// (`W(t_stop + d) - tare`, from `weight.csv`).
    pub mean_measured_g: Option<f64>,
    /// Mean modelled part of the final weight over the counted rows, g (what still flows
    /// out during rotate-back, after the cap).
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
        flow_model_pours: {
            let mut ids: Vec<&str> = counted
                .iter()
                .filter(|(r, _, _)| r.owe_model == Some(OweModel::Flow))
                .map(|(r, _, _)| r.id.as_str())
                .collect();
            ids.sort_unstable();
            ids.dedup();
            ids.len()
        },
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
        if g.flow_model_pours > 0 {
            notes.push(format!("{} flow-model pours", g.flow_model_pours));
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
