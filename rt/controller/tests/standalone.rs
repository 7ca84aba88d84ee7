//! The controller on its own: no PWP, no device, no simulator, just the crate, a stop rule
//! written here and a feed written here. What the main crate's tests check with the real PWP,
//! the rig and the simulator, these check with nothing but the controller's own types: a new
//! rule is a new type, a new driver a new feed.

#[path = "../../../tests/ideal_arm/mod.rs"]
mod ideal_arm;

use ideal_arm::IdealArm;
use robocap_controller::{
    run, step, ArmCommand, ArmEvent, ControlConfig, Controller, Decision, Fault, Feed, JawSample,
    Phase, PwpOutput, Reading, Reason, StopPlan, StopQuery, StopRule, TickInputs, TickOutputs,
    Window, TICK_NS,
};
use std::ops::ControlFlow;

/// A rule with a fixed flow: every window "pours" `dw_g`, and it rotates back once the
/// estimate (plus what a stall most likely holds) reaches the plan's stop weight.
struct ConstantFlow {
    dw_g: f32,
    /// Windows read, and whether `begin` saw the pour's resting window.
    reads: usize,
    rest: Option<f32>,
    /// Return a NaN from this read on.
    nan_after: Option<usize>,
}

impl ConstantFlow {
    fn new(dw_g: f32) -> ConstantFlow {
        ConstantFlow {
            dw_g,
            reads: 0,
            rest: None,
            nan_after: None,
        }
    }
}

impl StopRule for ConstantFlow {
    fn begin(&mut self, rest: &Window) {
        self.rest = Some(rest.iter().sum::<f32>() / rest.len() as f32);
    }

    fn read(&mut self, window: &Window, _phase: Phase, _tilt_deg: f32) -> Reading {
        // The tick hands the resting window over before the first read, and the windows are
        // the jaws' counts joined e0-e9 (the bench sends 600..609).
        assert!(self.rest.is_some(), "read before begin");
        assert_eq!(
            &window[..10],
            &core::array::from_fn::<f32, 10, _>(|e| 600.0 + e as f32)
        );
        self.reads += 1;
        let dw_g = match self.nan_after {
            Some(n) if self.reads > n => f32::NAN,
            _ => self.dw_g,
        };
        let out = PwpOutput {
            dw_g,
            o_start_s: 0.2,
            o_end_s: 0.3,
        };
        Reading {
            pwp: Some(out),
            not_finite: !out.is_finite(),
        }
    }

    fn decide(&mut self, q: &StopQuery) -> Decision {
        q.stop_weight_decision()
    }
}

/// Both boards every 10 ms on their own stamps, an arm that integrates the commanded wrist
/// velocity and acknowledges each command on the next tick. `stall` holds both jaws' samples
/// back over a range of ticks and delivers them all at its end, as a busy host does.
struct Bench {
    k: u64,
    arm: IdealArm,
    stall: std::ops::Range<u64>,
    held: [Vec<JawSample>; 2],
    jaws: [Vec<JawSample>; 2],
    events: Vec<ArmEvent>,
    commands: Vec<ArmCommand>,
    records: Vec<TickOutputs>,
    max_ticks: u64,
}

impl Bench {
    fn new() -> Bench {
        Bench {
            k: 0,
            arm: IdealArm::default(),
            stall: 0..0,
            held: Default::default(),
            jaws: Default::default(),
            events: Vec::new(),
            commands: Vec::new(),
            records: Vec::new(),
            max_ticks: 6_000,
        }
    }
}

impl Feed for Bench {
    fn next(&mut self, _c: &Controller) -> Option<TickInputs<'_>> {
        if self.k >= self.max_ticks {
            return None;
        }
        self.k += 1;
        let now = 3_600_000_000_000 + self.k * TICK_NS;
        let counts = core::array::from_fn(|e| 600 + e as u16);
        for (j, sample) in JawSample::pair_at(&counts, now).into_iter().enumerate() {
            self.held[j].push(sample);
            self.jaws[j].clear();
            if !self.stall.contains(&self.k) {
                self.jaws[j].append(&mut self.held[j]);
            }
        }
        self.events.clear();
        let (report, ack) = self.arm.tick(now);
        self.events.push(report);
        self.events.extend(ack);
        Some(TickInputs {
            now_ns: now,
            jaws: [&self.jaws[0], &self.jaws[1]],
            arm: &self.events,
            interrupt: false,
        })
    }

    fn apply(&mut self, _c: &Controller, out: &TickOutputs) -> ControlFlow<()> {
        self.arm.obey(out.command);
        self.commands.extend(out.command);
        self.records.push(*out);
        ControlFlow::Continue(())
    }
}

/// Forward ticks until the estimate reaches 3 g at 0.1 g per frame: the tick that starts the
/// pour reads nothing, then 30 frames.
const FORWARD_TICKS: usize = 30;

fn plan(stop_weight_g: f64) -> StopPlan {
    StopPlan {
        target_g: stop_weight_g,
        stop_weight_g,
        expected_overpour_g: 0.0,
        extrapolated: false,
    }
}

fn controller(rule: ConstantFlow, stop_weight_g: f64) -> Controller {
    Controller::new(
        ControlConfig::default(),
        plan(stop_weight_g),
        Box::new(rule),
    )
    .unwrap()
}

fn path(bench: &Bench) -> Vec<(Phase, Phase)> {
    bench
        .records
        .iter()
        .filter_map(|r| r.record.transition)
        .map(|t| (t.from, t.to))
        .collect()
}

#[test]
fn a_pour_runs_ready_forward_back_settling_done_and_stops_where_the_rule_says() {
    // 1 g per 0.1 s window, one window per 10 ms frame, each adding a tenth: 1 g per 0.1 s.
    let mut c = controller(ConstantFlow::new(1.0), 3.0);
    let mut bench = Bench::new();
    let outcome = run(&mut c, &mut bench);
    assert_eq!(outcome.phase, Phase::Done, "{:?}", c.transitions());
    assert_eq!(
        path(&bench),
        [
            (Phase::Ready, Phase::Forward),
            (Phase::Forward, Phase::Back),
            (Phase::Back, Phase::Settling),
            (Phase::Settling, Phase::Done)
        ]
    );
    // Rotate back on the frame that brings the estimate to 3 g: 30 frames of 0.1 g.
    let forward = bench
        .records
        .iter()
        .filter(|r| r.record.phase == Phase::Forward)
        .count();
    assert_eq!(
        forward, FORWARD_TICKS,
        "the 30th forward frame turns the wrist back"
    );
    let stop = outcome.estimate_at_stop_g.unwrap();
    assert!((stop - 3.0).abs() < 1e-9, "{stop}");
    // Forward at the configured speed, back at the configured speed, then zero once.
    let cfg = ControlConfig::default();
    let speeds: Vec<f64> = bench
        .commands
        .iter()
        .map(|c| match c {
            ArmCommand::Wrist { velocity_rad_s, .. } => f64::from(*velocity_rad_s).to_degrees(),
            other => panic!("{other:?}"),
        })
        .collect();
    assert!((speeds[0] - cfg.forward_deg_s).abs() < 1e-4, "{speeds:?}");
    assert!(
        speeds.iter().any(|v| (v + cfg.back_deg_s).abs() < 1e-4),
        "{speeds:?}"
    );
    assert_eq!(*speeds.last().unwrap(), 0.0);
}

#[test]
fn a_stalled_delivery_is_caught_up_and_the_rule_is_told_what_it_most_likely_holds() {
    // Both jaws silent for 150 ms around where the estimate crosses 3 g (frame 30 of Forward,
    // which begins at tick 51 after the 0.5 s ready wait): the rule decides on the
    // extrapolation, inside the stall.
    let mut c = controller(ConstantFlow::new(1.0), 3.0);
    let mut bench = Bench::new();
    bench.stall = 70..85;
    let outcome = run(&mut c, &mut bench);
    assert_eq!(outcome.phase, Phase::Done);
    let back = bench
        .records
        .iter()
        .find_map(|r| r.record.transition.filter(|t| t.from == Phase::Forward))
        .unwrap();
    match back.reason {
        Reason::StopWeight { extrapolated_g, .. } => {
            assert!(extrapolated_g > 0.0, "decided on the extrapolation")
        }
        other => panic!("{other}"),
    }
    assert!(
        outcome.lagging_ticks > 0 && outcome.max_lag_ms >= 50.0,
        "{outcome:?}"
    );
    // Every sample reached the window: none missing, none bridged.
    for jaw in outcome.jaws {
        assert_eq!((jaw.missed, jaw.bridged), (0, 0), "{jaw:?}");
    }
}

#[test]
fn one_step_at_a_time_reads_every_forward_frame_and_nothing_before() {
    // The rule asserts it got the resting window first and the jaws' counts in order.
    let mut c = controller(ConstantFlow::new(0.2), 1e6);
    let mut bench = Bench::new();
    bench.max_ticks = 80;
    while step(&mut c, &mut bench).is_some() {}
    assert_eq!(c.phase(), Phase::Forward);
    let forward: Vec<_> = bench
        .records
        .iter()
        .filter(|r| r.record.phase == Phase::Forward)
        .collect();
    // The tick that starts the pour reads nothing (its frame is the resting window's last);
    // every later one reads its frame and adds 0.2 g / 10.
    assert!(forward[0].record.pwp.is_none());
    assert!(forward[1..].iter().all(|r| r.record.pwp.is_some()));
    let expected = f64::from(0.2f32) / 10.0 * (forward.len() - 1) as f64;
    let got = c.outcome().final_estimate_g;
    assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
}

#[test]
fn a_non_finite_reading_rotates_back_and_aborts() {
    let mut rule = ConstantFlow::new(0.5);
    rule.nan_after = Some(5);
    let mut c = controller(rule, 1e6);
    let mut bench = Bench::new();
    let outcome = run(&mut c, &mut bench);
    assert_eq!(outcome.phase, Phase::Aborted);
    assert_eq!(outcome.fault, Some(Fault::ModelNotFinite));
    assert!(
        path(&bench).contains(&(Phase::Forward, Phase::Aborting)),
        "rotated back first: {:?}",
        path(&bench)
    );
    assert!(
        matches!(bench.commands.last(), Some(ArmCommand::Wrist { velocity_rad_s, .. }) if *velocity_rad_s == 0.0)
    );
}

/// A rule whose PWP reads 1 g per window for its first 40 windows and 3 g after (a flow of 10,
/// then 30 g/s), keeping the flow of every query it is asked.
struct FlowWatcher {
    reads: usize,
    flows: std::sync::Arc<std::sync::Mutex<Vec<f64>>>,
}

impl StopRule for FlowWatcher {
    fn begin(&mut self, _rest: &Window) {}

    fn read(&mut self, _window: &Window, _phase: Phase, _tilt_deg: f32) -> Reading {
        self.reads += 1;
        Reading {
            pwp: Some(PwpOutput {
                dw_g: if self.reads <= 40 { 1.0 } else { 3.0 },
                o_start_s: 0.2,
                o_end_s: 0.3,
            }),
            not_finite: false,
        }
    }

    fn decide(&mut self, q: &StopQuery) -> Decision {
        self.flows.lock().unwrap().push(q.flow_g_s);
        q.stop_weight_decision()
    }
}

#[test]
fn the_rule_sees_the_estimates_rise_over_the_last_two_tenths_of_a_second() {
    let flows = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let rule = FlowWatcher {
        reads: 0,
        flows: flows.clone(),
    };
    // 4 g at 0.1 g per frame for 40 frames, then 0.3 g per frame: 10 g at frame 60.
    let mut c = Controller::new(ControlConfig::default(), plan(10.0), Box::new(rule)).unwrap();
    let mut bench = Bench::new();
    let outcome = run(&mut c, &mut bench);
    assert_eq!(outcome.phase, Phase::Done);
    let flows = flows.lock().unwrap().clone();
    // The first query (the tick after the one that starts the pour) has one frame: 0.
    assert_eq!(flows[0], 0.0);
    // From two frames on, over what there is: 0.1 g per 10 ms.
    for (k, &f) in flows[1..40].iter().enumerate() {
        assert!((f - 10.0).abs() < 1e-9, "query {}: {f}", k + 1);
    }
    // Then the new flow enters the 0.2 s window frame by frame: 10 + 1 g/s per frame ...
    for k in 1..=20 {
        let f = flows[39 + k];
        assert!(
            (f - (10.0 + k as f64)).abs() < 1e-9,
            "{k} frames into 30 g/s: {f}"
        );
    }
    assert_eq!(flows.len(), 60, "10 g at the 60th frame");
    // ... and the stop records the flow it was decided at (30 g/s by then).
    let back = c
        .transitions()
        .iter()
        .find(|t| t.from == Phase::Forward)
        .unwrap();
    match back.reason {
        Reason::StopWeight { flow_g_s, .. } => {
            assert!((flow_g_s - 30.0).abs() < 1e-9, "{flow_g_s}");
            assert_eq!(outcome.flow_at_stop_g_s, Some(flow_g_s));
            assert!(back.reason.to_string().contains("at a flow of 30.0 g/s"));
        }
        other => panic!("{other}"),
    }
}
