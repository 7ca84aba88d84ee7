//! Pours for an Overpoured Weight Estimation fit on the virtual rig (`robocap collect-owe`).
//!
//! The overpour polynomial belongs to one rig: what still reaches the receiver after
//! rotate-back begins depends on the container, the rotate-back speed, the PWP's lag and the
//! scale. To fit one, the controller pours without any overpour correction, rotating back as
//! soon as its estimate reaches a chosen stop value `x` (the plan of
//! `OweCalibration::new(s, [0, 0, 0])`), at several stop values and with several repeats; the
//! final weight on the scale minus `x` is the overpour to fit (`robocap-train owe`).
//!
//! Every pour runs the real decision code ([`crate::control::lockstep::run`]) in virtual time
//! against the simulator. Each pour gets its own simulator seed (a function of the collection's
//! seed, the substance, the stop value and the repeat, so a pour's numbers do not depend on
//! which other pours were asked for) and its repeat number as the world's `iteration`: the
//! boards' offsets, the content's avalanches and the scale's noise differ from pour to pour.
//!
//! Each pour is written as a trial of a `robocap-dataset/1` pour dataset with id
//! `owe-<substance>-s<stop>-r<repeat>`; its `meta.json` has `final_g` (the scale's settled
//! reading, what a lab has), `extra.estimate_at_stop_g` (the `x` of the fit),
//! `extra.true_g` (the simulator's truth) and `extra.owe_collect` (stop, repeat, seed).

use crate::control::lockstep::{self, LockstepConfig, LockstepPour};
use crate::control::record::PourFacts;
use crate::control::{ControlConfig, Controller, OweCalibration, Phase};
use crate::dataset::{DatasetInfo, DatasetWriter, Trial, TrialKind};
use crate::pwp::{PwpModel, PwpPredictor};
use crate::sim::{Substance, World, WorldConfig};
use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// What to pour.
#[derive(Debug, Clone)]
pub struct OweCollectConfig {
    /// Substances, each poured at every stop value `repeats` times.
    pub substances: Vec<Substance>,
    /// Stop values, g: rotate back once the estimate reaches each.
    pub stops_g: Vec<f64>,
    /// Pours per substance and stop value.
    pub repeats: u32,
    /// Seed of the collection; each pour's simulator seed is derived from it.
    pub seed: u64,
    /// The world every pour starts from (container, fill, day, scale); its substance, seed and
    /// iteration are set per pour.
    pub world: WorldConfig,
    /// When set, each pour's fill is drawn uniformly from this range, g (from the pour's own
    /// seed), instead of `world.fill_g`: a lab's cups are never filled exactly alike, and a
    /// fit on one fill level misjudges the others.
    pub fill_range_g: Option<(f64, f64)>,
    /// The controller's settings (the fit holds for their `back_deg_s` only).
    pub control: ControlConfig,
    /// The lockstep runner's settings.
    pub lockstep: LockstepConfig,
}

impl OweCollectConfig {
    /// Defaults for everything but what to pour: the PP cup with 150 g, day 0, the default
    /// controller and lockstep settings.
    pub fn new(substances: Vec<Substance>, stops_g: Vec<f64>, repeats: u32, seed: u64) -> Self {
        OweCollectConfig {
            substances,
            stops_g,
            repeats,
            seed,
            world: WorldConfig::default(),
            fill_range_g: None,
            control: ControlConfig::default(),
            lockstep: LockstepConfig::default(),
        }
    }

    /// Number of pours asked for.
    pub fn pours(&self) -> usize {
        self.substances.len() * self.stops_g.len() * self.repeats as usize
    }

    fn validate(&self) -> Result<()> {
        if self.substances.is_empty() {
            bail!("no substance to pour");
        }
        if self.stops_g.is_empty() {
            bail!("no stop value");
        }
        if let Some(s) = self.stops_g.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            bail!("stop value {s} g is not a positive number of grams");
        }
        if self.repeats == 0 {
            bail!("repeats must be at least 1");
        }
        self.control
            .validate()
            .map_err(|e| anyhow::anyhow!("control settings: {e}"))?;
        Ok(())
    }
}

/// One finished pour.
#[derive(Debug, Clone)]
pub struct OwePour {
    /// Trial id, `owe-<substance>-s<stop>-r<repeat>`.
    pub id: String,
    pub substance: Substance,
    /// The stop value the controller rotated back at, g.
    pub stop_g: f64,
    /// Repeat number, from 1.
    pub repeat: u32,
    /// The simulator's seed for this pour.
    pub world_seed: u64,
    /// The runner's result (outcome, log, truth).
    pub run: LockstepPour,
    /// The scale's settled final reading, g.
    pub final_g: Option<f64>,
    /// The pour as written to the dataset.
    pub trial: Trial,
}

impl OwePour {
    /// The estimate when rotate-back began, g (the `x` of the fit).
    pub fn estimate_at_stop_g(&self) -> Option<f64> {
        self.run.outcome.estimate_at_stop_g
    }

    /// Whether the pour ended normally (rotate-back on the estimate, settled).
    pub fn is_done(&self) -> bool {
        self.run.outcome.phase == Phase::Done
    }

    /// One line for a log: id, outcome, x, final, overpour, truth.
    pub fn summary(&self) -> String {
        let g = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        let over = match (self.final_g, self.estimate_at_stop_g()) {
            (Some(f), Some(x)) => format!("{:+.1}", f - x),
            _ => "-".into(),
        };
        let fault = self
            .run
            .outcome
            .fault
            .map_or(String::new(), |f| format!(" ({f})"));
        format!(
            "{:<22} {:<8} x {:>6} g  final {:>6} g  overpour {:>6} g  true {:>6.1} g  {:>5.1} s{fault}",
            self.id,
            self.run.outcome.phase.name(),
            g(self.estimate_at_stop_g()),
            g(self.final_g),
            over,
            self.run.true_g,
            self.run.seconds,
        )
    }
}

/// `owe-<substance>-s<stop>-r<repeat>`: the stop in whole grams as three digits (`s070`), or
/// with a `p` for a fraction (`s072p5`).
pub fn trial_id(substance: Substance, stop_g: f64, repeat: u32) -> String {
    let stop = if stop_g.fract() == 0.0 {
        format!("{:03}", stop_g as u64)
    } else {
        let mut s = format!("{stop_g:05.1}");
        while s.ends_with('0') {
            s.pop();
        }
        s.replace('.', "p")
    };
    format!("owe-{}-s{stop}-r{repeat}", substance.name())
}

/// The simulator seed of one pour: a mix of the collection's seed, the substance, the stop
/// value and the repeat.
pub fn world_seed(seed: u64, substance: Substance, stop_g: f64, repeat: u32) -> u64 {
    let mut h = splitmix(seed ^ 0x0E0E_C011_EC70_0000);
    for v in [
        substance.index() as u64,
        (stop_g * 1000.0).round() as u64,
        u64::from(repeat),
    ] {
        h = splitmix(h ^ v);
    }
    h
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Runs one uncorrected pour of `substance` that rotates back at `stop_g`.
pub fn pour_once(
    model: &PwpModel,
    cfg: &OweCollectConfig,
    substance: Substance,
    stop_g: f64,
    repeat: u32,
) -> Result<OwePour> {
    let name = substance.name();
    let row = model.card.substance_row(name).with_context(|| {
        format!(
            "the model does not know `{name}` (it knows {})",
            model.card.substances.join(", ")
        )
    })?;
    let plan = OweCalibration::new(name, [0.0; 3])
        .plan(stop_g)
        .with_context(|| format!("planning a stop at {stop_g} g"))?;
    let controller = Controller::new(
        cfg.control.clone(),
        plan,
        PwpPredictor::new(model.clone(), 1),
        row,
    )
    .map_err(|e| anyhow::anyhow!("controller: {e}"))?;
    let seed = world_seed(cfg.seed, substance, stop_g, repeat);
    let fill_g = match cfg.fill_range_g {
        // A draw of its own from the pour's seed, so the fill does not shift the world's.
        Some((lo, hi)) => {
            lo + (hi - lo) * crate::rng::Rng::seed_from_u64(seed ^ 0xF111).uniform_f64()
        }
        None => cfg.world.fill_g,
    };
    let world_cfg = WorldConfig {
        substance,
        seed,
        iteration: repeat,
        fill_g,
        ..cfg.world.clone()
    };
    let world =
        World::try_new(world_cfg.clone()).map_err(|e| anyhow::anyhow!("world of {name}: {e}"))?;
    let run = lockstep::run(controller, world, &cfg.lockstep);
    let final_g = run.log.settled_scale_g();
    let id = trial_id(substance, stop_g, repeat);
    let mut extra = serde_json::Map::new();
    extra.insert("runner".into(), json!("lockstep (virtual rig)"));
    extra.insert("landed_g".into(), json!(run.landed_g));
    extra.insert(
        "owe_collect".into(),
        json!({"stop_g": stop_g, "repeat": repeat, "world_seed": seed, "seed": cfg.seed}),
    );
    extra.insert(
        "model_trained_on".into(),
        json!(model.card.training.dataset),
    );
    let facts = PourFacts {
        substance: name.into(),
        container: world_cfg.container.name().into(),
        fill_g: Some(world_cfg.fill_g),
        outcome: run.outcome,
        measured_g: final_g,
        true_g: Some(run.true_g),
        extra,
    };
    let mut trial = run.log.to_trial(&id, &facts);
    trial.meta.day = Some(world_cfg.day);
    trial.meta.iteration = Some(repeat);
    Ok(OwePour {
        id,
        substance,
        stop_g,
        repeat,
        world_seed: seed,
        run,
        final_g,
        trial,
    })
}

/// Repeat numbers already present per (substance, stop id part) among `ids`.
fn highest_repeats<'a>(ids: impl Iterator<Item = &'a str>) -> BTreeMap<String, u32> {
    let mut out = BTreeMap::new();
    for id in ids {
        if let Some((stem, r)) = id.rsplit_once("-r") {
            if let Ok(r) = r.parse::<u32>() {
                let e = out.entry(stem.to_owned()).or_insert(0);
                *e = (*e).max(r);
            }
        }
    }
    out
}

/// Pours every substance at every stop value `repeats` times into the dataset at `out`,
/// calling `on_pour` after each pour is written (with its index from 0 and the pour).
///
/// Without `append`, `out` must not hold a dataset yet. With `append`, the pours are added to
/// the pour dataset there, their repeat numbers continuing after the highest already present
/// for the same substance and stop value (so that they get new ids and new simulator seeds).
/// Returns the number of pours written.
pub fn collect_owe(
    model: &PwpModel,
    cfg: &OweCollectConfig,
    out: &Path,
    append: bool,
    mut on_pour: impl FnMut(usize, &OwePour),
) -> Result<usize> {
    cfg.validate()?;
    for s in &cfg.substances {
        if model.card.substance_row(s.name()).is_none() {
            bail!(
                "the model does not know `{}` (it knows {})",
                s.name(),
                model.card.substances.join(", ")
            );
        }
    }
    let mut writer = if append && out.join("dataset.json").exists() {
        let w = DatasetWriter::open_existing(out)
            .with_context(|| format!("opening {} to append", out.display()))?;
        if w.info().kind != TrialKind::Pour {
            bail!(
                "{}: a {} dataset; collect-owe appends pours only",
                out.display(),
                w.info().kind
            );
        }
        w
    } else {
        let mut info = DatasetInfo::new(TrialKind::Pour);
        info.extra.insert("description".into(), json!(
            "Uncorrected pours on the virtual rig for an overpour (OWE) fit: each rotates back once \
             the PWP estimate reaches the stop value; fit final_g - estimate_at_stop_g \
             with `robocap-train owe`."
        ));
        info.extra.insert("generator".into(), collection_json(cfg));
        DatasetWriter::create(out, &info).with_context(|| format!("creating {}", out.display()))?
    };
    let first = highest_repeats(writer.trial_ids());
    let mut written = 0;
    for &substance in &cfg.substances {
        for &stop in &cfg.stops_g {
            let stem = trial_id(substance, stop, 0)
                .trim_end_matches("-r0")
                .to_owned();
            let start = first.get(&stem).copied().unwrap_or(0);
            for k in 1..=cfg.repeats {
                let pour = pour_once(model, cfg, substance, stop, start + k)?;
                writer
                    .write_trial(&pour.trial)
                    .with_context(|| format!("writing trial {}", pour.id))?;
                on_pour(written, &pour);
                written += 1;
            }
        }
    }
    Ok(written)
}

/// The collection's settings as kept in `dataset.json`.
fn collection_json(cfg: &OweCollectConfig) -> Value {
    json!({
        "command": "robocap collect-owe",
        "substances": cfg.substances.iter().map(|s| s.name()).collect::<Vec<_>>(),
        "stops_g": cfg.stops_g,
        "repeats": cfg.repeats,
        "seed": cfg.seed,
        "container": cfg.world.container.name(),
        "fill_g": cfg.world.fill_g,
        "day": cfg.world.day,
        "control": serde_json::to_value(&cfg.control).unwrap_or(Value::Null),
        "command_latency_ticks": cfg.lockstep.command_latency_ticks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_seeds() {
        assert_eq!(trial_id(Substance::Water, 70.0, 1), "owe-water-s070-r1");
        assert_eq!(trial_id(Substance::Rice, 110.0, 3), "owe-rice-s110-r3");
        assert_eq!(trial_id(Substance::Oil, 72.5, 2), "owe-oil-s072p5-r2");
        let a = world_seed(0, Substance::Water, 70.0, 1);
        assert_eq!(a, world_seed(0, Substance::Water, 70.0, 1));
        assert_ne!(a, world_seed(0, Substance::Water, 70.0, 2));
        assert_ne!(a, world_seed(0, Substance::Water, 80.0, 1));
        assert_ne!(a, world_seed(0, Substance::Rice, 70.0, 1));
        assert_ne!(a, world_seed(1, Substance::Water, 70.0, 1));
    }

    #[test]
    fn repeats_continue_after_the_highest() {
        let ids = [
            "owe-water-s070-r1",
            "owe-water-s070-r3",
            "owe-rice-s070-r2",
            "other",
        ];
        let m = highest_repeats(ids.into_iter());
        assert_eq!(m["owe-water-s070"], 3);
        assert_eq!(m["owe-rice-s070"], 2);
        assert_eq!(m.len(), 2);
    }
}
