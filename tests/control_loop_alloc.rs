//! Proof that the real-time loop allocates nothing after start-up: the control thread
//! ([`robocap::feed::realtime`]) runs 10,000 ticks with the shipped PWP on every tick, fed
//! through its real rings by a sensor thread, its arm events arriving from two producer
//! threads (the arm link's command and report threads) through the bounded crossbeam channel,
//! its commands and records drained by them and a recorder thread, while a counting global
//! allocator watches every thread of the process.
//!
//! One `#[test]` only: the counter is global, and a second test's thread could land inside the
//! measured window (see tests/pwp_forward_alloc.rs). The loop runs at a 1 ms period instead of
//! 10 ms so that 10,000 ticks take 10 s, not 100 s; nothing in it depends on the period.

mod counting_alloc;

use counting_alloc::allocations;
use robocap::feed::realtime::{spawn_control_thread, LoopConfig, LoopCounters, LoopRings};
use robocap::pwp::{PwpModel, PwpPredictor};
use robocap::stop::{owe_controller_with, OweCalibration};
use robocap_controller::{
    AckStatus, ArmCommand, ArmEvent, ArmState, CommandKind, ControlConfig, JawSample, Phase,
    TickRecord,
};
use robocap_rt::{now_ns, Periodic, RtRequest};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

#[global_allocator]
static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;

const TICKS: u64 = 10_000;
const WARM_UP: u64 = 200;
const PERIOD_NS: u64 = 1_000_000;

#[test]
fn ten_thousand_ticks_with_the_real_pwp_allocate_nothing() {
    counting_alloc::assert_it_counts();

    // The virtual rig's PWP: it reads every window against the resting level, which the tick
    // sets when the pour starts, so that path is measured too.
    let model = PwpModel::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(robocap::rig::VIRTUAL_RIG_MODEL),
    )
    .unwrap();
    assert!(PwpPredictor::new(model.clone(), 1).needs_rest_level());
    let row = model.card.substance_row("water").unwrap();
    // A stop weight and limits the synthetic pour never reaches: every tick runs the PWP. The
    // calibration has a flow term, so every tick also reads the flow ring and solves for the
    // stop weight at the flow it sees (the flow-aware rule's hot path).
    let cal = OweCalibration::new("water", [0.0; 3]).with_flow(0.1, 50.0, Some([0.0, 500.0]));
    let plan = cal.plan(1e6).unwrap();
    let cfg = ControlConfig {
        // Pour at once: at this 1 ms period the usual 0.5 s wait would be 500 ticks.
        ready_min_s: 0.0,
        pour_time_limit_s: 1e4,
        max_angle_deg: 180.0,
        ..ControlConfig::default()
    };
    let controller =
        owe_controller_with(cfg, plan, &cal, PwpPredictor::new(model, 1), row).unwrap();

    let (jaw0_tx, jaw0_rx) = rtrb::RingBuffer::<JawSample>::new(256);
    let (jaw1_tx, jaw1_rx) = rtrb::RingBuffer::<JawSample>::new(256);
    let (event_tx, event_rx) = crossbeam_channel::bounded::<ArmEvent>(256);
    let (command_tx, mut command_rx) = rtrb::RingBuffer::<ArmCommand>::new(256);
    let (telemetry_tx, mut telemetry_rx) = rtrb::RingBuffer::<TickRecord>::new(4096);
    let stop = Arc::new(AtomicBool::new(false));
    let records = Arc::new(AtomicU64::new(0));
    let forward = Arc::new(AtomicU64::new(0));

    // Sensors at the loop's rate, pushed like the reader threads do.
    let feeder = {
        let stop = stop.clone();
        let mut jaws = [jaw0_tx, jaw1_tx];
        std::thread::spawn(move || {
            let mut periodic = Periodic::new(PERIOD_NS, 0);
            let mut k = 0u64;
            while !stop.load(Ordering::Relaxed) {
                periodic.wait();
                k += 1;
                let now = now_ns();
                for (j, ring) in jaws.iter_mut().enumerate() {
                    let counts =
                        core::array::from_fn(|i| 600 + ((k * 7 + (j * 5 + i) as u64) % 9) as u16);
                    let _ = ring.push(JawSample {
                        jaw: j as u8,
                        counts,
                        micros: (now / 1000) as u32,
                        received_ns: now,
                        missed_before: 0,
                    });
                }
            }
        })
    };
    // The arm link's two threads, each a producer of events: the command thread
    // acknowledging commands, the report thread reporting; and the recorder.
    let arm_reports = {
        let (stop, events) = (stop.clone(), event_tx.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                let _ = events.try_send(ArmEvent::Report {
                    received_ns: now_ns(),
                    state: ArmState::Moving,
                    velocity_mode: true,
                    joint7_rad: 0.0,
                });
                robocap_rt::sleep_until_ns(now_ns() + 400_000);
            }
        })
    };
    let sink = {
        let (stop, records, forward) = (stop.clone(), records.clone(), forward.clone());
        let events = event_tx;
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                let now = now_ns();
                while let Ok(c) = command_rx.pop() {
                    if let ArmCommand::Wrist { issued_ns, .. } = c {
                        let _ = events.try_send(ArmEvent::Ack {
                            command: CommandKind::Wrist,
                            issued_ns,
                            written_ns: now,
                            status: AckStatus::Accepted,
                        });
                    }
                }
                while let Ok(r) = telemetry_rx.pop() {
                    records.fetch_add(1, Ordering::Relaxed);
                    if r.phase == Phase::Forward {
                        let ran = r.frames.as_slice().iter().filter(|f| f.pwp.is_some());
                        forward.fetch_add(ran.count() as u64, Ordering::Relaxed);
                    }
                }
                robocap_rt::sleep_until_ns(now_ns() + 200_000);
            }
        })
    };

    let rings = LoopRings {
        jaws: [jaw0_rx, jaw1_rx],
        arm_events: event_rx,
        commands: command_tx,
        telemetry: telemetry_tx,
    };
    let loop_cfg = LoopConfig {
        period_ns: PERIOD_NS,
        spin_ns: 0,
        rt: RtRequest::default(),
        max_ticks: WARM_UP + TICKS,
        ..LoopConfig::default()
    };
    let counters = Arc::new(LoopCounters::default());
    let control = spawn_control_thread(
        controller,
        rings,
        loop_cfg,
        Arc::new(AtomicBool::new(false)),
        counters.clone(),
    )
    .unwrap();

    // Start counting once every thread runs and the loop is past its first ticks.
    while records.load(Ordering::Relaxed) < WARM_UP / 2 && !control.is_finished() {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let start = allocations();
    let start_records = records.load(Ordering::Relaxed);
    while !control.is_finished() {
        robocap_rt::sleep_until_ns(now_ns() + 5_000_000);
    }
    let end = allocations();
    let measured = records.load(Ordering::Relaxed) - start_records;

    stop.store(true, Ordering::Relaxed);
    let result = control.join().unwrap();
    feeder.join().unwrap();
    arm_reports.join().unwrap();
    sink.join().unwrap();

    assert_eq!(result.stats.ticks(), WARM_UP + TICKS);
    assert!(
        measured >= TICKS,
        "{measured} ticks inside the measured window"
    );
    // The PWP runs once per frame the jaws complete; the feeder and the loop are two
    // independent clocks, so a tick now and then finds no new frame and the next makes two.
    let frames = forward.load(Ordering::Relaxed);
    assert!(
        frames >= TICKS * 9 / 10,
        "the PWP ran on {frames} frames of the forward pour in {TICKS} ticks"
    );
    assert_eq!(result.outcome.phase, Phase::Forward, "{:?}", result.outcome);
    assert_eq!(
        end - start,
        0,
        "allocations over {measured} ticks of the control loop and its feeding threads"
    );
    assert_eq!(counters.telemetry_dropped.get(), 0);
}
