//! The cyclictest-style baseline and the busy load, briefly (about 100 ms each).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use robocap_rt::{spawn_baseline, spawn_busy_load, GrantStatus, RtRequest, SetupError};

const MS: u64 = 1_000_000;

#[test]
fn the_baseline_records_one_lateness_per_tick_until_stopped() {
    let core = core_affinity::get_core_ids().unwrap()[0].id;
    let stop = Arc::new(AtomicBool::new(false));
    let handle = spawn_baseline(
        MS,
        RtRequest {
            core: Some(core),
            // It sleeps every tick, so FIFO here takes nothing from the other tests.
            priority: Some(10),
            lock_memory: false,
        },
        stop.clone(),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    stop.store(true, Ordering::Relaxed);
    let result = handle.join().unwrap();

    assert_eq!(result.grant.core, GrantStatus::Granted);
    assert_eq!(result.lateness.count(), result.ticks);
    // 100 ms at 1 ms: about 100 ticks; the bounds only catch a loop that does not run or
    // does not sleep.
    assert!(
        (20..=150).contains(&result.ticks),
        "{} ticks in 100 ms",
        result.ticks
    );
    let p = result.lateness.percentiles();
    assert!(p.p50_us <= p.max_us);
    assert!(p.max_us < 1_000_000.0, "{p:?}");
    println!("{}\n{p:?}", result.grant);
}

#[test]
fn the_busy_load_runs_until_stopped() {
    let stop = Arc::new(AtomicBool::new(false));
    let handle = spawn_busy_load(None, 0, stop.clone()).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    stop.store(true, Ordering::Relaxed);
    assert!(handle.join().unwrap() > 0);
}

#[test]
fn an_invalid_core_is_refused_before_any_thread_starts() {
    let stop = Arc::new(AtomicBool::new(true));
    let err = spawn_baseline(
        MS,
        RtRequest {
            core: Some(9999),
            ..RtRequest::default()
        },
        stop.clone(),
    )
    .unwrap_err();
    assert!(matches!(err, SetupError::NoSuchCore { .. }), "{err}");
    assert!(matches!(
        spawn_busy_load(Some(9999), 0, stop).unwrap_err(),
        SetupError::NoSuchCore { .. }
    ));
}
