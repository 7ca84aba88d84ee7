//! Training pours on the virtual rig, in virtual time: the paper's protocol
//! ([`crate::stop::protocol`]) through the same control tick as the arm, each pour kept as a
//! robocap-dataset/1 trial like the authors' recordings (capacitance at 100 Hz, the scale, the
//! wrist's angle and phase), ready for `robocap-train pwp`. `robocap record` without
//! `--config`; with it, the same pours run live on the lab's arm
//! ([`crate::live::session::run_pour_with`] with [`PourPolicy::Protocol`]).
//!
//! [`PourPolicy::Protocol`]: crate::live::session::PourPolicy::Protocol

use crate::dataset::{DatasetInfo, DatasetWriter, Trial, TrialKind};
use crate::feed::lockstep::{self, LockstepConfig};
use crate::live::record::PourFacts;
use crate::live::session::protocol_json;
use crate::sim::{Substance, World, WorldConfig};
use crate::stop::protocol::{protocol_controller, ProtocolMotion};
use anyhow::{bail, Context, Result};
use robocap_controller::ControlConfig;
use serde_json::json;
use std::path::Path;

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordConfig {
    /// What the container holds.
    pub substance: Substance,
    /// Pours to add.
    pub trials: u32,
    /// Seed of the recording; each pour's simulator seed is derived from it, the substance and
    /// the pour's number.
    pub seed: u64,
    /// The world every pour starts from (container, fill, day); substance, seed and iteration
    /// are set per pour.
    pub world: WorldConfig,
    /// When set, each pour's fill is drawn from this range, g (from the pour's own seed).
    pub fill_range_g: Option<(f64, f64)>,
    /// How the wrist moves.
    pub motion: ProtocolMotion,
    /// The controller's other settings (fault thresholds, settle time).
    pub control: ControlConfig,
    /// The lockstep runner's settings.
    pub lockstep: LockstepConfig,
}

impl RecordConfig {
    /// The paper's protocol for `trials` pours of `substance`: the PP cup with 150 g, day 0.
    pub fn new(substance: Substance, trials: u32, seed: u64) -> RecordConfig {
        RecordConfig {
            substance,
            trials,
            seed,
            world: WorldConfig::default(),
            fill_range_g: None,
            motion: ProtocolMotion::default(),
            control: ControlConfig::default(),
            lockstep: LockstepConfig::default(),
        }
    }
}

/// The id of pour `number` (1-based) of `substance`: `lentils-03`, like the authors' trials.
pub fn trial_id(substance: &str, number: u32) -> String {
    format!("{substance}-{number:02}")
}

/// The highest pour number of `substance` among `ids` (0: none).
pub fn highest_number<'a>(substance: &str, ids: impl Iterator<Item = &'a str>) -> u32 {
    let prefix = format!("{substance}-");
    ids.filter_map(|id| id.strip_prefix(&prefix)?.parse::<u32>().ok())
        .max()
        .unwrap_or(0)
}

/// The output dataset: created with its description, or opened to add pours.
pub fn open_recording(out: &Path, description: &str) -> Result<DatasetWriter> {
    if out.join("dataset.json").exists() {
        let w = DatasetWriter::open_existing(out)
            .with_context(|| format!("opening {} to add pours", out.display()))?;
        if w.info().kind != TrialKind::Pour {
            bail!(
                "{}: a {} dataset; record adds pours",
                out.display(),
                w.info().kind
            );
        }
        return Ok(w);
    }
    let mut info = DatasetInfo::new(TrialKind::Pour);
    info.extra.insert("description".into(), json!(description));
    DatasetWriter::create(out, &info).with_context(|| format!("creating {}", out.display()))
}

/// One training pour on the virtual rig, numbered `number`: the trial, or why it could not run.
pub fn record_one(cfg: &RecordConfig, number: u32) -> Result<Trial> {
    let name = cfg.substance.name();
    let seed = crate::rng::mix_seed(
        cfg.seed,
        0x7EC0_4D00_0000_0000,
        &[cfg.substance.index() as u64, u64::from(number)],
    );
    let fill_g = match cfg.fill_range_g {
        Some((lo, hi)) => {
            let u = crate::rng::splitmix64(seed ^ 0xF111) as f64 / u64::MAX as f64;
            lo + (hi - lo) * u
        }
        None => cfg.world.fill_g,
    };
    let world_cfg = WorldConfig {
        substance: cfg.substance,
        seed,
        iteration: number,
        fill_g,
        ..cfg.world.clone()
    };
    let world =
        World::try_new(world_cfg.clone()).map_err(|e| anyhow::anyhow!("world of {name}: {e}"))?;
    let controller = protocol_controller(&cfg.motion, &cfg.control, fill_g)
        .map_err(|e| anyhow::anyhow!("the protocol's settings: {e}"))?;
    let run = lockstep::run(controller, world, &cfg.lockstep);
    let mut extra = serde_json::Map::new();
    extra.insert("runner".into(), json!("lockstep (virtual rig)"));
    extra.insert("policy".into(), json!("protocol"));
    extra.insert("protocol".into(), protocol_json(&cfg.motion));
    extra.insert("world_seed".into(), json!(seed));
    let facts = PourFacts {
        substance: name.into(),
        container: world_cfg.container.name().into(),
        fill_g: Some(fill_g),
        outcome: run.outcome,
        measured_g: run.log.settled_scale_g(),
        true_g: Some(run.true_g),
        extra,
    };
    let id = trial_id(name, number);
    let mut trial = run.log.to_trial(&id, &facts);
    trial.meta.day = Some(world_cfg.day);
    trial.meta.iteration = Some(number);
    Ok(trial)
}
