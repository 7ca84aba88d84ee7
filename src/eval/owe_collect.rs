//! Pours for an Overpoured Weight Estimation fit on the virtual rig (`robocap collect-owe`).
//!
//! The overpour polynomial belongs to one rig: what still reaches the receiver after
//! rotate-back begins depends on the container, the rotate-back speed, the PWP's lag and the
//! scale. To fit one, the controller pours without any overpour correction, rotating back as
//! soon as its estimate reaches a chosen stop value `x` (the plan of
//! `OweCalibration::new(s, [0, 0, 0])`), at several stop values and with several repeats; the
//! final weight on the scale minus `x` is the overpour to fit (`robocap-train owe`).
//!
//! Every pour runs the real decision code ([`crate::feed::lockstep::run`]) in virtual time
//! against the simulator. Each pour gets its own simulator seed (a function of the collection's
//! seed, the substance, the stop value and the repeat, so a pour's numbers do not depend on
//! which other pours were asked for) and its repeat number as the world's `iteration`: the
//! boards' offsets, the content's avalanches and the scale's noise differ from pour to pour.
//!
//! Each pour is written as a trial of a `robocap-dataset/1` pour dataset with id
//! `owe-<substance>-s<stop>-r<repeat>`; its `meta.json` has `final_g` (the scale's settled
//! reading, what a lab has), `extra.estimate_at_stop_g` (the `x` of the fit),
//! `extra.flow_at_stop_g_s` (the controller's flow then, the `r` of a flow-aware fit),
//! `extra.true_g` (the simulator's truth) and `extra.owe_collect` (stop, repeat, seed).
//!
//! A collection never stops at one pour: a pour that aborts is kept like any other (its
//! `meta.json` outcome says `aborted`, with the fault, and `robocap-train owe` skips it), and a
//! pour that cannot run or be written is counted as failed, said, and left out; the next pour
//! goes on. [`CollectMode::Resume`] finishes a collection that stopped part-way: every pour
//! whose id is in the dataset already is skipped, the others are poured with the very seeds
//! they would have had. What happened is returned ([`OweCollectSummary`]) and kept in
//! `<out>/reports/collect-owe.json`.

use crate::dataset::{DatasetInfo, DatasetWriter, Trial, TrialKind};
use crate::feed::lockstep::{self, LockstepConfig, LockstepPour};
use crate::live::record::{write_keeping_what_it_can, PourFacts};
use crate::pwp::{PwpModel, PwpPredictor};
use crate::sim::{Substance, World, WorldConfig};
use crate::stop::provenance::{PourConditions, SETUP_KEY, VIRTUAL_RIG_NAME};
use crate::stop::OweCalibration;
use anyhow::{bail, Context, Result};
use robocap_controller::{ControlConfig, Phase};
use serde::Serialize;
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
    /// sha256 of the PWP's weight file, when known: every pour then records its setup
    /// ([`PourConditions`], `meta.json`'s `setup`), which `robocap-train owe` writes into the
    /// calibration's provenance.
    pub pwp_sha256: Option<String>,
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
            pwp_sha256: None,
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
    /// What was poured.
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

    /// The flow the controller saw when rotate-back began, g/s (the `r` of a flow-aware fit).
    pub fn flow_at_stop_g_s(&self) -> Option<f64> {
        self.run.outcome.flow_at_stop_g_s
    }

    /// Whether the pour ended normally (rotate-back on the estimate, settled).
    pub fn is_done(&self) -> bool {
        self.run.outcome.phase == Phase::Done
    }

    /// One line for a log: id, outcome, x, the flow at the stop, final, overpour, truth.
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
            "{:<22} {:<8} x {:>6} g  flow {:>6} g/s  final {:>6} g  overpour {:>6} g  true {:>6.1} g  {:>5.1} s{fault}",
            self.id,
            self.run.outcome.phase.name(),
            g(self.estimate_at_stop_g()),
            g(self.flow_at_stop_g_s()),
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
    trial_id_of(substance.name(), stop_g, repeat)
}

/// [`trial_id`] for a substance by name (a lab's live pours may name any substance).
pub fn trial_id_of(substance: &str, stop_g: f64, repeat: u32) -> String {
    let stop = if stop_g.fract() == 0.0 {
        format!("{:03}", stop_g as u64)
    } else {
        let mut s = format!("{stop_g:05.1}");
        while s.ends_with('0') {
            s.pop();
        }
        s.replace('.', "p")
    };
    format!("owe-{substance}-s{stop}-r{repeat}")
}

/// The simulator seed of one pour: a mix of the collection's seed, the substance, the stop
/// value and the repeat.
pub fn world_seed(seed: u64, substance: Substance, stop_g: f64, repeat: u32) -> u64 {
    let stop_mg = (stop_g * 1000.0).round() as u64;
    let parts = [substance.index() as u64, stop_mg, u64::from(repeat)];
    crate::rng::mix_seed(seed, 0x0E0E_C011_EC70_0000, &parts)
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
    let controller = crate::stop::owe_controller(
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
    if let Some(sha) = &cfg.pwp_sha256 {
        // The lockstep runner is the virtual rig in virtual time: its rig, its physics.
        let conditions =
            PourConditions::new(sha.clone(), &cfg.control, Some(VIRTUAL_RIG_NAME.into()));
        extra.insert(SETUP_KEY.into(), conditions.to_json());
    }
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
pub fn highest_repeats<'a>(ids: impl Iterator<Item = &'a str>) -> BTreeMap<String, u32> {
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

/// What to do with a dataset already at the output folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CollectMode {
    /// The folder must not hold a dataset yet.
    #[default]
    New,
    /// Add `repeats` new pours per substance and stop value, their repeat numbers continuing
    /// after the highest already there (new ids, new simulator seeds). Creates the dataset if
    /// missing.
    Append,
    /// Finish the collection: pour repeats `1..=repeats` of every substance and stop value
    /// whose id is not in the dataset yet, with the seeds they would have had (the
    /// collection's seed, container, fill and day must be those the dataset was made with).
    /// Creates the dataset if missing.
    Resume,
}

/// One pour of the plan, as it came out.
#[derive(Debug)]
pub enum Collected<'a> {
    /// Poured and written (done or aborted: [`OwePour::is_done`]). `problems`: what of its
    /// record the writer would not keep (the rest was kept).
    Poured {
        /// The pour and its trial.
        pour: &'a OwePour,
        /// One message per part of the record that was not kept; empty when all was.
        problems: &'a [String],
    },
    /// It could not be poured or not be written at all; nothing of it was kept.
    Failed {
        /// The trial id it would have had.
        id: &'a str,
        /// What was to be poured.
        substance: Substance,
        /// Why it failed, with its context.
        error: &'a str,
    },
}

/// One pour that failed, for the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailedPour {
    /// The trial id it would have had.
    pub id: String,
    /// Why it failed, with its context.
    pub error: String,
}

/// What a collection did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct OweCollectSummary {
    /// Pours the plan asked for.
    pub asked: usize,
    /// Of those, already in the dataset and not poured again ([`CollectMode::Resume`]).
    pub already_there: usize,
    /// Pours written (done and aborted).
    pub written: usize,
    /// Of those, done (what the fit uses).
    pub done: usize,
    /// Of those, not done, per fault kind (`interrupted`, `jaw_silent`, ...; the phase's name
    /// when it carries no fault).
    pub aborted: BTreeMap<String, usize>,
    /// Pours that could not be poured or written.
    pub failed: Vec<FailedPour>,
    /// Trials written without a series the writer refused (id: what).
    pub incomplete: BTreeMap<String, Vec<String>>,
}

impl OweCollectSummary {
    /// Pours written that did not end done.
    pub fn aborted_total(&self) -> usize {
        self.aborted.values().sum()
    }

    /// Whether every pour asked for is in the dataset, done.
    pub fn all_done(&self) -> bool {
        self.aborted.is_empty() && self.failed.is_empty()
    }

    /// One line: the counts.
    pub fn line(&self) -> String {
        let aborted = if self.aborted.is_empty() {
            "0 aborted".to_owned()
        } else {
            let kinds: Vec<String> = self
                .aborted
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            format!("{} aborted ({})", self.aborted_total(), kinds.join(", "))
        };
        format!(
            "{} pours asked: {} already in the dataset, {} poured: {} done, {aborted}; {} failed{}",
            self.asked,
            self.already_there,
            self.written,
            self.done,
            self.failed.len(),
            if self.incomplete.is_empty() {
                String::new()
            } else {
                format!("; {} kept incompletely", self.incomplete.len())
            }
        )
    }

    fn count(&mut self, pour: &OwePour) {
        self.written += 1;
        if pour.is_done() {
            self.done += 1;
        } else {
            let o = &pour.run.outcome;
            let kind = o.fault.map_or(o.phase.name(), |f| f.kind());
            *self.aborted.entry(kind.to_owned()).or_insert(0) += 1;
        }
    }
}

/// One pour of a plan: which, and whether it is in the dataset already.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPour {
    /// The substance's name.
    pub substance: String,
    /// The estimate to rotate back at, g.
    pub stop_g: f64,
    /// Repeat number of this substance and stop value, from 1.
    pub repeat: u32,
    /// [`trial_id_of`] of the above.
    pub id: String,
    /// In the dataset already (skipped by [`CollectMode::Resume`]).
    pub already_there: bool,
}

/// The pours of a collection, in order (substance, stop value, repeat), given the ids already
/// in the output dataset: with [`CollectMode::Append`] numbered after the highest repeat there,
/// otherwise `1..=repeats`, marked when already there. Shared by the virtual and the live
/// collection.
pub fn plan_pours(
    substances: &[&str],
    stops_g: &[f64],
    repeats: u32,
    existing: &[impl AsRef<str>],
    mode: CollectMode,
) -> Vec<PlannedPour> {
    let first = highest_repeats(existing.iter().map(AsRef::as_ref));
    let have: std::collections::BTreeSet<&str> = existing.iter().map(AsRef::as_ref).collect();
    let mut out = Vec::new();
    for &substance in substances {
        for &stop_g in stops_g {
            let stem = trial_id_of(substance, stop_g, 0)
                .trim_end_matches("-r0")
                .to_owned();
            let start = match mode {
                CollectMode::Append => first.get(&stem).copied().unwrap_or(0),
                CollectMode::New | CollectMode::Resume => 0,
            };
            for k in 1..=repeats {
                let id = trial_id_of(substance, stop_g, start + k);
                out.push(PlannedPour {
                    substance: substance.to_owned(),
                    stop_g,
                    repeat: start + k,
                    already_there: have.contains(id.as_str()),
                    id,
                });
            }
        }
    }
    out
}

/// Pours every substance at every stop value `repeats` times into the dataset at `out` (see
/// [`CollectMode`] for a dataset already there), calling `on` after each pour of the plan
/// that was not already there (with its index among those, from 0). A pour that aborts is
/// kept, one that fails is counted and left out; either way the collection goes on. Fails
/// only before the first pour (bad settings, a model that does not know a substance, a
/// dataset that cannot be created or resumed). The summary is also written to
/// `<out>/reports/collect-owe.json`.
pub fn collect_owe(
    model: &PwpModel,
    cfg: &OweCollectConfig,
    out: &Path,
    mode: CollectMode,
    mut on: impl FnMut(usize, Collected<'_>),
) -> Result<OweCollectSummary> {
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
    let exists = out.join("dataset.json").exists();
    let mut writer = if exists && mode != CollectMode::New {
        let w = DatasetWriter::open_existing(out)
            .with_context(|| format!("opening {} to {}", out.display(), mode_verb(mode)))?;
        if w.info().kind != TrialKind::Pour {
            bail!(
                "{}: a {} dataset; collect-owe adds pours only",
                out.display(),
                w.info().kind
            );
        }
        if mode == CollectMode::Resume {
            same_collection(w.info().extra.get("generator"), &collection_json(cfg))
                .with_context(|| format!("resuming {}", out.display()))?;
        }
        w
    } else {
        if exists {
            bail!(
                "{} holds a dataset already: --resume to finish its collection (pours already \
                 there are skipped), --append to add more pours, or another --out",
                out.display()
            );
        }
        let mut info = DatasetInfo::new(TrialKind::Pour);
        info.extra.insert("description".into(), json!(
            "Uncorrected pours on the virtual rig for an overpour (OWE) fit: each rotates back once \
             the PWP estimate reaches the stop value; fit final_g - estimate_at_stop_g \
             with `robocap-train owe`."
        ));
        info.extra.insert("generator".into(), collection_json(cfg));
        DatasetWriter::create(out, &info).with_context(|| format!("creating {}", out.display()))?
    };
    let names: Vec<&str> = cfg.substances.iter().map(|s| s.name()).collect();
    let existing: Vec<String> = writer.trial_ids().map(str::to_owned).collect();
    let plan = plan_pours(&names, &cfg.stops_g, cfg.repeats, &existing, mode);
    let mut summary = OweCollectSummary {
        asked: plan.len(),
        ..OweCollectSummary::default()
    };
    let mut index = 0;
    for p in &plan {
        if p.already_there {
            summary.already_there += 1;
            continue;
        }
        let substance: Substance = p.substance.parse().expect("a name of cfg.substances");
        let poured = pour_once(model, cfg, substance, p.stop_g, p.repeat)
            .with_context(|| format!("pour {}", p.id));
        let failed = |summary: &mut OweCollectSummary, error: String| {
            summary.failed.push(FailedPour {
                id: p.id.clone(),
                error,
            });
        };
        match poured {
            Ok(pour) => {
                let kept = write_keeping_what_it_can(&mut writer, pour.trial.clone());
                if kept.dir.is_some() {
                    summary.count(&pour);
                    if !kept.problems.is_empty() {
                        summary
                            .incomplete
                            .insert(pour.id.clone(), kept.problems.clone());
                    }
                    on(
                        index,
                        Collected::Poured {
                            pour: &pour,
                            problems: &kept.problems,
                        },
                    );
                } else {
                    let error = kept.problems.join("; ");
                    failed(&mut summary, error.clone());
                    on(
                        index,
                        Collected::Failed {
                            id: &p.id,
                            substance,
                            error: &error,
                        },
                    );
                }
            }
            Err(e) => {
                let error = format!("{e:#}");
                failed(&mut summary, error.clone());
                on(
                    index,
                    Collected::Failed {
                        id: &p.id,
                        substance,
                        error: &error,
                    },
                );
            }
        }
        index += 1;
    }
    write_summary(out, &summary);
    Ok(summary)
}

fn mode_verb(mode: CollectMode) -> &'static str {
    match mode {
        CollectMode::Resume => "resume",
        _ => "append",
    }
}

/// Keeps the summary beside the pour reports; a failure to is logged, not fatal (the pours
/// are kept either way).
pub fn write_summary(out: &Path, summary: &OweCollectSummary) {
    let dir = out.join("reports");
    let path = dir.join("collect-owe.json");
    let written = std::fs::create_dir_all(&dir).and_then(|()| {
        let text = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
        crate::output::write_atomic(&path, text)
    });
    if let Err(e) = written {
        tracing::warn!("writing {}: {e}", path.display());
    }
}

/// Checks that a resumed collection pours as the dataset's did: the keys every pour's
/// numbers depend on (seed, container, fill, day, controller, latency) must match. A dataset
/// that does not say how it was made is taken as it is.
fn same_collection(made: Option<&Value>, now: &Value) -> Result<()> {
    let Some(made) = made.filter(|m| m.get("command").is_some()) else {
        return Ok(());
    };
    for key in [
        "seed",
        "container",
        "fill_g",
        "fill_range_g",
        "day",
        "control",
        "command_latency_ticks",
    ] {
        let (was, is) = (made.get(key), now.get(key));
        // A key the dataset predates is taken as matching.
        if was.is_some() && was != is {
            bail!(
                "the dataset was collected with {key} = {}, this collection has {}; the same \
                 settings resume it (or --append to add pours made differently)",
                was.map_or("-".into(), Value::to_string),
                is.map_or("-".into(), Value::to_string)
            );
        }
    }
    Ok(())
}

/// The collection's settings as kept in `dataset.json`.
/// Stop values that cover the stop weights of `targets_g`: every 10 g from half the smallest
/// target to 1.2 times the largest, rounded out to multiples of 10 g. The stop weight of a
/// target lies below it where grams still flow after rotate-back (the authors' rig: 73 g for
/// 100 g of water) and above it where the estimate runs ahead of the scale (the virtual rig:
/// about 137 g for 125 g of water); half to 1.2 times spans both.
pub fn stops_for_targets(targets_g: &[f64]) -> Result<Vec<f64>, String> {
    if targets_g.is_empty() {
        return Err("no target".into());
    }
    if let Some(t) = targets_g
        .iter()
        .find(|t| !(t.is_finite() && **t > 0.0 && **t <= 10_000.0))
    {
        return Err(format!("{t} is not a target of 0-10000 g"));
    }
    let min = targets_g.iter().copied().fold(f64::INFINITY, f64::min);
    let max = targets_g.iter().copied().fold(0.0, f64::max);
    let lo = ((0.5 * min / STOP_STEP_G).floor() * STOP_STEP_G).max(STOP_STEP_G);
    let hi = (1.2 * max / STOP_STEP_G).ceil() * STOP_STEP_G;
    let n = ((hi - lo) / STOP_STEP_G).round() as usize;
    Ok((0..=n).map(|i| lo + i as f64 * STOP_STEP_G).collect())
}

/// Spacing of the stops [`stops_for_targets`] derives, g.
pub const STOP_STEP_G: f64 = 10.0;

fn collection_json(cfg: &OweCollectConfig) -> Value {
    json!({
        "command": "robocap collect-owe",
        "substances": cfg.substances.iter().map(|s| s.name()).collect::<Vec<_>>(),
        "stops_g": cfg.stops_g,
        "repeats": cfg.repeats,
        "seed": cfg.seed,
        "container": cfg.world.container.name(),
        "fill_g": cfg.world.fill_g,
        "fill_range_g": cfg.fill_range_g.map(|(lo, hi)| [lo, hi]),
        "day": cfg.world.day,
        "control": serde_json::to_value(&cfg.control).unwrap_or(Value::Null),
        "command_latency_ticks": cfg.lockstep.command_latency_ticks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_targets_give_stops_from_30_to_150_g() {
        let stops = stops_for_targets(&[50.0, 75.0, 100.0, 125.0]).unwrap();
        assert_eq!(stops.first(), Some(&20.0));
        assert_eq!(stops.last(), Some(&150.0));
        assert_eq!(stops.len(), 14);
        assert_eq!(stops_for_targets(&[10.0]).unwrap(), vec![10.0, 20.0]);
        assert!(stops_for_targets(&[]).is_err());
        assert!(stops_for_targets(&[-5.0]).is_err());
    }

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

    #[test]
    fn a_plan_skips_what_is_there_or_numbers_after_it() {
        let there = ["owe-water-s070-r1", "owe-water-s070-r3"];
        let plan = |mode| {
            plan_pours(&["water"], &[70.0, 80.0], 2, &there, mode)
                .into_iter()
                .map(|p| (p.id, p.already_there))
                .collect::<Vec<_>>()
        };
        let ids = |v: &[(&str, bool)]| {
            v.iter()
                .map(|&(id, a)| (id.to_owned(), a))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            plan(CollectMode::Resume),
            ids(&[
                ("owe-water-s070-r1", true),
                ("owe-water-s070-r2", false),
                ("owe-water-s080-r1", false),
                ("owe-water-s080-r2", false),
            ])
        );
        assert_eq!(
            plan(CollectMode::Append),
            ids(&[
                ("owe-water-s070-r4", false),
                ("owe-water-s070-r5", false),
                ("owe-water-s080-r1", false),
                ("owe-water-s080-r2", false),
            ])
        );
    }

    #[test]
    fn a_resume_with_other_settings_is_refused() {
        let cfg = OweCollectConfig::new(vec![Substance::Water], vec![40.0], 1, 7);
        let made = collection_json(&cfg);
        assert!(same_collection(Some(&made), &made).is_ok());
        assert!(same_collection(None, &made).is_ok());
        let other = collection_json(&OweCollectConfig::new(
            vec![Substance::Rice],
            vec![50.0],
            3,
            7,
        ));
        assert!(
            same_collection(Some(&made), &other).is_ok(),
            "what to pour may differ"
        );
        let reseeded = collection_json(&OweCollectConfig::new(
            vec![Substance::Water],
            vec![40.0],
            1,
            8,
        ));
        let e = same_collection(Some(&made), &reseeded)
            .unwrap_err()
            .to_string();
        assert!(e.contains("seed = 7") && e.contains("8"), "{e}");
    }
}
