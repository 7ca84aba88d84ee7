//! The control tick and its state machine: whole pours in virtual time on the simulator, and
//! every fault the tick detects, fed through its inputs exactly as the I/O threads would.

use robocap::feed::lockstep::{self, LockstepConfig};
mod ideal_arm;

use ideal_arm::IdealArm;
use robocap::io::arm::ack_status;
use robocap::pwp::{PwpModel, PwpPredictor};
use robocap::sim::{Substance, World, WorldConfig};
use robocap::stop::{owe_controller, OweCalibration};
use robocap_controller::{
    ArmCommand, ArmEvent, ArmState, CommandKind, ControlConfig, Controller, Fault, JawSample,
    Phase, Reason, Refusal, TickInputs, TickOutputs, TICK_NS,
};
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::OnceLock;

fn model() -> PwpModel {
    static MODEL: OnceLock<PwpModel> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            PwpModel::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("models/pwp.safetensors"))
                .expect("the shipped PWP loads")
        })
        .clone()
}

fn controller(cfg: ControlConfig, substance: &str, stop_g: f64) -> Controller {
    let model = model();
    let row = model.card.substance_row(substance).unwrap();
    let plan = OweCalibration::new(substance, [0.0; 3])
        .plan(stop_g)
        .unwrap();
    owe_controller(cfg, plan, PwpPredictor::new(model, 1), row).unwrap()
}

fn world(substance: &str, seed: u64) -> World {
    World::new(WorldConfig {
        substance: substance.parse::<Substance>().unwrap(),
        seed,
        ..WorldConfig::default()
    })
}

fn reasons(pour: &lockstep::LockstepPour) -> Vec<(Phase, Phase, Reason)> {
    pour.log
        .ticks
        .iter()
        .filter_map(|t| t.transition)
        .map(|t| (t.from, t.to, t.reason))
        .collect()
}

#[test]
fn a_lockstep_pour_stops_at_the_stop_weight_and_returns_upright() {
    let pour = lockstep::run(
        controller(ControlConfig::default(), "water", 60.0),
        world("water", 3),
        &LockstepConfig::default(),
    );
    let path: Vec<(Phase, Phase)> = reasons(&pour).iter().map(|r| (r.0, r.1)).collect();
    assert_eq!(
        path,
        [
            (Phase::Ready, Phase::Forward),
            (Phase::Forward, Phase::Back),
            (Phase::Back, Phase::Settling),
            (Phase::Settling, Phase::Done)
        ]
    );
    let o = pour.outcome;
    assert_eq!(o.phase, Phase::Done);
    assert!(o.fault.is_none());
    let at_stop = o.estimate_at_stop_g.unwrap();
    assert!((60.0..62.0).contains(&at_stop), "stopped at {at_stop}");
    assert!(matches!(reasons(&pour)[1].2, Reason::StopWeight { .. }));
    // Something was poured, less than the fill, and the wrist is upright again.
    assert!(pour.true_g > 10.0 && pour.true_g < 150.0, "{}", pour.true_g);
    let last = pour.log.ticks.last().unwrap();
    assert!(last.tilt_deg.abs() <= 1.5, "{}", last.tilt_deg);
    // The estimate is frozen once rotate-back begins.
    assert_eq!(o.final_estimate_g, at_stop);
    // Every record of the moving phases commands the wrist.
    assert!(pour
        .log
        .ticks
        .iter()
        .filter(|t| t.phase == Phase::Forward)
        .all(|t| t.command_deg_s > 8.9));
}

#[test]
fn the_maximum_angle_and_the_time_limit_start_rotate_back() {
    let cfg = ControlConfig {
        max_angle_deg: 40.0,
        ..ControlConfig::default()
    };
    let pour = lockstep::run(
        controller(cfg, "rice", 500.0),
        world("rice", 1),
        &LockstepConfig::default(),
    );
    let r = reasons(&pour);
    match r[1].2 {
        Reason::MaxAngle { tilt_deg } => assert!((40.0..42.0).contains(&tilt_deg), "{tilt_deg}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(pour.outcome.phase, Phase::Done);

    let cfg = ControlConfig {
        pour_time_limit_s: 2.0,
        ..ControlConfig::default()
    };
    let pour = lockstep::run(
        controller(cfg, "rice", 500.0),
        world("rice", 1),
        &LockstepConfig::default(),
    );
    match reasons(&pour)[1].2 {
        Reason::TimeLimit { seconds } => assert!((2.0..2.05).contains(&seconds), "{seconds}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn an_arm_error_mid_pour_stops_the_arm_where_it_is() {
    let cfg = LockstepConfig {
        arm_faults: robocap::rig::ArmFaults {
            error_code: Some(31),
            error_after_motion_s: 1.0,
            ..Default::default()
        },
        ..LockstepConfig::default()
    };
    let pour = lockstep::run(
        controller(ControlConfig::default(), "water", 60.0),
        world("water", 0),
        &cfg,
    );
    assert_eq!(pour.outcome.phase, Phase::Aborted);
    // The stopped state (from the 10 ms report) or the code (from the 100 ms error poll),
    // whichever comes first; the code reaches the outcome either way.
    assert!(
        matches!(
            pour.outcome.fault,
            Some(
                Fault::ArmError { code: 31 }
                    | Fault::ArmState {
                        state: ArmState::Stopped
                    }
            )
        ),
        "{:?}",
        pour.outcome.fault
    );
    assert_eq!(pour.outcome.arm_error, 31);
    assert!(
        pour.log.ticks.last().unwrap().tilt_deg > 5.0,
        "stopped where it was"
    );
}

/// Where the synthetic clock starts: hours into the machine's uptime, like CLOCK_MONOTONIC.
const EPOCH_NS: u64 = 7_200 * 1_000_000_000;

/// A synthetic rig for the tick, fed through [`robocap_controller::Feed`] like every other
/// driver: both jaws deliver noisy counts every tick, the arm reports in velocity mode and
/// integrates the commanded wrist velocity. Each tick's inputs may be edited before the
/// controller sees them.
struct Feed {
    /// This tick's inputs, as built (and edited) by [`Feed::tick`].
    jaws: [Vec<JawSample>; 2],
    arm: Vec<ArmEvent>,
    interrupt: bool,
    now: u64,
    k: u64,
    /// The arm, doing what it is told.
    arm_model: IdealArm,
    counts: [u16; 10],
    /// Recorded frames to deliver instead of the synthetic counts (one per tick).
    rows: Option<Vec<[u16; 10]>>,
}

impl Feed {
    fn new() -> Feed {
        Feed {
            jaws: Default::default(),
            arm: Vec::new(),
            interrupt: false,
            now: 0,
            k: 0,
            arm_model: IdealArm::default(),
            counts: [600, 760, 790, 630, 860, 680, 700, 720, 560, 680],
            rows: None,
        }
    }

    /// A feed that delivers a real recorded pour's frames, if the recordings are here.
    fn recorded(trial: &str) -> Option<Feed> {
        let root = std::env::var_os("ROBOCAP_REAL_DATA")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| {
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/robocap-pours-2023")
            });
        if !root.join("dataset.json").is_file() {
            assert!(std::env::var_os("CI").is_none(), "real dataset not found");
            eprintln!("SKIPPED: real dataset not found");
            return None;
        }
        let t = robocap::dataset::Trial::load(&root.join("trials").join(trial)).unwrap();
        let rows = t
            .capacitance
            .counts
            .iter()
            .map(|r| r.map(|c| c as u16))
            .collect();
        Some(Feed {
            rows: Some(rows),
            ..Feed::new()
        })
    }

    fn jaw(&self, jaw: usize, now: u64) -> JawSample {
        JawSample {
            jaw: jaw as u8,
            counts: core::array::from_fn(|i| {
                let e = jaw * 5 + i;
                match &self.rows {
                    Some(rows) => rows[(self.k as usize).min(rows.len() - 1)][e],
                    None => self.counts[e] + ((self.k * 7 + e as u64 * 3) % 5) as u16,
                }
            }),
            micros: (now / 1000) as u32,
            received_ns: now,
            missed_before: 0,
        }
    }

    /// One tick; `edit` may change what arrives.
    fn tick(
        &mut self,
        c: &mut Controller,
        edit: impl FnOnce(&mut [Vec<JawSample>; 2], &mut Vec<ArmEvent>, &mut bool),
    ) -> TickOutputs {
        self.k += 1;
        // Far from 0, as the monotonic clock is.
        let now = EPOCH_NS + self.k * TICK_NS;
        self.jaws = [vec![self.jaw(0, now)], vec![self.jaw(1, now)]];
        let (report, ack) = self.arm_model.tick(now);
        self.arm = vec![report];
        self.arm.extend(ack);
        self.interrupt = false;
        self.now = now;
        edit(&mut self.jaws, &mut self.arm, &mut self.interrupt);
        let (out, _) = robocap_controller::step(c, self).expect("a scripted feed never runs out");
        out
    }
}

impl robocap_controller::Feed for Feed {
    fn next(&mut self, _c: &Controller) -> Option<TickInputs<'_>> {
        Some(TickInputs {
            now_ns: self.now,
            jaws: [&self.jaws[0], &self.jaws[1]],
            arm: &self.arm,
            interrupt: self.interrupt,
        })
    }

    fn apply(&mut self, _c: &Controller, out: &TickOutputs) -> ControlFlow<()> {
        self.arm_model.obey(out.command);
        ControlFlow::Continue(())
    }
}

impl Feed {
    /// Ticks until the pour is in Forward, then `n` more.
    fn pour_for(&mut self, c: &mut Controller, n: usize) {
        for _ in 0..200 {
            if c.phase() == Phase::Forward {
                break;
            }
            self.tick(c, |_, _, _| {});
        }
        assert_eq!(c.phase(), Phase::Forward);
        for _ in 0..n {
            self.tick(c, |_, _, _| {});
        }
        assert_eq!(c.phase(), Phase::Forward, "still pouring");
    }
}

fn pouring() -> (Controller, Feed) {
    let mut c = controller(ControlConfig::default(), "water", 500.0);
    let mut f = Feed::new();
    f.pour_for(&mut c, 50);
    (c, f)
}

/// Runs until the pour ends (at most 20 s), returning the commands seen.
fn finish(
    c: &mut Controller,
    f: &mut Feed,
    mut edit: impl FnMut(&mut [Vec<JawSample>; 2]),
) -> Vec<ArmCommand> {
    let mut commands = Vec::new();
    for _ in 0..2000 {
        if c.is_finished() {
            break;
        }
        let out = f.tick(c, |j, _, _| edit(j));
        commands.extend(out.command);
    }
    assert!(c.is_finished(), "phase {:?}", c.phase());
    commands
}

#[test]
fn a_silent_jaw_rotates_back_and_aborts_with_the_jaw_named() {
    let (mut c, mut f) = pouring();
    let commands = finish(&mut c, &mut f, |j| j[1].clear());
    let o = c.outcome();
    assert_eq!(o.phase, Phase::Aborted);
    match o.fault {
        Some(Fault::JawSilent { jaw: 1, silent_ms }) => {
            assert!((400.0..=420.0).contains(&silent_ms), "{silent_ms}")
        }
        other => panic!("{other:?}"),
    }
    // It rotated back (negative velocity) and never stopped the arm by set_state(4).
    assert!(commands
        .iter()
        .any(|c| matches!(c, ArmCommand::Wrist { velocity_rad_s, .. } if *velocity_rad_s < 0.0)));
    assert!(!commands
        .iter()
        .any(|c| matches!(c, ArmCommand::Stop { .. })));
    assert!(
        f.arm_model.joint7.to_degrees().abs() <= 1.5,
        "{}",
        f.arm_model.joint7.to_degrees()
    );
    let t = c.transitions();
    assert_eq!(t[t.len() - 2].to, Phase::Aborting);
    assert_eq!(t[t.len() - 1].to, Phase::Aborted);
}

#[test]
fn implausible_counts_abort_the_pour() {
    let (mut c, mut f) = pouring();
    finish(&mut c, &mut f, |j| j[0][0].counts[2] = 65_535);
    assert_eq!(
        c.outcome().fault,
        Some(Fault::CountsOutOfRange {
            electrode: 2,
            count: 65_535
        })
    );

    let (mut c, mut f) = pouring();
    finish(&mut c, &mut f, |j| j[1][0].counts[3] = 777);
    match c.outcome().fault {
        Some(Fault::ElectrodeStuck {
            electrode: 8,
            count: 777,
            seconds,
        }) => assert!((1.5..1.6).contains(&seconds), "{seconds}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn arm_faults_stop_the_arm_at_once() {
    type Edit = fn(&mut Vec<ArmEvent>, u64);
    type Expected = fn(Fault) -> bool;
    let cases: [(&str, Edit, Expected); 5] = [
        (
            "stalled",
            |a, _| a.retain(|e| !matches!(e, ArmEvent::Ack { .. })),
            |f| matches!(f, Fault::ArmStalled { unacknowledged_ms } if (250.0..=270.0).contains(&unacknowledged_ms)),
        ),
        (
            "error",
            |a, now| {
                a.push(ArmEvent::ErrWarn {
                    received_ns: now,
                    error: 22,
                    warn: 0,
                })
            },
            |f| f == Fault::ArmError { code: 22 },
        ),
        (
            "state",
            |a, now| {
                a[0] = ArmEvent::Report {
                    received_ns: now,
                    state: ArmState::Stopped,
                    velocity_mode: true,
                    joint7_rad: 0.1,
                }
            },
            |f| {
                f == Fault::ArmState {
                    state: ArmState::Stopped,
                }
            },
        ),
        (
            "disconnected",
            |a, now| {
                a.push(ArmEvent::Disconnected {
                    at_ns: now,
                    command_port: true,
                })
            },
            |f| f == Fault::ArmDisconnected { command_port: true },
        ),
        (
            "rejected",
            |a, now| {
                a.push(ArmEvent::Ack {
                    command: CommandKind::Wrist,
                    issued_ns: now,
                    written_ns: now,
                    // The not-ready bit, as the arm thread decodes it.
                    status: ack_status(0x10),
                })
            },
            |f| {
                f == Fault::CommandRejected {
                    command: CommandKind::Wrist,
                    refusal: Refusal::NotReady,
                }
            },
        ),
    ];
    for (name, edit, expected) in cases {
        let (mut c, mut f) = pouring();
        let mut last = None;
        for _ in 0..100 {
            let now = EPOCH_NS + (f.k + 1) * TICK_NS;
            let out = f.tick(&mut c, |_, a, _| edit(a, now));
            if c.is_finished() {
                last = Some(out);
                break;
            }
        }
        let out = last.unwrap_or_else(|| panic!("{name}: never finished"));
        let fault = c.outcome().fault.unwrap();
        assert!(expected(fault), "{name}: {fault:?}");
        assert_eq!(c.phase(), Phase::Aborted, "{name}");
        assert!(
            matches!(out.command, Some(ArmCommand::Stop { .. })),
            "{name}: {:?}",
            out.command
        );
    }
}

#[test]
fn an_interrupt_rotates_back_and_a_warning_is_not_a_refusal() {
    let (mut c, mut f) = pouring();
    // A warning bit on an acknowledged command is not a fault.
    for _ in 0..10 {
        let now = EPOCH_NS + (f.k + 1) * TICK_NS;
        f.tick(&mut c, |_, a, _| {
            a.push(ArmEvent::Ack {
                command: CommandKind::Wrist,
                issued_ns: now,
                written_ns: now,
                // The warning bit, as the arm thread decodes it.
                status: ack_status(0x20),
            })
        });
    }
    assert_eq!(c.phase(), Phase::Forward);
    f.tick(&mut c, |_, _, i| *i = true);
    assert_eq!(c.phase(), Phase::Aborting);
    finish(&mut c, &mut f, |_| {});
    assert_eq!(c.outcome().fault, Some(Fault::Interrupted));
}

/// A pour with the shipped PWP after `poison` set one of its parameters, past the 0.5 s ready
/// wait and 0.3 s of pouring: the model runs from the first forward tick.
fn pour_with_poisoned_model(poison: impl FnOnce(&mut PwpModel)) -> (Controller, Feed) {
    let mut model = model();
    poison(&mut model);
    let row = model.card.substance_row("water").unwrap();
    let plan = OweCalibration::new("water", [0.0; 3]).plan(500.0).unwrap();
    let mut c = owe_controller(
        ControlConfig::default(),
        plan,
        PwpPredictor::new(model, 1),
        row,
    )
    .unwrap();
    let mut f = Feed::new();
    for _ in 0..80 {
        f.tick(&mut c, |_, _, _| {});
    }
    (c, f)
}

#[test]
fn a_model_that_outputs_nan_is_a_fault_not_a_zero() {
    let (mut c, mut f) = pour_with_poisoned_model(|m| {
        let n = m.mlp.params().len();
        m.mlp.params_mut()[n - 1] = f32::NAN; // the last output bias
    });
    assert_eq!(c.outcome().fault, Some(Fault::ModelNotFinite));
    finish(&mut c, &mut f, |_| {});
    assert_eq!(c.phase(), Phase::Aborted);
}

#[test]
fn a_nan_inside_a_residual_block_faults_the_tick() {
    // Inference's ReLU must keep a NaN (as training's does), not read it as 0.
    let (c, _) = pour_with_poisoned_model(|m| {
        let offset = m
            .mlp
            .spec()
            .tensors()
            .into_iter()
            .find(|t| t.name == "linears.3.bias")
            .expect("a residual block")
            .offset;
        m.mlp.params_mut()[offset + 7] = f32::NAN;
    });
    assert_eq!(c.outcome().fault, Some(Fault::ModelNotFinite));
}

#[test]
fn sensors_that_never_arrive_end_in_not_ready() {
    let mut c = controller(ControlConfig::default(), "water", 60.0);
    let mut f = Feed::new();
    let mut commands = Vec::new();
    for _ in 0..400 {
        let out = f.tick(&mut c, |j, _, _| j[0].clear());
        commands.extend(out.command);
        if c.is_finished() {
            break;
        }
    }
    assert_eq!(c.phase(), Phase::Aborted);
    assert_eq!(
        c.outcome().fault,
        Some(Fault::NotReady {
            jaws_ready: [false, true],
            arm_ready: true
        })
    );
    assert!(commands
        .iter()
        .all(|c| !matches!(c, ArmCommand::Wrist { velocity_rad_s, .. } if *velocity_rad_s > 0.0)));
}

/// A simulated water pour to 60 g (no overpour) by a PWP of `card` with random weights drawn
/// from `weights_seed`: the model, its water row, the pour and the tick that began Forward.
fn pour_with_random_weights(
    card: robocap::pwp::PwpCard,
    weights_seed: u64,
    world_seed: u64,
) -> (PwpModel, usize, lockstep::LockstepPour, usize) {
    card.validate().unwrap();
    let mlp = robocap::nn::ResidualMlp::init(
        card.architecture,
        &mut robocap::rng::Rng::seed_from_u64(weights_seed),
    );
    let model = PwpModel { mlp, card };
    let row = model.card.substance_row("water").unwrap();
    let plan = OweCalibration::new("water", [0.0; 3]).plan(60.0).unwrap();
    let c = owe_controller(
        ControlConfig::default(),
        plan,
        PwpPredictor::new(model.clone(), 1),
        row,
    )
    .unwrap();
    let pour = lockstep::run(c, world("water", world_seed), &LockstepConfig::default());
    let start = pour
        .log
        .ticks
        .iter()
        .position(|t| t.phase == Phase::Forward)
        .expect("the pour started");
    (model, row, pour, start)
}

#[test]
fn a_rest_referenced_pwp_reads_every_window_against_the_window_before_the_tilt() {
    // The shipped model's card and shape, reading the resting level too (random weights: the
    // test is about what the network is fed, not what it says).
    let mut card = model().card;
    card.kind.input_reference = robocap::pwp::InputReference::Rest {
        levels: Some(robocap::pwp::Normalization {
            mean: card.kind.normalization.mean.clone(),
            std: vec![20.0; 10],
        }),
    };
    card.kind.normalization.mean = vec![0.0; 10];
    card.kind.context = Default::default();
    card.architecture.inputs = 100 + 10;
    let (model, row, pour, start) = pour_with_random_weights(card, 3, 5);
    let ticks = &pour.log.ticks;
    let window = |end: usize| -> Vec<f32> {
        ticks[end - 9..=end]
            .iter()
            .flat_map(|t| t.counts.map(f32::from))
            .collect()
    };
    // The start tick's own window (its frame included) is the resting level.
    let rest = robocap::pwp::rest_level(&window(start));
    let mut reference = PwpPredictor::new(model.clone(), 1);
    reference.set_rest_level(&rest);
    let mut checked = 0;
    for (k, tick) in ticks.iter().enumerate().skip(start) {
        let (Some(out), Phase::Forward) = (tick.pwp, tick.phase) else {
            continue;
        };
        assert_eq!(reference.predict(&window(k), row), out, "tick {k}");
        checked += 1;
    }
    assert!(checked > 100, "only {checked} forward ticks");
    // Read against a different level, the same windows give different grams: the level matters.
    let mut shifted = PwpPredictor::new(model, 1);
    shifted.set_rest_level(&rest.map(|r| r + 20.0));
    let k = start + 50;
    assert_ne!(shifted.predict(&window(k), row), ticks[k].pwp.unwrap());
}

#[test]
fn a_pwp_with_wrist_and_history_reads_live_what_it_reads_offline() {
    // Rest-referenced counts without levels, the wrist angle and five 0.1 s blocks of
    // history (random weights): every forward tick's output must be the model's output on
    // the context built offline from the same frames, by the function the trainer uses.
    use robocap::pwp::context::recorded_context;
    use robocap::pwp::{HistorySpec, InputContext, ScalarNorm, WindowContext};
    let mut card = model().card;
    card.kind.input_reference = robocap::pwp::InputReference::Rest { levels: None };
    card.kind.normalization.mean = vec![0.0; 10];
    card.kind.context = InputContext {
        wrist_deg: Some(ScalarNorm {
            mean: 60.0,
            std: 30.0,
        }),
        history: Some(HistorySpec {
            blocks: 5,
            block_samples: 10,
        }),
    };
    card.architecture.inputs = 100 + 1 + 5 * 10;
    let (model, row, pour, start) = pour_with_random_weights(card, 4, 6);
    let ticks = &pour.log.ticks;
    // The pour's samples from the resting window on, as a recording would hold them.
    let counts: Vec<f32> = ticks[start - 9..]
        .iter()
        .flat_map(|t| t.counts.map(f32::from))
        .collect();
    let rest = robocap::pwp::rest_level(&counts[..100]);
    let mut reference = PwpPredictor::new(model.clone(), 1);
    reference.set_rest_level(&rest);
    let mut ctx = WindowContext::at_rest(&rest);
    let (mut checked, mut tilted) = (0, false);
    for (k, tick) in ticks.iter().enumerate().skip(start + 1) {
        let (Some(out), Phase::Forward) = (tick.pwp, tick.phase) else {
            continue;
        };
        let first = k - 9 - (start - 9);
        recorded_context(
            &model.card.kind.context,
            &counts,
            first,
            tick.tilt_deg as f32,
            &rest,
            &mut ctx,
        );
        let window = &counts[first * 10..(first + 10) * 10];
        assert_eq!(reference.predict_with(window, &ctx, row), out, "tick {k}");
        tilted |= tick.tilt_deg > 2.0;
        checked += 1;
    }
    assert!(checked > 100 && tilted, "only {checked} forward ticks");
    // The context matters: the same window read upright and at rest says something else.
    let k = start + 80;
    let first = k - 9 - (start - 9);
    let upright = WindowContext::at_rest(&rest);
    let window = &counts[first * 10..(first + 10) * 10];
    assert_ne!(
        reference.predict_with(window, &upright, row),
        ticks[k].pwp.unwrap()
    );
}

#[test]
fn an_arm_that_stops_reporting_is_rotated_back_by_dead_reckoning() {
    let (mut c, mut f) = pouring();
    let tilt_before = f.arm_model.joint7.to_degrees();
    assert!(tilt_before > 3.0, "{tilt_before}");
    let mut commands = Vec::new();
    for _ in 0..2000 {
        if c.is_finished() {
            break;
        }
        // Reports stop; acknowledgements go on (the command port is fine).
        let out = f.tick(&mut c, |_, a, _| {
            a.retain(|e| !matches!(e, ArmEvent::Report { .. }))
        });
        commands.extend(out.command);
    }
    assert_eq!(c.phase(), Phase::Aborted);
    match c.outcome().fault {
        Some(Fault::ArmSilent { silent_ms }) => {
            assert!((300.0..=320.0).contains(&silent_ms), "{silent_ms}")
        }
        other => panic!("{other:?}"),
    }
    assert!(!commands
        .iter()
        .any(|c| matches!(c, ArmCommand::Stop { .. })));
    // The feed's wrist integrates exactly what was commanded, so the reckoning brings it back.
    assert!(
        f.arm_model.joint7.to_degrees().abs() <= 1.5,
        "{}",
        f.arm_model.joint7.to_degrees()
    );
}

#[test]
fn a_wrist_off_upright_refuses_the_pour_before_moving() {
    let mut c = controller(ControlConfig::default(), "water", 60.0);
    let mut f = Feed::new();
    f.arm_model.joint7 = 10f32.to_radians();
    let mut commands = Vec::new();
    for _ in 0..400 {
        let out = f.tick(&mut c, |_, _, _| {});
        commands.extend(out.command);
        if c.is_finished() {
            break;
        }
    }
    assert_eq!(c.phase(), Phase::Aborted);
    let fault = c.outcome().fault.unwrap();
    assert!(
        matches!(fault, Fault::NotUpright { tilt_deg, .. } if (9.9..10.1).contains(&tilt_deg)),
        "{fault:?}"
    );
    assert!(fault.is_refusal());
    assert!(fault.to_string().contains("robocap home"), "{fault}");
    assert!(commands
        .iter()
        .all(|c| matches!(c, ArmCommand::Wrist { velocity_rad_s, .. } if *velocity_rad_s == 0.0)));
    // Within the tolerance it pours, and tilts are measured from upright, not from the start.
    let mut c = controller(ControlConfig::default(), "water", 500.0);
    let mut f = Feed::new();
    f.arm_model.joint7 = 1.5f32.to_radians();
    f.pour_for(&mut c, 10);
    let out = f.tick(&mut c, |_, _, _| {});
    assert!((out.record.tilt_deg - f.arm_model.joint7.to_degrees() as f64).abs() < 0.2);
}

/// The estimate after `ticks` forward ticks, with jaw 1's samples from tick `from` on held
/// back for `hold` ticks and then delivered at once (their stamps as sampled).
fn estimate_with_stall(from: u64, hold: u64, ticks: u64) -> (f64, robocap_controller::Outcome) {
    let (mut c, mut f) = pouring();
    let mut held: Vec<JawSample> = Vec::new();
    let start = f.k;
    for _ in 0..ticks {
        let k = f.k + 1 - start;
        f.tick(&mut c, |j, _, _| {
            if (from..from + hold).contains(&k) {
                held.append(&mut j[1]);
            } else if k == from + hold {
                held.append(&mut j[1]);
                j[1] = std::mem::take(&mut held);
            }
        });
        assert_eq!(
            c.phase(),
            Phase::Forward,
            "tick {k}: {:?}",
            c.outcome().fault
        );
    }
    (c.outcome().final_estimate_g, c.outcome())
}

#[test]
fn a_late_but_complete_delivery_is_caught_up_and_costs_no_accuracy() {
    let (clean, _) = estimate_with_stall(0, 0, 120);
    // 250 ms of jaw 1's frames held back, then delivered in one burst.
    let (stalled, o) = estimate_with_stall(20, 25, 120);
    assert_eq!(o.fault, None);
    assert_eq!(o.jaws[1].bridged, 0, "every frame arrived, none bridged");
    assert!(
        o.max_lag_ms >= 230.0 && o.max_lag_ms <= 260.0,
        "{}",
        o.max_lag_ms
    );
    assert!(
        (stalled - clean).abs() < 1e-9,
        "caught up from the stamps: {stalled} vs {clean}"
    );
}

#[test]
fn garbage_samples_are_bridged_gaps_and_a_run_of_them_is_a_fault() {
    let (mut c, mut f) = pouring();
    // Every 20th sample of jaw 0 is garbage: out of range, or in range but far off.
    for n in 0..200u64 {
        f.tick(&mut c, |j, _, _| match n % 20 {
            3 => j[0][0].counts[2] = 65_535,
            13 => j[0][0].counts[0] += 160,
            _ => {}
        });
        assert!(!c.is_finished(), "tick {n}: {:?}", c.outcome().fault);
    }
    let o = c.outcome();
    assert_eq!(o.jaws[0].rejected, 20);
    assert_eq!(o.jaws[0].bridged, 20);
    assert_eq!(c.phase(), Phase::Forward);

    // A jaw that keeps lying for more than `max_gap_s` (0.1 s) is a fault.
    let (mut c, mut f) = pouring();
    for n in 0..20u64 {
        f.tick(&mut c, |j, _, _| {
            if n >= 5 {
                j[0][0].counts[1] = 9_000 + (n as u16 % 2) * 3_000;
            }
        });
    }
    assert!(
        matches!(
            c.outcome().fault,
            Some(Fault::CountsImplausible {
                electrode: 1,
                frames: 11,
                ..
            })
        ),
        "{:?}",
        c.outcome().fault
    );
}

/// A real water pour through the tick with `stop_g`, jaw 1 stalled over ticks `stall` (its
/// samples held and delivered at once when it ends): the tick that left Forward, and why.
fn recorded_pour(stop_g: f64, stall: std::ops::Range<u64>) -> Option<(u64, Reason, Vec<f64>)> {
    let mut f = Feed::recorded("water-03")?;
    let mut c = controller(ControlConfig::default(), "water", stop_g);
    let mut held = Vec::new();
    let mut estimates = Vec::new();
    for _ in 0..1500 {
        let k = f.k + 1;
        f.tick(&mut c, |j, _, _| {
            if stall.contains(&k) {
                held.append(&mut j[1]);
            } else if k == stall.end {
                held.append(&mut j[1]);
                j[1] = std::mem::take(&mut held);
            }
        });
        estimates.push(c.outcome().final_estimate_g);
        if c.phase() != Phase::Forward && c.phase() != Phase::Ready {
            let t = *c.transitions().iter().find(|t| t.from == Phase::Forward)?;
            return Some((k, t.reason, estimates));
        }
    }
    None
}

#[test]
fn a_stop_that_falls_inside_a_stall_is_decided_on_the_extrapolated_estimate() {
    // Without a stall: where the estimate of a real pour crosses 60 g.
    let Some((clean, _, estimates)) = recorded_pour(60.0, 0..0) else {
        return;
    };
    assert!(estimates.last().unwrap() >= &60.0);
    // Jaw 1 silent for 300 ms around that moment: the stop does not wait for the data.
    let stall = clean - 15..clean + 15;
    let (stopped, reason, _) = recorded_pour(60.0, stall.clone()).expect("rotated back");
    assert!(
        stall.contains(&stopped),
        "decided at tick {stopped}, stall {stall:?}"
    );
    assert!(
        stopped.abs_diff(clean) <= 5,
        "decided at tick {stopped}, without the stall at {clean}"
    );
    match reason {
        Reason::StopWeight { extrapolated_g, .. } => assert!(extrapolated_g > 0.0),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_sensor_fault_after_rotate_back_is_kept_but_does_not_abort() {
    let cfg = ControlConfig {
        max_angle_deg: 3.0,
        ..ControlConfig::default()
    };
    let mut c = controller(cfg, "water", 500.0);
    let mut f = Feed::new();
    for _ in 0..200 {
        f.tick(&mut c, |_, _, _| {});
        if c.phase() == Phase::Back {
            break;
        }
    }
    assert_eq!(c.phase(), Phase::Back);
    finish(&mut c, &mut f, |j| j[1].clear());
    let o = c.outcome();
    assert_eq!(o.phase, Phase::Done);
    assert!(
        matches!(o.late_fault, Some(Fault::JawSilent { jaw: 1, .. })),
        "{:?}",
        o.late_fault
    );
}
