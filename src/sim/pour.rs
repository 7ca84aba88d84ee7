//! A full pour recorded like the authors' 40 real ones: the wrist tilts at 9 deg/s to
//! 123.5 deg and holds, 20 s of capacitance at 100 Hz, the scale, the arm's angle.
//!
//! Timing. The real `dataset.json` says the rotation was commanded when recording began and
//! the first 500 samples (5 s) were cut. In all 40 recordings, though, both jaws read the
//! same resting level at t = 0 and the level starts to move within the first 0.3 s (water,
//! vinegar); the electrodes' crossing times and the flow onsets (water 7.5 s, rice 10.6 s)
//! fit a 9 deg/s tilt that begins at t = 0.15 s, and not one that began 5 s earlier (that would
//! put the cup at 45 deg at t = 0 and rice's onset past the 123.5 deg maximum). So: the
//! rotation is commanded `command_lead_s` = 5 s before t = 0 and the wrist starts moving
//! `start_latency_s` = 5.15 s after the command (an arm start-up latency), at t = 0.15 s.
//! Both are settings.

use super::preprocess;
use super::world::{World, WorldConfig};
use crate::dataset::{
    ArmPhase, ArmSeries, Capacitance, ExtraColumns, Trial, TrialMeta, WeightSeries, ELECTRODES,
};
use serde_json::json;

/// Capacitance sample rate, Hz.
pub const RATE_HZ: f64 = 100.0;

/// What `weight.csv` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightOutput {
    /// The 10 Hz readings interpolated onto the 100 Hz clock and preprocessed as the authors
    /// did (`filtfilt` low-pass, dip removal): comparable with the real recordings.
    Authors,
    /// The 10 Hz readings held onto the 100 Hz clock.
    Held,
    /// The 10 Hz readings at their own timestamps.
    Raw,
}

impl WeightOutput {
    /// `authors`, `held` or `raw`, as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            WeightOutput::Authors => "authors",
            WeightOutput::Held => "held",
            WeightOutput::Raw => "raw",
        }
    }
}

/// A pour to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct PourSimConfig {
    /// The world (container, substance, fill, day, seed, ...).
    pub world: WorldConfig,
    /// Trial id.
    pub id: String,
    /// Forward tilt speed, deg/s.
    pub angular_velocity_deg_s: f64,
    /// Largest tilt, deg; the wrist holds there.
    pub max_angle_deg: f64,
    /// Length of the recording, s (samples at 0, 0.01, ..., `record_s`).
    pub record_s: f64,
    /// The rotation is commanded this long before t = 0, s.
    pub command_lead_s: f64,
    /// The wrist starts moving this long after the command, s.
    pub start_latency_s: f64,
    /// Start rotating back at this recording time, s (`None`: never, as in the real pours).
    pub rotate_back_at_s: Option<f64>,
    /// Rotate-back speed, deg/s.
    pub back_velocity_deg_s: f64,
    /// What `weight.csv` holds.
    pub weight: WeightOutput,
}

impl Default for PourSimConfig {
    fn default() -> Self {
        PourSimConfig {
            world: WorldConfig::default(),
            id: "sim-pour".into(),
            angular_velocity_deg_s: 9.0,
            max_angle_deg: 123.5,
            record_s: 20.0,
            command_lead_s: 5.0,
            start_latency_s: 5.15,
            rotate_back_at_s: None,
            back_velocity_deg_s: 30.0,
            weight: WeightOutput::Authors,
        }
    }
}

/// Ground truth at each capacitance sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PourTruth {
    /// The capacitance samples' times, s (the trial's `t_s`).
    pub t_s: Vec<f64>,
    /// Grams in the receiving cup.
    pub poured_g: Vec<f64>,
    /// Grams that have left the lip but not yet landed.
    pub in_flight_g: Vec<f64>,
    /// Grams still in the container.
    pub remaining_g: Vec<f64>,
    /// Grams per second over the lip.
    pub outflow_g_s: Vec<f64>,
    /// The wrist's tilt from upright, deg.
    pub angle_deg: Vec<f64>,
}

/// A simulated pour with what the recording does not show.
#[derive(Debug, Clone)]
pub struct PourRecording {
    /// What the rig would have recorded (capacitance, weight as configured, meta).
    pub trial: Trial,
    /// What really happened, at each capacitance sample.
    pub truth: PourTruth,
    /// The scale's 10 Hz readings on the recording clock: their times, s,
    pub scale_t_s: Vec<f64>,
    /// and their grams.
    pub scale_g: Vec<f64>,
}

/// The pour as a trial in the dataset layout (kind `pour`).
pub fn simulate_pour(cfg: &PourSimConfig) -> Trial {
    record_pour(cfg).trial
}

/// The pour with its ground truth.
pub fn record_pour(cfg: &PourSimConfig) -> PourRecording {
    let mut world = World::new(cfg.world.clone());
    let dt = 1.0 / RATE_HZ;
    let n = (cfg.record_s * RATE_HZ).round() as usize + 1;
    let lead = cfg.command_lead_s;
    let tilt_start = cfg.start_latency_s - lead;
    let omega = cfg.angular_velocity_deg_s.to_radians();
    let back = cfg.back_velocity_deg_s.to_radians();
    let max = cfg.max_angle_deg.to_radians();

    let mut scale_t = Vec::new();
    let mut scale_g = Vec::new();
    let mut last_reading_t = world.scale_reading_time_s();
    let mut record_scale = |w: &mut World, last: &mut f64| {
        let t = w.scale_reading_time_s();
        if t > *last {
            *last = t;
            scale_t.push(t - lead);
            scale_g.push(w.scale_reading_g());
        }
    };
    // Command given, arm not yet moving: the pre-roll before t = 0.
    let pre = (lead * RATE_HZ).round() as usize;
    for _ in 0..pre {
        world.step(dt);
        record_scale(&mut world, &mut last_reading_t);
    }

    let mut t_s = Vec::with_capacity(n);
    let mut counts = Vec::with_capacity(n);
    let mut angle = Vec::with_capacity(n);
    let mut phase = Vec::with_capacity(n);
    let mut truth = PourTruth::default();
    for k in 0..n {
        let t = k as f64 / RATE_HZ;
        let a = world.wrist_angle_rad();
        let backing = cfg.rotate_back_at_s.is_some_and(|s| t >= s);
        let cmd = if backing {
            -back.min(a / dt)
        } else if t + 1e-9 >= tilt_start {
            omega.min(((max - a) / dt).max(0.0))
        } else {
            0.0
        };
        world.set_wrist_velocity(cmd);
        let c = world.sample_counts();
        t_s.push(t);
        counts.push(c.map(f32::from));
        angle.push(a.to_degrees());
        phase.push(Some(if backing {
            ArmPhase::Back
        } else {
            ArmPhase::Forward
        }));
        truth.t_s.push(t);
        truth.poured_g.push(world.poured_g());
        truth.in_flight_g.push(world.in_flight_g());
        truth.remaining_g.push(world.remaining_g());
        truth.outflow_g_s.push(world.outflow_g_s());
        truth.angle_deg.push(a.to_degrees());
        world.step(dt);
        record_scale(&mut world, &mut last_reading_t);
    }

    // Readings before t = 0 only feed the filter's memory in the real data; keep ours within
    // the recording.
    let keep: Vec<usize> = (0..scale_t.len())
        .filter(|&i| scale_t[i] >= -1e-9 && scale_t[i] <= cfg.record_s + 1e-9)
        .collect();
    let st: Vec<f64> = keep.iter().map(|&i| scale_t[i].max(0.0)).collect();
    let sg: Vec<f64> = keep.iter().map(|&i| scale_g[i]).collect();
    let weight = match cfg.weight {
        WeightOutput::Authors => {
            WeightSeries::new(t_s.clone(), preprocess::authors_weight(&st, &sg, &t_s))
        }
        WeightOutput::Held => WeightSeries::new(t_s.clone(), preprocess::hold(&st, &sg, &t_s)),
        WeightOutput::Raw => {
            // Strictly increasing timestamps (a reading exactly at 0 is kept once).
            let mut rt = Vec::new();
            let mut rg = Vec::new();
            for (t, g) in st.iter().zip(&sg) {
                if rt.last().is_none_or(|&l| *t > l) {
                    rt.push(*t);
                    rg.push(*g);
                }
            }
            WeightSeries::new(rt, rg)
        }
    };

    let w = &cfg.world;
    let mut meta = TrialMeta::new(w.substance.name(), w.container.name());
    meta.fill_g = Some(w.fill_g);
    meta.day = Some(w.day);
    meta.iteration = Some(w.iteration);
    meta.final_g = Some(round3(world.poured_g()));
    meta.stop_s = cfg.rotate_back_at_s;
    let extra = json!({
        "simulated": true,
        "seed": w.seed,
        "weight_output": cfg.weight.name(),
        "angular_velocity_deg_s": cfg.angular_velocity_deg_s,
        "max_angle_deg": cfg.max_angle_deg,
        "tilt_start_s": tilt_start,
        "grasp_height_mm": w.grasp_height(),
        "packing": w.packing,
    });
    if let serde_json::Value::Object(map) = extra {
        meta.extra = map;
    }
    debug_assert_eq!(
        counts.first().map_or(ELECTRODES, |c: &[f32; 10]| c.len()),
        ELECTRODES
    );
    let trial = Trial {
        id: cfg.id.clone(),
        meta,
        capacitance: Capacitance::new(t_s.clone(), counts),
        weight: Some(weight),
        arm: Some(ArmSeries {
            t_s,
            angle_deg: angle.iter().map(|a| round3(*a)).collect(),
            phase,
            extra: ExtraColumns::default(),
        }),
    };
    PourRecording {
        trial,
        truth,
        scale_t_s: st,
        scale_g: sg,
    }
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}
