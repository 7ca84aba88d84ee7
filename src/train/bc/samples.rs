//! The BC trainer's samples: the demonstrations as it sees them and which of their ticks it
//! trains on, with their labels (the module documentation of [`super`] says which and why).

use super::BcTrainConfig;
use crate::bc::demos::label_at;
use crate::dataset::ELECTRODES;
use crate::pwp::WINDOW_SAMPLES;
use crate::train::pwp::series::PourSeries;

/// Inputs per sample: the window plus the target.
pub(super) const INPUTS: usize = WINDOW_SAMPLES * ELECTRODES + 1;

/// One demonstration as the trainer sees it.
#[derive(Debug, Clone)]
pub(super) struct Demo {
    /// The demonstration.
    pub series: PourSeries,
    /// Its late twin, if the dataset has one.
    pub late: Option<PourSeries>,
    /// Its target, g.
    pub target_g: f32,
    /// The oracle's rotate-back tick.
    pub stop_tick: usize,
}

/// One sample: the window of `trial` (its late twin when `late`) ending at sample `end`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    /// Index of its demonstration.
    pub trial: usize,
    /// Last sample of the window.
    pub end: usize,
    /// Whether the window is the late twin's.
    pub late: bool,
    /// 0: keep tilting, 1: rotate back.
    pub label: f32,
}

/// The samples of demonstration `t`, as the module documentation says.
pub(super) fn samples_of(t: usize, d: &Demo, cfg: &BcTrainConfig, out: &mut Vec<Sample>) {
    let k = d.stop_tick;
    let stride = cfg.far_stride.max(1);
    let near_from = k.saturating_sub(cfg.near_ticks);
    for end in WINDOW_SAMPLES - 1..k {
        if end < near_from && (near_from - end) % stride != 0 {
            continue;
        }
        out.push(Sample {
            trial: t,
            end,
            late: false,
            label: label_at(end, k),
        });
    }
    if let Some(late) = &d.late {
        for end in k..(k + cfg.after_ticks).min(late.len()) {
            out.push(Sample {
                trial: t,
                end,
                late: true,
                label: label_at(end, k),
            });
        }
    }
    for end in k..(k + cfg.back_ticks).min(d.series.len()) {
        out.push(Sample {
            trial: t,
            end,
            late: false,
            label: label_at(end, k),
        });
    }
}
