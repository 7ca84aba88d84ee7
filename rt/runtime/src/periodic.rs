//! The periodic runner: wakes on an absolute grid of deadlines, `origin + k * period`.
//!
//! A relative sleep (`sleep(period)`) adds the tick's own run time and the wake-up latency to
//! every period, so the loop drifts. Here every deadline is computed from the origin and the
//! tick number, never from the previous wake-up, so lateness of one tick never moves the next.
//!
//! # Overruns and skipped periods
//! A call to [`Periodic::wait`] marks the end of the previous tick's work. Let `d` be the
//! deadline of the next tick on the grid and `t` the time of the call:
//! - `t <= d`: on time. The thread sleeps until `d` and the tick runs there.
//! - `t > d`: an **overrun** (the work ended after the next deadline). Let
//!   `skip = (t - d) / period` (whole periods, rounded down). The `skip` ticks whose whole
//!   period has already passed are **skipped** (never run), and the tick after them runs at
//!   once, late by `(t - d) % period`, less than one period. Its deadline is still on the grid.
//!
//! So a tick late by a fraction of a period still runs (a 100 Hz controller would rather act
//! 1 ms late than wait 9 ms for the next grid point), while the loop never tries to catch up on
//! a backlog of ticks back to back. Example, period 2 ms: the tick at 10 ms works 7 ms and
//! calls `wait` at 17 ms; the next deadline was 12 ms, 5 ms ago, so `skip = 2` (12 and 14 ms
//! are dropped), the tick of 16 ms runs at once (1 ms late), and the next one at 18 ms.
//!
//! The first call counts the same way: if it comes after the first deadline, that is an
//! overrun of the set-up.
//!
//! # Real-time contract
//! [`Periodic::wait`] allocates nothing and takes no lock; its only system calls are
//! `clock_gettime` (usually the vDSO, no kernel entry) and `clock_nanosleep`.

use crate::clock::{now_ns, sleep_until_ns};

/// One wake-up of [`Periodic::wait`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wake {
    /// The tick's deadline, `origin + index * period`.
    pub deadline_ns: u64,
    /// When `wait` returned ([`now_ns`]); never before `deadline_ns`.
    pub woke_ns: u64,
    /// `woke_ns - deadline_ns`: the OS's wake-up latency, or the overrun's remainder.
    pub lateness_ns: u64,
    /// Whole periods skipped just before this tick because the previous work ran past them.
    pub skipped: u64,
    /// The tick number on the grid: 0 for the first deadline, +1 per period, +1 + `skipped`
    /// from one wake to the next.
    pub index: u64,
    /// The previous work (or set-up, for the first tick) ended after this tick's deadline.
    pub overrun: bool,
}

/// The runner; see the module documentation for its rules.
#[derive(Clone, Debug)]
pub struct Periodic {
    period_ns: u64,
    spin_ns: u64,
    /// Deadline of tick 0.
    origin_ns: u64,
    /// The tick the next `wait` aims at.
    next_index: u64,
    overruns: u64,
    skipped: u64,
}

/// What the next tick is, decided from the time `wait` was called.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Plan {
    index: u64,
    deadline_ns: u64,
    skipped: u64,
    overrun: bool,
}

impl Periodic {
    /// A runner whose first deadline is one period from now.
    ///
    /// `spin_ns`: the last `spin_ns` before each deadline are busy-waited on the clock instead
    /// of slept, trading a core's time for the OS's wake-up latency (0: always sleep). A
    /// spinning `SCHED_FIFO` thread holds its core entirely during the spin.
    ///
    /// # Panics
    /// If `period_ns` is 0 or `spin_ns >= period_ns`.
    #[track_caller]
    pub fn new(period_ns: u64, spin_ns: u64) -> Self {
        Self::starting_at(now_ns() + period_ns, period_ns, spin_ns)
    }

    /// A runner whose first deadline (tick 0) is `first_deadline_ns` on [`now_ns`]'s clock,
    /// e.g. to put two loops on one grid.
    ///
    /// # Panics
    /// If `period_ns` is 0 or `spin_ns >= period_ns`.
    #[track_caller]
    pub fn starting_at(first_deadline_ns: u64, period_ns: u64, spin_ns: u64) -> Self {
        assert!(period_ns > 0, "period must be positive");
        assert!(
            spin_ns < period_ns,
            "spin ({spin_ns} ns) must be shorter than the period ({period_ns} ns)"
        );
        Periodic {
            period_ns,
            spin_ns,
            origin_ns: first_deadline_ns,
            next_index: 0,
            overruns: 0,
            skipped: 0,
        }
    }

    /// Waits for the next tick's deadline (skipping the periods already passed, see the module
    /// documentation) and returns when it is reached, never before.
    pub fn wait(&mut self) -> Wake {
        let plan = self.plan(now_ns());
        let woke_ns = self.sleep_until(plan.deadline_ns);
        Wake {
            deadline_ns: plan.deadline_ns,
            woke_ns,
            lateness_ns: woke_ns - plan.deadline_ns,
            skipped: plan.skipped,
            index: plan.index,
            overrun: plan.overrun,
        }
    }

    /// Decides the next tick for a call of `wait` at `now_ns`, and advances the counters.
    fn plan(&mut self, now_ns: u64) -> Plan {
        let mut index = self.next_index;
        let mut deadline_ns = self.deadline_of(index);
        let mut skipped = 0;
        let overrun = now_ns > deadline_ns;
        if overrun {
            skipped = (now_ns - deadline_ns) / self.period_ns;
            index += skipped;
            deadline_ns = self.deadline_of(index);
            self.overruns += 1;
            self.skipped += skipped;
        }
        debug_assert!(
            now_ns < deadline_ns + self.period_ns,
            "late by a period or more"
        );
        self.next_index = index + 1;
        Plan {
            index,
            deadline_ns,
            skipped,
            overrun,
        }
    }

    /// Sleeps (then spins the last `spin_ns`) until `deadline_ns`; returns the time it woke.
    fn sleep_until(&self, deadline_ns: u64) -> u64 {
        if self.spin_ns > 0 {
            sleep_until_ns(deadline_ns.saturating_sub(self.spin_ns));
            loop {
                let t = now_ns();
                if t >= deadline_ns {
                    return t;
                }
                std::hint::spin_loop();
            }
        }
        loop {
            sleep_until_ns(deadline_ns);
            // clock_nanosleep with TIMER_ABSTIME does not return early, but the promise
            // "never before the deadline" should not rest on an unchecked return code.
            let t = now_ns();
            if t >= deadline_ns {
                return t;
            }
        }
    }

    fn deadline_of(&self, index: u64) -> u64 {
        self.origin_ns + index * self.period_ns
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The busy-wait before each deadline, ns (0: none).
    pub fn spin_ns(&self) -> u64 {
        self.spin_ns
    }

    /// The deadline of tick 0; tick `k`'s is `origin_ns() + k * period_ns()`.
    pub fn origin_ns(&self) -> u64 {
        self.origin_ns
    }

    /// Ticks whose work (or set-up) ended after the following deadline, so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Whole periods skipped after overruns, so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn at_origin(origin: u64, period: u64) -> Periodic {
        Periodic::starting_at(origin, period, 0)
    }

    #[test]
    fn on_time_calls_walk_the_grid_one_tick_at_a_time() {
        let mut p = at_origin(1_000 * MS, 2 * MS);
        for k in 0..10 {
            let plan = p.plan(1_000 * MS + k * 2 * MS - MS / 2);
            assert_eq!(
                plan,
                Plan {
                    index: k,
                    deadline_ns: 1_000 * MS + k * 2 * MS,
                    skipped: 0,
                    overrun: false
                }
            );
        }
        assert_eq!((p.overruns(), p.skipped()), (0, 0));
    }

    #[test]
    fn a_call_exactly_at_the_deadline_is_not_an_overrun() {
        let mut p = at_origin(50 * MS, 2 * MS);
        let plan = p.plan(50 * MS);
        assert!(!plan.overrun);
        assert_eq!(plan.index, 0);
    }

    #[test]
    fn less_than_a_period_late_runs_the_tick_at_once_without_skipping() {
        let mut p = at_origin(0, 2 * MS);
        p.plan(0); // tick 0
        let plan = p.plan(3 * MS); // tick 1 was due at 2 ms
        assert_eq!(
            plan,
            Plan {
                index: 1,
                deadline_ns: 2 * MS,
                skipped: 0,
                overrun: true
            }
        );
        assert_eq!((p.overruns(), p.skipped()), (1, 0));
        assert_eq!(p.plan(3 * MS + 1).index, 2);
    }

    #[test]
    fn a_seven_ms_stall_at_two_ms_skips_two_periods_and_stays_on_the_grid() {
        let mut p = at_origin(10 * MS, 2 * MS);
        p.plan(10 * MS); // tick 0 at 10 ms, then 7 ms of work
        let plan = p.plan(17 * MS);
        assert_eq!(
            plan,
            Plan {
                index: 3,
                deadline_ns: 16 * MS,
                skipped: 2,
                overrun: true
            }
        );
        let next = p.plan(17 * MS + MS / 2);
        assert_eq!((next.index, next.deadline_ns), (4, 18 * MS));
        assert_eq!((p.overruns(), p.skipped()), (1, 2));
    }

    #[test]
    fn exactly_whole_periods_late_skips_them_and_runs_on_the_boundary() {
        let mut p = at_origin(0, 2 * MS);
        p.plan(0);
        let plan = p.plan(6 * MS); // tick 1 due at 2 ms; 2 and 4 ms passed whole
        assert_eq!((plan.index, plan.deadline_ns, plan.skipped), (3, 6 * MS, 2));
    }

    #[test]
    fn a_late_first_call_counts_as_an_overrun_of_the_set_up() {
        let mut p = at_origin(100 * MS, 10 * MS);
        let plan = p.plan(125 * MS);
        assert_eq!(
            (plan.index, plan.deadline_ns, plan.skipped),
            (2, 120 * MS, 2)
        );
        assert!(plan.overrun);
    }

    #[test]
    #[should_panic(expected = "shorter than the period")]
    fn a_spin_as_long_as_the_period_is_refused() {
        Periodic::new(MS, MS);
    }

    #[test]
    fn a_spinning_wait_returns_at_or_after_its_deadline() {
        let mut p = Periodic::new(2 * MS, 200_000);
        for _ in 0..5 {
            let w = p.wait();
            assert!(w.woke_ns >= w.deadline_ns);
            assert_eq!(w.lateness_ns, w.woke_ns - w.deadline_ns);
        }
    }
}
