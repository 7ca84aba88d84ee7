//! Demonstrations for the behaviour-cloning baseline: simulated pours that rotate back at the
//! moment an oracle chose, so that the settled true weight lies within `tolerance_g` of the
//! target (the paper: 50/75/100/125 g, under 2 g error, 5 per substance and target).
//!
//! The oracle bisects the rotate-back tick: the final weight of a pour is non-decreasing in
//! the tick it rotates back at, so about a dozen simulated pours (each a few milliseconds of
//! CPU) find the tick whose pour ends closest to the target. A demonstration whose final
//! weight still misses the tolerance (a granular avalanche can jump past it) is redrawn with
//! the next seed.
//!
//! The rotate-back moment is a whole tick (`stop_tick`, at `stop_tick x 0.01 s` of the
//! recording), so labels are exact: the window ending at sample `k` is labeled 0 ("keep tilting
//! forward") for `k < stop_tick` and 1 ("rotate back") from `stop_tick` on
//! ([`label_at`]). Sample `stop_tick` itself was read before the wrist reversed (the simulator
//! samples, then steps), so the window labeled first 1 is the state the expert decided on.
//!
//! Each demonstration is written as a `robocap-dataset/1` pour trial (`meta.json`: `target_g`,
//! `stop_s`, `final_g`, and under `bc_demo` the tick, the attempts and the oracle's settings),
//! recorded until `settle_s` after the wrist is upright again, so it can be read like any
//! other pour.
//!
//! Beside it goes its *late* twin, `<id>-late`: the same pour (same world, same seed) whose
//! wrist does not turn back, recorded `after_s` past the moment. Up to the moment both read
//! the very same counts; after it, the twin shows what a policy that has not yet rotated back
//! sees, the states where the expert's action is "rotate back" (label 1). The demonstration
//! itself shows, after the moment, a wrist turning back, which a policy deciding in the
//! forward phase never sees. Its meta has `target_g` and `stop_s` (the labels) but no
//! `final_g`, and `bc_demo.role = "late"`, `bc_demo.of = <id>`.

use crate::dataset::{DatasetError, DatasetWriter, Trial, TrialKind};
use crate::rng::Rng;
use crate::sim::dataset::{dataset_info, trial_seed};
use crate::sim::pour::{record_pour, PourSimConfig, RATE_HZ};
use crate::sim::Substance;
use serde_json::json;
use std::path::Path;

/// What to demonstrate and how strictly.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoConfig {
    /// Substances demonstrated.
    pub substances: Vec<Substance>,
    /// Targets, g.
    pub targets_g: Vec<f64>,
    /// Demonstrations per substance and target.
    pub per_target: u32,
    /// Seed of every demonstration's world.
    pub seed: u64,
    /// Largest |final - target| accepted, g.
    pub tolerance_g: f64,
    /// Nominal fill, g, varied by `fill_spread_g` (uniform ±) and never below
    /// `target + min_headroom_g`.
    pub fill_g: f64,
    /// Half-width of the uniform spread of the fill around `fill_g`, g.
    pub fill_spread_g: f64,
    /// Grams the fill must exceed the target by, so that a demonstration can reach it.
    pub min_headroom_g: f64,
    /// After the wrist is upright again, how long the recording goes on, s (the controller's
    /// `settle_s`: the final weight is what the scale would show when a pour is done).
    pub settle_s: f64,
    /// Latest rotate-back the oracle considers, s of the recording.
    pub latest_stop_s: f64,
    /// Seeds tried per demonstration before giving up.
    pub max_attempts: u32,
    /// How long each late twin goes on past the rotate-back moment, s.
    pub after_s: f64,
    /// Speeds, angles and latencies of every pour (its world, id, rotate-back and length are
    /// set per demonstration).
    pub base: PourSimConfig,
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            substances: vec![
                Substance::Water,
                Substance::Vinegar,
                Substance::Oil,
                Substance::Rice,
                Substance::Lentils,
            ],
            targets_g: vec![50.0, 75.0, 100.0, 125.0],
            per_target: 5,
            seed: 2023,
            tolerance_g: 2.0,
            fill_g: 150.0,
            fill_spread_g: 5.0,
            min_headroom_g: 20.0,
            settle_s: 3.0,
            latest_stop_s: 30.0,
            max_attempts: 8,
            after_s: 2.0,
            base: PourSimConfig {
                back_velocity_deg_s: 30.0,
                ..PourSimConfig::default()
            },
        }
    }
}

/// One accepted demonstration.
#[derive(Debug, Clone)]
pub struct Demo {
    /// The pour as recorded (meta: target_g, stop_s, final_g, bc_demo).
    pub trial: Trial,
    /// Its late twin: the same pour tilting on past the moment (meta: target_g, stop_s,
    /// bc_demo.role = "late").
    pub late: Trial,
    /// The pour as simulated (world, seed, fill, rotate-back, length): `record_pour` of it
    /// gives the trial again.
    pub config: PourSimConfig,
    /// What was poured.
    pub substance: Substance,
    /// The grams the demonstration aimed for (and landed within [`DemoConfig::tolerance_g`] of).
    pub target_g: f64,
    /// Tick (sample index) at which rotate-back began.
    pub stop_tick: usize,
    /// Settled true grams in the receiver.
    pub final_g: f64,
    /// Seeds tried (1 = the first was accepted).
    pub attempts: u32,
    /// Pours simulated by the oracle for this demonstration.
    pub simulations: u32,
}

impl Demo {
    /// |final - target|, g.
    pub fn error_g(&self) -> f64 {
        (self.final_g - self.target_g).abs()
    }
}

/// Label of the window ending at sample `tick` of a demonstration that rotated back at
/// `stop_tick`: 0 = keep tilting forward, 1 = rotate back.
#[inline]
pub fn label_at(tick: usize, stop_tick: usize) -> f32 {
    if tick >= stop_tick {
        1.0
    } else {
        0.0
    }
}

/// Trial id of a demonstration: `bc-<substance>-t<target>-<k>`.
pub fn demo_id(substance: Substance, target_g: f64, k: u32) -> String {
    format!(
        "bc-{}-t{:03}-{k:02}",
        substance.name(),
        target_g.round() as u64
    )
}

/// Trial id of a demonstration's late twin.
pub fn late_id(demo_id: &str) -> String {
    format!("{demo_id}-late")
}

/// For a late twin, the id of the demonstration it continues (`meta.bc_demo.of`).
pub fn late_of(trial: &Trial) -> Option<&str> {
    let d = trial.meta.extra.get("bc_demo")?;
    if d.get("role").and_then(|r| r.as_str()) != Some("late") {
        return None;
    }
    d.get("of").and_then(|v| v.as_str())
}

/// The rotate-back tick of a demonstration trial (from `meta.bc_demo.stop_tick`, else
/// `stop_s` rounded to the sample clock).
pub fn stop_tick_of(trial: &Trial) -> Option<usize> {
    if let Some(k) = trial
        .meta
        .extra
        .get("bc_demo")
        .and_then(|d| d.get("stop_tick"))
        .and_then(|v| v.as_u64())
    {
        return Some(k as usize);
    }
    trial
        .meta
        .stop_s
        .filter(|s| s.is_finite() && *s >= 0.0)
        .map(|s| (s * RATE_HZ).round() as usize)
}

/// The pour `cfg` rotating back at `tick`, recorded until `settle_s` after it is upright.
fn pour_stopping_at(cfg: &PourSimConfig, tick: usize, settle_s: f64) -> PourSimConfig {
    let stop_s = tick as f64 / RATE_HZ;
    let tilt_start = cfg.start_latency_s - cfg.command_lead_s;
    let angle =
        (cfg.angular_velocity_deg_s * (stop_s - tilt_start).max(0.0)).min(cfg.max_angle_deg);
    let upright = stop_s + angle / cfg.back_velocity_deg_s;
    let mut c = cfg.clone();
    c.rotate_back_at_s = Some(stop_s);
    c.record_s = ((upright + settle_s) * RATE_HZ).ceil() / RATE_HZ;
    c
}

/// Settled true grams of `cfg` rotating back at `tick`.
fn final_at(cfg: &PourSimConfig, tick: usize, settle_s: f64) -> f64 {
    let rec = record_pour(&pour_stopping_at(cfg, tick, settle_s));
    rec.truth.poured_g.last().copied().unwrap_or(0.0)
}

/// The oracle: the rotate-back tick whose pour ends nearest `target_g`, by bisection over
/// ticks, with its final weight and the number of pours simulated. `None` when even the latest
/// rotate-back does not reach the target.
pub fn oracle_stop(
    cfg: &PourSimConfig,
    target_g: f64,
    latest_stop_s: f64,
    settle_s: f64,
) -> Option<(usize, f64, u32)> {
    let mut sims = 0u32;
    let mut f = |k: usize| {
        sims += 1;
        final_at(cfg, k, settle_s)
    };
    let tilt_start = cfg.start_latency_s - cfg.command_lead_s;
    // Invariant: f(lo) < target <= f(hi).
    let mut lo = (tilt_start.max(0.0) * RATE_HZ).floor() as usize;
    let mut hi = (latest_stop_s * RATE_HZ).round() as usize;
    let (mut f_lo, f_hi) = (f(lo), f(hi));
    if f_hi < target_g || f_lo >= target_g {
        return None;
    }
    let mut f_hi = f_hi;
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        let v = f(mid);
        if v < target_g {
            (lo, f_lo) = (mid, v);
        } else {
            (hi, f_hi) = (mid, v);
        }
    }
    let (k, v) = if (f_hi - target_g).abs() <= (target_g - f_lo).abs() {
        (hi, f_hi)
    } else {
        (lo, f_lo)
    };
    Some((k, v, sims))
}

/// The world and pour of attempt `attempt` of demonstration `k`.
fn attempt_config(
    cfg: &DemoConfig,
    substance: Substance,
    target_g: f64,
    k: u32,
    attempt: u32,
) -> PourSimConfig {
    let seed = trial_seed(
        cfg.seed,
        &[
            substance.index() as u64,
            target_g.round() as u64,
            k.into(),
            attempt.into(),
        ],
    );
    let mut r = Rng::seed_from_u64(seed);
    let lo = (cfg.fill_g - cfg.fill_spread_g).max(target_g + cfg.min_headroom_g);
    let hi = (cfg.fill_g + cfg.fill_spread_g).max(lo);
    let mut c = cfg.base.clone();
    c.id = demo_id(substance, target_g, k);
    c.world.substance = substance;
    c.world.seed = seed;
    c.world.iteration = k;
    c.world.fill_g = lo + (hi - lo) * r.uniform_f64();
    c
}

/// Why a demonstration could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemoError {
    /// No seed's oracle pour ended within the tolerance.
    #[error("no demonstration of {target_g} g of {substance} within {tolerance_g} g after {seeds} seeds (nearest {nearest_g:.2} g)")]
    NotFound {
        /// The target, g.
        target_g: f64,
        /// The substance's name.
        substance: &'static str,
        /// Largest accepted |final - target|, g.
        tolerance_g: f64,
        /// Seeds tried.
        seeds: u32,
        /// Smallest |final - target| reached, g.
        nearest_g: f64,
    },
}

/// Finds demonstration `k` of `substance` at `target_g`: the first attempt (seed) whose oracle
/// pour ends within the tolerance.
pub fn find_demo(
    cfg: &DemoConfig,
    substance: Substance,
    target_g: f64,
    k: u32,
) -> Result<Demo, DemoError> {
    let mut simulations = 0;
    let mut nearest = f64::INFINITY;
    for attempt in 0..cfg.max_attempts.max(1) {
        let pour = attempt_config(cfg, substance, target_g, k, attempt);
        let Some((tick, final_g, sims)) =
            oracle_stop(&pour, target_g, cfg.latest_stop_s, cfg.settle_s)
        else {
            simulations += 2;
            continue;
        };
        simulations += sims;
        nearest = nearest.min((final_g - target_g).abs());
        if (final_g - target_g).abs() > cfg.tolerance_g {
            continue;
        }
        let config = pour_stopping_at(&pour, tick, cfg.settle_s);
        let mut rec = record_pour(&config);
        let landed = rec.truth.poured_g.last().copied().unwrap_or(0.0);
        debug_assert!(
            (landed - final_g).abs() < 1e-9,
            "the simulator is deterministic"
        );
        let meta = &mut rec.trial.meta;
        meta.target_g = Some(target_g);
        meta.stop_s = Some(tick as f64 / RATE_HZ);
        meta.final_g = Some((final_g * 1000.0).round() / 1000.0);
        meta.extra.insert(
            "bc_demo".into(),
            json!({
                "role": "demonstration",
                "late": late_id(&pour.id),
                "stop_tick": tick,
                "error_g": ((final_g - target_g) * 1000.0).round() / 1000.0,
                "tolerance_g": cfg.tolerance_g,
                "attempt": attempt,
                "simulations": simulations,
                "settle_s": cfg.settle_s,
                "final_g_is": "true grams landed in the receiver settle_s after the wrist is upright",
                "labels": "the window ending at sample k: 0 (keep tilting forward) for k < stop_tick, 1 (rotate back) from stop_tick on",
            }),
        );
        let mut twin = config.clone();
        twin.id = late_id(&pour.id);
        twin.rotate_back_at_s = None;
        twin.record_s = ((tick as f64 / RATE_HZ + cfg.after_s) * RATE_HZ).ceil() / RATE_HZ;
        let mut late = record_pour(&twin).trial;
        let meta = &mut late.meta;
        meta.target_g = Some(target_g);
        meta.stop_s = Some(tick as f64 / RATE_HZ);
        meta.final_g = None;
        meta.extra.insert(
            "bc_demo".into(),
            json!({
                "role": "late",
                "of": pour.id,
                "stop_tick": tick,
                "after_s": cfg.after_s,
                "what": "the demonstration's pour with the wrist tilting on past stop_s: identical counts up to stop_s, then the states a policy that has not yet rotated back sees",
                "labels": "the window ending at sample k: 0 for k < stop_tick, 1 from stop_tick on",
            }),
        );
        return Ok(Demo {
            trial: rec.trial,
            late,
            config,
            substance,
            target_g,
            stop_tick: tick,
            final_g,
            attempts: attempt + 1,
            simulations,
        });
    }
    Err(DemoError::NotFound {
        target_g,
        substance: substance.name(),
        tolerance_g: cfg.tolerance_g,
        seeds: cfg.max_attempts,
        nearest_g: nearest,
    })
}

/// Every demonstration of `cfg`, substance by substance, target by target; `progress` is
/// called after each.
pub fn generate_demos(
    cfg: &DemoConfig,
    mut progress: impl FnMut(&Demo),
) -> Result<Vec<Demo>, DemoError> {
    let mut out = Vec::new();
    for &s in &cfg.substances {
        for &t in &cfg.targets_g {
            for k in 0..cfg.per_target {
                let d = find_demo(cfg, s, t, k)?;
                progress(&d);
                out.push(d);
            }
        }
    }
    Ok(out)
}

/// Writes demonstrations as a `robocap-dataset/1` pour dataset at `root`.
pub fn write_demos(root: &Path, cfg: &DemoConfig, demos: &[Demo]) -> Result<(), DatasetError> {
    let mut info = dataset_info(
        TrialKind::Pour,
        json!({
            "what": "behaviour-cloning demonstrations (robocap-train bc-demos)",
            "substances": cfg.substances.iter().map(|s| s.name()).collect::<Vec<_>>(),
            "targets_g": cfg.targets_g,
            "per_target": cfg.per_target,
            "seed": cfg.seed,
            "tolerance_g": cfg.tolerance_g,
            "fill_g": cfg.fill_g,
            "fill_spread_g": cfg.fill_spread_g,
            "min_headroom_g": cfg.min_headroom_g,
            "settle_s": cfg.settle_s,
            "after_s": cfg.after_s,
            "back_velocity_deg_s": cfg.base.back_velocity_deg_s,
            "angular_velocity_deg_s": cfg.base.angular_velocity_deg_s,
        }),
    );
    info.extra.insert(
        "weight_notes".into(),
        json!("simulated scale at 10 Hz, interpolated to the capacitance timestamps and preprocessed like the real recordings; meta.final_g is the true settled weight"),
    );
    let mut writer = DatasetWriter::create(root, &info)?;
    for d in demos {
        writer.write_trial(&d.trial)?;
        writer.write_trial(&d.late)?;
    }
    Ok(())
}
