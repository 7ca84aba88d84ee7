//! The periodic runner on the real clock. The machine is shared and noisy, so these tests
//! assert structure (never early, on the grid, index arithmetic, skip counts) exactly and
//! timing only within generous bounds.

use std::time::Duration;

use robocap_rt::{now_ns, Periodic, Wake};

const MS: u64 = 1_000_000;
const PERIOD: u64 = 2 * MS;

/// The invariants every wake must satisfy, given the previous one on the same runner.
fn check_wake(p: &Periodic, prev: Option<&Wake>, w: &Wake) {
    assert!(
        w.woke_ns >= w.deadline_ns,
        "woke {} ns early",
        w.deadline_ns - w.woke_ns
    );
    assert_eq!(w.lateness_ns, w.woke_ns - w.deadline_ns);
    assert_eq!(
        w.deadline_ns,
        p.origin_ns() + w.index * p.period_ns(),
        "deadline off the grid: {w:?}"
    );
    if let Some(prev) = prev {
        assert_eq!(w.index, prev.index + 1 + w.skipped, "{prev:?} -> {w:?}");
    }
    if w.skipped > 0 {
        assert!(w.overrun, "{w:?}");
    }
}

#[test]
fn fifty_ticks_at_two_ms_take_a_hundred_ms_on_the_grid() {
    let created = now_ns();
    let mut p = Periodic::new(PERIOD, 0);
    let mut prev: Option<Wake> = None;
    let mut unit_steps = 0;
    for _ in 0..50 {
        let w = p.wait();
        assert!(now_ns() >= w.deadline_ns, "returned before the deadline");
        check_wake(&p, prev.as_ref(), &w);
        if prev.is_some_and(|prev| w.index == prev.index + 1) {
            unit_steps += 1;
        }
        prev = Some(w);
    }
    let last = prev.unwrap();
    let elapsed = last.woke_ns - created;
    // Tick 0 is at least one period after `created`, tick 49 another 49 periods on.
    assert!(elapsed >= 50 * PERIOD, "{elapsed} ns");
    assert!(elapsed < 50 * PERIOD + 500 * MS, "{elapsed} ns");
    // On a quiet machine all 49 steps are +1; a preemption of more than a period may skip.
    assert!(unit_steps >= 40, "only {unit_steps} of 49 steps were +1");
    assert_eq!(p.skipped(), last.index - 49);
}

#[test]
fn a_seven_ms_stall_skips_whole_periods_and_the_grid_does_not_drift() {
    let mut p = Periodic::new(PERIOD, 0);
    let mut prev = p.wait();
    check_wake(&p, None, &prev);
    for _ in 0..3 {
        let w = p.wait();
        check_wake(&p, Some(&prev), &w);
        prev = w;
    }
    let (overruns_before, skipped_before) = (p.overruns(), p.skipped());

    // The tick's "work" takes 7 ms: the next deadline is at least 5 ms gone when we return.
    std::thread::sleep(Duration::from_millis(7));
    let after_stall = p.wait();
    check_wake(&p, Some(&prev), &after_stall);
    assert!(after_stall.overrun, "{after_stall:?}");
    assert!(after_stall.skipped >= 2, "{after_stall:?}");
    assert!(
        after_stall.lateness_ns < PERIOD + 50 * MS,
        "{after_stall:?}"
    );
    assert!(p.overruns() > overruns_before);
    assert!(p.skipped() >= skipped_before + 2);

    // The following ticks are back on the same grid, start + k * period.
    prev = after_stall;
    for _ in 0..5 {
        let w = p.wait();
        check_wake(&p, Some(&prev), &w);
        prev = w;
    }
}

#[test]
fn a_runner_started_at_a_given_deadline_uses_it_as_tick_zero() {
    let first = now_ns() + 3 * MS;
    let mut p = Periodic::starting_at(first, PERIOD, 0);
    let w = p.wait();
    assert_eq!((w.index, w.deadline_ns), (0, first));
    assert!(!w.overrun);
    let w2 = p.wait();
    check_wake(&p, Some(&w), &w2);
}

#[test]
fn spinning_wakes_are_never_early_either() {
    let mut p = Periodic::new(PERIOD, 300_000);
    let mut prev: Option<Wake> = None;
    for _ in 0..10 {
        let w = p.wait();
        check_wake(&p, prev.as_ref(), &w);
        prev = Some(w);
    }
}
