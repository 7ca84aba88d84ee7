//! Whole pours on the virtual rig through the real I/O code (pty Teensys and scale, the xArm
//! protocol on loopback TCP, the pinned loop): a pour that lands near its target, and every
//! injected fault ending in a safe stop with the right reason and the trial kept.

use robocap::dataset::Trial;
use robocap::live::session::{run_pour, PourJob, PourReport};
use robocap::rig::virtual_rig_setup;
use robocap::rig::{Rig, RigConfig, RigHandle, Window, WorldSettings};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

struct Poured {
    report: PourReport,
    trial: Trial,
    /// The rig's truth after the pour: wrist angle (deg) and velocity (rad/s), arm state.
    wrist_deg: f64,
    wrist_velocity: f64,
    _out: tempfile::TempDir,
}

/// One rig at a time: each runs real-time threads, and two at once on a 2-core CI machine in
/// the unoptimized test build measure the machine, not the controller.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn pour(mut cfg: RigConfig, substance: &str, target_g: f64, seed: u64) -> Poured {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    cfg.seed = seed;
    cfg.world = WorldSettings {
        substance: Some(substance.into()),
        seed: Some(seed),
        ..cfg.world
    };
    let rig: RigHandle = Rig::start(cfg).expect("rig starts");
    let out = tempfile::tempdir().unwrap();
    let mut setup = virtual_rig_setup(
        &rig,
        Path::new(env!("CARGO_MANIFEST_DIR")),
        out.path().join("runs"),
    );
    // The default jaw timeout (0.4 s) is long enough that a shared CI machine's stalls of tens
    // of ms are caught up, not faults; tests/control_tick.rs tests it exactly.
    setup.control = robocap_controller::ControlConfig::default();
    let job = PourJob {
        target_g,
        substance: substance.into(),
        fill_g: Some(150.0),
        id: Some(format!("test-{substance}-{seed}")),
        stop_at_estimate_g: None,
    };
    let truth = || {
        let t = rig.truth();
        t.poured_g + t.in_flight_g
    };
    let report = run_pour(&setup, &job, Arc::new(AtomicBool::new(false)), Some(&truth))
        .unwrap_or_else(|e| panic!("pour: {e:#}"));
    // Let the arm's last command run out before reading where it stopped.
    std::thread::sleep(std::time::Duration::from_millis(150));
    let t = rig.truth();
    rig.stop().unwrap();
    let trial = Trial::load(report.trial_dir.as_ref().expect("a trial was kept"))
        .expect("the trial is a valid robocap-dataset/1 trial");
    Poured {
        report,
        trial,
        wrist_deg: t.wrist_angle_rad.to_degrees(),
        wrist_velocity: t.wrist_velocity_rad_s,
        _out: out,
    }
}

/// The recorded trial says how it ended, and holds the ticks up to that point.
fn assert_recorded(p: &Poured, outcome: &str, fault_kind: Option<&str>) {
    let meta = &p.trial.meta;
    assert_eq!(meta.extra["outcome"], outcome, "{:?}", meta.extra);
    match fault_kind {
        Some(kind) => assert_eq!(meta.extra["fault"]["kind"], kind, "{:?}", meta.extra),
        None => assert!(!meta.extra.contains_key("fault")),
    }
    let ticks = p.report.latency.ticks as usize;
    let rows = p.trial.capacitance.len();
    // One row per frame the boards sampled: as many as ticks when both jaws kept delivering;
    // a jaw that went silent stops the rows while the wrist rotates back.
    assert!(
        rows > 50 && rows <= ticks + 20,
        "{rows} rows for {ticks} ticks"
    );
    if outcome == "done" {
        assert!(rows + 20 >= ticks, "{rows} rows for {ticks} ticks");
    }
    let transitions = meta.extra["transitions"].as_array().unwrap();
    assert!(transitions.len() >= 2, "{transitions:?}");
    assert!(
        p.trial.weight.as_ref().is_some_and(|w| w.len() > 10),
        "scale recorded"
    );
    assert!(
        p.trial.arm.as_ref().is_some_and(|a| a.len() > 50),
        "tilt recorded"
    );
    assert!(p.report.plot.as_ref().unwrap().exists() && p.report.report.exists());
}

/// A fault's pour: aborted with the fault, the wrist not moving at the end.
fn assert_safe_stop(p: &Poured, kind: &str) {
    assert_eq!(p.report.outcome, "aborted", "{:?}", p.report.transitions);
    assert_recorded(p, "aborted", Some(kind));
    assert_eq!(p.wrist_velocity, 0.0, "the arm is not moving");
}

#[test]
fn water_lands_within_a_few_grams_of_the_target() {
    let p = pour(RigConfig::default(), "water", 100.0, 5);
    assert_eq!(p.report.outcome, "done", "{:?}", p.report.transitions);
    assert_recorded(&p, "done", None);
    let measured = p.report.measured_g.unwrap();
    let true_g = p.report.true_g.unwrap();
    assert!((measured - 100.0).abs() <= 6.0, "scale {measured} g");
    assert!((true_g - 100.0).abs() <= 6.0, "true {true_g} g");
    assert!(p.wrist_deg.abs() <= 1.5, "back upright: {}", p.wrist_deg);
    // The loop kept its rate and lost nothing on the way.
    assert_eq!(p.report.loop_drops["telemetry"], 0);
    assert_eq!(p.report.loop_drops["commands"], 0);
    assert!(p.report.latency.sample_to_command.count > 500);
    // The tick grid was shifted onto the sensors' phase: samples are drained about 2 ms after
    // they arrive, not up to a period later.
    let age = p.report.sample_age.p50_us;
    assert!(age < 4_000.0, "median sample age {age} us");
    assert!(p.report.teensy.iter().all(|t| t.counts.frames > 500));
}

/// The recorded live pour, replayed through the replay feed with a fresh controller on the
/// same model and plan, rotates back at the same frame with the same estimate: the live loop
/// and the replay are the same tick fed two ways. The replay starts its pour where the
/// recording's did (`ready_min_s` up to the frame before the first that the PWP read).
#[test]
fn a_recorded_live_pour_replays_to_the_same_stop() {
    use robocap::feed::replay::{replay_stop, StopKind, TiltProfile, WristAngle};
    let p = pour(RigConfig::default(), "water", 60.0, 11);
    assert_recorded(&p, "done", None);
    let cap = &p.trial.capacitance;
    let column = |name: &str| cap.extra.column(name).expect(name).to_vec();
    let (phase, dw, estimate) = (column("phase"), column("dw_g"), column("estimate_g"));
    // The first frame the PWP read in Forward, and the stop tick's first frame (a tick's
    // frames carry the phase after it).
    let first_read = (0..cap.len())
        .find(|&i| phase[i] == "forward" && !dw[i].is_empty())
        .expect("the PWP read the pour");
    let first_back = (first_read..cap.len())
        .find(|&i| phase[i] == "back")
        .expect("the pour rotated back");

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = robocap::pwp::PwpModel::load(&root.join(robocap::rig::VIRTUAL_RIG_MODEL)).unwrap();
    let row = model.card.substance_row("water").unwrap();
    let cal =
        robocap::stop::owe::load_for(&root.join(robocap::rig::VIRTUAL_RIG_CALIBRATION), "water")
            .unwrap();
    let plan = cal.plan(60.0).unwrap();
    let cfg = robocap_controller::ControlConfig {
        ready_min_s: cap.t_s[first_read - 1] - cap.t_s[0],
        ..robocap_controller::ControlConfig::default()
    };
    // The live pour's rule: with a flow term, the stop weight at the flow of the tick.
    let controller = robocap::stop::owe_controller_with(
        cfg,
        plan,
        &cal,
        robocap::pwp::PwpPredictor::new(model, 1),
        row,
    )
    .unwrap();
    robocap_rt::flush_denormals();
    let angle = WristAngle::of(&p.trial, TiltProfile::default());
    assert_eq!(angle.source(), "arm.csv");
    let replay = replay_stop(controller, &p.trial, &angle);
    assert_eq!(replay.kind, StopKind::StopWeight, "{replay:?}");
    let stop = replay.stop_sample.unwrap();
    // The live stop tick may have caught up more than one frame; the replay decides on the
    // first of them at which the estimate crossed.
    let live_stop_tick_frames = first_back
        ..=(first_back..cap.len())
            .take_while(|&i| phase[i] == "back" && !dw[i].is_empty())
            .last()
            .unwrap_or(first_back);
    assert!(
        live_stop_tick_frames.contains(&stop),
        "replay stopped at frame {stop}, live in frames {live_stop_tick_frames:?}"
    );
    let recorded: f64 = estimate[stop].parse().unwrap();
    let replayed = replay.estimate_at_stop_g.unwrap();
    assert!(
        (recorded - replayed).abs() < 1e-3,
        "estimate at the stop: live {recorded} g, replayed {replayed} g"
    );
    // And every frame of the forward pour carries the same estimate.
    for (k, &(t, g)) in replay.trace.iter().enumerate() {
        let i = cap.t_s.iter().position(|&x| x == t).unwrap();
        let live: f64 = estimate[i].parse().unwrap();
        assert!(
            (live - g).abs() < 1e-3,
            "frame {i} ({k}): live {live}, replayed {g}"
        );
    }
}

#[test]
fn a_teensy_unplugged_mid_pour_rotates_back_and_says_which() {
    let mut cfg = RigConfig::default();
    cfg.faults.teensy_mut(1).vanish = vec![Window {
        at_s: 4.0,
        for_s: 60.0,
    }];
    let p = pour(cfg, "water", 100.0, 1);
    assert_safe_stop(&p, "jaw_silent");
    assert!(
        p.report.fault.as_ref().unwrap().contains("jaw 1"),
        "{:?}",
        p.report.fault
    );
    assert!(p.wrist_deg.abs() <= 1.5, "rotated back: {}", p.wrist_deg);
    assert!(p.report.teensy[1].counts.read_errors >= 1);
}

#[test]
fn garbage_on_a_teensy_line_silences_the_jaw_and_aborts() {
    let mut cfg = RigConfig::default();
    cfg.faults.teensy_mut(0).garbage = vec![Window {
        at_s: 4.0,
        for_s: 60.0,
    }];
    let p = pour(cfg, "water", 100.0, 2);
    assert_safe_stop(&p, "jaw_silent");
    assert!(
        p.report.fault.as_ref().unwrap().contains("jaw 0"),
        "{:?}",
        p.report.fault
    );
    assert!(p.wrist_deg.abs() <= 1.5, "rotated back: {}", p.wrist_deg);
    assert!(p.report.teensy[0].counts.bytes_dropped > 100);
}

#[test]
fn a_stuck_electrode_aborts_the_pour() {
    let mut cfg = RigConfig::default();
    cfg.faults.electrodes.stuck = vec![3];
    cfg.faults.electrodes.from_s = 2.0;
    let p = pour(cfg, "water", 100.0, 3);
    assert_safe_stop(&p, "electrode_stuck");
    assert!(
        p.report.fault.as_ref().unwrap().contains("e3"),
        "{:?}",
        p.report.fault
    );
    assert!(p.wrist_deg.abs() <= 1.5, "rotated back: {}", p.wrist_deg);
}

#[test]
fn a_stalled_arm_is_stopped() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.stall_p = 1.0;
    cfg.faults.arm.stall_ms = 400.0;
    cfg.faults.arm.stall_from_s = 3.0;
    let p = pour(cfg, "water", 100.0, 4);
    assert_safe_stop(&p, "arm_stalled");
    assert!(
        p.report.arm.counts.timeouts >= 1,
        "{:?}",
        p.report.arm.counts
    );
}

#[test]
fn an_arm_error_stops_the_arm_and_reports_its_code() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.error_code = Some(31);
    cfg.faults.arm.error_after_motion_s = 2.0;
    let p = pour(cfg, "water", 100.0, 6);
    assert_eq!(p.report.outcome, "aborted");
    let kind = p.trial.meta.extra["fault"]["kind"]
        .as_str()
        .unwrap()
        .to_owned();
    // Whichever the arm shows first: the 10 ms report's stopped state, a velocity command
    // refused with the error bit, or the 100 ms error poll's code. All three stop the arm, and
    // the code reaches the outcome below either way.
    assert!(
        ["arm_error", "arm_state", "command_rejected"].contains(&kind.as_str()),
        "{kind}"
    );
    assert_safe_stop(&p, &kind);
    let detail = p.report.outcome_detail.unwrap();
    assert_eq!(detail.arm_error, 31, "the code reaches the outcome");
    assert!(
        p.wrist_deg > 5.0,
        "stopped where it was, not rotated: {}",
        p.wrist_deg
    );
}

#[test]
fn a_dropped_arm_connection_stops_the_pour() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.drop_after_s = Some(3.0);
    let p = pour(cfg, "water", 100.0, 7);
    assert_safe_stop(&p, "arm_disconnected");
    assert!(p.report.arm.counts.disconnects >= 1);
}

#[test]
fn a_teensy_that_sends_nothing_usable_never_starts_the_pour() {
    let mut cfg = RigConfig::default();
    cfg.faults.teensy_mut(0).garbage = vec![Window {
        at_s: 0.0,
        for_s: 60.0,
    }];
    cfg.seed = 8;
    let rig = Rig::start(cfg).unwrap();
    let out = tempfile::tempdir().unwrap();
    let setup = virtual_rig_setup(
        &rig,
        Path::new(env!("CARGO_MANIFEST_DIR")),
        out.path().into(),
    );
    let job = PourJob {
        target_g: 50.0,
        substance: "water".into(),
        fill_g: None,
        id: Some("never-started".into()),
        stop_at_estimate_g: None,
    };
    let report = run_pour(&setup, &job, Arc::new(AtomicBool::new(false)), None).unwrap();
    let t = rig.truth();
    rig.stop().unwrap();
    assert_eq!(report.outcome, "aborted");
    let fault = report.fault.unwrap();
    assert!(
        fault.contains("not ready") && fault.contains("jaw 0"),
        "{fault}"
    );
    assert!(report.trial_dir.is_none(), "no frame, no trial");
    assert!(report.report.exists(), "the report is kept");
    assert_eq!(t.wrist_angle_rad, 0.0, "the wrist never moved");
}

#[test]
fn delivery_stalls_are_caught_up_and_the_pour_is_done() {
    let mut cfg = RigConfig::default();
    // Jaw 1's frames held back 250 ms and 200 ms mid-pour, then delivered at once.
    cfg.faults.teensy_mut(1).stall = vec![
        Window {
            at_s: 4.0,
            for_s: 0.25,
        },
        Window {
            at_s: 6.5,
            for_s: 0.2,
        },
    ];
    let p = pour(cfg, "water", 100.0, 9);
    assert_eq!(p.report.outcome, "done", "{:?}", p.report.transitions);
    assert_recorded(&p, "done", None);
    let detail = p.report.outcome_detail.unwrap();
    assert!(
        (150.0..=320.0).contains(&detail.max_lag_ms),
        "lag {} ms",
        detail.max_lag_ms
    );
    assert!(detail.lagging_ticks >= 20, "{}", detail.lagging_ticks);
    // Every frame arrived late but whole: caught up, none bridged, none lost.
    assert_eq!(detail.jaws[1].missed, 0, "{:?}", detail.jaws);
    let true_g = p.report.true_g.unwrap();
    assert!((true_g - 100.0).abs() <= 6.0, "true {true_g} g");
    // The capacitance rows are on the boards' 10 ms grid, stalls or not.
    let t = &p.trial.capacitance.t_s;
    assert!(t.windows(2).all(|w| (w[1] - w[0] - 0.01).abs() < 1e-6));
}

#[test]
fn garbage_inside_frames_is_rejected_and_the_pour_is_done() {
    let mut cfg = RigConfig::default();
    for jaw in 0..2 {
        cfg.faults.teensy_mut(jaw).garbage_frame_p = 0.02;
    }
    let p = pour(cfg, "water", 100.0, 10);
    assert_eq!(p.report.outcome, "done", "{:?}", p.report.transitions);
    assert_recorded(&p, "done", None);
    let true_g = p.report.true_g.unwrap();
    assert!((true_g - 100.0).abs() <= 6.0, "true {true_g} g");
    assert!(p.report.teensy.iter().all(|t| t.counts.bytes_dropped > 0));
    // No garbage count reached the window: every recorded count is a plausible touchRead.
    let counts = &p.trial.capacitance.counts;
    assert!(counts
        .iter()
        .flatten()
        .all(|&c| (300.0..2_000.0).contains(&c)));
}

#[test]
fn a_tilted_wrist_refuses_the_pour_and_home_brings_it_upright() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let mut cfg = RigConfig::default();
    cfg.world.initial_wrist_deg = Some(10.0);
    let rig = Rig::start(cfg).unwrap();
    let out = tempfile::tempdir().unwrap();
    let setup = virtual_rig_setup(
        &rig,
        Path::new(env!("CARGO_MANIFEST_DIR")),
        out.path().into(),
    );
    let job = |id: &str| PourJob {
        target_g: 50.0,
        substance: "water".into(),
        fill_g: None,
        id: Some(id.into()),
        stop_at_estimate_g: None,
    };
    let pour_now =
        |id: &str| run_pour(&setup, &job(id), Arc::new(AtomicBool::new(false)), None).unwrap();
    let refused = pour_now("tilted");
    assert_eq!(refused.outcome, "aborted", "{:?}", refused.transitions);
    let fault = refused.fault.clone().unwrap();
    assert!(
        fault.contains("from upright") && fault.contains("robocap home"),
        "{fault}"
    );
    let wrist = rig.truth().wrist_angle_rad.to_degrees();
    assert!((wrist - 10.0).abs() < 0.2, "never moved: {wrist}");

    let mut client = robocap::io::arm::XarmClient::connect(
        rig.command_addr(),
        std::time::Duration::from_millis(500),
    )
    .unwrap();
    let settings = robocap::live::home::HomeSettings::for_pour(0.0, 2.0);
    let homed = robocap::live::home::home_wrist(&mut client, &settings, |_| {}).unwrap();
    assert!((homed.from_deg - 10.0).abs() < 0.2, "{homed:?}");
    assert!(homed.to_deg.abs() <= 0.3, "{homed:?}");
    drop(client);
    let poured = pour_now("homed");
    assert_eq!(poured.outcome, "done", "{:?}", poured.transitions);
    rig.stop().unwrap();
}

#[test]
fn a_protective_stop_mid_tilt_leaves_the_wrist_where_it_stands() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.stop_after_motion_s = Some(2.0);
    let p = pour(cfg, "water", 100.0, 11);
    assert_eq!(p.report.outcome, "aborted");
    let kind = p.trial.meta.extra["fault"]["kind"]
        .as_str()
        .unwrap()
        .to_owned();
    assert!(
        ["arm_state", "command_rejected"].contains(&kind.as_str()),
        "{kind}"
    );
    assert_safe_stop(&p, &kind);
    assert!(
        p.wrist_deg > 10.0,
        "stopped where it stood: {}",
        p.wrist_deg
    );
}
