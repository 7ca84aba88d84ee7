//! The tick driven by the simulator in virtual time: no threads, no devices, no clock, the same
//! [`Controller::tick`] as on the arm. A 20 s pour takes a fraction of a second, so evaluations
//! can run hundreds of pours through the real decision code.
//!
//! Each 10 ms tick the [`Plant`] (world + simulated arm controller, the rig's own) steps ten
//! times; its electrode samples become both jaws' [`JawSample`]s, its state and wrist angle an
//! [`ArmEvent::Report`] (and every 100 ms an [`ArmEvent::ErrWarn`]), its scale readings the
//! log's weight. The tick's command goes to the simulated arm controller at once (the arm's
//! own latency is in [`LockstepConfig::command_latency_ticks`]).

use super::record::PourLog;
use super::tick::{Controller, Outcome, TickInputs, TICK_NS};
use crate::io::{ArmCommand, ArmEvent, JawSample, JAW_ELECTRODES};
use crate::proto::xarm::cmd::reg;
use crate::rig::arm::ArmModel;
use crate::rig::plant::{Plant, SAMPLE_EVERY};
use crate::rig::ArmFaults;
use crate::sim::World;
use std::collections::VecDeque;

/// How the lockstep run goes.
#[derive(Debug, Clone, PartialEq)]
pub struct LockstepConfig {
    /// Longest run, s of virtual time (a controller that never finishes is cut off).
    pub max_s: f64,
    /// Ticks between a command and the arm acting on it (0: the same tick).
    pub command_latency_ticks: usize,
    /// Faults of the simulated arm controller (errors after motion, ...).
    pub arm_faults: ArmFaults,
}

impl Default for LockstepConfig {
    fn default() -> Self {
        LockstepConfig {
            max_s: 90.0,
            command_latency_ticks: 1,
            arm_faults: ArmFaults::default(),
        }
    }
}

/// A finished lockstep pour.
#[derive(Debug, Clone)]
pub struct LockstepPour {
    pub outcome: Outcome,
    pub log: PourLog,
    /// Grams that left the container (landed plus still in flight) at the end.
    pub true_g: f64,
    /// Grams on the receiver at the end (what a perfect scale would read).
    pub landed_g: f64,
    /// Virtual seconds simulated.
    pub seconds: f64,
    /// Every tick: (seconds on the ticks' clock, true grams that left the container).
    pub truth: Vec<(f64, f64)>,
}

/// The simulated arm, ready for joint velocities as `XarmClient::prepare_for_velocity` leaves
/// the real one.
pub fn prepared_arm(faults: &ArmFaults) -> ArmModel {
    let mut arm = ArmModel::new(faults);
    arm.motion_enable(8, true)
        .and_then(|_| arm.set_mode(4))
        .and_then(|_| arm.set_state(0))
        .expect("a fresh simulated arm accepts enable, mode 4 and state 0");
    arm
}

/// Pours with `controller` on `world` until the controller finishes or `cfg.max_s` passes.
///
/// Sets flush-to-zero on the calling thread, as the control thread does, so that both make
/// bit-identical PWP predictions (and it is 2x faster on the shipped model's subnormal
/// weights).
pub fn run(mut controller: Controller, world: World, cfg: &LockstepConfig) -> LockstepPour {
    robocap_rt::flush_denormals();
    let mut plant = Plant::new(world, prepared_arm(&cfg.arm_faults));
    let mut log = PourLog::with_capacity_s(cfg.max_s.min(120.0));
    let mut pending: VecDeque<ArmCommand> = VecDeque::new();
    let mut events: Vec<ArmEvent> = Vec::with_capacity(8);
    let max_ticks = (cfg.max_s * 1e9 / TICK_NS as f64).ceil() as u64;
    let mut tick = 0u64;
    let mut truth = Vec::with_capacity(log.ticks.capacity());
    while tick < max_ticks && !controller.is_finished() {
        tick += 1;
        let mut jaws = [[JawSample::default(); 1]; 2];
        let mut fresh = false;
        for _ in 0..SAMPLE_EVERY {
            let step = plant.step();
            let now = (step.t_s * 1e9).round() as u64;
            if let Some(counts) = step.counts {
                for (jaw, slot) in jaws.iter_mut().enumerate() {
                    slot[0] = JawSample {
                        jaw: jaw as u8,
                        counts: core::array::from_fn(|i| counts[jaw * JAW_ELECTRODES + i]),
                        micros: (now / 1000) as u32,
                        received_ns: now,
                        missed_before: 0,
                    };
                }
                fresh = true;
            }
            if let Some(g) = step.scale_g {
                log.scale.push((step.t_s, g));
            }
        }
        let now_ns = tick * TICK_NS;
        // `events` already holds the replies to last tick's commands.
        events.push(ArmEvent::Report {
            received_ns: now_ns,
            state: plant.arm.state(),
            mode: plant.arm.mode(),
            joint7_rad: plant.joints()[6],
        });
        if tick % 10 == 0 {
            let (error, warn) = plant.arm.err_warn();
            events.push(ArmEvent::ErrWarn {
                received_ns: now_ns,
                error,
                warn,
            });
        }
        let samples: [&[JawSample]; 2] = if fresh {
            [&jaws[0], &jaws[1]]
        } else {
            [&[], &[]]
        };
        let out = controller.tick(&TickInputs {
            now_ns,
            jaws: samples,
            arm: &events,
            interrupt: false,
        });
        log.ticks.push(out.record);
        truth.push((
            out.record.t_s,
            plant.world.poured_g() + plant.world.in_flight_g(),
        ));
        events.clear();
        if let Some(c) = out.command {
            pending.push_back(c);
        }
        while pending.len() > cfg.command_latency_ticks {
            let c = pending.pop_front().expect("non-empty");
            apply(&mut plant, c, now_ns, &mut events);
        }
    }
    // One more error poll, as the real arm thread would deliver after the loop ends.
    let (error, warn) = plant.arm.err_warn();
    controller.observe_arm(&[ArmEvent::ErrWarn {
        received_ns: tick * TICK_NS,
        error,
        warn,
    }]);
    let (true_g, seconds) = (
        plant.world.poured_g() + plant.world.in_flight_g(),
        plant.time_s(),
    );
    LockstepPour {
        outcome: controller.outcome(),
        log,
        true_g,
        landed_g: plant.world.poured_g(),
        seconds,
        truth,
    }
}

/// Hands a command to the simulated arm controller, as the arm thread would over TCP.
fn apply(plant: &mut Plant, command: ArmCommand, now_ns: u64, events: &mut Vec<ArmEvent>) {
    let t_s = plant.time_s();
    let (register, status) = match command {
        ArmCommand::Wrist {
            velocity_rad_s,
            duration_s,
            ..
        } => {
            let mut v = [0.0f32; 7];
            v[6] = velocity_rad_s;
            let r = plant.arm.set_joint_velocity(t_s, v, Some(duration_s));
            (reg::VC_SET_JOINTV, r.err().unwrap_or(0))
        }
        ArmCommand::Stop { .. } => {
            let r = plant.arm.set_state(4);
            (reg::SET_STATE, r.err().unwrap_or(0))
        }
        ArmCommand::Gripper { opening_mm, .. } => {
            plant.world.set_gripper_target(f64::from(opening_mm));
            (reg::RS485_RTU, 0)
        }
    };
    let issued_ns = match command {
        ArmCommand::Wrist { issued_ns, .. }
        | ArmCommand::Stop { issued_ns }
        | ArmCommand::Gripper { issued_ns, .. } => issued_ns,
    };
    events.push(ArmEvent::Sent {
        register,
        issued_ns,
        written_ns: now_ns,
        status: status | plant.arm.status_byte(),
    });
}
