//! `robocap-train classify`: the container and substance classifiers (RoboCAP and the SLURP
//! baseline) on a grasp dataset, for each split asked for.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use robocap::classify::{load_closings, SplitKind, StandardizationScope};
use robocap::dataset::Dataset;
use robocap::eval::table::TextTable;
use robocap::plot::{LinePlot, Series, SeriesStyle};
use robocap::train::classify::{
    train_classifier, ClassifyEpochLog, ClassifyTrainConfig, ClassifyTrainJob, LrSchedule,
    NetworkKind, Validation, WeightDecayMode,
};
use std::path::{Path, PathBuf};

pub const LONG_ABOUT: &str = "\
Train the container and substance classifier on closings of the gripper (a grasp dataset,
robocap-dataset/1 kind grasp, e.g. `robocap sim grasps`): 200 samples x 10 electrodes per trial,
labeled by meta.json's container and substance (and day, for --split day).

  robocap  the paper's classifier: the 2000 standardized counts -> Linear 256 + ReLU -> 4
           residual blocks -> one logit per container x substance (81 for 9 x 9); container and
           substance are read off the most probable combination
  slurp    the SLURP baseline: [f, f'] (counts and their time gradient) -> container MLP
           200-100-25 -> container logits; [f, f', container logits] -> substance MLP
           200-100-25 -> substance logits; trained on container CE + substance CE together

Splits: `random` holds out 25 % of every container x substance combination (seeded), `day`
holds out the last recording day, `all` trains on everything (the model shipped for live use).
Both models are trained alike: full-batch Adam, lr 1e-3, weight decay 1e-2, cross entropy, a
cosine decay of the lr over 2000 epochs, the standardization fitted per electrode on the
training split. A share of every combination of the training split (15 %) is held out for
validation (--validation last-day holds out the last training day instead), and the epoch most
accurate on validation is kept; the test split is scored once at the end. For a model that must
work on a day it has not seen (the day split, live use), the offset augmentation adds random
offsets to every training closing at every epoch, as boards shift from day to day: one per
electrode (--offset-augmentation COUNTS) and one shared by all ten (--common-offset-augmentation
COUNTS); the shared part is what a new day needs (validated on a held-out training day: 43 % of
its closings right without it, 81 % with it). --offset-augmentation-from-days sizes both from
the training closings themselves: how each day's open-gripper counts move from day to day
(docs/classify.md).

Each model goes to OUT/<model>-<split>.safetensors with its card (.json: network, class lists
in order, normalization, split and test trials, seed, data hash, metrics reached, trainer
version), <stem>.train.jsonl (one JSON record per validated epoch) and <stem>.loss.png. With one
model and one split, OUT may name the .safetensors file itself. Judge them with
`robocap eval-classify` (Table I and confusion matrices).

Examples (Table I and the shipped model, docs/classify.md):
  robocap sim grasps --days 4 --iterations 10 --out out/sim-grasps
  robocap-train classify --dataset out/sim-grasps --split random --model both \\
      --out models/classify --force
  robocap-train classify --dataset out/sim-grasps --split day --model both \\
      --offset-augmentation 3 --common-offset-augmentation 3 --out models/classify --force
  robocap sim grasps --variation wide --out out/sim-grasps-wide
  robocap-train classify --dataset out/sim-grasps-wide --split all --val-fraction 0 \\
      --offset-augmentation-from-days --out models/classifier.safetensors --force

Without --out the models go to runs/classify/, so a command run from the repository cannot
replace the shipped ones; an existing model is replaced only with --force.";

/// Which networks to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// The RoboCAP residual MLP.
    Robocap,
    /// The SLURP baseline.
    Slurp,
    /// Both, one after the other.
    Both,
}

/// A split on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// 25 % of every combination held out, at random (seeded).
    Random,
    /// The last recording day held out.
    Day,
    /// No test split: train on everything.
    All,
}

impl From<SplitArg> for SplitKind {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Random => SplitKind::Random,
            SplitArg::Day => SplitKind::Day,
            SplitArg::All => SplitKind::All,
        }
    }
}

/// How the standardization pools its constants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScopeArg {
    /// One mean and std per electrode, pooled over the samples (default).
    PerElectrode,
    /// One mean and std per input feature (electrode x sample).
    PerFeature,
}

#[derive(Debug, Args)]
pub struct ClassifyArgs {
    /// Grasp dataset (robocap-dataset/1, kind grasp).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Splits to train for (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "random")]
    pub split: Vec<SplitArg>,
    /// Which network(s).
    #[arg(long, value_enum, default_value = "robocap")]
    pub model: ModelArg,
    /// Output folder (OUT/<model>-<split>.safetensors), or the weight file itself when one
    /// model and one split are trained.
    /// The default lies under runs/, so that a documented command run from the repository
    /// cannot replace the shipped models (give `--out models/classify --force` for that).
    #[arg(long, default_value = "runs/classify")]
    pub out: PathBuf,
    /// Replace existing weight files (and their cards, logs and loss curves); without it the
    /// command refuses before training.
    #[arg(long)]
    pub force: bool,
    /// Hyperparameters as TOML (keys as in `ClassifyTrainConfig`); flags override the file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Epochs, one full-batch step each (default 2000).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Adam's learning rate (default 1e-3).
    #[arg(long)]
    pub lr: Option<f32>,
    /// Adam's weight decay (default 1e-2).
    #[arg(long)]
    pub weight_decay: Option<f32>,
    /// How the weight decay acts (default coupled: an L2 term in the gradient, as
    /// torch.optim.Adam; decoupled: AdamW's shrink of lr x decay per step).
    #[arg(long, value_enum)]
    pub weight_decay_mode: Option<DecayModeArg>,
    /// Learning-rate schedule (default cosine).
    #[arg(long, value_enum)]
    pub schedule: Option<ScheduleArg>,
    /// Standardization (default per-electrode).
    #[arg(long, value_enum)]
    pub standardization: Option<ScopeArg>,
    /// Which training closings validate: a share of every combination (random, default) or
    /// the last day of the training split (last-day).
    #[arg(long, value_enum)]
    pub validation: Option<ValidationArg>,
    /// Share of every combination of the training split held out for validation (default
    /// 0.15; 0 keeps the last epoch).
    #[arg(long)]
    pub val_fraction: Option<f64>,
    /// Stop after this many epochs without a better validation score (default: never).
    #[arg(long)]
    pub patience: Option<usize>,
    /// Dropout inside RoboCAP's residual blocks (default 0).
    #[arg(long)]
    pub dropout: Option<f32>,
    /// Std of a random per-electrode offset (counts) added to each training closing at every
    /// epoch, for invariance to day-to-day sensor offsets (default 0: off).
    #[arg(long, value_name = "COUNTS")]
    pub offset_augmentation: Option<f32>,
    /// Std of one more random offset (counts) shared by all ten electrodes of a training
    /// closing, on top of --offset-augmentation (default 0: off).
    #[arg(long, value_name = "COUNTS")]
    pub common_offset_augmentation: Option<f32>,
    /// Size both offset augmentations from the training closings: how their open-gripper
    /// counts (first 5 samples, averaged per day) move from one training day to the next,
    /// split into a shared and a per-electrode part. Needs two training days or more.
    #[arg(long, conflicts_with_all = ["offset_augmentation", "common_offset_augmentation"])]
    pub offset_augmentation_from_days: bool,
    /// Seed of the split, validation, init and dropout (default 6).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads per RoboCAP step (default 2).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar or summary lines.
    #[arg(long)]
    pub quiet: bool,
}

/// Validation closings on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ValidationArg {
    /// A share of every combination of the training split.
    Random,
    /// The last day of the training split.
    LastDay,
}

/// Weight-decay mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DecayModeArg {
    /// Through the gradient (Adam + L2).
    Coupled,
    /// Apart from the gradient (AdamW).
    Decoupled,
}

/// Learning-rate schedule on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScheduleArg {
    /// The same lr throughout (the paper).
    Constant,
    /// Half a cosine from lr to 0.
    Cosine,
}

impl ClassifyArgs {
    fn config(&self) -> Result<ClassifyTrainConfig> {
        let mut c = match &self.config {
            Some(p) => ClassifyTrainConfig::from_toml_file(p)?,
            None => ClassifyTrainConfig::default(),
        };
        if let Some(v) = self.epochs {
            c.epochs = v;
        }
        if let Some(v) = self.lr {
            c.lr = v;
        }
        if let Some(v) = self.weight_decay {
            c.weight_decay = v;
        }
        if let Some(v) = self.weight_decay_mode {
            c.weight_decay_mode = match v {
                DecayModeArg::Coupled => WeightDecayMode::Coupled,
                DecayModeArg::Decoupled => WeightDecayMode::Decoupled,
            };
        }
        if let Some(v) = self.schedule {
            c.schedule = match v {
                ScheduleArg::Constant => LrSchedule::Constant,
                ScheduleArg::Cosine => LrSchedule::Cosine,
            };
        }
        if let Some(v) = self.standardization {
            c.standardization = match v {
                ScopeArg::PerElectrode => StandardizationScope::PerElectrode,
                ScopeArg::PerFeature => StandardizationScope::PerFeature,
            };
        }
        if let Some(v) = self.validation {
            c.validation = match v {
                ValidationArg::Random => Validation::Random,
                ValidationArg::LastDay => Validation::LastDay,
            };
        }
        if let Some(v) = self.val_fraction {
            c.val_fraction = v;
        }
        if self.patience.is_some() {
            c.patience = self.patience;
        }
        if let Some(v) = self.dropout {
            c.dropout = v;
        }
        if let Some(v) = self.offset_augmentation {
            c.offset_augmentation_counts = v;
        }
        if let Some(v) = self.common_offset_augmentation {
            c.common_offset_augmentation_counts = v;
        }
        if self.offset_augmentation_from_days {
            c.offset_augmentation_from_days = true;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.threads {
            c.threads = v;
        }
        c.validate()?;
        Ok(c)
    }

    fn networks(&self) -> Vec<NetworkKind> {
        match self.model {
            ModelArg::Robocap => vec![NetworkKind::Robocap],
            ModelArg::Slurp => vec![NetworkKind::Slurp],
            ModelArg::Both => vec![NetworkKind::Robocap, NetworkKind::Slurp],
        }
    }

    /// Weight file of one network and split.
    fn out_path(&self, network: NetworkKind, split: SplitKind, runs: usize) -> Result<PathBuf> {
        if self.out.extension().is_some_and(|e| e == "safetensors") {
            if runs > 1 {
                bail!(
                    "--out {} names one weight file, but {runs} models are trained; give a folder",
                    self.out.display()
                );
            }
            return Ok(self.out.clone());
        }
        Ok(self.out.join(format!(
            "{}-{}.safetensors",
            network.as_str(),
            split.as_str()
        )))
    }
}

fn loss_curve(path: &Path, title: &str, epochs: &[ClassifyEpochLog]) -> Result<()> {
    let pts = |f: &dyn Fn(&ClassifyEpochLog) -> Option<f64>| -> Vec<(f64, f64)> {
        epochs
            .iter()
            .filter_map(|e| f(e).map(|v| (e.epoch as f64, v)))
            .collect()
    };
    LinePlot::new(title, "epoch", "log scale")
        .log_y(true)
        .series(Series::new(
            "train cross entropy",
            pts(&|e| Some(e.train_loss)),
            SeriesStyle::Line,
        ))
        .series(Series::new(
            "validation cross entropy",
            pts(&|e| e.val.map(|v| v.loss)),
            SeriesStyle::Line,
        ))
        .series(Series::new(
            "validation error (1 - overall accuracy)",
            pts(&|e| e.val.map(|v| 1.0 - v.overall_accuracy)),
            SeriesStyle::DashedLine,
        ))
        .save_png(path)
}

pub fn run(args: ClassifyArgs) -> Result<()> {
    let config = args.config()?;
    let networks = args.networks();
    let mut splits: Vec<SplitKind> = args.split.iter().map(|s| (*s).into()).collect();
    splits.dedup();
    let runs = networks.len() * splits.len();
    // Outputs are checked before anything is loaded or trained.
    let mut outputs = Vec::new();
    for &split in &splits {
        for &network in &networks {
            outputs.extend(super::outputs_of(&args.out_path(network, split, runs)?));
        }
    }
    robocap::output::refuse_overwrite(outputs.iter().map(|p| p.as_path()), args.force)
        .map_err(anyhow::Error::msg)?;
    let dataset = Dataset::load(&args.dataset)
        .with_context(|| format!("loading dataset {}", args.dataset.display()))?;
    let closings = load_closings(&dataset)
        .with_context(|| format!("reading closings of {}", args.dataset.display()))?;
    let mut table = TextTable::new([
        "model",
        "split",
        "container",
        "substance",
        "overall",
        "epoch",
        "train s",
    ]);
    let mut written = Vec::new();
    for &split in &splits {
        for &network in &networks {
            let out = args.out_path(network, split, runs)?;
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let outcome = train_classifier(ClassifyTrainJob {
                closings: &closings,
                dataset_label: robocap::dataset::dataset_name(&args.dataset),
                network,
                split,
                config: config.clone(),
                log_path: Some(super::beside(&out, ".train.jsonl")),
                progress: !args.quiet,
            })?;
            outcome.model.save(&out)?;
            let name = outcome.model.card.network.name();
            loss_curve(
                &super::beside(&out, ".loss.png"),
                &format!("{name} classifier, split {}", split.as_str()),
                &outcome.epochs,
            )?;
            let pct = |v: f64| format!("{:.1} %", 100.0 * v);
            let (c, s, o) = outcome.test.as_ref().map_or(
                ("-".to_string(), "-".to_string(), "-".to_string()),
                |t| {
                    (
                        pct(t.container_accuracy),
                        pct(t.substance_accuracy),
                        pct(t.overall_accuracy),
                    )
                },
            );
            table.row([
                name.to_string(),
                split.as_str().to_string(),
                c,
                s,
                o,
                outcome.model.card.training.best_epoch.to_string(),
                format!("{:.0}", outcome.train_seconds),
            ]);
            written.push(out);
        }
    }
    if !args.quiet {
        eprintln!("\nTest accuracies (the trainer's own check; `robocap eval-classify` is the evaluation):");
        eprint!("{}", table.render());
    }
    for w in &written {
        println!("wrote {}", w.display());
    }
    Ok(())
}
