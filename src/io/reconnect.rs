//! The one reconnect policy of robocap's I/O threads: the Teensy and scale readers reopening a
//! serial device ([`super::serial::supervise`]), the arm's command thread reconnecting port 502
//! and its report thread port 30003 ([`super::arm::thread`]).
//!
//! * **Schedule.** A fixed pause, `every`, after the link is lost and after each failed
//!   attempt; the pause runs from the end of the attempt, so a connect that takes its whole
//!   timeout does not eat into it. No backoff: every device is local (USB, or the arm on its
//!   own cable), an attempt costs one failed `open`/`connect`, and a growing pause would only
//!   delay getting a pour back that is already under way.
//! * **Giving up.** Never by itself. The owner's stop flag is what ends the attempts: the
//!   control thread sees the link down (`ArmEvent::Disconnected`, a reader's `connected()`)
//!   and decides what that means for the pour; an I/O thread that quietly gave up would only
//!   hide it.
//! * **What is counted.** Every loss, every failed attempt and every success, each by the
//!   link's own counters (a serial reader's `read_errors`, `open_failures`, `reopens`; the arm
//!   link's `disconnects`, `reconnect_failures`, `reconnects`).
//!
//! [`Reconnect`] keeps only the schedule; it is told the time, so that the rule itself reads
//! no clock ([`Reconnect::attempt`] reads one only to start the pause after the attempt).

use std::time::{Duration, Instant};

/// Pause used when nothing else is said: between attempts to reopen a vanished serial device.
pub const DEFAULT_REOPEN_EVERY: Duration = Duration::from_millis(250);

/// When the next reconnection attempt of one link is due; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reconnect {
    /// Pause after a loss and after a failed attempt.
    every: Duration,
    /// No attempt before this.
    next_try: Instant,
}

/// What came of [`Reconnect::attempt`].
#[derive(Debug)]
pub enum Attempt<T, E> {
    /// No attempt was made: the pause is not over.
    NotDue,
    /// Connected again.
    Connected(T),
    /// The attempt failed; the next is due `every` from now.
    Failed(E),
}

impl Reconnect {
    /// The schedule of a link that is up at `now` (an attempt would be due at once).
    pub fn new(every: Duration, now: Instant) -> Reconnect {
        Reconnect {
            every,
            next_try: now,
        }
    }

    /// The pause between attempts.
    pub fn every(&self) -> Duration {
        self.every
    }

    /// The link was lost at `now`: the first attempt is due a pause later, not at once (a
    /// device that just vanished is rarely back within microseconds).
    pub fn lost(&mut self, now: Instant) {
        self.next_try = now + self.every;
    }

    /// An attempt that ended at `now` failed: the next is due a pause later.
    pub fn failed(&mut self, now: Instant) {
        self.next_try = now + self.every;
    }

    /// Whether an attempt is due at `now`.
    pub fn due(&self, now: Instant) -> bool {
        now >= self.next_try
    }

    /// How long a thread with nothing else to do may sleep at `now` before asking again: until
    /// the attempt is due, but at most `cap` (so that it still sees its stop flag).
    pub fn pause(&self, now: Instant, cap: Duration) -> Duration {
        self.next_try.saturating_duration_since(now).min(cap)
    }

    /// Calls `connect` if an attempt is due at `now`; a failure starts the next pause when
    /// `connect` returns.
    pub fn attempt<T, E>(
        &mut self,
        now: Instant,
        connect: impl FnOnce() -> Result<T, E>,
    ) -> Attempt<T, E> {
        if !self.due(now) {
            return Attempt::NotDue;
        }
        match connect() {
            Ok(t) => Attempt::Connected(t),
            Err(e) => {
                self.failed(Instant::now());
                Attempt::Failed(e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EVERY: Duration = Duration::from_millis(500);

    #[test]
    fn attempts_come_a_fixed_pause_after_a_loss_and_after_each_failure() {
        let t0 = Instant::now();
        let mut r = Reconnect::new(EVERY, t0);
        assert!(r.due(t0));
        r.lost(t0);
        assert!(!r.due(t0 + EVERY - Duration::from_nanos(1)));
        assert!(r.due(t0 + EVERY));
        // Not due: nothing is tried.
        let mut tried = false;
        let a: Attempt<(), ()> = r.attempt(t0, || {
            tried = true;
            Ok(())
        });
        assert!(matches!(a, Attempt::NotDue) && !tried);
        // A failure pushes the next attempt a whole pause on, counted from its end.
        assert!(matches!(
            r.attempt(t0 + EVERY, || Err::<(), _>("refused")),
            Attempt::Failed("refused")
        ));
        let after = Instant::now();
        assert!(!r.due(after + EVERY - Duration::from_millis(1)));
        assert!(r.due(after + EVERY + Duration::from_millis(50)));
        // No backoff and no giving up: the hundredth failure waits as long as the first.
        for i in 0..100 {
            r.failed(t0 + EVERY * i);
        }
        assert!(r.due(t0 + EVERY * 100));
        assert!(matches!(
            r.attempt(t0 + EVERY * 100, || Ok::<_, ()>(7)),
            Attempt::Connected(7)
        ));
    }

    #[test]
    fn a_waiting_thread_sleeps_until_due_but_at_most_its_cap() {
        let t0 = Instant::now();
        let mut r = Reconnect::new(EVERY, t0);
        r.lost(t0);
        let cap = Duration::from_millis(20);
        assert_eq!(r.pause(t0, cap), cap);
        assert_eq!(
            r.pause(t0 + EVERY - Duration::from_millis(5), cap),
            Duration::from_millis(5)
        );
        assert_eq!(r.pause(t0 + EVERY * 2, cap), Duration::ZERO);
    }
}
