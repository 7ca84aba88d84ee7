//! Whole simulated datasets in the `robocap-dataset/1` layout: the grasp set for
//! classification (every container x substance, days x iterations) and pour sets like the
//! authors' real recordings.
//!
//! Each trial's configuration — seed included — is a pure function of the generator's seed
//! and the trial's place in the set, so any one trial can be regenerated alone, and the set
//! does not change when it is generated on more threads or restricted to fewer classes.

use super::grasp::{simulate_grasp, GraspSimConfig};
use super::materials::{Container, Substance};
use super::pour::{simulate_pour, PourSimConfig, WeightOutput};
use super::world::WorldConfig;
use crate::dataset::{DatasetError, DatasetInfo, DatasetWriter, TrialKind};
use crate::rng::{splitmix64, Rng, GOLDEN_GAMMA};
use serde_json::json;
use std::path::Path;

/// A seed for one trial from the set's seed and the trial's coordinates (SplitMix64 mixing).
///
/// Not [`crate::rng::mix_seed`]: a coordinate is added as `h + p * gamma` (then one
/// [`splitmix64`] step), not xored in, and the base is not mixed first; the generated
/// datasets' trials are this function's outputs, so it keeps its own fold.
pub fn trial_seed(base: u64, parts: &[u64]) -> u64 {
    parts.iter().fold(base ^ 0x243F_6A88_85A3_08D3, |h, &p| {
        splitmix64(h.wrapping_add(p.wrapping_mul(GOLDEN_GAMMA)))
    })
}

/// How often a container is filled afresh in the grasp set.
///
/// What a closing has in common with the others of its combination decides what the two
/// splits measure. Filled once a day, the ten closings of a day share their fill level and
/// (granular media) their packing, and differ only in where the container stands and how high
/// the jaws meet it: a random split then tests closings whose filling the model has seen, the
/// day split fillings it has not. Refilled for every closing, both splits see new fillings
/// and differ only by the boards' day offsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refill {
    /// Every closing gets its own fill and packing.
    PerClosing,
    /// One fill and packing per container, substance and day; each closing re-places the
    /// container (height and offset) and the grains settle a little more (`settle_spread`).
    PerDay,
}

/// What varies from one grasp to the next, and by how much.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspVariation {
    /// Fill as a share of the container's volume: mean and spread (uniform ±).
    pub fill_share: f64,
    /// Spread of the fill share around `fill_share` (uniform ±, of the volume).
    pub fill_share_spread: f64,
    /// Grasp height spread around the container's nominal height, mm (uniform ±).
    pub height_spread_mm: f64,
    /// Off-centre placement spread, mm (uniform ±).
    pub offset_spread_mm: f64,
    /// Packing spread of granular fills (uniform ±, relative).
    pub packing_spread: f64,
    /// When fill and packing are drawn.
    pub refill: Refill,
    /// With [`Refill::PerDay`]: a granular filling's packing changes by up to this (uniform ±,
    /// relative) each time the container is picked up and set down again.
    pub settle_spread: f64,
}

impl GraspVariation {
    /// A lab's protocol, at the repeatability the real recordings show of this rig: the
    /// authors' 40 pours were filled to 150 g within about 1 g and grasped at the same height
    /// within about 1 mm (their partly covered electrodes repeat to 2-4 counts of a 150-count
    /// swing; the pour set's [`PourVariation`] was set to match them). So here: the fill within
    /// ±1 % (±1.6 g in the PP cup), the grasp height within ±1 mm, the packing of grains
    /// within ±2 %, as the pour set; the container set down by hand within ±4 mm of the
    /// gripper's centre (the jaws push it to the centre as they close).
    pub fn lab() -> Self {
        GraspVariation {
            fill_share: 0.5,
            fill_share_spread: 0.005,
            height_spread_mm: 1.0,
            offset_spread_mm: 4.0,
            packing_spread: 0.02,
            refill: Refill::PerClosing,
            settle_spread: 0.01,
        }
    }

    /// A deliberately loose protocol, set without data before any real recording was compared
    /// (and the set's only protocol until 2026-12-15): fills eyeballed to half within ±16 %,
    /// the grasp height within ±6 mm, grains packed within ±5 %. Harder than a lab's protocol;
    /// what a classifier must survive when fills are not measured.
    pub fn wide() -> Self {
        GraspVariation {
            fill_share_spread: 0.08,
            height_spread_mm: 6.0,
            packing_spread: 0.05,
            ..GraspVariation::lab()
        }
    }
}

impl Default for GraspVariation {
    /// [`GraspVariation::lab`].
    fn default() -> Self {
        GraspVariation::lab()
    }
}

/// Marks the seed of a day's filling apart from the closings' seeds.
const FILLING_SEED_TAG: u64 = 0xF111;

/// The grasp set: for each day, iteration, container and substance one trial, id
/// `<container>-<substance>-d<day>-i<iteration>`.
pub fn grasp_configs(
    containers: &[Container],
    substances: &[Substance],
    days: u32,
    iterations: u32,
    seed: u64,
    var: &GraspVariation,
) -> Vec<GraspSimConfig> {
    let mut out = Vec::new();
    for day in 0..days {
        for iteration in 0..iterations {
            for &c in containers {
                for &s in substances {
                    let ts = trial_seed(
                        seed,
                        &[
                            c.index() as u64,
                            s.index() as u64,
                            day.into(),
                            iteration.into(),
                        ],
                    );
                    let mut r = Rng::seed_from_u64(ts);
                    let mut sym = |spread: f64| spread * (2.0 * r.uniform_f64() - 1.0);
                    let (share, height, offset, packing, settle) = match var.refill {
                        // The draws in their original order: sets made before `Refill`
                        // existed come out the same.
                        Refill::PerClosing => {
                            let share = var.fill_share + sym(var.fill_share_spread);
                            let height = c.spec().grasp_height_mm + sym(var.height_spread_mm);
                            let offset = sym(var.offset_spread_mm);
                            let packing = 1.0 + sym(var.packing_spread);
                            (share, height, offset, packing, 1.0)
                        }
                        Refill::PerDay => {
                            let height = c.spec().grasp_height_mm + sym(var.height_spread_mm);
                            let offset = sym(var.offset_spread_mm);
                            let settle = 1.0 + sym(var.settle_spread);
                            let mut f = Rng::seed_from_u64(trial_seed(
                                seed,
                                &[
                                    FILLING_SEED_TAG,
                                    c.index() as u64,
                                    s.index() as u64,
                                    day.into(),
                                ],
                            ));
                            let mut fsym = |spread: f64| spread * (2.0 * f.uniform_f64() - 1.0);
                            let share = var.fill_share + fsym(var.fill_share_spread);
                            let packing = 1.0 + fsym(var.packing_spread);
                            (share, height, offset, packing, settle)
                        }
                    };
                    let (packing, settle) = if s.is_granular() {
                        (packing, settle)
                    } else {
                        (1.0, 1.0)
                    };
                    let mut world = WorldConfig {
                        container: c,
                        substance: s,
                        day,
                        iteration,
                        seed: ts,
                        grasp_height_mm: Some(height),
                        grasp_offset_mm: offset,
                        initial_opening_mm: Some(super::gripper::MAX_OPENING_MM),
                        packing,
                        ..WorldConfig::default()
                    };
                    // The grams poured in that day; handling then packs the same grams a
                    // little tighter or looser, which moves the level, not the weight.
                    world.fill_g = share * world.capacity_g();
                    world.packing *= settle;
                    out.push(GraspSimConfig {
                        world,
                        id: format!("{}-{}-d{day}-i{iteration:02}", c.name(), s.name()),
                        samples: 200,
                    });
                }
            }
        }
    }
    out
}

/// What varies from one pour to the next (the real 40 are remarkably repeatable).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PourVariation {
    /// Fill spread, g (uniform ±).
    pub fill_spread_g: f64,
    /// Grasp height spread, mm (uniform ±).
    pub height_spread_mm: f64,
    /// Packing spread of granular fills (uniform ±, relative).
    pub packing_spread: f64,
    /// Spread of the arm's start-up latency, s (uniform ±).
    pub latency_spread_s: f64,
}

impl Default for PourVariation {
    fn default() -> Self {
        PourVariation {
            fill_spread_g: 1.0,
            height_spread_mm: 1.0,
            packing_spread: 0.02,
            latency_spread_s: 0.05,
        }
    }
}

/// `trials` pours of `substance` from `base` (its container, fill, day, speeds, ...), ids
/// `<substance>-<k>`, iterations `0..trials`.
pub fn pour_configs(
    base: &PourSimConfig,
    substance: Substance,
    trials: u32,
    seed: u64,
    var: &PourVariation,
) -> Vec<PourSimConfig> {
    (0..trials)
        .map(|k| {
            let ts = trial_seed(seed, &[substance.index() as u64, k.into()]);
            let mut r = Rng::seed_from_u64(ts);
            let mut sym = |spread: f64| spread * (2.0 * r.uniform_f64() - 1.0);
            let mut cfg = base.clone();
            cfg.id = format!("{}-{k:02}", substance.name());
            cfg.world.substance = substance;
            cfg.world.seed = ts;
            cfg.world.iteration = k;
            cfg.world.fill_g = base.world.fill_g + sym(var.fill_spread_g);
            cfg.world.grasp_height_mm = Some(base.world.grasp_height() + sym(var.height_spread_mm));
            cfg.world.packing = if substance.is_granular() {
                base.world.packing * (1.0 + sym(var.packing_spread))
            } else {
                1.0
            };
            cfg.start_latency_s = base.start_latency_s + sym(var.latency_spread_s);
            cfg
        })
        .collect()
}

/// `dataset.json` of a simulated dataset.
pub fn dataset_info(kind: TrialKind, what: serde_json::Value) -> DatasetInfo {
    let mut info = DatasetInfo::new(kind);
    if let serde_json::Value::Object(extra) = json!({
        "electrodes": 10,
        "electrode_order": "e0-e4: jaw 1 (the side the container tips to; bottom to top e4, e1, e2, e3, e0), e5-e9: jaw 2 (bottom to top)",
        "capacitance_units": "simulated Teensy LC touchRead counts",
        "capacitance_rate_hz": 100.0,
        "source": format!("robocap {} simulator (src/sim)", env!("CARGO_PKG_VERSION")),
        "generator": what,
    }) {
        info.extra = extra;
    }
    info
}

/// Writes the grasp set; `progress` is called after every trial.
pub fn write_grasps(
    root: &Path,
    configs: &[GraspSimConfig],
    what: serde_json::Value,
    mut progress: impl FnMut(usize),
) -> Result<(), DatasetError> {
    let mut writer = DatasetWriter::create(root, &dataset_info(TrialKind::Grasp, what))?;
    for (i, cfg) in configs.iter().enumerate() {
        writer.write_trial(&simulate_grasp(cfg))?;
        progress(i + 1);
    }
    Ok(())
}

/// Writes a pour set; `progress` is called after every trial.
pub fn write_pours(
    root: &Path,
    configs: &[PourSimConfig],
    what: serde_json::Value,
    mut progress: impl FnMut(usize),
) -> Result<(), DatasetError> {
    let mut info = dataset_info(TrialKind::Pour, what);
    if let Some(first) = configs.first() {
        info.extra.insert(
            "weight_notes".into(),
            json!(match first.weight {
                WeightOutput::Authors => "simulated scale at 10 Hz, interpolated to the capacitance timestamps and preprocessed like the real recordings (order-1 Butterworth filtfilt Wn=0.02, dips removed)",
                WeightOutput::Held => "simulated scale at 10 Hz held onto the capacitance timestamps",
                WeightOutput::Raw => "simulated scale readings at their own 10 Hz timestamps",
            }),
        );
    }
    let mut writer = DatasetWriter::create(root, &info)?;
    for (i, cfg) in configs.iter().enumerate() {
        writer.write_trial(&simulate_pour(cfg))?;
        progress(i + 1);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grasp_set_is_complete_and_stable_under_restriction() {
        let all = grasp_configs(
            &Container::ALL,
            &Substance::ALL,
            2,
            3,
            9,
            &GraspVariation::default(),
        );
        assert_eq!(all.len(), 2 * 3 * 81);
        let mut ids: Vec<&str> = all.iter().map(|c| c.id.as_str()).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), all.len());
        let some = grasp_configs(
            &[Container::Glass],
            &[Substance::Rice],
            2,
            3,
            9,
            &GraspVariation::default(),
        );
        for c in &some {
            let same = all.iter().find(|a| a.id == c.id).unwrap();
            assert_eq!(same, c);
            assert!(c.world.validate().is_ok(), "{}", c.id);
        }
        for c in &all {
            assert!(
                c.world.validate().is_ok(),
                "{}: {:?}",
                c.id,
                c.world.validate()
            );
        }
    }

    #[test]
    fn pour_configs_vary_a_little() {
        let v = pour_configs(
            &PourSimConfig::default(),
            Substance::Rice,
            4,
            1,
            &PourVariation::default(),
        );
        assert_eq!(v.len(), 4);
        assert_eq!(v[3].id, "rice-03");
        assert!(v.iter().all(|c| (c.world.fill_g - 150.0).abs() <= 1.0));
        assert_ne!(v[0].world.seed, v[1].world.seed);
    }
}
