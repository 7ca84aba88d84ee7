//! `robocap eval-replay`: the stop decision replayed on recorded pours (robocap::eval::replay).

use crate::common::{create_dir, load_dataset, load_models, parse_stops, progress_bar, Stops};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::dataset::dataset_name;
use robocap::eval::replay::{
    evaluate_replay, results_csv, save_substance_png, summary_table, ReplayCalibration,
    ReplayConfig, DEFAULT_TARGETS_G, PAPER_MEAN_ABS_ERROR_G,
};
use robocap::stop::provenance::{file_sha256, Provenance};
use std::path::PathBuf;

pub const ABOUT: &str =
    "Replay the stop decision on recorded pours: measured + modelled final weight per target";

pub const LONG_ABOUT: &str = "\
Replay the controller's stop decision on recorded pours (e.g. the authors' 40 real ones).

Each recorded pour's capacitance goes through the real control tick in virtual time, for each
--targets value, with the stop weight of calibration/owe-<substance>.toml and the PWP of
--model that did not train on the pour (pass the cross-validation folds). The tick at which
the controller begins rotating back is the stop moment t_stop. The recording kept tilting, so
the pour's final weight is part measured, part modelled:

  measured  W(t_stop + d) - tare from weight.csv: the scale at t_stop plus what it shows
            arriving within the fall delay d (--fall-delay) after it
  modelled  what would still flow out while the wrist rotates back, which the recording cannot
            show: the outflow rate (dW/dt at t_stop + d) falling linearly to 0 over the time
            the wrist needs at back_deg_s (30 deg/s) to come back from its angle at t_stop to
            the angle at which this pour's flow began; at most what the recording had left

final = measured + modelled, error = final - target. '|track|' is the purely measured view:
|estimate at t_stop - (W(t_stop + d) - tare)|, the PWP's tracking error at the decision.
A target the recording cannot reach (its total below target + --headroom) is reported as
'not reachable' and left out of the means. The wrist angle is arm.csv's where a trial has
one; the authors' recordings have none, and tilt at 9 deg/s from 0.15 s to 123.5 deg.

Writes <OUT>/replay.csv (one row per pour and target, with the measured/modelled split),
<OUT>/summary.json and <OUT>/plots/<substance>.png (each pour at --plot-target); with
--calibration loo also <OUT>/owe_points.csv (every uncorrected replay's x, overpour and flow).
See docs/replay.md.

With --calibration loo the stop plans are fitted for this controller on the recordings
themselves, as the paper's OWE protocol does on a rig: every pour is first replayed without
correction, rotating back when the estimate reaches each --owe-stops value; each such replay
gives x = the estimate at the stop and y = final - x (measured + modelled, as above); a pour is
then judged at each target with the polynomial y = c0 + c1 x + c2 x^2 fitted by least squares
to the points of the other pours of its substance only, or with y = c0 + c1 x + c2 x^2 + c3 r
(r = the controller's flow at the stop, the estimate's rise over the last 0.2 s) where that
model's leave-one-pour-out RMS within those other pours is lower; the flow-aware rule then
rotates back at the stop weight for the flow it sees. replay.csv's owe_model column says which
model stopped each pour.

--write-calibration DIR (with --calibration loo) also fits every substance on all its pours
(the model chosen the same way) and writes DIR/owe-<substance>.toml: a calibration MODELLED
from replaying the recordings through this controller (the measured scale up to the decision,
the flow model above after it), for this PWP, back_deg_s and fall delay; not measured on a rig.

Examples:
  robocap eval-replay --dataset ../shared/data/robocap-pours-2023 --model models/pwp-cv
  robocap eval-replay --dataset ../shared/data/robocap-pours-2023 --model models/pwp-cv --calibration loo
  robocap eval-replay --dataset ../shared/data/robocap-pours-2023 --model models/pwp-cv --calibration loo \
      --write-calibration /tmp/cal-replay";

#[derive(Debug, Args)]
pub struct EvalReplayArgs {
    /// Dataset folder (robocap-dataset/1) of recorded pours with weight.csv.
    #[arg(long, value_name = "D")]
    pub dataset: PathBuf,
    /// PWP weights with their cards; repeat, or name a folder for every `*.safetensors`.
    #[arg(long = "model", value_name = "M", default_value = "models/pwp-cv")]
    pub models: Vec<PathBuf>,
    /// Targets, grams, comma-separated, each in (0, 10000] (a negative one is refused as a
    /// target, not taken for an unknown argument).
    #[arg(
        long,
        value_name = "G,...",
        value_delimiter = ',',
        default_values_t = DEFAULT_TARGETS_G,
        allow_negative_numbers = true
    )]
    pub targets: Vec<f64>,
    /// Folder of the overpour calibrations `owe-<substance>.toml` (default: the authors' rig's,
    /// fitted with their stop), or `loo`: fit the OWE for this controller on the recordings
    /// themselves, every pour replayed uncorrected at --owe-stops, and stop each pour with the
    /// polynomial fitted to the other pours of its substance (leave-one-pour-out).
    #[arg(long, value_name = "DIR|loo", default_value = "calibration")]
    pub calibration: PathBuf,
    /// Stop values of the uncorrected replays that a `--calibration loo` fit is made of, g:
    /// `start:end:step` or a list (the paper's protocol stops at 30, 40, ..., 100 g).
    #[arg(long, value_name = "G", default_value = "30:130:10", value_parser = parse_stops)]
    pub owe_stops: Stops,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out/eval-replay")]
    pub out: PathBuf,
    /// Stream fall delay: from leaving the lip to showing on the scale, s.
    #[arg(long, value_name = "S", default_value_t = 0.2)]
    pub fall_delay: f64,
    /// A target needs a recorded total of at least target + this, g.
    #[arg(long, value_name = "G", default_value_t = 5.0)]
    pub headroom: f64,
    /// Only the first N pours of the dataset (in its order).
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// The target the plots show (default 100 g if given, else the first target).
    #[arg(long, value_name = "G")]
    pub plot_target: Option<f64>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Count pours that every model trained on in the means.
    #[arg(long)]
    pub allow_in_sample: bool,
    /// Worker threads (default: the number of cores).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// With `--calibration loo`: also fit every substance on all its pours' uncorrected
    /// replays and write DIR/owe-<substance>.toml (modelled from the recordings, not measured
    /// on a rig).
    #[arg(long, value_name = "DIR")]
    pub write_calibration: Option<PathBuf>,
    /// With --write-calibration: the PWP the calibration is for, whose sha256 goes into its
    /// [provenance] (default: the one --model file; needed when --model names fold models,
    /// which stand in for the model trained on all pours, e.g. models/pwp.safetensors).
    #[arg(long, value_name = "FILE", requires = "write_calibration")]
    pub for_pwp: Option<PathBuf>,
}

pub fn run(args: EvalReplayArgs) -> Result<()> {
    super::common::check_targets("--targets", &args.targets)?;
    let (models, labels) = load_models(&args.models)?;
    let mut dataset = load_dataset(&args.dataset)?;
    if let Some(n) = args.limit {
        dataset.trials.truncate(n);
    }
    let cfg = ReplayConfig {
        targets_g: args.targets.clone(),
        fall_delay_s: args.fall_delay,
        headroom_g: args.headroom,
        include_in_sample: args.allow_in_sample,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        ..ReplayConfig::default()
    };
    let plot_target = match args.plot_target {
        Some(t) if !cfg.targets_g.contains(&t) => {
            bail!("--plot-target {t} is not one of --targets")
        }
        Some(t) => t,
        None if cfg.targets_g.contains(&100.0) => 100.0,
        None => cfg.targets_g[0],
    };
    let loo = args.calibration.as_os_str() == "loo";
    if args.write_calibration.is_some() && !loo {
        bail!("--write-calibration fits on the uncorrected replays: it needs --calibration loo");
    }
    // Before the long replay: the PWP the written calibration is for.
    let for_pwp = match (&args.write_calibration, &args.for_pwp) {
        (None, _) => None,
        (Some(_), Some(p)) => Some(p.clone()),
        (Some(_), None) if labels.len() == 1 => Some(PathBuf::from(&labels[0])),
        (Some(_), None) => bail!(
            "--write-calibration with {} models: name the PWP the calibration is for with \
             --for-pwp (the fold models stand in for the one trained on every pour)",
            labels.len()
        ),
    };
    let for_pwp_sha = match &for_pwp {
        Some(p) => {
            Some(file_sha256(p).with_context(|| format!("--for-pwp: reading {}", p.display()))?)
        }
        None => None,
    };
    let bar = progress_bar(0, "eval-replay");
    let calibration = if loo {
        ReplayCalibration::LeaveOnePourOut {
            stops_g: args.owe_stops.0.clone(),
        }
    } else {
        ReplayCalibration::Files(args.calibration.clone())
    };
    let ev = evaluate_replay(&models, &dataset, &calibration, &cfg, &bar)?;
    bar.finish_and_clear();
    for s in &ev.skipped {
        tracing::warn!(trial = %s.id, reason = %s.reason, "trial not replayed");
    }

    create_dir(&args.out)?;
    let csv = args.out.join("replay.csv");
    robocap::output::write_atomic(&csv, results_csv(&ev.rows))
        .with_context(|| format!("writing {}", csv.display()))?;
    if loo {
        let points = args.out.join("owe_points.csv");
        robocap::output::write_atomic(
            &points,
            robocap::eval::replay::owe_points_csv(&ev, &dataset),
        )
        .with_context(|| format!("writing {}", points.display()))?;
    }
    let dataset_label = args.dataset.display().to_string();
    let calibration_label = calibration.describe();
    let summary = ev.summary(&cfg, &dataset_label, &labels, &calibration_label);
    let json = args.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).context("serializing the summary")?;
    robocap::output::write_atomic(&json, text + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    if !args.no_plots {
        let dir = args.out.join("plots");
        create_dir(&dir)?;
        let mut substances: Vec<&str> = ev.rows.iter().map(|r| r.substance.as_str()).collect();
        substances.sort_unstable();
        substances.dedup();
        for s in substances {
            save_substance_png(
                &dir.join(format!("{s}.png")),
                s,
                plot_target,
                &ev.rows,
                &dataset,
                cfg.fall_delay_s,
            )?;
        }
    }

    println!(
        "Stop decision replayed on {} pours of {} x {} targets; grams. final = measured \
         (scale at t_stop + {} s) + modelled (outflow during rotate-back at {} deg/s); \
         |track| = |estimate - measured| at the decision",
        ev.rows.len() / cfg.targets_g.len(),
        args.dataset.display(),
        cfg.targets_g.len(),
        cfg.fall_delay_s,
        cfg.control.back_deg_s,
    );
    print!("{}", summary_table(&summary.groups));
    println!(
        "paper (closed-loop pours on the rig, OWE stop rule): {PAPER_MEAN_ABS_ERROR_G} g mean \
         absolute error"
    );
    for r in ev.rows.iter().filter(|r| !r.reachable) {
        println!(
            "not reachable: {} at {} g (the recording poured {:.1} g)",
            r.id, r.target_g, r.facts.total_g
        );
    }
    println!("wrote {} and {}", csv.display(), json.display());
    if loo {
        print_loo_choices(&ev);
    }
    if let Some(dir) = &args.write_calibration {
        let target = CalibrationTarget {
            dataset: &dataset,
            pwp_sha256: for_pwp_sha.unwrap_or_default(),
        };
        write_calibrations(&ev, dir, &args, &labels, &cfg, &target)?;
    }
    Ok(())
}

/// Which model each judged pour's calibration used, per substance.
fn print_loo_choices(ev: &robocap::eval::replay::ReplayEvaluation) {
    use robocap::train::owe::OweModel;
    let mut per: std::collections::BTreeMap<&str, (Vec<&str>, usize)> = Default::default();
    for r in &ev.rows {
        let e = per.entry(r.substance.as_str()).or_default();
        if !e.0.contains(&r.id.as_str()) {
            e.0.push(r.id.as_str());
            if r.owe_model == Some(OweModel::Flow) {
                e.1 += 1;
            }
        }
    }
    for (s, (ids, flow)) in per {
        println!(
            "{s}: {flow} of {} pours stopped by a quadratic + flow calibration (chosen by \
             leave-one-pour-out within the other pours), {} by the quadratic",
            ids.len(),
            ids.len() - flow
        );
    }
}

/// What a written calibration is for: the recordings' pours and the PWP.
struct CalibrationTarget<'a> {
    dataset: &'a robocap::dataset::Dataset,
    pwp_sha256: String,
}

/// `--write-calibration`: every substance fitted on all its pours' uncorrected replays.
fn write_calibrations(
    ev: &robocap::eval::replay::ReplayEvaluation,
    dir: &std::path::Path,
    args: &EvalReplayArgs,
    labels: &[String],
    cfg: &ReplayConfig,
    target: &CalibrationTarget,
) -> Result<()> {
    let fits = ev.full_calibrations();
    if fits.is_empty() {
        bail!("--write-calibration: no substance has enough uncorrected replays to fit");
    }
    let pwp: Vec<String> = labels
        .iter()
        .map(|l| match file_sha256(std::path::Path::new(l)) {
            Ok(h) => format!("{l} (sha256 {h})"),
            Err(_) => l.clone(),
        })
        .collect();
    let pours_total = {
        let mut ids: Vec<&str> = ev.rows.iter().map(|r| r.id.as_str()).collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    };
    let stops = args
        .owe_stops
        .0
        .iter()
        .map(|g| format!("{g}"))
        .collect::<Vec<_>>()
        .join(", ");
    let g3 = |v: f64| toml::Value::Float((v * 1000.0).round() / 1000.0);
    for (mut cal, cmp, n) in fits {
        let substance = cal.substance.clone();
        let pours = cmp.pours;
        cal.source = format!(
            "MODELLED, not measured on a rig: fitted by `robocap eval-replay --calibration loo` \
             from replaying {pours} of the {pours_total} recorded pours of {} ({substance}) through \
             this controller, each uncorrected at stops {stops} g; overpour = the measured scale \
             up to the decision (W(t_stop + d) - tare) plus the flow model of docs/replay.md \
             after it (the outflow falling linearly over the rotate-back), less x. PWP: {}, each \
             pour replayed with the model that did not train on it; back_deg_s = {} deg/s, fall \
             delay d = {} s.",
            dataset_name(&args.dataset),
            pwp.join(", "),
            cfg.control.back_deg_s,
            cfg.fall_delay_s,
        );
        let (res, loo) = cmp.chosen_residuals();
        let rms = |v: &[f64]| (v.iter().map(|r| r * r).sum::<f64>() / v.len().max(1) as f64).sqrt();
        let mut t = toml::Table::new();
        t.insert(
            "dataset".into(),
            toml::Value::String(dataset_name(&args.dataset)),
        );
        t.insert("pours".into(), toml::Value::Integer(pours as i64));
        t.insert("points".into(), toml::Value::Integer(n as i64));
        t.insert(
            "model".into(),
            toml::Value::String(cmp.chosen.name().into()),
        );
        t.insert("rmse_g".into(), g3(rms(res)));
        t.insert("loo_rmse_g".into(), g3(rms(loo)));
        t.insert(
            "quadratic_loo_rmse_g".into(),
            g3(cmp.quadratic.loo_rmse_g()),
        );
        match &cmp.flow {
            Ok(f) => {
                t.insert("flow_loo_rmse_g".into(), g3(f.fit.loo_rmse_g()));
                t.insert("flow_ref_g_s".into(), g3(f.flow_ref_g_s));
                t.insert(
                    "flow_range_g_s".into(),
                    toml::Value::Array(vec![g3(f.flow_range_g_s[0]), g3(f.flow_range_g_s[1])]),
                );
            }
            Err(why) => {
                t.insert(
                    "flow_unavailable".into(),
                    toml::Value::String(why.to_string()),
                );
            }
        }
        t.insert(
            "loo".into(),
            toml::Value::String("leave-one-pour-out".into()),
        );
        t.insert(
            "pwp".into(),
            toml::Value::Array(labels.iter().cloned().map(toml::Value::String).collect()),
        );
        t.insert(
            "back_deg_s".into(),
            toml::Value::Float(cfg.control.back_deg_s),
        );
        t.insert("fall_delay_s".into(), toml::Value::Float(cfg.fall_delay_s));
        t.insert(
            "fitted_by".into(),
            toml::Value::String(format!("robocap eval-replay {}", env!("CARGO_PKG_VERSION"))),
        );
        cal.extra.insert("fit".into(), toml::Value::Table(t));
        // For this controller's speeds and the recordings' container and fill; no rig (modelled)
        // and no command duration (the replay has no arm).
        let trials: Vec<&robocap::dataset::Trial> = target
            .dataset
            .trials
            .iter()
            .filter(|t| t.meta.substance == substance)
            .collect();
        let mut provenance = Provenance::of_pours(&trials, Some(dataset_name(&args.dataset)))
            .map_err(|e| anyhow::anyhow!("--write-calibration: {e}"))?;
        provenance.pwp_sha256 = Some(target.pwp_sha256.clone());
        provenance.forward_deg_s = Some(cfg.control.forward_deg_s);
        provenance.back_deg_s = Some(cfg.control.back_deg_s);
        cal.provenance = Some(provenance);
        let comment =
            format!(
            "Overpour calibration of {substance} MODELLED from replaying recorded pours through \
             this controller\n(robocap eval-replay --calibration loo --write-calibration): not \
             measured on a rig.\nModel: {} (leave-one-pour-out rmse {:.2} g quadratic, {}).",
            cmp.chosen.name(),
            cmp.quadratic.loo_rmse_g(),
            cmp.flow_loo_rmse_g()
                .map_or_else(|| "flow model not fitted".to_owned(), |v| format!("{v:.2} g flow")),
        );
        let path = robocap::train::owe::write_calibration_file(&cal, dir, &comment)?;
        println!(
            "wrote {} ({} model, {n} points of {pours} pours)",
            path.display(),
            cmp.chosen.name()
        );
    }
    Ok(())
}
