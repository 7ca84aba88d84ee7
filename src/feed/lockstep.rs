//! The simulator as the controller's feed, in virtual time: no threads, no devices, no clock,
//! the same [`Controller::tick`] as on the arm. A 20 s pour takes a fraction of a second, so evaluations
//! can run hundreds of pours through the real decision code.
//!
//! Each 10 ms tick the [`Plant`] (world + simulated arm controller, the rig's own) steps ten
//! times; its electrode samples become both jaws' [`JawSample`]s, its state and wrist angle an
//! [`ArmEvent::Report`] (and every 100 ms an [`ArmEvent::ErrWarn`]), its scale readings the
//! log's weight. The tick's command goes to the simulated arm controller at once (the arm's
//! own latency is in [`LockstepConfig::command_latency_ticks`]).

use crate::feed::log::PourLog;
use crate::io::arm::{ack_status, arm_state, is_velocity_mode};
use crate::rig::arm::ArmModel;
use crate::rig::plant::{Plant, SAMPLE_EVERY};
use crate::rig::ArmFaults;
use crate::sim::World;
use robocap_controller::{
    ArmCommand, ArmEvent, CommandKind, Controller, Feed, JawSample, Outcome, TickInputs,
    TickOutputs, TICK_NS,
};
use std::collections::VecDeque;
use std::ops::ControlFlow;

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
    /// The controller's outcome: phase, fault, stop plan, estimate at stop.
    pub outcome: Outcome,
    /// Every tick's record and the scale's readings, as the live recorder keeps them.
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

/// The simulator's plant ticking with the controller: see the module documentation.
pub struct LockstepFeed {
    plant: Plant,
    log: PourLog,
    truth: Vec<(f64, f64)>,
    /// Commands not yet acted on (the arm's latency).
    pending: VecDeque<ArmCommand>,
    /// Events for the next tick: the replies to this tick's commands, then the reports.
    events: Vec<ArmEvent>,
    jaws: [[JawSample; 1]; 2],
    fresh: bool,
    tick: u64,
    max_ticks: u64,
    command_latency_ticks: usize,
}

impl LockstepFeed {
    /// A feed of `world`, its arm as `cfg` says.
    pub fn new(world: World, cfg: &LockstepConfig) -> LockstepFeed {
        let log = PourLog::with_capacity_s(cfg.max_s.min(120.0));
        let truth = Vec::with_capacity(log.ticks.capacity());
        LockstepFeed {
            plant: Plant::new(world, prepared_arm(&cfg.arm_faults)),
            log,
            truth,
            pending: VecDeque::new(),
            events: Vec::with_capacity(8),
            jaws: [[JawSample::default(); 1]; 2],
            fresh: false,
            tick: 0,
            max_ticks: (cfg.max_s * 1e9 / TICK_NS as f64).ceil() as u64,
            command_latency_ticks: cfg.command_latency_ticks,
        }
    }

    /// The finished pour: one more error poll first, as the real arm thread would deliver
    /// after the loop ends.
    pub fn finish(self, controller: &mut Controller) -> LockstepPour {
        let (error, warn) = self.plant.arm.err_warn();
        controller.observe_arm(&[ArmEvent::ErrWarn {
            received_ns: self.tick * TICK_NS,
            error,
            warn,
        }]);
        let world = &self.plant.world;
        LockstepPour {
            outcome: controller.outcome(),
            true_g: world.poured_g() + world.in_flight_g(),
            landed_g: world.poured_g(),
            seconds: self.plant.time_s(),
            log: self.log,
            truth: self.truth,
        }
    }

    /// Hands a command to the simulated arm controller, as the arm thread would over TCP.
    fn send(&mut self, command: ArmCommand, now_ns: u64) {
        let plant = &mut self.plant;
        let t_s = plant.time_s();
        let status = match command {
            ArmCommand::Wrist {
                velocity_rad_s,
                duration_s,
                ..
            } => {
                let mut v = [0.0f32; 7];
                v[6] = velocity_rad_s;
                let r = plant.arm.set_joint_velocity(t_s, v, Some(duration_s));
                r.err().unwrap_or(0)
            }
            ArmCommand::Stop { .. } => plant.arm.set_state(4).err().unwrap_or(0),
            ArmCommand::Gripper { opening_mm, .. } => {
                plant.world.set_gripper_target(f64::from(opening_mm));
                0
            }
        };
        let command_kind: CommandKind = command.kind();
        self.events.push(ArmEvent::Ack {
            command: command_kind,
            issued_ns: command.issued_ns(),
            written_ns: now_ns,
            status: ack_status(status | plant.arm.status_byte()),
        });
    }
}

impl Feed for LockstepFeed {
    fn next(&mut self, _controller: &Controller) -> Option<TickInputs<'_>> {
        if self.tick >= self.max_ticks {
            return None;
        }
        self.tick += 1;
        self.fresh = false;
        for _ in 0..SAMPLE_EVERY {
            let step = self.plant.step();
            let now = (step.t_s * 1e9).round() as u64;
            if let Some(counts) = step.counts {
                self.jaws = JawSample::pair_at(&counts, now).map(|s| [s]);
                self.fresh = true;
            }
            if let Some(g) = step.scale_g {
                self.log.scale.push((step.t_s, g));
            }
        }
        let now_ns = self.tick * TICK_NS;
        // `events` already holds the replies to last tick's commands.
        self.events.push(ArmEvent::Report {
            received_ns: now_ns,
            state: arm_state(self.plant.arm.state()),
            velocity_mode: is_velocity_mode(self.plant.arm.mode()),
            joint7_rad: self.plant.joints()[6],
        });
        if self.tick % 10 == 0 {
            let (error, warn) = self.plant.arm.err_warn();
            self.events.push(ArmEvent::ErrWarn {
                received_ns: now_ns,
                error,
                warn,
            });
        }
        let jaws: [&[JawSample]; 2] = if self.fresh {
            [&self.jaws[0], &self.jaws[1]]
        } else {
            [&[], &[]]
        };
        Some(TickInputs {
            now_ns,
            jaws,
            arm: &self.events,
            interrupt: false,
        })
    }

    fn apply(&mut self, _controller: &Controller, out: &TickOutputs) -> ControlFlow<()> {
        let now_ns = self.tick * TICK_NS;
        self.log.ticks.push(out.record);
        let world = &self.plant.world;
        self.truth
            .push((out.record.t_s, world.poured_g() + world.in_flight_g()));
        self.events.clear();
        if let Some(c) = out.command {
            self.pending.push_back(c);
        }
        while self.pending.len() > self.command_latency_ticks {
            let c = self.pending.pop_front().expect("non-empty");
            self.send(c, now_ns);
        }
        ControlFlow::Continue(())
    }
}

/// Pours with `controller` on `world` until the controller finishes or `cfg.max_s` passes.
///
/// Sets flush-to-zero on the calling thread, as the control thread does, so that both make
/// bit-identical PWP predictions (and it is 2x faster on the shipped model's subnormal
/// weights).
pub fn run(mut controller: Controller, world: World, cfg: &LockstepConfig) -> LockstepPour {
    robocap_rt::flush_denormals();
    let mut feed = LockstepFeed::new(world, cfg);
    robocap_controller::run(&mut controller, &mut feed);
    feed.finish(&mut controller)
}
