//! The device layer of the rig: one byte-link trait that every virtual device writes through,
//! and the decorators that inject faults into it or trace it (the smoltcp `phy` pattern).
//!
//! A device emits *units* — a 17-byte Teensy frame, one scale line, one arm reply, one report —
//! with [`Link::send`]. The endpoint at the bottom of a chain is a pseudo-terminal
//! ([`super::pty::PtyLink`]) or a TCP socket ([`TcpLink`]); the decorators above it change what
//! arrives, each driven by its own seeded [`Rng`] so that a fault schedule is a function of the
//! rig's seed:
//!
//! | decorator | fault |
//! |---|---|
//! | [`ByteFaults`] | bytes dropped or corrupted (XOR with a non-zero byte), each with a probability |
//! | [`Vanishing`] | the device disappears (endpoint closed) for a time window, then comes back |
//! | [`Delay`] | every unit held for a fixed time plus jitter; with a probability, a long stall |
//! | [`Cutoff`] | the connection is closed a given time after it was opened |
//! | [`Tracer`] | no fault: counts and logs (at `trace` level) what the device sent |
//!
//! Time is passed in (`t_s`, seconds of rig time), never read inside a decorator; only
//! [`Delay`] sleeps, because holding a reply back *is* its fault. Every decorator counts what
//! it did in the chain's shared [`LinkStats`], so a test can compare what a decoder saw with
//! what was injected.

use std::io;
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::rng::Rng;

/// A byte link as a device sees it.
pub trait Link: Send {
    /// Sends one unit (frame, line, reply) at rig time `t_s`. An error means the link is
    /// broken for good (a closed connection); a device with nobody listening is not an error.
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()>;

    /// Lets time-driven decorators act when nothing is sent (a vanish that starts or ends, a
    /// connection cut that falls due). Errors as for [`Link::send`].
    fn tick(&mut self, _t_s: f64) -> io::Result<()> {
        Ok(())
    }

    /// Takes the endpoint away: a pseudo-terminal is closed (its reader sees EOF or an I/O
    /// error) and its symlink removed; a socket is shut down.
    fn detach(&mut self) -> io::Result<()> {
        Ok(())
    }

    /// Brings a detached endpoint back (a new pseudo-terminal behind the same symlink).
    fn reattach(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl<L: Link + ?Sized> Link for Box<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        (**self).send(t_s, bytes)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        (**self).tick(t_s)
    }
    fn detach(&mut self) -> io::Result<()> {
        (**self).detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        (**self).reattach()
    }
}

/// What one device's link chain did, shared between its decorators, its endpoint and the
/// [`super::RigHandle`]. All counters only grow.
#[derive(Debug, Default)]
pub struct LinkStats {
    /// Units the device handed to the chain (counted by [`Tracer`]).
    pub units: AtomicU64,
    /// Bytes the device handed to the chain (counted by [`Tracer`]).
    pub bytes: AtomicU64,
    /// Bytes removed by [`ByteFaults`].
    pub dropped_bytes: AtomicU64,
    /// Bytes altered by [`ByteFaults`].
    pub corrupted_bytes: AtomicU64,
    /// Bytes discarded while the device had vanished ([`Vanishing`]).
    pub vanished_bytes: AtomicU64,
    /// Times the device vanished.
    pub vanishes: AtomicU64,
    /// Times it came back.
    pub returns: AtomicU64,
    /// Units held back by [`Delay`], and of those, stalls.
    pub delayed_units: AtomicU64,
    /// Long stalls injected by [`Delay`].
    pub stalls: AtomicU64,
    /// Total time held back by [`Delay`], microseconds.
    pub delay_us: AtomicU64,
    /// Connections closed by [`Cutoff`].
    pub cuts: AtomicU64,
    /// Bytes the endpoint wrote.
    pub written_bytes: AtomicU64,
    /// Bytes the endpoint discarded because no reader had it open (as a USB host does).
    pub unread_bytes: AtomicU64,
    /// Bytes the endpoint discarded because its buffer was full (a reader that stopped reading).
    pub overflow_bytes: AtomicU64,
    /// Times a reader opened the endpoint.
    pub opens: AtomicU64,
}

/// A plain copy of [`LinkStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounts {
    pub units: u64,
    pub bytes: u64,
    pub dropped_bytes: u64,
    pub corrupted_bytes: u64,
    pub vanished_bytes: u64,
    pub vanishes: u64,
    pub returns: u64,
    pub delayed_units: u64,
    pub stalls: u64,
    pub delay_us: u64,
    pub cuts: u64,
    pub written_bytes: u64,
    pub unread_bytes: u64,
    pub overflow_bytes: u64,
    pub opens: u64,
}

impl LinkStats {
    /// A snapshot of every counter.
    pub fn counts(&self) -> LinkCounts {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LinkCounts {
            units: g(&self.units),
            bytes: g(&self.bytes),
            dropped_bytes: g(&self.dropped_bytes),
            corrupted_bytes: g(&self.corrupted_bytes),
            vanished_bytes: g(&self.vanished_bytes),
            vanishes: g(&self.vanishes),
            returns: g(&self.returns),
            delayed_units: g(&self.delayed_units),
            stalls: g(&self.stalls),
            delay_us: g(&self.delay_us),
            cuts: g(&self.cuts),
            written_bytes: g(&self.written_bytes),
            unread_bytes: g(&self.unread_bytes),
            overflow_bytes: g(&self.overflow_bytes),
            opens: g(&self.opens),
        }
    }
}

/// Adds `n` to a counter.
#[inline]
pub(crate) fn add(counter: &AtomicU64, n: u64) {
    counter.fetch_add(n, Ordering::Relaxed);
}

// ---------------------------------------------------------------------------------------------
// Tracer

/// Counts every unit and byte the device sends and logs them at `trace` level
/// (`RUST_LOG=robocap::rig=trace`), then passes them on unchanged.
pub struct Tracer<L> {
    inner: L,
    name: &'static str,
    stats: Arc<LinkStats>,
}

impl<L: Link> Tracer<L> {
    pub fn new(inner: L, name: &'static str, stats: Arc<LinkStats>) -> Self {
        Tracer { inner, name, stats }
    }
}

impl<L: Link> Link for Tracer<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        add(&self.stats.units, 1);
        add(&self.stats.bytes, bytes.len() as u64);
        tracing::trace!(device = self.name, t_s, len = bytes.len(), bytes = ?Hex(bytes), "send");
        self.inner.send(t_s, bytes)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        self.inner.tick(t_s)
    }
    fn detach(&mut self) -> io::Result<()> {
        tracing::trace!(device = self.name, "detach");
        self.inner.detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        tracing::trace!(device = self.name, "reattach");
        self.inner.reattach()
    }
}

/// Bytes as space-separated hex in a log line.
struct Hex<'a>(&'a [u8]);

impl std::fmt::Debug for Hex<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, b) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// ByteFaults

/// Drops each byte with probability `drop_p` and otherwise corrupts it (XOR with a uniformly
/// drawn non-zero byte) with probability `corrupt_p`; inside a garbage window every byte is
/// replaced by a random one (a wrong baud rate, a noisy cable).
pub struct ByteFaults<L> {
    inner: L,
    rng: Rng,
    drop_p: f64,
    corrupt_p: f64,
    garbage: Vec<Window>,
    buf: Vec<u8>,
    stats: Arc<LinkStats>,
}

impl<L: Link> ByteFaults<L> {
    /// # Panics
    /// If a probability is outside `[0, 1]` or their sum exceeds 1.
    #[track_caller]
    pub fn new(inner: L, rng: Rng, drop_p: f64, corrupt_p: f64, stats: Arc<LinkStats>) -> Self {
        assert!(
            (0.0..=1.0).contains(&drop_p)
                && (0.0..=1.0).contains(&corrupt_p)
                && drop_p + corrupt_p <= 1.0,
            "byte fault probabilities drop {drop_p}, corrupt {corrupt_p} must lie in [0, 1] and sum to at most 1"
        );
        ByteFaults {
            inner,
            rng,
            drop_p,
            corrupt_p,
            garbage: Vec::new(),
            buf: Vec::with_capacity(64),
            stats,
        }
    }

    /// Sends random bytes instead of the real ones during `windows`.
    pub fn with_garbage(mut self, windows: Vec<Window>) -> Self {
        self.garbage = windows;
        self
    }
}

impl<L: Link> Link for ByteFaults<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        if self.garbage.iter().any(|w| w.contains(t_s)) {
            self.buf.clear();
            for _ in bytes {
                self.buf.push(self.rng.below(256) as u8);
            }
            add(&self.stats.corrupted_bytes, bytes.len() as u64);
            return self.inner.send(t_s, &self.buf);
        }
        if self.drop_p == 0.0 && self.corrupt_p == 0.0 {
            return self.inner.send(t_s, bytes);
        }
        self.buf.clear();
        let (mut dropped, mut corrupted) = (0u64, 0u64);
        for &b in bytes {
            let u = self.rng.uniform_f64();
            if u < self.drop_p {
                dropped += 1;
            } else if u < self.drop_p + self.corrupt_p {
                corrupted += 1;
                self.buf.push(b ^ (1 + self.rng.below(255)) as u8);
            } else {
                self.buf.push(b);
            }
        }
        add(&self.stats.dropped_bytes, dropped);
        add(&self.stats.corrupted_bytes, corrupted);
        if self.buf.is_empty() {
            return Ok(());
        }
        self.inner.send(t_s, &self.buf)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        self.inner.tick(t_s)
    }
    fn detach(&mut self) -> io::Result<()> {
        self.inner.detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        self.inner.reattach()
    }
}

// ---------------------------------------------------------------------------------------------
// Vanishing

/// A time window `[at_s, at_s + for_s)` of rig time (a fault's active period).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// Start, seconds of rig time.
    pub at_s: f64,
    /// Length, seconds.
    pub for_s: f64,
}

impl Window {
    /// Whether `t_s` lies in the window.
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.at_s + self.for_s
    }
}

/// Detaches its endpoint at the start of each window and reattaches it at the end; while the
/// device is gone, what it sends is discarded (and counted).
pub struct Vanishing<L> {
    inner: L,
    /// Windows not yet started, earliest last (popped from the end).
    pending: Vec<Window>,
    /// End of the current window while the device is gone.
    gone_until: Option<f64>,
    stats: Arc<LinkStats>,
}

impl<L: Link> Vanishing<L> {
    pub fn new(inner: L, mut windows: Vec<Window>, stats: Arc<LinkStats>) -> Self {
        windows.sort_by(|a, b| b.at_s.total_cmp(&a.at_s));
        Vanishing {
            inner,
            pending: windows,
            gone_until: None,
            stats,
        }
    }

    fn advance(&mut self, t_s: f64) -> io::Result<()> {
        loop {
            if let Some(end) = self.gone_until {
                if t_s < end {
                    return Ok(());
                }
                self.inner.reattach()?;
                self.gone_until = None;
                add(&self.stats.returns, 1);
                tracing::info!(t_s, "rig fault: device is back");
            }
            match self.pending.last() {
                Some(w) if t_s >= w.at_s => {
                    let w = self.pending.pop().expect("just looked");
                    self.inner.detach()?;
                    self.gone_until = Some(w.at_s + w.for_s);
                    add(&self.stats.vanishes, 1);
                    tracing::info!(t_s, for_s = w.for_s, "rig fault: device vanished");
                }
                _ => return Ok(()),
            }
        }
    }
}

impl<L: Link> Link for Vanishing<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        self.advance(t_s)?;
        if self.gone_until.is_some() {
            add(&self.stats.vanished_bytes, bytes.len() as u64);
            return Ok(());
        }
        self.inner.send(t_s, bytes)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        self.advance(t_s)?;
        self.inner.tick(t_s)
    }
    fn detach(&mut self) -> io::Result<()> {
        self.inner.detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        self.inner.reattach()
    }
}

// ---------------------------------------------------------------------------------------------
// Delay

/// How long [`Delay`] holds each unit back: `fixed + U(0, jitter)`, plus `stall` with
/// probability `stall_p`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DelaySchedule {
    pub fixed: Duration,
    pub jitter: Duration,
    pub stall_p: f64,
    pub stall: Duration,
    /// Stalls happen only from this rig time on, s (so a test can let set-up pass first).
    pub stall_from_s: f64,
}

impl DelaySchedule {
    /// True when it never delays anything.
    pub fn is_none(&self) -> bool {
        self.fixed.is_zero()
            && self.jitter.is_zero()
            && (self.stall_p == 0.0 || self.stall.is_zero())
    }

    /// The next hold-back time at rig time `t_s` and whether it is a stall.
    pub fn draw(&self, rng: &mut Rng, t_s: f64) -> (Duration, bool) {
        let mut d = self.fixed + self.jitter.mul_f64(rng.uniform_f64());
        let stalled =
            self.stall_p > 0.0 && rng.uniform_f64() < self.stall_p && t_s >= self.stall_from_s;
        if stalled {
            d += self.stall;
        }
        (d, stalled)
    }
}

/// Holds every unit back by a time drawn from its [`DelaySchedule`] before passing it on —
/// an arm controller that answers late, or now and then stalls. It blocks the calling thread,
/// which is the point: a stalled controller also reads nothing meanwhile.
pub struct Delay<L> {
    inner: L,
    rng: Rng,
    schedule: DelaySchedule,
    stats: Arc<LinkStats>,
}

impl<L: Link> Delay<L> {
    pub fn new(inner: L, rng: Rng, schedule: DelaySchedule, stats: Arc<LinkStats>) -> Self {
        Delay {
            inner,
            rng,
            schedule,
            stats,
        }
    }
}

impl<L: Link> Link for Delay<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        if !self.schedule.is_none() {
            let (d, stalled) = self.schedule.draw(&mut self.rng, t_s);
            add(&self.stats.delayed_units, 1);
            add(&self.stats.delay_us, d.as_micros() as u64);
            if stalled {
                add(&self.stats.stalls, 1);
                tracing::debug!(t_s, ms = d.as_secs_f64() * 1e3, "rig fault: reply stalled");
            }
            std::thread::sleep(d);
        }
        self.inner.send(t_s, bytes)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        self.inner.tick(t_s)
    }
    fn detach(&mut self) -> io::Result<()> {
        self.inner.detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        self.inner.reattach()
    }
}

// ---------------------------------------------------------------------------------------------
// Cutoff

/// Closes the connection (detaches its endpoint) once rig time reaches `at_s`; every call
/// after that fails with `ConnectionAborted`, so the device's loop ends.
pub struct Cutoff<L> {
    inner: L,
    at_s: Option<f64>,
    cut: bool,
    stats: Arc<LinkStats>,
}

impl<L: Link> Cutoff<L> {
    /// `at_s = None` never cuts.
    pub fn new(inner: L, at_s: Option<f64>, stats: Arc<LinkStats>) -> Self {
        Cutoff {
            inner,
            at_s,
            cut: false,
            stats,
        }
    }

    fn check(&mut self, t_s: f64) -> io::Result<()> {
        if !self.cut && self.at_s.is_some_and(|at| t_s >= at) {
            self.cut = true;
            add(&self.stats.cuts, 1);
            tracing::info!(t_s, "rig fault: connection dropped");
            let _ = self.inner.detach();
        }
        if self.cut {
            return Err(io::Error::new(
                io::ErrorKind::ConnectionAborted,
                "connection dropped by the rig's fault injector",
            ));
        }
        Ok(())
    }
}

impl<L: Link> Link for Cutoff<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        self.check(t_s)?;
        self.inner.send(t_s, bytes)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        self.check(t_s)?;
        self.inner.tick(t_s)
    }
    fn detach(&mut self) -> io::Result<()> {
        self.inner.detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        self.inner.reattach()
    }
}

// ---------------------------------------------------------------------------------------------
// Endpoints

/// A connected TCP socket as a link: `send` writes the whole unit.
pub struct TcpLink {
    stream: TcpStream,
    stats: Arc<LinkStats>,
}

impl TcpLink {
    pub fn new(stream: TcpStream, stats: Arc<LinkStats>) -> Self {
        TcpLink { stream, stats }
    }
}

impl Link for TcpLink {
    fn send(&mut self, _t_s: f64, bytes: &[u8]) -> io::Result<()> {
        use std::io::Write as _;
        self.stream.write_all(bytes)?;
        add(&self.stats.written_bytes, bytes.len() as u64);
        Ok(())
    }
    fn detach(&mut self) -> io::Result<()> {
        self.stream.shutdown(Shutdown::Both)
    }
}

/// A link that keeps what it is sent, for tests of the decorators.
#[derive(Debug, Default)]
pub struct Capture {
    /// Every unit received, with its time.
    pub units: Vec<(f64, Vec<u8>)>,
    /// Calls of `detach` and `reattach`, in order (`true` = detach).
    pub attach_log: Vec<bool>,
}

impl Link for Capture {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        self.units.push((t_s, bytes.to_vec()));
        Ok(())
    }
    fn detach(&mut self) -> io::Result<()> {
        self.attach_log.push(true);
        Ok(())
    }
    fn reattach(&mut self) -> io::Result<()> {
        self.attach_log.push(false);
        Ok(())
    }
}

impl Link for &mut Capture {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        (**self).send(t_s, bytes)
    }
    fn detach(&mut self) -> io::Result<()> {
        (**self).detach()
    }
    fn reattach(&mut self) -> io::Result<()> {
        (**self).reattach()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats() -> Arc<LinkStats> {
        Arc::new(LinkStats::default())
    }

    #[test]
    fn byte_faults_are_seeded_and_counted() {
        let run = |seed| {
            let mut cap = Capture::default();
            let s = stats();
            {
                let mut l =
                    ByteFaults::new(&mut cap, Rng::seed_from_u64(seed), 0.1, 0.1, s.clone());
                for i in 0..1000u32 {
                    l.send(i as f64, &[0xAA; 17]).unwrap();
                }
            }
            (cap.units, s.counts())
        };
        let (a, ca) = run(7);
        let (b, cb) = run(7);
        assert_eq!(a, b, "same seed, same faults");
        let total: usize = a.iter().map(|(_, u)| u.len()).sum();
        assert_eq!(total as u64 + ca.dropped_bytes, 17_000);
        let altered = a
            .iter()
            .flat_map(|(_, u)| u.iter())
            .filter(|&&x| x != 0xAA)
            .count();
        assert_eq!(altered as u64, ca.corrupted_bytes);
        assert!((1400..2000).contains(&ca.dropped_bytes), "{ca:?}");
        assert!((1400..2000).contains(&ca.corrupted_bytes), "{ca:?}");
        let (c, _) = run(8);
        assert_ne!(a, c);
        assert_eq!(cb, ca);
    }

    #[test]
    fn vanishing_detaches_in_its_window_only() {
        let mut cap = Capture::default();
        let s = stats();
        {
            let w = vec![
                Window {
                    at_s: 1.0,
                    for_s: 0.5,
                },
                Window {
                    at_s: 3.0,
                    for_s: 0.25,
                },
            ];
            let mut l = Vanishing::new(&mut cap, w, s.clone());
            for i in 0..40 {
                let t = i as f64 * 0.1;
                l.send(t, &[i as u8]).unwrap();
            }
        }
        assert_eq!(cap.attach_log, vec![true, false, true, false]);
        let kept: Vec<u8> = cap.units.iter().map(|(_, u)| u[0]).collect();
        // 1.0..1.5 (t = 1.0 .. 1.4 → 5 units) and 3.0..3.25 (3 units) are lost.
        assert_eq!(kept.len(), 40 - 5 - 3);
        assert!(!kept.contains(&10) && !kept.contains(&14) && kept.contains(&15));
        assert_eq!(s.counts().vanishes, 2);
        assert_eq!(s.counts().returns, 2);
        assert_eq!(s.counts().vanished_bytes, 8);
    }

    #[test]
    fn cutoff_fails_from_its_time_on() {
        let mut cap = Capture::default();
        let s = stats();
        let mut l = Cutoff::new(&mut cap, Some(2.0), s.clone());
        l.send(1.0, b"a").unwrap();
        assert!(l.tick(1.5).is_ok());
        let e = l.tick(2.0).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::ConnectionAborted);
        assert!(l.send(2.1, b"b").is_err());
        drop(l);
        assert_eq!(cap.units.len(), 1);
        assert_eq!(cap.attach_log, vec![true]);
        assert_eq!(s.counts().cuts, 1);
    }

    #[test]
    fn delay_schedule_draws_fixed_jitter_and_stalls() {
        let sched = DelaySchedule {
            fixed: Duration::from_millis(5),
            jitter: Duration::from_millis(2),
            stall_p: 0.25,
            stall: Duration::from_millis(190),
            stall_from_s: 0.0,
        };
        let mut rng = Rng::seed_from_u64(3);
        let mut stalls = 0;
        for _ in 0..4000 {
            let (d, stalled) = sched.draw(&mut rng, 0.0);
            let base = if stalled { 195 } else { 5 };
            assert!(d >= Duration::from_millis(base) && d <= Duration::from_millis(base + 2));
            stalls += stalled as u32;
        }
        assert!((850..1150).contains(&stalls), "{stalls}");
        assert!(DelaySchedule::default().is_none());
    }
}
