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
//! | [`GarbageBursts`] | with a probability per unit, a burst of 1-16 random, 0xFF-rich bytes inserted into it (or written over it) |
//! | [`Stall`] | delivery stalls: units held back (at a rate, or in fixed windows), then written all at once |
//! | [`Batch`] | units held and written in groups (several scale lines in one read) |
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
    /// Long stalls injected by [`Delay`] (arm replies) or delivery stalls by [`Stall`].
    pub stalls: AtomicU64,
    /// Units [`Stall`] held back and then delivered late.
    pub stalled_units: AtomicU64,
    /// Longest delivery stall of [`Stall`], microseconds of rig time from its start to the
    /// write that ended it.
    pub longest_stall_us: AtomicU64,
    /// Bursts injected by [`GarbageBursts`].
    pub garbage_bursts: AtomicU64,
    /// Bytes [`GarbageBursts`] inserted (the stream grew by exactly this).
    pub inserted_bytes: AtomicU64,
    /// Bytes [`GarbageBursts`] wrote over (replaced in place; a random byte may equal the one
    /// it replaced).
    pub overwritten_bytes: AtomicU64,
    /// Groups of more than one unit written together by [`Batch`].
    pub batches: AtomicU64,
    /// Units written in those groups.
    pub batched_units: AtomicU64,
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
    /// Units the device handed to the chain (counted by [`Tracer`]).
    pub units: u64,
    /// Bytes the device handed to the chain (counted by [`Tracer`]).
    pub bytes: u64,
    /// Bytes removed by [`ByteFaults`].
    pub dropped_bytes: u64,
    /// Bytes altered by [`ByteFaults`].
    pub corrupted_bytes: u64,
    /// Bytes discarded while the device had vanished ([`Vanishing`]).
    pub vanished_bytes: u64,
    /// Times the device vanished.
    pub vanishes: u64,
    /// Times it came back.
    pub returns: u64,
    /// Units held back by [`Delay`], and of those, stalls.
    pub delayed_units: u64,
    /// Long stalls injected by [`Delay`] (arm replies) or delivery stalls by [`Stall`].
    pub stalls: u64,
    /// Units [`Stall`] held back and then delivered late.
    pub stalled_units: u64,
    /// Longest delivery stall of [`Stall`], microseconds of rig time from its start to the
    /// write that ended it.
    pub longest_stall_us: u64,
    /// Bursts injected by [`GarbageBursts`].
    pub garbage_bursts: u64,
    /// Bytes [`GarbageBursts`] inserted (the stream grew by exactly this).
    pub inserted_bytes: u64,
    /// Bytes [`GarbageBursts`] wrote over (replaced in place; a random byte may equal the one
    /// it replaced).
    pub overwritten_bytes: u64,
    /// Groups of more than one unit written together by [`Batch`].
    pub batches: u64,
    /// Units written in those groups.
    pub batched_units: u64,
    /// Total time held back by [`Delay`], microseconds.
    pub delay_us: u64,
    /// Connections closed by [`Cutoff`].
    pub cuts: u64,
    /// Bytes the endpoint wrote.
    pub written_bytes: u64,
    /// Bytes the endpoint discarded because no reader had it open (as a USB host does).
    pub unread_bytes: u64,
    /// Bytes the endpoint discarded because its buffer was full (a reader that stopped reading).
    pub overflow_bytes: u64,
    /// Times a reader opened the endpoint.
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
            stalled_units: g(&self.stalled_units),
            longest_stall_us: g(&self.longest_stall_us),
            garbage_bursts: g(&self.garbage_bursts),
            inserted_bytes: g(&self.inserted_bytes),
            overwritten_bytes: g(&self.overwritten_bytes),
            batches: g(&self.batches),
            batched_units: g(&self.batched_units),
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
    /// Traces `inner` under `name` (the device, in the log lines), counting into `stats`.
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
// GarbageBursts

/// How [`GarbageBursts`] puts its burst into a unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GarbageMode {
    /// The burst is inserted: the unit grows by the burst's length (electrical noise on a
    /// USB cable that the host's UART took for bytes).
    #[default]
    Insert,
    /// The burst replaces as many of the unit's bytes in place: its length is unchanged.
    Overwrite,
}

/// Longest burst [`GarbageBursts`] injects, bytes.
pub const MAX_BURST: usize = 16;

/// With probability `p` per unit, a burst of 1-[`MAX_BURST`] random bytes, each 0xFF with
/// probability 1/2 and otherwise uniform (so bursts are rich in would-be frame headers), put
/// into the unit at a uniform offset: inserted at `0..=len`, or written over `len` bytes at
/// `0..=len - n` ([`GarbageMode`]; an overwrite burst is cut to the unit's length).
pub struct GarbageBursts<L> {
    inner: L,
    rng: Rng,
    p: f64,
    mode: GarbageMode,
    buf: Vec<u8>,
    stats: Arc<LinkStats>,
}

impl<L: Link> GarbageBursts<L> {
    /// # Panics
    /// If `p` is outside `[0, 1]`.
    #[track_caller]
    pub fn new(inner: L, rng: Rng, p: f64, mode: GarbageMode, stats: Arc<LinkStats>) -> Self {
        assert!(
            (0.0..=1.0).contains(&p),
            "garbage burst probability {p} must lie in [0, 1]"
        );
        GarbageBursts {
            inner,
            rng,
            p,
            mode,
            buf: Vec::with_capacity(64),
            stats,
        }
    }

    fn garbage_byte(&mut self) -> u8 {
        if self.rng.below(2) == 0 {
            0xFF
        } else {
            self.rng.below(256) as u8
        }
    }
}

impl<L: Link> Link for GarbageBursts<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        if self.p == 0.0 || bytes.is_empty() || self.rng.uniform_f64() >= self.p {
            return self.inner.send(t_s, bytes);
        }
        let n = self.rng.range_inclusive(1, MAX_BURST);
        self.buf.clear();
        match self.mode {
            GarbageMode::Insert => {
                let at = self.rng.range_inclusive(0, bytes.len());
                self.buf.extend_from_slice(&bytes[..at]);
                for _ in 0..n {
                    let b = self.garbage_byte();
                    self.buf.push(b);
                }
                self.buf.extend_from_slice(&bytes[at..]);
                add(&self.stats.inserted_bytes, n as u64);
            }
            GarbageMode::Overwrite => {
                let n = n.min(bytes.len());
                let at = self.rng.range_inclusive(0, bytes.len() - n);
                self.buf.extend_from_slice(bytes);
                for i in at..at + n {
                    self.buf[i] = self.garbage_byte();
                }
                add(&self.stats.overwritten_bytes, n as u64);
            }
        }
        add(&self.stats.garbage_bursts, 1);
        tracing::debug!(t_s, n, mode = ?self.mode, "rig fault: garbage burst in a frame");
        let GarbageBursts { inner, buf, .. } = self;
        inner.send(t_s, buf)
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
// Stall

/// When [`Stall`] holds a device's units back.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StallSchedule {
    /// Random stalls per second of rig time (their starts a Poisson process over the time the
    /// device is not stalled); 0 = none.
    pub per_s: f64,
    /// A random stall lasts a uniform draw in `[min_s, max_s]`, seconds.
    pub min_s: f64,
    /// Upper end of a random stall's length, seconds (see `min_s`).
    pub max_s: f64,
    /// Fixed stalls: every unit sent inside a window is held until its end.
    pub windows: Vec<Window>,
}

impl StallSchedule {
    /// True when it never stalls.
    pub fn is_none(&self) -> bool {
        self.per_s == 0.0 && self.windows.is_empty()
    }
}

/// Delivery stalls (a host that does not schedule its USB reader, a hub that buffers): while
/// stalled, every unit is held back; when the stall ends, everything held goes out in one
/// write (with the unit that ended it, if a send did). The units themselves are unchanged, so
/// a Teensy frame keeps the `micros()` of when it was sampled: only its delivery was late.
/// A stall ends at the first send or tick at or after its end (the device threads tick every
/// few ms).
pub struct Stall<L> {
    inner: L,
    rng: Rng,
    schedule: StallSchedule,
    /// Fixed windows not yet reached, earliest last.
    pending: Vec<Window>,
    /// Start of the next random stall, rig time.
    next_random_s: f64,
    /// The stall in progress: (start, end), rig time.
    active: Option<(f64, f64)>,
    held: Vec<u8>,
    stats: Arc<LinkStats>,
}

impl<L: Link> Stall<L> {
    /// # Panics
    /// If the rate is negative or not finite, or a random stall's range is not
    /// `0 < min_s <= max_s` while the rate is positive.
    #[track_caller]
    pub fn new(inner: L, mut rng: Rng, schedule: StallSchedule, stats: Arc<LinkStats>) -> Self {
        assert!(
            schedule.per_s.is_finite() && schedule.per_s >= 0.0,
            "stall rate {} must be >= 0",
            schedule.per_s
        );
        assert!(
            schedule.per_s == 0.0 || (schedule.min_s > 0.0 && schedule.min_s <= schedule.max_s),
            "stall lengths {}..{} s need 0 < min <= max",
            schedule.min_s,
            schedule.max_s
        );
        let mut pending = schedule.windows.clone();
        pending.sort_by(|a, b| b.at_s.total_cmp(&a.at_s));
        let next_random_s = exponential(&mut rng, schedule.per_s);
        Stall {
            inner,
            rng,
            schedule,
            pending,
            next_random_s,
            active: None,
            held: Vec::with_capacity(1024),
            stats,
        }
    }

    /// Ends a stall that is due (returns true when it did: the caller then writes `held`), or
    /// starts one.
    fn advance(&mut self, t_s: f64) -> bool {
        if let Some((_, end)) = self.active {
            return t_s >= end;
        }
        while self.pending.last().is_some_and(|w| t_s >= w.at_s + w.for_s) {
            self.pending.pop();
        }
        if let Some(w) = self.pending.last().filter(|w| w.contains(t_s)) {
            self.active = Some((t_s, w.at_s + w.for_s));
            self.pending.pop();
        } else if t_s >= self.next_random_s {
            let s = &self.schedule;
            let len = s.min_s + (s.max_s - s.min_s) * self.rng.uniform_f64();
            self.active = Some((t_s, t_s + len));
        }
        if let Some((_, end)) = self.active {
            add(&self.stats.stalls, 1);
            tracing::debug!(t_s, for_s = end - t_s, "rig fault: delivery stalled");
        }
        false
    }

    /// Writes what was held (plus `extra`) in one send, and ends the stall.
    fn release(&mut self, t_s: f64, extra: &[u8]) -> io::Result<()> {
        let (start, end) = self.active.take().expect("a stall in progress");
        self.held.extend_from_slice(extra);
        self.stats
            .longest_stall_us
            .fetch_max(((t_s - start) * 1e6) as u64, Ordering::Relaxed);
        if self.schedule.per_s > 0.0 {
            self.next_random_s = end.max(t_s) + exponential(&mut self.rng, self.schedule.per_s);
        }
        let r = if self.held.is_empty() {
            Ok(())
        } else {
            self.inner.send(t_s, &self.held)
        };
        self.held.clear();
        r
    }
}

/// An exponential draw of rate `per_s` (infinite for rate 0).
fn exponential(rng: &mut Rng, per_s: f64) -> f64 {
    if per_s > 0.0 {
        -(1.0 - rng.uniform_f64()).ln() / per_s
    } else {
        f64::INFINITY
    }
}

impl<L: Link> Link for Stall<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        if self.advance(t_s) {
            return self.release(t_s, bytes);
        }
        if self.active.is_some() {
            add(&self.stats.stalled_units, 1);
            self.held.extend_from_slice(bytes);
            return Ok(());
        }
        self.inner.send(t_s, bytes)
    }
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        if self.advance(t_s) {
            self.release(t_s, &[])?;
        }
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
// Batch

/// Holds units and writes them in groups: with probability `p` a group is `lines` units long,
/// otherwise one unit. A scale line printed into a USB-serial chip that flushes late, so the
/// reader gets several lines in one read. A group goes out when its last unit is sent (a held
/// group waits for the device's next unit, not for a clock).
pub struct Batch<L> {
    inner: L,
    rng: Rng,
    lines: usize,
    p: f64,
    /// Size of the group being collected (0: none begun).
    group: usize,
    held_units: usize,
    held: Vec<u8>,
    stats: Arc<LinkStats>,
}

impl<L: Link> Batch<L> {
    /// `lines <= 1` never batches.
    ///
    /// # Panics
    /// If `p` is outside `[0, 1]`.
    #[track_caller]
    pub fn new(inner: L, rng: Rng, lines: usize, p: f64, stats: Arc<LinkStats>) -> Self {
        assert!(
            (0.0..=1.0).contains(&p),
            "batch probability {p} must lie in [0, 1]"
        );
        Batch {
            inner,
            rng,
            lines,
            p,
            group: 0,
            held_units: 0,
            held: Vec::with_capacity(256),
            stats,
        }
    }
}

impl<L: Link> Link for Batch<L> {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        if self.lines <= 1 {
            return self.inner.send(t_s, bytes);
        }
        if self.group == 0 {
            self.group = if self.p >= 1.0 || self.rng.uniform_f64() < self.p {
                self.lines
            } else {
                1
            };
        }
        if self.group == 1 && self.held_units == 0 {
            self.group = 0;
            return self.inner.send(t_s, bytes);
        }
        self.held.extend_from_slice(bytes);
        self.held_units += 1;
        if self.held_units < self.group {
            return Ok(());
        }
        add(&self.stats.batches, 1);
        add(&self.stats.batched_units, self.held_units as u64);
        self.group = 0;
        self.held_units = 0;
        let r = self.inner.send(t_s, &self.held);
        self.held.clear();
        r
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
    /// Vanishes `inner` during each of `windows` (given in any order), counting into `stats`.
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
    /// Held back from every unit.
    pub fixed: Duration,
    /// Upper end of the uniform random extra added to every unit.
    pub jitter: Duration,
    /// Probability that a unit also stalls, in [0, 1].
    pub stall_p: f64,
    /// How long a stall adds.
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
    /// Delays `inner`'s units by draws from `schedule` with `rng`, counting into `stats`.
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
    /// Sends over `stream`, counting into `stats`.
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

    /// 17-byte stand-ins for Teensy frames: `FF FF FF`, then the frame number in every byte.
    fn frame(k: u32) -> Vec<u8> {
        let mut f = vec![0xFF, 0xFF, 0xFF];
        f.extend(std::iter::repeat_n((k % 200) as u8, 14));
        f
    }

    #[test]
    fn garbage_bursts_are_counted_byte_for_byte() {
        for mode in [GarbageMode::Insert, GarbageMode::Overwrite] {
            let mut cap = Capture::default();
            let s = stats();
            {
                let mut l =
                    GarbageBursts::new(&mut cap, Rng::seed_from_u64(4), 0.2, mode, s.clone());
                for k in 0..2000 {
                    l.send(k as f64 * 0.01, &frame(k)).unwrap();
                }
            }
            let c = s.counts();
            assert!((320..480).contains(&c.garbage_bursts), "{c:?}");
            let total: u64 = cap.units.iter().map(|(_, u)| u.len() as u64).sum();
            let (mut ff, mut garbage, mut offsets) = (0u64, 0u64, [0u32; 18]);
            for (k, (_, u)) in cap.units.iter().enumerate() {
                let original = frame(k as u32);
                match mode {
                    GarbageMode::Insert => {
                        let n = u.len() - 17;
                        assert!(n <= MAX_BURST);
                        if n == 0 {
                            assert_eq!(u, &original);
                            continue;
                        }
                        // Exactly one offset at which taking the burst out gives the frame back.
                        let at = (0..=17)
                            .find(|&at| u[..at] == original[..at] && u[at + n..] == original[at..])
                            .expect("a burst inside an intact frame");
                        offsets[at] += 1;
                        ff += u[at..at + n].iter().filter(|&&b| b == 0xFF).count() as u64;
                        garbage += n as u64;
                    }
                    GarbageMode::Overwrite => {
                        assert_eq!(u.len(), 17);
                    }
                }
            }
            match mode {
                GarbageMode::Insert => {
                    assert_eq!(
                        total,
                        17 * 2000 + c.inserted_bytes,
                        "the stream grew by exactly that"
                    );
                    assert_eq!(garbage, c.inserted_bytes);
                    assert_eq!(c.overwritten_bytes, 0);
                    // About half the garbage is 0xFF (the bytes of a header), the rest uniform.
                    let share = ff as f64 / garbage as f64;
                    assert!((0.45..0.6).contains(&share), "{share}");
                    assert!(
                        offsets.iter().all(|&n| n > 0),
                        "every offset 0..=17: {offsets:?}"
                    );
                }
                GarbageMode::Overwrite => {
                    assert_eq!(total, 17 * 2000);
                    assert_eq!(c.inserted_bytes, 0);
                    assert!(c.overwritten_bytes >= c.garbage_bursts);
                    assert!(c.overwritten_bytes <= 16 * c.garbage_bursts);
                }
            }
        }
    }

    #[test]
    fn a_fixed_stall_holds_units_and_writes_them_at_once() {
        let mut cap = Capture::default();
        let s = stats();
        {
            let sched = StallSchedule {
                windows: vec![Window {
                    at_s: 1.0,
                    for_s: 0.3,
                }],
                ..StallSchedule::default()
            };
            let mut l = Stall::new(&mut cap, Rng::seed_from_u64(1), sched, s.clone());
            for k in 0..200u32 {
                l.send(k as f64 * 0.01 + 0.005, &frame(k)).unwrap();
            }
        }
        let c = s.counts();
        assert_eq!((c.stalls, c.stalled_units), (1, 30));
        assert_eq!(c.longest_stall_us, 300_000);
        // 100 units before, one write of the 30 held plus the one that ended the stall, 69 after.
        assert_eq!(cap.units.len(), 100 + 1 + 69);
        let (t, burst) = &cap.units[100];
        assert!((t - 1.305).abs() < 1e-9, "{t}");
        let all: Vec<u8> = (100..131).flat_map(frame).collect();
        assert_eq!(burst, &all, "every held unit, in order, unchanged");
        let joined: Vec<u8> = cap.units.iter().flat_map(|(_, u)| u.clone()).collect();
        assert_eq!(
            joined,
            (0..200).flat_map(frame).collect::<Vec<u8>>(),
            "nothing lost"
        );
    }

    #[test]
    fn random_stalls_come_at_their_rate_and_lengths() {
        let mut cap = Capture::default();
        let s = stats();
        let sched = StallSchedule {
            per_s: 2.0,
            min_s: 0.05,
            max_s: 0.3,
            windows: Vec::new(),
        };
        {
            let mut l = Stall::new(&mut cap, Rng::seed_from_u64(9), sched, s.clone());
            for k in 0..60_000u32 {
                l.send(k as f64 * 0.01, &[k as u8]).unwrap();
                l.tick(k as f64 * 0.01 + 0.005).unwrap();
            }
        }
        let c = s.counts();
        // 600 s at 2 per unstalled second (about 0.35 s of each second is stalled).
        assert!((700..1000).contains(&c.stalls), "{c:?}");
        assert!((290_000..=305_000).contains(&c.longest_stall_us), "{c:?}");
        let delivered: u64 = cap.units.iter().map(|(_, u)| u.len() as u64).sum();
        assert!(
            delivered <= 60_000 && 60_000 - delivered <= 31,
            "at most one stall still held"
        );
        // Every write of several units is one stall's release: as many as stalls, less one
        // still open at the end at most.
        let releases = cap.units.iter().filter(|(_, u)| u.len() > 1).count() as u64;
        assert!(
            releases + 1 >= c.stalls && releases <= c.stalls,
            "{releases} {c:?}"
        );
        // Held units: 5-30 frames each, at 100 Hz.
        let mean = c.stalled_units as f64 / c.stalls as f64;
        assert!((14.0..21.0).contains(&mean), "{mean}");
    }

    #[test]
    fn batch_writes_groups_of_units() {
        let mut cap = Capture::default();
        let s = stats();
        {
            let mut l = Batch::new(&mut cap, Rng::seed_from_u64(2), 3, 1.0, s.clone());
            for k in 0..10u8 {
                l.send(k as f64, &[k, b'\n']).unwrap();
            }
        }
        let got: Vec<&[u8]> = cap.units.iter().map(|(_, u)| &u[..]).collect();
        assert_eq!(
            got,
            vec![
                &b"\x00\n\x01\n\x02\n"[..],
                b"\x03\n\x04\n\x05\n",
                b"\x06\n\x07\n\x08\n"
            ]
        );
        assert_eq!((s.counts().batches, s.counts().batched_units), (3, 9));
        let mut cap = Capture::default();
        {
            let mut l = Batch::new(&mut cap, Rng::seed_from_u64(2), 2, 0.5, stats());
            for k in 0..1000u16 {
                l.send(k as f64, &k.to_le_bytes()).unwrap();
            }
        }
        let pairs = cap.units.iter().filter(|(_, u)| u.len() == 4).count();
        assert!((280..390).contains(&pairs), "{pairs}");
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
