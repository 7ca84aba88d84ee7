//! The experiment's numbers: [`ErrorStats`] of a group of pours, the groups per substance x
//! target, substance, target and overall ([`summarize`]), and the paper's table of them
//! ([`summary_table`]).

use super::grid::fmt_g;
use super::run::{PourResult, PourStatus};
use crate::eval::table::TextTable;
use crate::sim::Substance;
use serde::Serialize;
use std::fmt::Write as _;

/// Error statistics of a group of pours, g. `None` where no pour counted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Pours in the group.
    pub pours: usize,
    /// Pours whose errors count ([`PourResult::counted`]).
    pub counted: usize,
    /// Pours that did not finish normally (aborted, unfinished, error, no scale reading).
    pub failed: usize,
    /// Counted pours that rotated back at the maximum angle or the time limit.
    pub limit_stops: usize,
    /// Mean |final_g - target| over the counted pours, g.
    pub mean_abs_g: Option<f64>,
    /// Largest |final_g - target| over the counted pours, g.
    pub max_abs_g: Option<f64>,
    /// Mean of final_g - target (over- is positive).
    pub mean_error_g: Option<f64>,
    /// Mean |true_g - target| over the same counted pours, g (the simulator's truth: grams
    /// that left the container).
    pub mean_abs_true_g: Option<f64>,
    /// Largest |true_g - target| over the same counted pours, g.
    pub max_abs_true_g: Option<f64>,
}

impl ErrorStats {
    /// The statistics of `results`.
    pub fn of<'a>(results: impl IntoIterator<Item = &'a PourResult>) -> ErrorStats {
        let mut s = ErrorStats {
            pours: 0,
            counted: 0,
            failed: 0,
            limit_stops: 0,
            mean_abs_g: None,
            max_abs_g: None,
            mean_error_g: None,
            mean_abs_true_g: None,
            max_abs_true_g: None,
        };
        let (mut abs, mut err, mut tabs) = (Vec::new(), Vec::new(), Vec::new());
        for r in results {
            s.pours += 1;
            if !r.counted() {
                s.failed += 1;
                continue;
            }
            s.counted += 1;
            if r.status == PourStatus::Limit {
                s.limit_stops += 1;
            }
            if let Some(e) = r.error_g {
                abs.push(e.abs());
                err.push(e);
            }
            if let Some(e) = r.true_error_g {
                tabs.push(e.abs());
            }
        }
        s.mean_abs_g = mean(&abs);
        s.max_abs_g = max(&abs);
        s.mean_error_g = mean(&err);
        s.mean_abs_true_g = mean(&tabs);
        s.max_abs_true_g = max(&tabs);
        s
    }
}

/// The mean of `v` summed in order; `None` when empty.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The largest of `v`; `None` when empty.
pub fn max(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::max)
}

/// One substance x target cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellSummary {
    /// The substance's name (e.g. `water`).
    pub substance: String,
    /// The target, g.
    pub target_g: f64,
    /// The statistics of this substance's pours at this target.
    #[serde(flatten)]
    pub stats: ErrorStats,
}

/// One substance over all targets.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubstanceSummary {
    /// The substance's name (e.g. `water`).
    pub substance: String,
    /// The statistics of this substance's pours at every target.
    #[serde(flatten)]
    pub stats: ErrorStats,
}

/// One target over all substances.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetSummary {
    /// The target, g.
    pub target_g: f64,
    /// The statistics of every substance's pours at this target.
    #[serde(flatten)]
    pub stats: ErrorStats,
}

/// A pour that did not count, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailureNote {
    /// The pour's [`PourCase::id`](super::grid::PourCase::id), e.g. `water-50-3`.
    pub id: String,
    /// How it ended ([`PourStatus::Aborted`], [`PourStatus::Unfinished`] or
    /// [`PourStatus::Error`], or done/limit without a scale reading).
    pub status: PourStatus,
    /// `Fault::kind` of the fault that aborted it, if one did.
    pub fault: Option<&'static str>,
    /// The fault's or error's message, else `no scale reading` when the pour has none.
    pub message: Option<String>,
}

/// The experiment's numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PourEvalSummary {
    /// Every pour of the experiment as one group.
    pub overall: ErrorStats,
    /// In the order the substances first appear among the results.
    pub by_substance: Vec<SubstanceSummary>,
    /// In the order the targets first appear.
    pub by_target: Vec<TargetSummary>,
    /// Substance-major, then target.
    pub cells: Vec<CellSummary>,
    /// Every pour that did not count.
    pub failures: Vec<FailureNote>,
}

/// Groups `results` and computes every group's [`ErrorStats`].
pub fn summarize(results: &[PourResult]) -> PourEvalSummary {
    let mut substances: Vec<Substance> = Vec::new();
    let mut targets: Vec<f64> = Vec::new();
    for r in results {
        if !substances.contains(&r.case.substance) {
            substances.push(r.case.substance);
        }
        if !targets.contains(&r.case.target_g) {
            targets.push(r.case.target_g);
        }
    }
    let of_substance = |s: Substance| results.iter().filter(move |r| r.case.substance == s);
    let mut cells = Vec::new();
    for &s in &substances {
        for &t in &targets {
            let group: Vec<&PourResult> =
                of_substance(s).filter(|r| r.case.target_g == t).collect();
            if group.is_empty() {
                continue;
            }
            cells.push(CellSummary {
                substance: s.name().into(),
                target_g: t,
                stats: ErrorStats::of(group),
            });
        }
    }
    PourEvalSummary {
        overall: ErrorStats::of(results),
        by_substance: substances
            .iter()
            .map(|&s| SubstanceSummary {
                substance: s.name().into(),
                stats: ErrorStats::of(of_substance(s)),
            })
            .collect(),
        by_target: targets
            .iter()
            .map(|&t| TargetSummary {
                target_g: t,
                stats: ErrorStats::of(results.iter().filter(|r| r.case.target_g == t)),
            })
            .collect(),
        cells,
        failures: results
            .iter()
            .filter(|r| !r.counted())
            .map(|r| FailureNote {
                id: r.case.id(),
                status: r.status,
                fault: r.fault,
                message: r
                    .message
                    .clone()
                    .or_else(|| r.final_g.is_none().then(|| "no scale reading".to_owned())),
            })
            .collect(),
    }
}

/// Which error a table shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableBasis {
    /// The scale's settled weight (what the paper reports).
    Scale,
    /// The simulator's truth.
    Truth,
}

/// The paper's table: one row per substance and `all`, one column per target and `all`;
/// cells `mean|max` absolute error in g, followed by ` !k` when k pours of the group failed
/// (aborted, unfinished or errors: left out of its numbers).
pub fn summary_table(summary: &PourEvalSummary, basis: TableBasis) -> String {
    let cell = |s: &ErrorStats| {
        let (mean, max) = match basis {
            TableBasis::Scale => (s.mean_abs_g, s.max_abs_g),
            TableBasis::Truth => (s.mean_abs_true_g, s.max_abs_true_g),
        };
        let mut text = match (mean, max) {
            (Some(a), Some(b)) => format!("{a:.1}|{b:.1}"),
            _ => "-".into(),
        };
        if s.failed > 0 {
            let _ = write!(text, " !{}", s.failed);
        }
        text
    };
    let mut headers = vec!["substance".to_string()];
    headers.extend(
        summary
            .by_target
            .iter()
            .map(|t| format!("{} g", fmt_g(t.target_g))),
    );
    headers.push("all".into());
    let mut table = TextTable::new(headers);
    for s in &summary.by_substance {
        let mut row = vec![s.substance.clone()];
        for t in &summary.by_target {
            row.push(
                summary
                    .cells
                    .iter()
                    .find(|c| c.substance == s.substance && c.target_g == t.target_g)
                    .map_or("".into(), |c| cell(&c.stats)),
            );
        }
        row.push(cell(&s.stats));
        table.row(row);
    }
    let mut row = vec!["all".to_string()];
    row.extend(summary.by_target.iter().map(|t| cell(&t.stats)));
    row.push(cell(&summary.overall));
    table.row(row);
    table.render()
}
