//! Hyperparameters of `robocap-train pwp`, readable from TOML, every default with its reason.

use super::loss::LossConfig;
use crate::train::epochs::Schedule;
use crate::train::limits::{self, End, OutOfRange};
use serde::{Deserialize, Serialize};

/// Which input a fresh model reads ([`crate::pwp::InputReference`], whose rest levels the
/// trainer fits).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceChoice {
    /// Raw counts (the paper).
    #[default]
    Absolute,
    /// Counts less the pour's resting level, plus the level.
    Rest,
}

/// What a fresh model reads beyond one window ([`crate::pwp::InputContext`]); a fine-tune
/// keeps its model's.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContextChoice {
    /// The wrist's tilt at the window's last sample (`arm.csv`, or the authors' tilt profile
    /// for recordings without one).
    pub wrist_angle: bool,
    /// Blocks of counts before the window (0: none).
    pub history_blocks: usize,
    /// Samples per history block.
    pub history_block_samples: usize,
}

/// Random changes to each training window, drawn afresh every time a window is used; what a
/// real rig changes between pours that 40 recordings cannot show. All zero: none.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Augment {
    /// Standard deviation of a per-electrode gain on the counts' change from rest (a board
    /// that reads the same movement 5 % larger: 0.05).
    pub gain_std: f32,
    /// Standard deviation of a per-electrode offset added to every count and to the resting
    /// level, counts (another board, another grasp).
    pub offset_counts: f32,
    /// Standard deviation of independent noise on every count, counts.
    pub noise_counts: f32,
    /// Standard deviation of an offset on the wrist angle the network reads, deg (another
    /// fill starts to flow at another angle).
    pub wrist_jitter_deg: f32,
    /// Time warp of the tilt: each training pour is also trained on as if tilted `1 - w` and
    /// `1 + w` times as fast (counts, scale and wrist resampled together; 0: not). A rig's
    /// tilt speed, and how fast a content gives way, differ from the recordings'.
    pub time_warp: f32,
}

impl Augment {
    /// Whether any change is drawn.
    pub fn is_on(&self) -> bool {
        self.gain_std > 0.0
            || self.offset_counts > 0.0
            || self.noise_counts > 0.0
            || self.wrist_jitter_deg > 0.0
    }

    /// Whether windows are drawn and changed per use (the time warp is applied once, to
    /// copies of the pours, not per window).
    pub fn changes_windows(&self) -> bool {
        self.gain_std > 0.0
            || self.offset_counts > 0.0
            || self.noise_counts > 0.0
            || self.wrist_jitter_deg > 0.0
    }
}

/// Everything that shapes a PWP training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PwpTrainConfig {
    /// Passes over all training windows. With 20, the four cross-validation folds on the real
    /// pours kept epochs 17, 18, 18 and 13: the validation loss was still falling, so the default
    /// is 40. The best epoch is kept, so more epochs cost time, never quality.
    pub epochs: usize,
    /// Windows per step (paper: 128).
    pub batch_size: usize,
    /// Peak learning rate of Adam. The authors used 3e-5 on raw counts; inputs here are
    /// standardized per electrode, which tolerates a larger step and converges in fewer epochs.
    pub lr: f32,
    /// Steps of linear warm-up before the linear decay to zero (authors: 100).
    pub warmup_steps: usize,
    /// Adam's L2 weight decay (authors: 1e-3).
    pub weight_decay: f32,
    /// Dropout inside the residual blocks (paper: 0.05).
    pub dropout: f32,
    /// Width of a fresh model's hidden layers (paper: 256).
    pub hidden: usize,
    /// Residual blocks of a fresh model (paper: 7).
    pub blocks: usize,
    /// Random prefixes per step for `L_aux`/`L_p2`. The authors cut one prefix per batch element
    /// (128 per step, about 13,000 extra windows), which is why their epoch takes minutes; two per
    /// step give the same expected gradient direction at 1/64 of the cost.
    pub aux_prefixes: usize,
    /// Shortest and longest prefix end, in seconds from the start of the recording and before its
    /// end (authors: between 5 s from the start and 5 s before the end).
    pub prefix_margin_s: f64,
    /// Fraction of each substance's trials held out for validation (whole trials only).
    pub val_fraction: f64,
    /// Seed of everything random: split, init, shuffling, dropout, prefixes.
    pub seed: u64,
    /// Worker threads for a step (data-parallel halves of the batch, summed in a fixed order so
    /// the result does not depend on scheduling).
    pub threads: usize,
    /// What the counts are taken relative to: `absolute` (the paper) or `rest` (less each
    /// pour's resting level, so that electrode offsets and the day cancel, with the level itself
    /// as ten more inputs, which tell how full the cup is). A fine-tune keeps its model's.
    pub input_reference: ReferenceChoice,
    /// Smallest per-electrode standard deviation of the normalization, counts. An electrode
    /// that barely moves in training (the real pours' e8/e9 vary by about 1 count) would
    /// otherwise be scaled up until one count of drift looks like a pour: the shipped real-data
    /// model moves its total from 152 to 105 g on one count of e8/e9 offset. 1 keeps only a
    /// dead electrode from dividing by zero (the paper's behaviour).
    pub std_floor_counts: f32,
    /// With `input_reference = "rest"`: whether the resting levels themselves are ten more
    /// inputs (they tell the fill; in recordings of one fill they tell only the grasp).
    pub rest_level_inputs: bool,
    /// What a fresh model reads beyond the window.
    pub context: ContextChoice,
    /// Random changes to the training windows.
    pub augment: Augment,
    /// Loss weights and constants.
    pub loss: LossConfig,
}

impl Default for PwpTrainConfig {
    fn default() -> Self {
        PwpTrainConfig {
            epochs: 40,
            batch_size: 128,
            lr: 3e-4,
            warmup_steps: 100,
            weight_decay: 1e-3,
            dropout: 0.05,
            hidden: 256,
            blocks: 7,
            aux_prefixes: 2,
            prefix_margin_s: 5.0,
            val_fraction: 0.25,
            seed: 412,
            threads: 2,
            input_reference: ReferenceChoice::Absolute,
            std_floor_counts: 1.0,
            rest_level_inputs: true,
            context: ContextChoice::default(),
            augment: Augment::default(),
            loss: LossConfig::default(),
        }
    }
}

impl PwpTrainConfig {
    /// Reads a TOML file; unknown keys are an error that names them.
    pub fn from_toml_file(path: &std::path::Path) -> anyhow::Result<Self> {
        crate::train::read_toml_config(path)
    }

    /// Checks every number's range, naming the key (as in the TOML file and the flags):
    /// called before anything is loaded or written, so `--epochs 0` or `--lr NaN` is refused
    /// up front instead of panicking or training on nothing.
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
        limits::count("batch_size", self.batch_size, 1, 1 << 20)?;
        limits::count("hidden", self.hidden, 1, 4096)?;
        limits::count("blocks", self.blocks, 0, 64)?;
        limits::count("warmup_steps", self.warmup_steps, 0, 10_000_000)?;
        limits::count("aux_prefixes", self.aux_prefixes, 0, 1024)?;
        limits::real(
            "prefix_margin_s",
            self.prefix_margin_s,
            (0.0, Closed),
            (3600.0, Closed),
        )?;
        limits::real(
            "std_floor_counts",
            self.std_floor_counts.into(),
            (0.0, Open),
            (65535.0, Closed),
        )?;
        let c = &self.context;
        limits::count(
            "context.history_blocks",
            c.history_blocks,
            0,
            crate::pwp::context::MAX_HISTORY_BLOCKS,
        )?;
        if c.history_blocks > 0 {
            limits::count(
                "context.history_block_samples",
                c.history_block_samples,
                1,
                crate::pwp::context::MAX_BLOCK_SAMPLES,
            )?;
        }
        let a = &self.augment;
        for (key, v, hi) in [
            ("augment.gain_std", a.gain_std, 1.0),
            ("augment.offset_counts", a.offset_counts, 1000.0),
            ("augment.noise_counts", a.noise_counts, 1000.0),
            ("augment.wrist_jitter_deg", a.wrist_jitter_deg, 90.0),
            ("augment.time_warp", a.time_warp, 0.5),
        ] {
            limits::real(key, v.into(), (0.0, Closed), (hi, Closed))?;
        }
        let l = &self.loss;
        for (key, v) in [
            ("loss.aux_weight", l.aux_weight),
            ("loss.p1_weight", l.p1_weight),
            ("loss.p2_weight", l.p2_weight),
            ("loss.o_min_samples", l.o_min_samples),
            ("loss.track_weight", l.track_weight),
            ("loss.target_floor_g", l.target_floor_g),
        ] {
            limits::real(key, v.into(), (0.0, Closed), (1e6, Closed))?;
        }
        Ok(())
    }

    /// Learning rate at optimizer step `step` of `total`: linear warm-up, then linear decay.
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
    fn toml_overrides_and_rejects_unknown_keys() {
        let c: PwpTrainConfig = toml::from_str("epochs = 3\n[loss]\naux_weight = 0.5\n").unwrap();
        assert_eq!(c.epochs, 3);
        assert_eq!(c.loss.aux_weight, 0.5);
        assert_eq!(c.batch_size, 128);
        let e = toml::from_str::<PwpTrainConfig>("epoch = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("epoch"), "{e}");
    }

    #[test]
    fn out_of_range_numbers_are_named() {
        type Change = fn(&mut PwpTrainConfig);
        let cases: [(Change, &str); 6] = [
            (|c| c.epochs = 0, "epochs"),
            (|c| c.lr = f32::NAN, "lr"),
            (|c| c.lr = -1.0, "lr"),
            (|c| c.dropout = 7.5, "dropout"),
            (|c| c.val_fraction = 1.0, "val_fraction"),
            (|c| c.loss.aux_weight = f32::INFINITY, "loss.aux_weight"),
        ];
        crate::train::limits::assert_each_is_named(PwpTrainConfig::validate, &cases);
    }

    #[test]
    fn schedule_warms_up_then_decays() {
        let c = PwpTrainConfig::default();
        assert!(c.lr_at(0, 1000) < c.lr_at(50, 1000));
        assert_eq!(c.lr_at(99, 1000), c.lr);
        assert!(c.lr_at(900, 1000) < c.lr_at(200, 1000));
    }
}
