//! `robocap predict`: one predictions CSV per trial.

use crate::common::{create_dir, load_dataset, load_model, progress_bar};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::dataset::TrialKind;
use robocap::predict::{
    batch_predictor, predict_trial, stride_samples, write_predictions_csv, CSV_HEADER,
};
use std::path::PathBuf;

pub const ABOUT: &str =
    "Run a PWP over every trial of a dataset and write one predictions CSV per trial";

pub const LONG_ABOUT: &str = "\
Run a Poured Weight Predictor over every trial of a dataset and write one CSV per trial,
<OUT>/<trial id>.csv, with the columns

  t_s,dw_g,o_start_s,o_end_s,w_hat_g

t_s is the time of the window's first sample (from capacitance.csv); dw_g the grams predicted
to leave the container during the 0.1 s window; o_start_s and o_end_s the predicted delays (s)
from the window's start and end until that flow reaches the scale; w_hat_g the running
estimate of grams poured, this window included.

By default windows do not overlap: window k covers samples 10k..10k+9 and w_hat_g is the plain
cumulative sum of dw_g (floor(n/10) rows for n samples). With --stride S (a multiple of the
10 ms sample period) a window starts every S seconds and each adds dw_g * S/0.1 s, exactly as
the 100 Hz control tick accumulates; --stride 0.01 gives n-9 rows, the estimate the
controller acts on.

Every trial's substance must be in the model's card (its embedding rows); otherwise the
command fails naming the substance and listing those the model knows.

Example:
  robocap predict --model models/pwp.safetensors --dataset data/pours --out out/pred --stride 0.01";

#[derive(Debug, Args)]
pub struct PredictArgs {
    /// PWP weights (safetensors); its card `<stem>.json` must lie beside it.
    #[arg(long, value_name = "M", default_value = "models/pwp.safetensors")]
    pub model: PathBuf,
    /// Dataset folder (robocap-dataset/1 layout: dataset.json, trials/<id>/...).
    #[arg(long, value_name = "D")]
    pub dataset: PathBuf,
    /// Folder for the CSVs (created if missing). An existing CSV of a trial is refused
    /// unless --force is given.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace existing prediction CSVs.
    #[arg(long)]
    pub force: bool,
    /// Sliding windows every S seconds (e.g. 0.01) instead of non-overlapping 0.1 s windows.
    #[arg(long, value_name = "S")]
    pub stride: Option<f64>,
}

pub fn run(args: PredictArgs) -> Result<()> {
    let model = load_model(&args.model)?;
    let card = &model.card;
    let stride = match args.stride {
        None => card.window_samples,
        Some(s) => stride_samples(s, card.sample_rate_hz).context("--stride")?,
    };
    let dataset = load_dataset(&args.dataset)?;
    if dataset.info.kind != TrialKind::Pour {
        bail!(
            "{}: the dataset's kind is `{}`; a PWP predicts pours",
            args.dataset.display(),
            dataset.info.kind
        );
    }
    let paths: Vec<PathBuf> = dataset
        .trials
        .iter()
        .map(|t| args.out.join(format!("{}.csv", t.id)))
        .collect();
    robocap::output::refuse_overwrite(paths.iter().map(|p| p.as_path()), args.force)
        .map_err(anyhow::Error::msg)?;
    let model_path = args.model.display().to_string();
    let mut pred = batch_predictor(model);
    let bar = progress_bar(dataset.trials.len() as u64, "predict");
    // Every trial is predicted before any file is written: a trial that fails (a substance
    // the model does not know) leaves no partial output.
    let mut all = Vec::with_capacity(dataset.trials.len());
    for trial in &dataset.trials {
        bar.set_message(trial.id.clone());
        let rows = predict_trial(&mut pred, trial, stride)
            .with_context(|| format!("predicting {} with {model_path}", trial.id))?;
        all.push(rows);
        bar.inc(1);
    }
    bar.finish_and_clear();
    create_dir(&args.out)?;
    let mut rows_written = 0usize;
    for (path, rows) in paths.iter().zip(&all) {
        write_predictions_csv(path, rows)?;
        rows_written += rows.len();
    }
    tracing::info!(
        trials = dataset.trials.len(),
        rows = rows_written,
        stride_samples = stride,
        out = %args.out.display(),
        header = CSV_HEADER,
        "wrote predictions"
    );
    Ok(())
}
