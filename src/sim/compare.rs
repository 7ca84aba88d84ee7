//! Simulated pours against the real ones, substance by substance: the same statistics
//! computed the same way on both (the simulated scale goes through the authors'
//! preprocessing first), overlay plots, and how well the PWP trained on the real pours tracks
//! simulated ones.
//!
//! Statistics of one pour (`weight.csv` at 100 Hz):
//! - onset: first time the weight reaches 2 g;
//! - peak flow: the largest rise of the weight over 0.1 s (10 samples);
//! - total: mean weight over the last 0.5 s;
//! - per electrode: the counts at rest (first 0.5 s), the count range (min, max), the change during the pour (mean over the
//!   0.5 s before the onset minus the mean over the last second) and the half-change time
//!   (when the counts first moved half of their largest excursion from the first 0.5 s).

use super::dataset::{pour_configs, PourVariation};
use super::materials::Substance;
use super::pour::{record_pour, PourSimConfig, WeightOutput};
use crate::dataset::{Dataset, DatasetInfo, Trial, TrialKind, ELECTRODES};
use crate::eval::crossval::{evaluate_pwp, PwpEvalConfig, PwpEvaluation};
use crate::eval::table::TextTable;
use crate::plot::{save_grid_png, LinePlot, Series};
use crate::pwp::PwpModel;
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Weight at which a pour counts as started, g.
pub const ONSET_G: f64 = 2.0;

/// Statistics of one pour.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PourStats {
    /// First time the weight reaches [`ONSET_G`], s; `None` if it never does.
    pub onset_s: Option<f64>,
    /// Largest rise of the weight over 0.1 s (10 samples), g.
    pub peak_g_per_100ms: f64,
    /// Mean weight over the last 0.5 s, g.
    pub total_g: f64,
    /// Mean counts over the first 0.5 s (the content at rest).
    pub start_counts: [f64; ELECTRODES],
    /// Least count over the pour, per electrode.
    pub min_counts: [f64; ELECTRODES],
    /// Greatest count over the pour, per electrode.
    pub max_counts: [f64; ELECTRODES],
    /// Counts before the onset minus counts at the end (NaN without an onset).
    pub change_counts: [f64; ELECTRODES],
    /// When the counts first moved half of their largest excursion from `start_counts`, s;
    /// `None` for an electrode that never moved 8 counts.
    pub half_change_s: [Option<f64>; ELECTRODES],
}

fn mean_of(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Statistics of a pour; `None` without a weight series of the capacitance's length.
pub fn pour_stats(trial: &Trial) -> Option<PourStats> {
    let w = trial.weight.as_ref()?;
    let cap = &trial.capacitance;
    let n = cap.len().min(w.len());
    if n < 200 {
        return None;
    }
    let g = &w.grams[..n];
    let t = &cap.t_s[..n];
    let onset = g.iter().position(|&x| x >= ONSET_G);
    let peak = (0..n - 10)
        .map(|i| g[i + 10] - g[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let total = mean_of(g[n - 50..].iter().copied());
    let mut start_counts = [f64::NAN; ELECTRODES];
    let mut min_counts = [f64::INFINITY; ELECTRODES];
    let mut max_counts = [f64::NEG_INFINITY; ELECTRODES];
    let mut change_counts = [f64::NAN; ELECTRODES];
    let mut half_change_s = [None; ELECTRODES];
    for e in 0..ELECTRODES {
        let c = |i: usize| f64::from(cap.counts[i][e]);
        for i in 0..n {
            min_counts[e] = min_counts[e].min(c(i));
            max_counts[e] = max_counts[e].max(c(i));
        }
        if let Some(o) = onset {
            let before = mean_of((o.saturating_sub(50)..o.max(1)).map(c));
            let end = mean_of((n - 100..n).map(c));
            change_counts[e] = before - end;
        }
        let start = mean_of((0..50).map(c));
        start_counts[e] = start;
        let far = (0..n).map(|i| (c(i) - start).abs()).fold(0.0, f64::max);
        if far >= 8.0 {
            half_change_s[e] = (0..n)
                .find(|&i| (c(i) - start).abs() >= 0.5 * far)
                .map(|i| t[i]);
        }
    }
    Some(PourStats {
        onset_s: onset.map(|i| t[i]),
        peak_g_per_100ms: peak,
        total_g: total,
        start_counts,
        min_counts,
        max_counts,
        change_counts,
        half_change_s,
    })
}

/// Mean, standard deviation and median over trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanSd {
    /// Mean of the finite values (NaN when there is none).
    pub mean: f64,
    /// Population standard deviation (divided by `n`).
    pub sd: f64,
    /// Robust to an odd trial (one real vinegar pour had a wet cup outside).
    pub median: f64,
    /// Finite values counted (non-finite ones, such as a missing onset, are left out).
    pub n: usize,
}

impl MeanSd {
    /// The statistics of the finite values of `xs`.
    pub fn of(xs: impl IntoIterator<Item = f64>) -> MeanSd {
        let mut v: Vec<f64> = xs.into_iter().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return MeanSd {
                mean: f64::NAN,
                sd: f64::NAN,
                median: f64::NAN,
                n,
            };
        }
        v.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        MeanSd {
            mean,
            sd: var.sqrt(),
            median,
            n,
        }
    }

    fn show(&self, digits: usize) -> String {
        if self.n == 0 {
            "-".into()
        } else {
            format!("{:.*} ± {:.*}", digits, self.mean, digits, self.sd)
        }
    }
}

/// Statistics of a group of pours.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupStats {
    /// Pours in the group.
    pub trials: usize,
    /// Of [`PourStats::onset_s`], s.
    pub onset_s: MeanSd,
    /// Of [`PourStats::peak_g_per_100ms`], g.
    pub peak_g_per_100ms: MeanSd,
    /// Of [`PourStats::total_g`], g.
    pub total_g: MeanSd,
    /// Of [`PourStats::start_counts`], one per electrode.
    pub start_counts: Vec<MeanSd>,
    /// Of [`PourStats::min_counts`], one per electrode.
    pub min_counts: Vec<MeanSd>,
    /// Of [`PourStats::max_counts`], one per electrode.
    pub max_counts: Vec<MeanSd>,
    /// Of [`PourStats::change_counts`], one per electrode.
    pub change_counts: Vec<MeanSd>,
    /// Of [`PourStats::half_change_s`], one per electrode, s.
    pub half_change_s: Vec<MeanSd>,
}

/// Means and spreads of the statistics of `stats`.
pub fn group_stats(stats: &[PourStats]) -> GroupStats {
    let per = |f: &dyn Fn(&PourStats) -> f64| MeanSd::of(stats.iter().map(f));
    let per_e = |f: &dyn Fn(&PourStats, usize) -> f64| {
        (0..ELECTRODES)
            .map(|e| MeanSd::of(stats.iter().map(|s| f(s, e))))
            .collect()
    };
    GroupStats {
        trials: stats.len(),
        onset_s: per(&|s| s.onset_s.unwrap_or(f64::NAN)),
        peak_g_per_100ms: per(&|s| s.peak_g_per_100ms),
        total_g: per(&|s| s.total_g),
        start_counts: per_e(&|s, e| s.start_counts[e]),
        min_counts: per_e(&|s, e| s.min_counts[e]),
        max_counts: per_e(&|s, e| s.max_counts[e]),
        change_counts: per_e(&|s, e| s.change_counts[e]),
        half_change_s: per_e(&|s, e| s.half_change_s[e].unwrap_or(f64::NAN)),
    }
}

/// PWP metrics of a group, grams.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tracking {
    /// Trials in the group.
    pub trials: usize,
    /// Mean `|estimate - measured|` over the rows in the tracking band, grams.
    pub tracking_g: Option<f64>,
    /// Mean `|final estimate - final measured|`, grams.
    pub final_abs_error_g: Option<f64>,
    /// Mean over trials of each trial's mean error at the raw level crossings, grams.
    pub level_mean_abs_g: Option<f64>,
}

/// Per-substance PWP metrics of an evaluation.
pub fn tracking_by_substance(eval: &PwpEvaluation) -> BTreeMap<String, Tracking> {
    eval.summary(false)
        .into_iter()
        .map(|g| {
            (
                g.group,
                Tracking {
                    trials: g.aggregate.trials,
                    tracking_g: g.aggregate.tracking_g,
                    final_abs_error_g: g.aggregate.final_abs_error_g,
                    level_mean_abs_g: g.aggregate.level_mean_abs_g,
                },
            )
        })
        .collect()
}

/// One substance, real and simulated.
#[derive(Debug, Clone, Serialize)]
pub struct SubstanceComparison {
    /// The substance, as named in the real dataset.
    pub substance: String,
    /// Statistics of its real pours.
    pub real: GroupStats,
    /// Statistics of its simulated pours (the scale preprocessed as the real one was).
    pub sim: GroupStats,
    /// The PWP on the real pours, each judged by a cross-validation fold that did not see it.
    pub real_tracking: Option<Tracking>,
    /// The PWP trained on the real pours, on the simulated ones.
    pub sim_tracking: Option<Tracking>,
}

/// The whole comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// One per substance of the real dataset, in its order.
    pub substances: Vec<SubstanceComparison>,
    /// How the simulated pours were made: this many per substance,
    pub sim_trials_per_substance: u32,
    /// from this seed ([`CompareConfig::seed`]).
    pub seed: u64,
}

/// How to compare.
#[derive(Debug, Clone)]
pub struct CompareConfig {
    /// Simulated pours per substance.
    pub trials: u32,
    /// Seed of the simulated pours.
    pub seed: u64,
    /// The simulated pour (container, fill, timing); substance and seed are set per trial.
    pub base: PourSimConfig,
    /// How much each simulated pour differs from `base` (fill, speed, timing).
    pub variation: PourVariation,
    /// Prediction threads.
    pub threads: usize,
}

impl Default for CompareConfig {
    fn default() -> Self {
        CompareConfig {
            trials: 8,
            seed: 2023,
            base: PourSimConfig {
                weight: WeightOutput::Authors,
                ..PourSimConfig::default()
            },
            variation: PourVariation::default(),
            threads: 2,
        }
    }
}

/// Simulated pours of every substance of `real`, as a dataset in memory (ids prefixed
/// `sim-`), with the ground truth poured grams per sample beside each.
pub fn simulate_like(real: &Dataset, cfg: &CompareConfig) -> Result<(Dataset, Vec<Vec<f64>>)> {
    let mut trials = Vec::new();
    let mut truth = Vec::new();
    for name in real.substances() {
        let substance: Substance = name
            .parse()
            .with_context(|| format!("the real dataset's substance `{name}`"))?;
        for c in pour_configs(&cfg.base, substance, cfg.trials, cfg.seed, &cfg.variation) {
            let mut rec = record_pour(&c);
            rec.trial.id = format!("sim-{}", rec.trial.id);
            truth.push(rec.truth.poured_g);
            trials.push(rec.trial);
        }
    }
    Ok((
        Dataset {
            root: PathBuf::from("<simulated>"),
            info: DatasetInfo::new(TrialKind::Pour),
            trials,
        },
        truth,
    ))
}

fn by_substance(ds: &Dataset) -> BTreeMap<String, Vec<&Trial>> {
    let mut m: BTreeMap<String, Vec<&Trial>> = BTreeMap::new();
    for t in &ds.trials {
        m.entry(t.meta.substance.clone()).or_default().push(t);
    }
    m
}

/// Compares `real` with `sim`, with PWP evaluations of each when given.
pub fn compare(
    real: &Dataset,
    sim: &Dataset,
    real_eval: Option<&PwpEvaluation>,
    sim_eval: Option<&PwpEvaluation>,
    cfg: &CompareConfig,
) -> Comparison {
    let real_by = by_substance(real);
    let sim_by = by_substance(sim);
    let real_track = real_eval.map(tracking_by_substance);
    let sim_track = sim_eval.map(tracking_by_substance);
    let stats = |ts: Option<&Vec<&Trial>>| {
        let s: Vec<PourStats> = ts
            .map(|v| v.iter().filter_map(|t| pour_stats(t)).collect())
            .unwrap_or_default();
        group_stats(&s)
    };
    let substances = real_by
        .keys()
        .map(|name| SubstanceComparison {
            substance: name.clone(),
            real: stats(real_by.get(name)),
            sim: stats(sim_by.get(name)),
            real_tracking: real_track.as_ref().and_then(|m| m.get(name).copied()),
            sim_tracking: sim_track.as_ref().and_then(|m| m.get(name).copied()),
        })
        .collect();
    Comparison {
        substances,
        sim_trials_per_substance: cfg.trials,
        seed: cfg.seed,
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.2}"))
}

impl Comparison {
    /// The terminal report: a summary table, then one electrode table per substance.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let mut t = TextTable::new([
            "substance",
            "onset s real",
            "sim",
            "peak g/0.1s real",
            "sim",
            "total g real",
            "sim",
            "PWP tracking g real(cv)",
            "sim",
        ]);
        for s in &self.substances {
            t.row([
                s.substance.clone(),
                s.real.onset_s.show(2),
                s.sim.onset_s.show(2),
                s.real.peak_g_per_100ms.show(1),
                s.sim.peak_g_per_100ms.show(1),
                s.real.total_g.show(1),
                s.sim.total_g.show(1),
                opt(s.real_tracking.and_then(|x| x.tracking_g)),
                opt(s.sim_tracking.and_then(|x| x.tracking_g)),
            ]);
        }
        out.push_str(&t.render());
        let mut t = TextTable::new([
            "substance",
            "PWP final |err| g real(cv)",
            "sim",
            "level mean g real(cv)",
            "sim",
        ]);
        for s in &self.substances {
            t.row([
                s.substance.clone(),
                opt(s.real_tracking.and_then(|x| x.final_abs_error_g)),
                opt(s.sim_tracking.and_then(|x| x.final_abs_error_g)),
                opt(s.real_tracking.and_then(|x| x.level_mean_abs_g)),
                opt(s.sim_tracking.and_then(|x| x.level_mean_abs_g)),
            ]);
        }
        out.push('\n');
        out.push_str(&t.render());
        for s in &self.substances {
            let _ = writeln!(
                out,
                "\n{} ({} real, {} simulated pours): counts per electrode",
                s.substance, s.real.trials, s.sim.trials
            );
            let mut t = TextTable::new([
                "electrode",
                "start real",
                "start sim",
                "range real",
                "range sim",
                "change real",
                "change sim",
                "half-change s real",
                "sim",
            ]);
            let range = |g: &GroupStats, e: usize| {
                format!("{:.0}-{:.0}", g.min_counts[e].mean, g.max_counts[e].mean)
            };
            for e in 0..ELECTRODES {
                t.row([
                    format!("e{e}"),
                    format!("{:.0}", s.real.start_counts[e].mean),
                    format!("{:.0}", s.sim.start_counts[e].mean),
                    range(&s.real, e),
                    range(&s.sim, e),
                    s.real.change_counts[e].show(0),
                    s.sim.change_counts[e].show(0),
                    s.real.half_change_s[e].show(2),
                    s.sim.half_change_s[e].show(2),
                ]);
            }
            out.push_str(&t.render());
        }
        out
    }
}

/// Mean over trials of a per-sample series, over the shortest trial.
fn mean_curve(series: &[Vec<f64>]) -> Vec<f64> {
    let n = series.iter().map(Vec::len).min().unwrap_or(0);
    (0..n)
        .map(|i| series.iter().map(|s| s[i]).sum::<f64>() / series.len() as f64)
        .collect()
}

fn points(ys: &[f64]) -> Vec<(f64, f64)> {
    ys.iter()
        .enumerate()
        .map(|(i, &y)| (i as f64 / 100.0, y))
        .collect()
}

/// One overlay figure per substance under `dir` (`compare-<substance>.png`): weight (real,
/// simulated, the PWP's estimate on the simulated pours), flow per 0.1 s, and every
/// electrode's counts, each the mean over the trials. Returns the files written.
pub fn overlay_plots(
    real: &Dataset,
    sim: &Dataset,
    sim_eval: Option<&PwpEvaluation>,
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    let real_by = by_substance(real);
    let sim_by = by_substance(sim);
    let mut written = Vec::new();
    for (name, reals) in &real_by {
        let Some(sims) = sim_by.get(name) else {
            continue;
        };
        let weight = |ts: &[&Trial]| {
            mean_curve(
                &ts.iter()
                    .filter_map(|t| t.weight.as_ref().map(|w| w.grams.clone()))
                    .collect::<Vec<_>>(),
            )
        };
        let flow = |w: &[f64]| -> Vec<f64> {
            (0..w.len().saturating_sub(10))
                .map(|i| w[i + 10] - w[i])
                .collect()
        };
        let counts = |ts: &[&Trial], e: usize| {
            mean_curve(
                &ts.iter()
                    .map(|t| {
                        t.capacitance
                            .counts
                            .iter()
                            .map(|c| f64::from(c[e]))
                            .collect()
                    })
                    .collect::<Vec<_>>(),
            )
        };
        let (wr, ws) = (weight(reals), weight(sims));
        let mut weight_plot = LinePlot::new(format!("{name}: weight"), "t (s)", "g")
            .series(Series::line("real", points(&wr)))
            .series(Series::line("sim", points(&ws)));
        if let Some(eval) = sim_eval {
            let est: Vec<Vec<f64>> = eval
                .trials
                .iter()
                .filter(|t| t.substance == *name)
                .map(|t| {
                    // The estimate at its aligned time, resampled onto the 100 Hz clock.
                    let mut v = vec![0.0; ws.len()];
                    for r in &t.rows {
                        let at = r.t_s + 0.1 + f64::from(r.o_end_s);
                        let i = (at * 100.0).round() as usize;
                        if i < v.len() {
                            v[i] = r.w_hat_g;
                        }
                    }
                    for i in 1..v.len() {
                        if v[i] == 0.0 {
                            v[i] = v[i - 1];
                        }
                    }
                    v
                })
                .collect();
            if !est.is_empty() {
                weight_plot =
                    weight_plot.series(Series::dashed("PWP on sim", points(&mean_curve(&est))));
            }
        }
        let mut panels = vec![
            weight_plot,
            LinePlot::new(format!("{name}: flow"), "t (s)", "g per 0.1 s")
                .series(Series::line("real", points(&flow(&wr))))
                .series(Series::line("sim", points(&flow(&ws)))),
        ];
        for e in 0..ELECTRODES {
            panels.push(
                LinePlot::new(format!("e{e}"), "t (s)", "counts")
                    .series(Series::line("real", points(&counts(reals, e))))
                    .series(Series::line("sim", points(&counts(sims, e)))),
            );
        }
        let path = dir.join(format!("compare-{name}.png"));
        save_grid_png(&path, &panels, 4, (2000, 1350))?;
        written.push(path);
    }
    Ok(written)
}

/// Everything `robocap sim compare` does, as a library call: simulate like `real`, evaluate
/// `sim_model` (trained on the real pours) on the simulated pours and `real_models` (its
/// cross-validation folds) on the real ones, and compare.
///
/// `progress` follows the PWP evaluations (its length is set by each).
pub fn run_compare(
    real: &Dataset,
    sim_model: Option<&PwpModel>,
    real_models: &[PwpModel],
    cfg: &CompareConfig,
    progress: &indicatif::ProgressBar,
) -> Result<(Comparison, Dataset, Option<PwpEvaluation>)> {
    let (sim, _) = simulate_like(real, cfg)?;
    let ecfg = PwpEvalConfig {
        stride_samples: 1,
        threads: cfg.threads.max(1),
    };
    let sim_eval = match sim_model {
        Some(m) => Some(
            evaluate_pwp(std::slice::from_ref(m), &sim, &ecfg, progress)
                .context("evaluating the PWP on the simulated pours")?,
        ),
        None => None,
    };
    let real_eval = if real_models.is_empty() {
        None
    } else {
        Some(
            evaluate_pwp(real_models, real, &ecfg, progress)
                .context("evaluating the PWP folds on the real pours")?,
        )
    };
    let cmp = compare(real, &sim, real_eval.as_ref(), sim_eval.as_ref(), cfg);
    Ok((cmp, sim, sim_eval))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_a_simulated_pour_are_sane() {
        let cfg = PourSimConfig::default();
        let t = record_pour(&cfg).trial;
        let s = pour_stats(&t).unwrap();
        let onset = s.onset_s.unwrap();
        assert!(onset > 5.0 && onset < 10.0, "{onset}");
        assert!(s.peak_g_per_100ms > 3.0 && s.peak_g_per_100ms < 10.0);
        assert!((s.total_g - 152.0).abs() < 4.0, "{}", s.total_g);
        let g = group_stats(&[s.clone(), s]);
        assert_eq!(g.trials, 2);
        assert_eq!(g.onset_s.sd, 0.0);
    }
}
