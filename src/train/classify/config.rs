//! Hyperparameters of `robocap-train classify`, readable from TOML, every default with its
//! reason. The same run shapes the RoboCAP classifier and the SLURP baseline, so the two are
//! compared under one recipe.

use crate::classify::StandardizationScope;
use crate::train::limits::{self, End, OutOfRange};
use serde::{Deserialize, Serialize};

/// Learning-rate schedule over the epochs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// `lr` throughout (the paper's recipe).
    Constant,
    /// Half a cosine from `lr` down to 0 over the epochs.
    Cosine,
}

/// How Adam's weight decay acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightDecayMode {
    /// Added to the gradient (Adam + L2, PyTorch's `Adam(weight_decay=...)`).
    Coupled,
    /// Applied apart from the gradient (AdamW).
    Decoupled,
}

/// Which training closings validate (choose the epoch to keep).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Validation {
    /// `val_fraction` of every combination of the training split, at random.
    Random,
    /// Every closing of the last day of the training split: validation on a day the fit has
    /// not seen, as the day split's test (costs that day's closings for fitting).
    LastDay,
}

/// Everything that shapes a classifier training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassifyTrainConfig {
    /// Full-batch steps (one per epoch); the epoch most accurate on validation is kept.
    /// 2000: the validation loss and accuracy still improve at 1000 (docs/classify.md).
    pub epochs: usize,
    /// Adam's learning rate (the paper: 1e-3).
    pub lr: f32,
    /// Adam's weight decay (the paper: 1e-2).
    pub weight_decay: f32,
    /// How the decay acts: through the gradient as an L2 penalty (`torch.optim.Adam`'s
    /// `weight_decay`, coupled) or as a shrink of its own each step (AdamW, decoupled).
    pub weight_decay_mode: WeightDecayMode,
    /// Learning-rate schedule. Cosine by default: at a constant 1e-3 full-batch Adam on this
    /// set keeps jumping out of its minimum (the training loss spikes every few hundred
    /// epochs), and the decay lets it settle (docs/classify.md).
    pub schedule: LrSchedule,
    /// How the input's means and stds are pooled. Per electrode by default: per feature,
    /// the samples before the jaws touch the container (whose spread is only sensor noise)
    /// are scaled up until a day's offset of a few counts dominates the input, and the
    /// leave-a-day-out accuracy collapses (docs/classify.md).
    pub standardization: StandardizationScope,
    /// Dropout inside the residual blocks (RoboCAP only; the paper's classifier has none).
    pub dropout: f32,
    /// Standard deviation, in counts, of a random offset added to each electrode of every
    /// training closing at every epoch (the same over its samples): trains invariance to the
    /// offsets a board's counts shift by from one day to the next. 0 = off.
    pub offset_augmentation_counts: f32,
    /// Standard deviation, in counts, of one more offset shared by all ten electrodes of a
    /// closing (a rig that reads higher or lower as a whole on some day), added like
    /// `offset_augmentation_counts`. 0 = off.
    pub common_offset_augmentation_counts: f32,
    /// Size both offset augmentations from the training split itself
    /// ([`super::day_offsets::estimate_day_offsets`]: how the open-gripper counts move from one
    /// training day to the next) instead of giving them: the sizes found replace both counts
    /// above (and are what the card's copy of this config holds, so feeding that copy back
    /// trains the same model). Needs two training days or more.
    pub offset_augmentation_from_days: bool,
    /// Share of every combination held out for testing by the random split (the paper: 25 %).
    pub test_fraction: f64,
    /// Which training closings validate (early stopping only; never the test split).
    pub validation: Validation,
    /// Share of every combination of the training split held out by `validation = random`
    /// (0: no validation, the last epoch is kept).
    pub val_fraction: f64,
    /// Validation every this many epochs (and at the last).
    pub eval_every: usize,
    /// Stop when validation has not improved for this many epochs (None: run all).
    pub patience: Option<usize>,
    /// Seed of everything random: split, validation, init, dropout.
    pub seed: u64,
    /// Worker threads for a step (RoboCAP: data-parallel, summed in a fixed order).
    pub threads: usize,
}

impl Default for ClassifyTrainConfig {
    fn default() -> Self {
        ClassifyTrainConfig {
            epochs: 2000,
            lr: 1e-3,
            weight_decay: 1e-2,
            weight_decay_mode: WeightDecayMode::Coupled,
            schedule: LrSchedule::Cosine,
            standardization: StandardizationScope::PerElectrode,
            dropout: 0.0,
            offset_augmentation_counts: 0.0,
            common_offset_augmentation_counts: 0.0,
            offset_augmentation_from_days: false,
            test_fraction: 0.25,
            validation: Validation::Random,
            val_fraction: 0.15,
            eval_every: 10,
            patience: None,
            seed: 6,
            threads: 2,
        }
    }
}

impl ClassifyTrainConfig {
    /// Whether training closings get random offsets at every epoch.
    pub fn augments(&self) -> bool {
        self.offset_augmentation_counts > 0.0 || self.common_offset_augmentation_counts > 0.0
    }

    /// Reads a TOML file; unknown keys are an error that names them.
    pub fn from_toml_file(path: &std::path::Path) -> anyhow::Result<Self> {
        crate::train::read_toml_config(path)
    }

    /// Learning rate of epoch `epoch` (0-based).
    pub fn lr_at(&self, epoch: usize) -> f32 {
        match self.schedule {
            LrSchedule::Constant => self.lr,
            LrSchedule::Cosine => {
                let t = epoch as f64 / self.epochs.max(1) as f64;
                (f64::from(self.lr) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())) as f32
            }
        }
    }

    /// Refuses settings no run can use; the message names the key.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        use End::{Closed, Open};
        limits::common(
            self.epochs,
            self.threads,
            self.lr,
            self.weight_decay,
            self.dropout,
            self.val_fraction,
        )?;
        limits::count("eval_every", self.eval_every, 1, 100_000)?;
        if let Some(p) = self.patience {
            limits::count("patience", p, 0, 100_000)?;
        }
        // Offsets in touchRead counts: no more than the counts' whole range.
        for (key, v) in [
            (
                "offset_augmentation_counts",
                self.offset_augmentation_counts,
            ),
            (
                "common_offset_augmentation_counts",
                self.common_offset_augmentation_counts,
            ),
        ] {
            limits::real(key, v.into(), (0.0, Closed), (65535.0, Closed))?;
        }
        limits::real(
            "test_fraction",
            self.test_fraction,
            (0.0, Open),
            (1.0, Open),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_and_absurd_values_are_named() {
        type Change = fn(&mut ClassifyTrainConfig);
        let cases: [(Change, &str); 6] = [
            (|c| c.epochs = usize::MAX, "epochs"),
            (|c| c.eval_every = 0, "eval_every"),
            (|c| c.lr = 1e30, "lr"),
            (|c| c.threads = 0, "threads"),
            (
                |c| c.offset_augmentation_counts = 1e12,
                "offset_augmentation_counts",
            ),
            (|c| c.test_fraction = 1.0, "test_fraction"),
        ];
        crate::train::limits::assert_each_is_named(ClassifyTrainConfig::validate, &cases);
    }
}
