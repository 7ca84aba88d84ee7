//! Real-time pacing on absolute deadlines: `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`,
//! so lateness in one period never shifts the next (no drift), unlike a relative sleep.

use std::time::Duration;

/// The loop's monotonic clock and absolute sleep: one definition for the controller and the
/// rig.
pub use robocap_rt::clock::{now_ns as monotonic_ns, sleep_until_ns};

/// The rig's clock: seconds since the rig started, shared by every thread.
#[derive(Debug, Clone, Copy)]
pub struct RigClock {
    start_ns: u64,
}

impl RigClock {
    /// A clock that reads 0 now.
    pub fn start() -> Self {
        RigClock {
            start_ns: monotonic_ns(),
        }
    }

    /// Seconds since start.
    pub fn now_s(&self) -> f64 {
        monotonic_ns().saturating_sub(self.start_ns) as f64 * 1e-9
    }

    /// The monotonic time at rig time `t_s`, nanoseconds.
    pub fn deadline_ns(&self, t_s: f64) -> u64 {
        self.start_ns + (t_s.max(0.0) * 1e9) as u64
    }

    /// Sleeps until rig time `t_s`.
    pub fn sleep_until(&self, t_s: f64) {
        sleep_until_ns(self.deadline_ns(t_s));
    }
}

/// A periodic loop: period `k` is due at `start + k * period`.
#[derive(Debug)]
pub struct Pacer {
    clock: RigClock,
    period_ns: u64,
}

impl Pacer {
    /// Periods of `period` counted from `clock`'s start (rig time 0), not from now.
    pub fn new(clock: RigClock, period: Duration) -> Self {
        Pacer {
            clock,
            period_ns: period.as_nanos() as u64,
        }
    }

    /// How many whole periods have elapsed since start.
    pub fn periods_due(&self) -> u64 {
        monotonic_ns().saturating_sub(self.clock.start_ns) / self.period_ns
    }

    /// Sleeps until period `k` is due.
    pub fn wait_for(&self, k: u64) {
        sleep_until_ns(self.clock.start_ns + k * self.period_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_deadlines_do_not_drift() {
        let clock = RigClock::start();
        let pacer = Pacer::new(clock, Duration::from_millis(2));
        for k in 1..=50 {
            pacer.wait_for(k);
        }
        let t = clock.now_s();
        assert!(t >= 0.100, "woke early: {t}");
        assert!(t < 0.150, "drifted: {t}");
        assert!(pacer.periods_due() >= 50);
    }
}
