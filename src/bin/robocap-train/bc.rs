//! `robocap-train bc-demos` and `robocap-train bc`: the behaviour-cloning baseline's
//! demonstrations and its training.

use anyhow::{Context, Result};
use clap::Args;
use robocap::bc::demos::{generate_demos, write_demos, DemoConfig};
use robocap::dataset::Dataset;
use robocap::plot::{LinePlot, Series, SeriesStyle};
use robocap::sim::Substance;
use robocap::train::bc::{train_bc, BcEpochLog, BcTrainConfig, BcTrainJob};
use std::path::{Path, PathBuf};

pub const DEMOS_LONG_ABOUT: &str = "\
Simulate the behaviour-cloning baseline's demonstrations: for each substance and target, pours
whose rotate-back moment an oracle chose so that the settled true weight ends within the
tolerance of the target (the paper: 50/75/100/125 g, under 2 g, 5 per substance and target).

The oracle bisects the rotate-back tick with the simulator (the final weight grows with the tick
the wrist turns back at; about a dozen pours of a few milliseconds each per demonstration); a
seed whose best tick still misses the tolerance is replaced by the next. Fills vary by +-5 g
around 150 g and are never below target + 20 g.

It writes a robocap-dataset/1 pour dataset: every demonstration's meta.json has target_g, stop_s
(the rotate-back moment, a whole 10 ms tick) and final_g (true grams landed settle_s after the
wrist is upright), and bc_demo.stop_tick. The label of the window ending at sample k is 0 (keep
tilting forward) before stop_tick and 1 (rotate back) from it on. Beside each demonstration
<id> goes <id>-late, the same pour (same seed) with the wrist tilting on for 2 s past the
moment: identical up to it, then the states a policy that has not yet rotated back sees (the
trainer's 'rotate back' samples).


Examples:
  robocap-train bc-demos --out data/bc-demos
  robocap-train bc-demos --out /tmp/demos --substance water,rice --targets 50,100 --per-target 2";

pub const TRAIN_LONG_ABOUT: &str = "\
Train the behaviour-cloning (BC) stop policy on demonstrations (robocap-train bc-demos).

The network has the PWP's shape: the 0.1 s window of 10 electrodes (standardized with the
training demonstrations' per-electrode mean and std) ++ target_g / 100 ++ a 50-d substance
embedding -> Linear 256 + ReLU -> 7 residual blocks -> 1 logit; its sigmoid is the probability
of 'rotate back now'. Loss: binary cross entropy on the logits. Samples: the 150 ticks before
each demonstration's moment (label 0) and every 10th earlier one, the moment and the 149 ticks
after it from the late twin (label 1): about 235 against 150 per demonstration, the class
imbalance handled by that sampling with weight 1 on both (--pos-weight 0 balances by weight
instead, which moves the stop earlier). Validation holds out whole demonstrations (20 % of each
substance and target); the epoch with the lowest validation loss is kept.

Alongside OUT it writes the card OUT-stem.json, OUT-stem.train.jsonl (one JSON record per epoch)
and OUT-stem.loss.png. The pour controller uses it with `robocap pour --policy bc`.

Examples:
  robocap-train bc --dataset data/bc-demos --out models/bc.safetensors
  robocap-train bc --dataset data/bc-demos --out /tmp/bc.safetensors --epochs 2";

#[derive(Args)]
pub struct DemosArgs {
    /// Output dataset folder (must not hold a dataset yet).
    #[arg(long)]
    pub out: PathBuf,
    /// Substances (comma-separated; default water, vinegar, oil, rice, lentils).
    #[arg(long, value_delimiter = ',', value_name = "S")]
    pub substance: Vec<String>,
    /// Targets in grams (comma-separated; default 50,75,100,125).
    #[arg(long, value_delimiter = ',', value_name = "G")]
    pub targets: Vec<f64>,
    /// Demonstrations per substance and target (default 5).
    #[arg(long)]
    pub per_target: Option<u32>,
    /// Largest |final - target| accepted, g (default 2).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Seed of the demonstrations' worlds (default 2023).
    #[arg(long)]
    pub seed: Option<u64>,
}

pub fn run_demos(args: DemosArgs) -> Result<()> {
    let mut cfg = DemoConfig::default();
    if !args.substance.is_empty() {
        cfg.substances = args
            .substance
            .iter()
            .map(|s| s.parse::<Substance>())
            .collect::<Result<_, _>>()?;
    }
    if !args.targets.is_empty() {
        anyhow::ensure!(
            args.targets.iter().all(|t| t.is_finite() && *t > 0.0),
            "--targets must be positive grams"
        );
        cfg.targets_g = args.targets.clone();
    }
    if let Some(v) = args.per_target {
        cfg.per_target = v;
    }
    if let Some(v) = args.tolerance {
        cfg.tolerance_g = v;
    }
    if let Some(v) = args.seed {
        cfg.seed = v;
    }
    let total = cfg.substances.len() * cfg.targets_g.len() * cfg.per_target as usize;
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("demos [{bar:30}] {pos}/{len} {elapsed} {msg}")
            .expect("valid template"),
    );
    let started = std::time::Instant::now();
    let demos = generate_demos(&cfg, |d| {
        bar.set_message(format!(
            "{}: {:.2} g at {:.2} s",
            d.trial.id,
            d.final_g,
            d.stop_tick as f64 / 100.0
        ));
        bar.inc(1);
    })
    .map_err(|e| anyhow::anyhow!(e))?;
    bar.finish_and_clear();
    write_demos(&args.out, &cfg, &demos)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let worst = demos.iter().map(|d| d.error_g()).fold(0.0, f64::max);
    let mean = demos.iter().map(|d| d.error_g()).sum::<f64>() / demos.len().max(1) as f64;
    let sims: u32 = demos.iter().map(|d| d.simulations).sum();
    let redrawn = demos.iter().filter(|d| d.attempts > 1).count();
    eprintln!(
        "wrote {} demonstrations to {} in {:.1} s ({sims} simulated pours, {redrawn} redrawn): |final - target| mean {mean:.2} g, worst {worst:.2} g",
        demos.len(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

#[derive(Args)]
pub struct TrainArgs {
    /// Demonstrations (robocap-train bc-demos).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output weight file; the card goes beside it with the extension .json.
    #[arg(long, default_value = "models/bc.safetensors")]
    pub out: PathBuf,
    /// Replace OUT (and its card, log and loss curve) when they exist; without it the command
    /// refuses before training.
    #[arg(long)]
    pub force: bool,
    /// Hyperparameters as TOML (keys as in `BcTrainConfig`); flags override the file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Epochs (default 20).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Peak learning rate (default 3e-4).
    #[arg(long)]
    pub lr: Option<f32>,
    /// Seed of the split, init, shuffling and dropout (default 412).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Weight of a rotate-back sample (default 1; 0 = balanced, the ratio of the class
    /// counts).
    #[arg(long)]
    pub pos_weight: Option<f32>,
    /// Rotate-back ticks kept from each late twin (default 150).
    #[arg(long)]
    pub after_ticks: Option<usize>,
    /// Rotate-back ticks kept from the demonstration's own turning back (default 0).
    #[arg(long)]
    pub back_ticks: Option<usize>,
    /// Worker threads per step (default 2).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar or per-epoch lines.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainArgs {
    fn config(&self) -> Result<BcTrainConfig> {
        let mut c = match &self.config {
            Some(p) => BcTrainConfig::from_toml_file(p)?,
            None => BcTrainConfig::default(),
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
        if let Some(w) = self.pos_weight {
            c.pos_weight = (w > 0.0).then_some(w);
        }
        if let Some(v) = self.after_ticks {
            c.after_ticks = v;
        }
        if let Some(v) = self.back_ticks {
            c.back_ticks = v;
        }
        if let Some(v) = self.threads {
            c.threads = v;
        }
        c.validate().map_err(|e| match &self.config {
            Some(p) => anyhow::anyhow!("{} or its flag: {e}", p.display()),
            None => anyhow::anyhow!("hyperparameter {e}"),
        })?;
        Ok(c)
    }
}

fn loss_curve(path: &Path, epochs: &[BcEpochLog]) -> Result<()> {
    let pts = |f: &dyn Fn(&BcEpochLog) -> Option<f64>| -> Vec<(f64, f64)> {
        epochs
            .iter()
            .filter_map(|e| f(e).map(|v| (e.epoch as f64, v)))
            .collect()
    };
    LinePlot::new("BC training loss", "epoch", "weighted BCE (log scale)")
        .log_y(true)
        .series(Series::new(
            "train",
            pts(&|e| Some(e.train_bce)),
            SeriesStyle::Line,
        ))
        .series(Series::new(
            "validation",
            pts(&|e| e.val.map(|v| v.bce)),
            SeriesStyle::Line,
        ))
        .save_png(path)
}

pub fn run_train(args: TrainArgs) -> Result<()> {
    let config = args.config()?;
    robocap::output::refuse_overwrite(
        super::outputs_of(&args.out).iter().map(|p| p.as_path()),
        args.force,
    )
    .map_err(anyhow::Error::msg)?;
    let dataset = Dataset::load(&args.dataset)?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let outcome = train_bc(BcTrainJob {
        dataset: &dataset,
        dataset_label: robocap::dataset::dataset_name(&args.dataset),
        config,
        log_path: Some(super::beside(&args.out, ".train.jsonl")),
        progress: !args.quiet,
    })?;
    outcome.model.save(&args.out)?;
    loss_curve(&super::beside(&args.out, ".loss.png"), &outcome.epochs)?;
    let secs: f64 = outcome.epochs.iter().map(|e| e.train_seconds).sum();
    eprintln!(
        "wrote {} (best epoch {} of {}, {:.1} s of training)",
        args.out.display(),
        outcome.model.card.training.best_epoch,
        outcome.epochs.len(),
        secs
    );
    Ok(())
}
