//! `robocap eval-pwp`: cross-validation aware evaluation of PWP models on recorded pours.

use crate::common::{create_dir, load_dataset, load_models, progress_bar};
use anyhow::{Context, Result};
use clap::Args;
use robocap::eval::crossval::{evaluate_pwp, PwpEvalConfig, PwpEvaluation};
use robocap::eval::figure::trial_figure;
use robocap::eval::table::pwp_summary_table;
use robocap::predict::{stride_samples, write_predictions_csv};
use std::path::PathBuf;

pub const ABOUT: &str =
    "Evaluate PWP models on recorded pours, never judging a trial by a model trained on it";

pub const LONG_ABOUT: &str = "\
Evaluate one or more Poured Weight Predictors on the recorded pours of a dataset.

Cross-validation aware: each trial is judged by the first --model whose card knows its
substance and was neither trained nor validated on it. Cards list the content fingerprints of
their trials (training.trial_sha256: capacitance and scale, not the id), so a pour of another
dataset that shares an id with a training pour is not in-sample, and a renamed copy of one is;
older cards are compared by id (training.train_trials, training.validation_trials). Pass the fold models of a cross-validation and every pour is judged
by the fold that held it out. A trial that every model saw is still evaluated (by the first
model knowing its substance), marked in-sample in metrics.json, and left out of the table
unless --allow-in-sample is given.

The estimate is the sliding one at --stride (default 0.01 s: what the controller acts on;
0.1 gives non-overlapping windows). A row k (window starting at t_k) refers to the scale at
t_k + 0.1 s + o_end_k, where w, the measured weight, is interpolated from weight.csv.
Metrics, in grams, per trial and then averaged over trials per substance and overall:

  tracking     mean |w_hat - w| over the rows whose w lies in 5..145 g
  final |err|  |w_hat at the last row - last measured weight|  (signed in metrics.json)
  @50g..@125g  at the first row whose w_hat reaches the level L: |w - L|, the error a
               controller stopping there would make before overpour; 'level mean' averages
               the four
  calibrated   the level mean after mapping w_hat by measured = a + b w_hat + c w_hat^2,
               least squares per substance on the judging model's own training trials
               (n/a when none of them is in the dataset)

Writes <OUT>/metrics.json (every trial's metrics and judging model, calibration maps,
aggregates), <OUT>/predictions/<id>.csv (as `robocap predict`), and <OUT>/plots/<id>.png
(measured weight, the estimate at its shifted time, the four levels).

Examples:
  robocap eval-pwp --model models/pwp.safetensors --dataset data/pours
  robocap eval-pwp --model cv/fold0.safetensors --model cv/fold1.safetensors \\
      --model cv/fold2.safetensors --dataset data/pours --out out/cv";

#[derive(Debug, Args)]
pub struct EvalPwpArgs {
    /// PWP weights (safetensors) with the card `<stem>.json` beside them; repeat for the
    /// models of a cross-validation, or name a folder to take every `*.safetensors` in it.
    #[arg(
        long = "model",
        value_name = "M",
        default_value = "models/pwp.safetensors"
    )]
    pub models: Vec<PathBuf>,
    /// Dataset folder (robocap-dataset/1 layout) with weight.csv in the trials to evaluate.
    #[arg(long, value_name = "D")]
    pub dataset: PathBuf,
    /// Output folder for metrics.json, predictions/ and plots/.
    #[arg(long, value_name = "DIR", default_value = "out/eval-pwp")]
    pub out: PathBuf,
    /// Stride of the sliding estimate, seconds (a multiple of the 10 ms sample period).
    #[arg(long, value_name = "S", default_value_t = 0.01)]
    pub stride: f64,
    /// Count trials that every model trained or validated on in the table (with a warning).
    #[arg(long)]
    pub allow_in_sample: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Prediction threads (default: the number of cores).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

pub fn run(args: EvalPwpArgs) -> Result<()> {
    let (models, labels) = load_models(&args.models)?;
    let stride = stride_samples(args.stride, models[0].card.sample_rate_hz).context("--stride")?;
    let dataset = load_dataset(&args.dataset)?;
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let cfg = PwpEvalConfig {
        stride_samples: stride,
        threads,
    };
    let bar = progress_bar(0, "eval-pwp");
    let ev = evaluate_pwp(&models, &dataset, &cfg, &bar)?;
    bar.finish_and_clear();
    for s in &ev.skipped {
        tracing::warn!(trial = %s.id, reason = %s.reason, "trial not evaluated");
    }
    let in_sample = ev.in_sample_ids();
    if !in_sample.is_empty() {
        if args.allow_in_sample {
            tracing::warn!(
                "{} trial(s) were trained or validated on by every model and are COUNTED in \
                 the table (--allow-in-sample): {}",
                in_sample.len(),
                in_sample.join(", ")
            );
        } else {
            tracing::info!(
                "{} in-sample trial(s) left out of the table (see metrics.json; \
                 --allow-in-sample counts them): {}",
                in_sample.len(),
                in_sample.join(", ")
            );
        }
    }
    for c in ev.calibrations.iter().filter(|c| c.coefficients.is_none()) {
        tracing::info!(
            model = %labels[c.model],
            substance = %c.substance,
            "no training trial of this substance in the dataset: calibrated levels unavailable"
        );
    }

    let clock = robocap::eval::clock::clock_baseline(&dataset);
    write_outputs(&args, &ev, &dataset, &labels, &clock)?;

    let summary = ev.summary(args.allow_in_sample);
    if summary
        .last()
        .is_some_and(|overall| overall.aggregate.trials == 0)
    {
        tracing::warn!(
            "every evaluated trial was trained or validated on by every model given: the table \
             is empty (pass the cross-validation fold models, or --allow-in-sample)"
        );
    }
    println!(
        "PWP evaluation of {} on {}: stride {} s, grams, means over trials",
        labels.join(", "),
        args.dataset.display(),
        args.stride
    );
    print!("{}", pwp_summary_table(&summary));
    print!("{}", robocap::eval::clock::clock_lines(&clock));
    println!("wrote {}", args.out.join("metrics.json").display());
    Ok(())
}

fn write_outputs(
    args: &EvalPwpArgs,
    ev: &PwpEvaluation,
    dataset: &robocap::dataset::Dataset,
    labels: &[String],
    clock: &[robocap::eval::clock::ClockBaseline],
) -> Result<()> {
    create_dir(&args.out)?;
    let dataset_label = args.dataset.display().to_string();
    let report = ev.report(labels, &dataset_label, args.allow_in_sample);
    let path = args.out.join("metrics.json");
    let mut report = serde_json::to_value(&report).context("serializing metrics")?;
    report["clock_baseline"] = serde_json::to_value(clock).context("serializing metrics")?;
    let text = serde_json::to_string_pretty(&report).context("serializing metrics")?;
    robocap::output::write_atomic(&path, text + "\n")
        .with_context(|| format!("writing {}", path.display()))?;

    let pred_dir = args.out.join("predictions");
    let plot_dir = args.out.join("plots");
    for t in &ev.trials {
        write_predictions_csv(&pred_dir.join(format!("{}.csv", t.id)), &t.rows)?;
    }
    if args.no_plots {
        return Ok(());
    }
    create_dir(&plot_dir)?;
    let bar = progress_bar(ev.trials.len() as u64, "plots");
    for t in &ev.trials {
        bar.set_message(t.id.clone());
        let trial = dataset
            .trial(&t.id)
            .expect("judged trials are in the dataset");
        let model = std::path::Path::new(&labels[t.choice.model]);
        let title = format!(
            "{} ({}), model {}{}",
            t.id,
            t.substance,
            model
                .file_name()
                .unwrap_or(model.as_os_str())
                .to_string_lossy(),
            if t.choice.in_sample {
                ", IN-SAMPLE"
            } else {
                ""
            }
        );
        let path = plot_dir.join(format!("{}.png", t.id));
        trial_figure(trial, &t.rows, ev.window_s, t.metrics.calibration, &title)
            .save_png(&path)
            .with_context(|| format!("plotting trial {}", t.id))?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}
