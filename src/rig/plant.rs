//! The simulated plant: the world and the arm controller that moves its wrist, stepped together
//! in 1 ms steps. The rig's world thread steps it on the wall clock; the lockstep runner
//! ([`crate::feed::lockstep`]) steps it in virtual time. One definition of how a command
//! becomes motion, and when the electrodes and the scale are sampled.

use super::arm::ArmModel;
use crate::sim::World;
use robocap_controller::JAW_ELECTRODES;

/// One plant step, seconds.
pub const DT_S: f64 = 1e-3;
/// Steps between electrode samples (100 Hz).
pub const SAMPLE_EVERY: u64 = 10;
/// Steps between scale readings (the HX711 sketch's ~10 Hz).
pub const SCALE_EVERY: u64 = (super::scale::PERIOD_S / DT_S) as u64;
/// The step within a scale period at which the scale is read (half-way, so readings never
/// coincide with a sample instant).
const SCALE_PHASE: u64 = SCALE_EVERY / 2;

/// How fast [`tilt_at_rest`] turns the wrist, rad/s (about 29 deg/s).
const PRE_TILT_RAD_S: f64 = 0.5;
/// How long [`tilt_at_rest`] lets the content settle afterwards, s.
const PRE_TILT_SETTLE_S: f64 = 1.0;

/// Turns the world's wrist to `rad` before a run (at 0.5 rad/s, `PRE_TILT_RAD_S`, then 1 s still so
/// the content's surface settles), as if the arm had been left tilted: the world's clock
/// advances by that time. Content above the lip spills meanwhile, as it would.
pub fn tilt_at_rest(world: &mut World, rad: f64) {
    let rad = rad.clamp(0.0, std::f64::consts::PI);
    if rad <= 0.0 {
        return;
    }
    let steps = (rad / PRE_TILT_RAD_S / DT_S).ceil().max(1.0) as u64;
    world.set_wrist_velocity(rad / (steps as f64 * DT_S));
    for _ in 0..steps {
        world.step(DT_S);
    }
    world.set_wrist_velocity(0.0);
    world.step(PRE_TILT_SETTLE_S);
}

/// The world and the arm's controller.
pub struct Plant {
    /// The simulated cup, content, gripper, electrodes and scale.
    pub world: World,
    /// The simulated xArm controller (state, mode, velocity commands, gripper).
    pub arm: ArmModel,
    /// Steps taken.
    steps: u64,
}

/// What one step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantStep {
    /// Plant time at the end of the step, seconds.
    pub t_s: f64,
    /// Both jaws' counts, on every [`SAMPLE_EVERY`]th step.
    pub counts: Option<[u16; 2 * JAW_ELECTRODES]>,
    /// A scale reading, on every [`SCALE_EVERY`]th step.
    pub scale_g: Option<f64>,
}

impl Plant {
    /// A plant at time 0.
    pub fn new(world: World, arm: ArmModel) -> Plant {
        Plant {
            world,
            arm,
            steps: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Plant time, seconds.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * DT_S
    }

    /// One step: the arm's controller sets the wrist's velocity, the world moves, and the
    /// electrodes and the scale are read when due.
    pub fn step(&mut self) -> PlantStep {
        self.steps += 1;
        let k = self.steps;
        let t_s = k as f64 * DT_S;
        let v = self.arm.step(t_s, DT_S, self.world.wrist_angle_rad());
        self.world.set_wrist_velocity(v);
        if let Some(mm) = self.arm.take_gripper_target_mm() {
            self.world.set_gripper_target(mm);
        }
        self.world.step(DT_S);
        PlantStep {
            t_s,
            counts: (k % SAMPLE_EVERY == 0).then(|| self.world.sample_counts()),
            scale_g: (k % SCALE_EVERY == SCALE_PHASE).then(|| self.world.scale_reading_g()),
        }
    }

    /// Joint angles as the arm reports them: joint 7 is the world's wrist.
    pub fn joints(&self) -> [f32; 7] {
        let mut j = self.arm.joints();
        j[6] = self.world.wrist_angle_rad() as f32;
        j
    }
}
