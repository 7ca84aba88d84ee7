//! One grasp for material classification: the gripper closes from fully open on a container
//! standing on the table, 200 samples at 100 Hz (2 s, the time the gripper takes to close its
//! 90 mm), as the classifier reads it.

use super::pour::RATE_HZ;
use super::world::{World, WorldConfig};
use crate::dataset::{Capacitance, Trial, TrialMeta};
use serde_json::json;

/// A grasp to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspSimConfig {
    /// The world; `initial_opening_mm` is the opening the closing starts from (90 if unset).
    pub world: WorldConfig,
    /// Trial id.
    pub id: String,
    /// Samples to record.
    pub samples: usize,
}

impl Default for GraspSimConfig {
    fn default() -> Self {
        GraspSimConfig {
            world: WorldConfig {
                initial_opening_mm: Some(super::gripper::MAX_OPENING_MM),
                ..WorldConfig::default()
            },
            id: "sim-grasp".into(),
            samples: 200,
        }
    }
}

/// The grasp as a trial in the dataset layout (kind `grasp`, capacitance only).
pub fn simulate_grasp(cfg: &GraspSimConfig) -> Trial {
    let mut wc = cfg.world.clone();
    if wc.initial_opening_mm.is_none() {
        wc.initial_opening_mm = Some(super::gripper::MAX_OPENING_MM);
    }
    let mut world = World::new(wc.clone());
    world.set_gripper_target(0.0);
    let dt = 1.0 / RATE_HZ;
    let mut t_s = Vec::with_capacity(cfg.samples);
    let mut counts = Vec::with_capacity(cfg.samples);
    for k in 0..cfg.samples {
        t_s.push(k as f64 / RATE_HZ);
        counts.push(world.sample_counts().map(f32::from));
        world.step(dt);
    }
    let mut meta = TrialMeta::new(wc.substance.name(), wc.container.name());
    meta.fill_g = Some((wc.fill_g * 10.0).round() / 10.0);
    meta.day = Some(wc.day);
    meta.iteration = Some(wc.iteration);
    if let serde_json::Value::Object(map) = json!({
        "simulated": true,
        "seed": wc.seed,
        "grasp_height_mm": (wc.grasp_height() * 100.0).round() / 100.0,
        "grasp_offset_mm": (wc.grasp_offset_mm * 100.0).round() / 100.0,
        "packing": (wc.packing * 1000.0).round() / 1000.0,
        "final_opening_mm": (world.gripper_opening_mm() * 100.0).round() / 100.0,
    }) {
        meta.extra = map;
    }
    Trial {
        id: cfg.id.clone(),
        meta,
        capacitance: Capacitance::new(t_s, counts),
        weight: None,
        arm: None,
    }
}
