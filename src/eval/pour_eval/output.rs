//! The experiment's files: `results.csv`, one row per pour ([`results_csv`]), Fig. 8 of the
//! paper ([`save_fig8`]) and one plot per kept pour over time ([`save_traces`]).

use super::grid::fmt_g;
use super::run::{PourResult, StopReason};
use super::stats::{mean, ErrorStats};
use crate::plot::{save_grid_png, LinePlot, Series};
use crate::sim::Substance;
use anyhow::{anyhow, Context, Result};
use robocap_controller::Phase;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The columns of [`results_csv`].
pub const RESULTS_COLUMNS: &str = "id,substance,target_g,repeat,seed,fill_g,day,status,phase,\
fault,stop_reason,stop_weight_g,stop_extrapolated,estimate_at_stop_g,stop_s,final_g,true_g,\
landed_g,error_g,abs_error_g,true_error_g,seconds";

/// One row per pour (header [`RESULTS_COLUMNS`]); numbers in Rust's shortest round-trip form,
/// an empty cell where a value is missing. Fault kinds, not messages (those are in the
/// summary's failures).
pub fn results_csv(results: &[PourResult]) -> String {
    let g = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    let mut out = String::from(RESULTS_COLUMNS);
    out.push('\n');
    for r in results {
        let c = &r.case;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.id(),
            c.substance.name(),
            c.target_g,
            c.repeat,
            c.seed,
            c.fill_g,
            c.day,
            r.status.name(),
            r.phase.map_or("", Phase::name),
            r.fault.unwrap_or(""),
            r.stop_reason.map_or("", StopReason::name),
            g(r.stop_weight_g),
            u8::from(r.stop_extrapolated),
            g(r.estimate_at_stop_g),
            g(r.stop_s),
            g(r.final_g),
            g(r.true_g),
            g(r.landed_g),
            g(r.error_g),
            g(r.abs_error_g),
            g(r.true_error_g),
            r.seconds,
        );
    }
    out
}

/// Fig. 8 of the paper: per substance, the scale's final weight of every counted pour against
/// its target, the mean per target and the line y = x; failed pours that have a reading as
/// their own series.
pub fn fig8_plots(results: &[PourResult]) -> Vec<LinePlot> {
    let mut substances: Vec<Substance> = Vec::new();
    for r in results {
        if !substances.contains(&r.case.substance) {
            substances.push(r.case.substance);
        }
    }
    let (lo, hi) = results
        .iter()
        .map(|r| r.case.target_g)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t), b.max(t))
        });
    let pad = ((hi - lo) * 0.1).max(5.0);
    let ideal = vec![(lo - pad, lo - pad), (hi + pad, hi + pad)];
    substances
        .iter()
        .map(|&s| {
            let mine: Vec<&PourResult> = results.iter().filter(|r| r.case.substance == s).collect();
            let stats = ErrorStats::of(mine.iter().copied());
            let points: Vec<(f64, f64)> = mine
                .iter()
                .filter(|r| r.counted())
                .filter_map(|r| Some((r.case.target_g, r.final_g?)))
                .collect();
            let mut targets: Vec<f64> = mine.iter().map(|r| r.case.target_g).collect();
            targets.sort_by(f64::total_cmp);
            targets.dedup();
            let means: Vec<(f64, f64)> = targets
                .iter()
                .filter_map(|&t| {
                    let v: Vec<f64> = points.iter().filter(|p| p.0 == t).map(|p| p.1).collect();
                    Some((t, mean(&v)?))
                })
                .collect();
            let failed: Vec<(f64, f64)> = mine
                .iter()
                .filter(|r| !r.counted())
                .filter_map(|r| Some((r.case.target_g, r.final_g?)))
                .collect();
            let title = format!(
                "{s}: mean |error| {} g, max {} g{}",
                stats.mean_abs_g.map_or("-".into(), |v| format!("{v:.1}")),
                stats.max_abs_g.map_or("-".into(), |v| format!("{v:.1}")),
                if stats.failed > 0 {
                    format!(", {} failed", stats.failed)
                } else {
                    String::new()
                }
            );
            let mut plot = LinePlot::new(title, "target (g)", "scale, settled (g)")
                .series(Series::points("pours", points))
                .series(Series::line("mean", means))
                .series(Series::dashed("y = x", ideal.clone()));
            if !failed.is_empty() {
                plot = plot.series(Series::points("failed", failed));
            }
            plot
        })
        .collect()
}

/// Writes [`fig8_plots`] as one PNG, three panels a row.
pub fn save_fig8(path: &Path, results: &[PourResult]) -> Result<()> {
    let plots = fig8_plots(results);
    let columns = plots.len().min(3);
    let rows = plots.len().div_ceil(columns.max(1));
    save_grid_png(
        path,
        &plots,
        columns,
        (500 * columns.max(1) as u32, 420 * rows.max(1) as u32),
    )
}

/// One kept pour over time, like Fig. 7: the PWP estimate, the scale, the simulator's truth,
/// the target, the stop weight and rotate-back above; the wrist's tilt and command below.
/// Fails when the result kept no trace.
pub fn save_trace_png(path: &Path, result: &PourResult) -> Result<()> {
    let trace = result
        .trace
        .as_ref()
        .ok_or_else(|| anyhow!("pour {} kept no trace", result.case.id()))?;
    let framed = || trace.log.ticks.iter().filter(|r| r.newest_sample_ns != 0);
    let o = &trace.outcome;
    let title = format!(
        "{} g of {} (repeat {}, fill {:.0} g): {}, scale {} g, true {} g",
        fmt_g(result.case.target_g),
        result.case.substance,
        result.case.repeat,
        result.case.fill_g,
        result.status.name(),
        result.final_g.map_or("-".into(), |g| format!("{g:.1}")),
        result.true_g.map_or("-".into(), |g| format!("{g:.1}")),
    );
    let mut grams = LinePlot::new(title, "time (s)", "grams")
        .series(Series::line(
            "PWP estimate",
            framed().map(|r| (r.t_s, r.estimate_g)).collect(),
        ))
        .series(Series::points("scale", trace.log.scale.clone()))
        .series(Series::line("true (left the cup)", trace.truth.clone()))
        .hline(o.plan.target_g, "target")
        .hline(o.plan.stop_weight_g, "stop weight");
    if let Some(s) = o.stop_s {
        let top = o.plan.target_g.max(o.plan.stop_weight_g) * 1.1;
        grams = grams.series(Series::dashed("rotate-back", vec![(s, 0.0), (s, top)]));
    }
    let arm = LinePlot::new("wrist", "time (s)", "deg, deg/s")
        .series(Series::line(
            "tilt (deg)",
            framed()
                .filter(|r| r.tilt_deg.is_finite())
                .map(|r| (r.t_s, r.tilt_deg))
                .collect(),
        ))
        .series(Series::dashed(
            "command (deg/s)",
            framed().map(|r| (r.t_s, r.command_deg_s)).collect(),
        ));
    save_grid_png(path, &[grams, arm], 1, (1000, 900))
}

/// Writes `<dir>/traces/<id>.png` for every result that kept a trace; returns the paths.
pub fn save_traces(dir: &Path, results: &[PourResult]) -> Result<Vec<PathBuf>> {
    let traces = dir.join("traces");
    let mut out = Vec::new();
    for r in results.iter().filter(|r| r.trace.is_some()) {
        std::fs::create_dir_all(&traces)
            .with_context(|| format!("creating {}", traces.display()))?;
        let path = traces.join(format!("{}.png", r.case.id()));
        save_trace_png(&path, r).with_context(|| format!("writing {}", path.display()))?;
        out.push(path);
    }
    Ok(out)
}
