//! Real-time pacing on absolute deadlines: `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`,
//! so lateness in one period never shifts the next (no drift), unlike a relative sleep.

use std::time::Duration;

/// Monotonic time in nanoseconds (CLOCK_MONOTONIC, the clock `std::time::Instant` uses on
/// Linux).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(r, 0);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the monotonic clock reads `deadline_ns` (returns at once if it already has).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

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
