//! Hyperparameters of `robocap-train bc`, readable from TOML, every default with its reason.

use crate::train::epochs::Schedule;
use crate::train::limits::{self, End, OutOfRange};
use serde::{Deserialize, Serialize};

/// Everything that shapes a BC training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcTrainConfig {
    /// Passes over the training samples; the epoch with the lowest validation loss is kept.
    pub epochs: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Peak learning rate of Adam (the PWP's, on the same standardized inputs).
    pub lr: f32,
    /// Steps of linear warm-up before the linear decay.
    pub warmup_steps: usize,
    /// Adam's L2 weight decay (the PWP's).
    pub weight_decay: f32,
    /// Dropout inside the residual blocks (the PWP's).
    pub dropout: f32,
    /// "Keep tilting" ticks this close before the rotate-back tick are all kept: the
    /// decision is made here, and both sides of it keep their full density.
    pub near_ticks: usize,
    /// Earlier "keep tilting" ticks (the cup barely tilted, nothing flowing: easy) are thinned
    /// to every `far_stride`th. This, not a class weight, is what balances the classes.
    pub far_stride: usize,
    /// "Rotate back" ticks kept from each demonstration's late twin (the pour tilting on past
    /// the moment): the rotate-back tick and the next `after_ticks - 1`.
    pub after_ticks: usize,
    /// "Rotate back" ticks kept from the demonstration itself after the moment, the wrist
    /// turning back (a state a policy deciding in the forward phase never sees). Also the
    /// only source of label 1 for a demonstration without a late twin.
    pub back_ticks: usize,
    /// Weight of a "rotate back" sample relative to a "keep tilting" one; `None`: balanced,
    /// the ratio of their counts in the training set. Default 1: with the sampling above the
    /// classes are near balance already, and a weight away from 1 moves the 0.5 crossing off
    /// the moment (balanced weights on a 25:1 sample set stopped 0.57 s early, see [`crate::bc`]).
    pub pos_weight: Option<f32>,
    /// Fraction of each (substance, target) group's demonstrations held out for validation
    /// (whole trials only).
    pub val_fraction: f64,
    /// Seed of everything random: split, init, shuffling, dropout.
    pub seed: u64,
    /// Worker threads for a step (data-parallel, summed in a fixed order).
    pub threads: usize,
}

impl Default for BcTrainConfig {
    fn default() -> Self {
        BcTrainConfig {
            epochs: 20,
            batch_size: 128,
            lr: 3e-4,
            warmup_steps: 100,
            weight_decay: 1e-3,
            dropout: 0.05,
            near_ticks: 150,
            far_stride: 10,
            after_ticks: 150,
            back_ticks: 0,
            pos_weight: Some(1.0),
            val_fraction: 0.2,
            seed: 412,
            threads: 2,
        }
    }
}

impl BcTrainConfig {
    /// Refuses settings no run can use, each bounded above too; the message names the key.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        limits::common(
            self.epochs,
            self.threads,
            self.lr,
            self.weight_decay,
            self.dropout,
            self.val_fraction,
        )?;
        limits::count("batch_size", self.batch_size, 1, 1 << 20)?;
        limits::count("warmup_steps", self.warmup_steps, 0, 10_000_000)?;
        // Ticks of a pour: 100 Hz, far longer than any pour (10 min).
        limits::count("near_ticks", self.near_ticks, 0, 60_000)?;
        limits::count("far_stride", self.far_stride, 1, 60_000)?;
        limits::count("after_ticks", self.after_ticks, 0, 60_000)?;
        limits::count("back_ticks", self.back_ticks, 0, 60_000)?;
        if let Some(w) = self.pos_weight {
            limits::real("pos_weight", w.into(), (0.0, End::Open), (1e4, End::Closed))?;
        }
        Ok(())
    }

    /// Reads a TOML file; unknown keys are an error that names them.
    pub fn from_toml_file(path: &std::path::Path) -> anyhow::Result<Self> {
        crate::train::read_toml_config(path)
    }

    /// Learning rate at optimizer step `step` of `total`: linear warm-up, then linear decay
    /// (to 2 % of the peak), as the PWP trainer's.
    pub fn lr_at(&self, step: usize, total: usize) -> f32 {
        self.schedule().lr_at(step, total)
    }

    /// The learning rate over a run: warm-up to `lr`, then decay.
    pub fn schedule(&self) -> Schedule {
        Schedule {
            peak: self.lr,
            warmup_steps: self.warmup_steps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_and_absurd_values_are_named() {
        type Change = fn(&mut BcTrainConfig);
        let cases: [(Change, &str); 6] = [
            (|c| c.epochs = usize::MAX, "epochs"),
            (|c| c.batch_size = 0, "batch_size"),
            (|c| c.lr = f32::NAN, "lr"),
            (|c| c.dropout = 7.5, "dropout"),
            (|c| c.threads = 100_000, "threads"),
            (|c| c.pos_weight = Some(f32::INFINITY), "pos_weight"),
        ];
        crate::train::limits::assert_each_is_named(BcTrainConfig::validate, &cases);
    }
}
