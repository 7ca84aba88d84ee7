//! The one monotonic clock of the loop: `CLOCK_MONOTONIC` in nanoseconds.
//!
//! Every timestamp the controller compares — a sample's arrival, a tick's deadline, a command's
//! departure — comes from [`now_ns`], so they share one time base across threads.

/// Nanoseconds of `CLOCK_MONOTONIC` (since an unspecified start, never going backwards).
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` on [`now_ns`]'s clock (`clock_nanosleep`, `TIMER_ABSTIME`):
/// an absolute deadline, so time spent before the call never accumulates as drift. Returns at
/// once if the deadline has passed; resumes after signal interruptions.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeping_until_a_deadline_never_returns_early() {
        let start = now_ns();
        let deadline = start + 3_000_000;
        sleep_until_ns(deadline);
        assert!(now_ns() >= deadline);
    }

    #[test]
    fn a_past_deadline_returns_at_once() {
        let start = now_ns();
        sleep_until_ns(start.saturating_sub(1_000_000_000));
        assert!(now_ns() - start < 50_000_000);
    }
}
