//! `robocap-train`: the offline trainer. It reads recorded trials in `robocap-dataset/1` and
//! writes weight files (safetensors + JSON model card) that `robocap` loads.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use robocap::dataset::Dataset;
use robocap::plot::{LinePlot, Series, SeriesStyle};
use robocap::pwp::PwpModel;
use robocap::rng::Rng;
use robocap::train::pwp::config::ReferenceChoice;
use robocap::train::pwp::{split, train_pwp, EpochLog, PwpTrainConfig, PwpTrainJob};
use std::path::{Path, PathBuf};

#[path = "robocap-train/bc.rs"]
mod bc;
#[path = "robocap-train/classify.rs"]
mod classify;
#[path = "robocap-train/convert.rs"]
mod convert;
#[path = "robocap-train/owe.rs"]
mod owe;

#[derive(Parser)]
#[command(
    name = "robocap-train",
    version,
    about = "Train robocap's models offline from recorded trials",
    long_about = "Train robocap's models offline from recorded trials (robocap-dataset/1).\n\n\
`pwp` writes a safetensors weight file with a JSON model card beside it (same stem, \
.json) holding the architecture, substances, normalization, the training trials and a hash of \
them, the seed and the metrics. The pour controller and `robocap eval-pwp` load these files. \
`owe` writes the per-substance overpour calibrations (owe-<substance>.toml) the controller's \
stop rule reads. `bc-demos` and `bc` make the behaviour-cloning baseline's oracle demonstrations \
and its stop policy (models/bc.safetensors, for `robocap pour --policy bc`). `classify` trains \
the container and substance classifier and its SLURP baseline on grasp datasets (models/classify/, \
models/classifier.safetensors)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train the Poured Weight Predictor (PWP) on recorded pours.
    #[command(
        long_about = "Train the Poured Weight Predictor (PWP) on recorded pours.\n\n\
The PWP reads 0.1 s windows (10 samples x 10 electrodes) plus a learned substance embedding and \
predicts the grams leaving the container in the window and two delays (start, end) until that \
flow lands on the scale. The loss is the paper's L_weight + 0.2 L_aux + 1.0 L_p1 + 0.1 L_p2.\n\n\
Validation holds out whole trials, stratified by substance; the epoch with the lowest validation \
loss is kept. The same seed on the same data gives an identical weight file.\n\n\
Alongside OUT it writes OUT-stem.train.jsonl (one JSON record per epoch) and OUT-stem.loss.png.\n\n\
Examples:\n  \
robocap-train pwp --dataset ../shared/data/robocap-pours-2023 --out models/pwp.safetensors --cv 4\n  \
robocap-train pwp --dataset lab-pours --substance honey --init models/pwp.safetensors --out models/pwp-honey.safetensors"
    )]
    Pwp(PwpArgs),
    /// Fit each substance's overpour (OWE) polynomial to recorded pours.
    #[command(long_about = owe::LONG_ABOUT)]
    Owe(owe::OweArgs),
    /// Simulate the behaviour-cloning baseline's oracle demonstrations.
    #[command(name = "bc-demos", long_about = bc::DEMOS_LONG_ABOUT)]
    BcDemos(bc::DemosArgs),
    /// Train the behaviour-cloning (BC) stop policy on demonstrations.
    #[command(long_about = bc::TRAIN_LONG_ABOUT)]
    Bc(bc::TrainArgs),
    /// Train the container and substance classifier (RoboCAP, SLURP) on closings.
    #[command(long_about = classify::LONG_ABOUT)]
    Classify(classify::ClassifyArgs),
    /// Store a trained PWP's weights as f16 or bf16 (half the bytes; the predictor then runs
    /// its 16-bit kernel).
    #[command(long_about = convert::LONG_ABOUT)]
    Convert(convert::ConvertArgs),
}

#[derive(Args)]
struct PwpArgs {
    /// Dataset folder (robocap-dataset/1, kind pour, with weight.csv in each trial).
    #[arg(long)]
    dataset: PathBuf,
    /// Output weight file; the card goes beside it with the extension .json.
    #[arg(long, default_value = "models/pwp.safetensors")]
    out: PathBuf,
    /// Replace OUT (and its card, log and loss curve, and the fold models of --cv) when they
    /// exist; without it the command refuses before training.
    #[arg(long)]
    force: bool,
    /// Hyperparameters as TOML (keys as in `PwpTrainConfig`: epochs, batch_size, lr, ...).
    /// Flags given on the command line override the file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Train (or, with --init, fine-tune) on this substance's trials only.
    #[arg(long)]
    substance: Option<String>,
    /// Start from this model instead of a fresh one (fine-tuning). A substance the model does not
    /// know gets a new embedding row; the model's normalization is kept.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Epochs (default 40).
    #[arg(long)]
    epochs: Option<usize>,
    /// Peak learning rate (default 3e-4).
    #[arg(long, allow_negative_numbers = true)]
    lr: Option<f32>,
    /// Seed of the split, init, shuffling and dropout (default 412).
    #[arg(long)]
    seed: Option<u64>,
    /// Fraction of each substance's trials held out for validation (default 0.25).
    #[arg(long)]
    val_fraction: Option<f64>,
    /// Worker threads per step (default 2).
    #[arg(long)]
    threads: Option<usize>,
    /// Counts relative to: `absolute` (default, the paper) or `rest` (each pour's resting level
    /// before the tilt, which cancels electrode offsets and the day, with the level itself as
    /// ten more inputs that tell how full the cup is; the controller measures it in its ready
    /// phase).
    #[arg(long, value_name = "REF", value_parser = parse_reference)]
    input_reference: Option<ReferenceChoice>,
    /// Smallest per-electrode standard deviation of the input normalization, counts (default
    /// 1: only a dead electrode is clamped). 5 keeps an electrode that barely moved in training
    /// from turning one count of drift into grams.
    #[arg(long, value_name = "COUNTS")]
    std_floor: Option<f32>,
    /// K-fold cross-validation by trial before the final fit: trains K fold models (each never
    /// sees its fold) into OUT-stem-cv/, then trains OUT on ALL trials for the median of the
    /// folds' best epochs. Evaluate the folds with `robocap eval-pwp --model OUT-stem-cv/*.safetensors`.
    #[arg(long)]
    cv: Option<usize>,
    /// No progress bar or per-epoch lines.
    #[arg(long)]
    quiet: bool,
}

impl PwpArgs {
    fn config(&self) -> Result<PwpTrainConfig> {
        let mut c = match &self.config {
            Some(p) => PwpTrainConfig::from_toml_file(p)?,
            None => PwpTrainConfig::default(),
        };
        if let Some(v) = self.epochs {
            c.epochs = v;
        }
        if let Some(v) = self.lr {
            c.lr = v;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.val_fraction {
            c.val_fraction = v;
        }
        if let Some(v) = self.threads {
            c.threads = v;
        }
        if let Some(v) = self.input_reference {
            c.input_reference = v;
        }
        if let Some(v) = self.std_floor {
            c.std_floor_counts = v;
        }
        c.validate().map_err(|e| match &self.config {
            Some(p) => anyhow::anyhow!("{} or its flag: {e}", p.display()),
            None => anyhow::anyhow!("hyperparameter {e}"),
        })?;
        Ok(c)
    }
}

fn parse_reference(s: &str) -> Result<ReferenceChoice, String> {
    match s {
        "absolute" => Ok(ReferenceChoice::Absolute),
        "rest" => Ok(ReferenceChoice::Rest),
        other => Err(format!("`{other}`: expected absolute or rest")),
    }
}

/// Companion file of `out`: same folder, stem plus `suffix`.
fn beside(out: &Path, suffix: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.with_file_name(format!("{stem}{suffix}"))
}

fn loss_curve(path: &Path, epochs: &[EpochLog]) -> Result<()> {
    let pts = |f: &dyn Fn(&EpochLog) -> Option<f64>| -> Vec<(f64, f64)> {
        epochs
            .iter()
            .filter_map(|e| f(e).map(|v| (e.epoch as f64, v)))
            .collect()
    };
    let line = |name: &str, points, style| Series {
        name: name.into(),
        points,
        style,
    };
    LinePlot::new("PWP training loss", "epoch", "loss (log scale)")
        .log_y(true)
        .series(line(
            "train total",
            pts(&|e| Some(e.train.total)),
            SeriesStyle::Line,
        ))
        .series(line(
            "train L_weight",
            pts(&|e| Some(e.train.weight)),
            SeriesStyle::DashedLine,
        ))
        .series(line(
            "val total",
            pts(&|e| e.val.map(|v| v.total)),
            SeriesStyle::Line,
        ))
        .series(line(
            "val L_weight",
            pts(&|e| e.val.map(|v| v.weight)),
            SeriesStyle::DashedLine,
        ))
        .series(line(
            "val L_aux",
            pts(&|e| e.val.map(|v| v.aux)),
            SeriesStyle::Points,
        ))
        .save_png(path)
}

/// Trains one model, saves it with its log and loss curve.
fn train_and_save(
    dataset: &Dataset,
    args: &PwpArgs,
    config: PwpTrainConfig,
    exclude: Vec<String>,
    out: &Path,
) -> Result<PwpModel> {
    let init = args
        .init
        .as_ref()
        .map(|p| PwpModel::load(p).with_context(|| format!("loading --init {}", p.display())))
        .transpose()?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let outcome = train_pwp(PwpTrainJob {
        dataset,
        dataset_label: robocap::dataset::dataset_name(&args.dataset),
        substance: args.substance.clone(),
        exclude,
        init,
        config,
        log_path: Some(beside(out, ".train.jsonl")),
        progress: !args.quiet,
    })?;
    outcome.model.save(out)?;
    loss_curve(&beside(out, ".loss.png"), &outcome.epochs)?;
    let secs: Vec<f64> = outcome.epochs.iter().map(|e| e.train_seconds).collect();
    let mean = secs.iter().sum::<f64>() / secs.len().max(1) as f64;
    eprintln!(
        "wrote {} (best epoch {} of {}, {:.2} s per epoch)",
        out.display(),
        outcome.model.card.training.best_epoch,
        outcome.epochs.len(),
        mean
    );
    Ok(outcome.model)
}

/// Every file `train_and_save` writes for `out`.
fn outputs_of(out: &Path) -> [PathBuf; 4] {
    [
        out.to_owned(),
        robocap::pwp::card_path(out),
        beside(out, ".train.jsonl"),
        beside(out, ".loss.png"),
    ]
}

fn run_pwp(args: PwpArgs) -> Result<()> {
    // Flags and outputs are checked before anything is loaded or written.
    let config = args.config()?;
    let mut outputs = outputs_of(&args.out).to_vec();
    if let Some(k) = args.cv {
        let cv_dir = beside(&args.out, "-cv");
        for i in 0..k {
            outputs.extend(outputs_of(&cv_dir.join(format!("fold-{i}.safetensors"))));
        }
    }
    robocap::output::refuse_overwrite(outputs.iter().map(|p| p.as_path()), args.force)
        .map_err(anyhow::Error::msg)?;
    let dataset = Dataset::load(&args.dataset)?;
    let Some(k) = args.cv else {
        train_and_save(&dataset, &args, config, Vec::new(), &args.out)?;
        return Ok(());
    };
    if k < 2 {
        bail!("--cv needs at least 2 folds, got {k}");
    }
    let trials: Vec<_> = dataset
        .trials
        .iter()
        .filter(|t| {
            args.substance
                .as_ref()
                .is_none_or(|s| &t.meta.substance == s)
        })
        .collect();
    let names = dataset.substances();
    let rows: Vec<usize> = trials
        .iter()
        .map(|t| {
            names
                .iter()
                .position(|n| *n == t.meta.substance)
                .expect("listed")
        })
        .collect();
    let folds = split::stratified_folds(&rows, k, &mut Rng::seed_from_u64(config.seed ^ 0xF01D));
    let cv_dir = beside(&args.out, "-cv");
    let mut best_epochs = Vec::new();
    for (i, fold) in folds.iter().enumerate() {
        let held: Vec<String> = fold.iter().map(|&j| trials[j].id.clone()).collect();
        eprintln!("fold {}/{k}: holding out {}", i + 1, held.join(", "));
        let m = train_and_save(
            &dataset,
            &args,
            config.clone(),
            held,
            &cv_dir.join(format!("fold-{i}.safetensors")),
        )?;
        best_epochs.push(m.card.training.best_epoch);
    }
    let mut sorted = best_epochs.clone();
    sorted.sort_unstable();
    let epochs = sorted[sorted.len() / 2].max(1);
    eprintln!("folds' best epochs {best_epochs:?}: final model on all trials for {epochs} epochs");
    let final_config = PwpTrainConfig {
        epochs,
        val_fraction: 0.0,
        ..config
    };
    let mut model = train_and_save(&dataset, &args, final_config, Vec::new(), &args.out)?;
    model.card.metrics.insert(
        "cross_validation".into(),
        serde_json::json!({
            "folds": k,
            "fold_models": cv_dir.display().to_string(),
            "fold_best_epochs": best_epochs,
            "evaluate_with": format!("robocap eval-pwp --dataset {} --model {}/fold-*.safetensors", args.dataset.display(), cv_dir.display()),
        }),
    );
    model.save(&args.out)?;
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Pwp(args) => run_pwp(args),
        Command::Owe(args) => owe::run(args),
        Command::BcDemos(args) => bc::run_demos(args),
        Command::Bc(args) => bc::run_train(args),
        Command::Classify(args) => classify::run(args),
        Command::Convert(args) => convert::run(args),
    }
}
