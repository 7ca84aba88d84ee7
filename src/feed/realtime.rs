//! The control thread: the tick on the wall clock, pinned, on absolute 10 ms deadlines.
//!
//! [`RealtimeFeed`] is the controller's feed here. Per period it wakes at the deadline
//! ([`robocap_rt::Periodic`]), drains the jaws' rings and the arm's event channel into fixed
//! stack buffers ([`Feed::next`]); the controller ticks; the feed pushes its command into the
//! arm's ring and its record into the telemetry ring and records the latencies
//! ([`Feed::apply`]). Nothing here allocates, locks or makes a system call but the sleep and
//! the clock: the jaws' rings and the command and telemetry rings are rtrb's wait-free SPSC
//! queues, the arm's events (two producers, the arm link's command and report threads) a
//! bounded crossbeam channel, the buffers `heapless`, the histograms preallocated. A full
//! ring is counted, never waited on.
//!
//! Latencies, all on [`robocap_rt::now_ns`]:
//! - wake-up lateness: deadline to wake-up;
//! - compute: wake-up to the end of the tick's work;
//! - sample-to-command: from draining the newest sample (the tick's start) to the command
//!   being in the arm's ring — what the controller adds between a sample and the arm;
//! - sample age: a sample's arrival at the reader to its drain (up to a period: the readers
//!   and the loop are not phase-locked);
//! - command-to-wire: a command's push to its request being written to the socket by the arm
//!   thread (reported back by [`ArmEvent::Ack`]).

use crate::io::Counter;
use robocap_controller::{ArmCommand, ArmEvent, JawSample};
use robocap_controller::{Controller, Outcome, TickInputs, TickRecord, TICK_NS};
use robocap_controller::{Feed, Phase, TickOutputs};
use robocap_rt::{now_ns, LatencyHistogram, LoopStats, Periodic, RtGrant, RtRequest};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Samples per jaw one tick takes off its ring (a tick normally finds one; after a stalled
/// delivery it finds many, and what is beyond this stays in the ring for the next tick: every
/// sample reaches the controller, which catches up from their stamps).
pub const DRAIN_SAMPLES: usize = 16;
/// Arm events one tick takes off its ring.
pub const DRAIN_EVENTS: usize = 32;

/// The rings of the control thread.
pub struct LoopRings {
    /// Each jaw's samples, from its reader thread.
    pub jaws: [rtrb::Consumer<JawSample>; 2],
    /// The arm link's events, from its two threads.
    pub arm_events: crossbeam_channel::Receiver<ArmEvent>,
    /// Commands to the arm link's command thread.
    pub commands: rtrb::Producer<ArmCommand>,
    /// Every tick's record, to the recorder.
    pub telemetry: rtrb::Producer<TickRecord>,
}

/// How the control thread runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    /// Period, ns (10 ms: the sensors' rate; tests may run faster).
    pub period_ns: u64,
    /// Busy-wait this long before each deadline, ns (0: sleep only).
    pub spin_ns: u64,
    /// Wake this long before the spin to pull the PWP's weights into the cache, ns (0: never).
    /// A forward on cold weights takes 3-4 times a hot one.
    pub warm_ns: u64,
    /// Shift the tick grid once, while waiting to pour, so that each deadline falls this long
    /// after the later jaw's sample arrives, ns (`None`: keep the grid where it started).
    /// Samples are then at most about this old when drained, instead of up to a period.
    pub phase_lock_ns: Option<u64>,
    /// Core, SCHED_FIFO priority, mlockall.
    pub rt: RtRequest,
    /// Stop after this many ticks even if the pour is not finished (0: no limit).
    pub max_ticks: u64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            period_ns: TICK_NS,
            spin_ns: 0,
            warm_ns: 400_000,
            phase_lock_ns: Some(2_000_000),
            rt: RtRequest::default(),
            max_ticks: 0,
        }
    }
}

/// Counters of what the loop could not pass on.
#[derive(Debug, Default)]
pub struct LoopCounters {
    /// Samples dropped by the loop: none since samples beyond [`DRAIN_SAMPLES`] wait in their
    /// ring (kept in the report's schema).
    pub samples_dropped: Counter,
    /// Events dropped because a tick found more than [`DRAIN_EVENTS`].
    pub events_dropped: Counter,
    /// Commands not sent because the arm's ring was full.
    pub commands_dropped: Counter,
    /// Records not kept because the telemetry ring was full.
    pub telemetry_dropped: Counter,
}

/// What the control thread returns.
pub struct LoopResult {
    /// The rings, handed back so that the caller can drain what arrives after the loop.
    pub rings: LoopRings,
    /// The controller as the loop left it (its transitions; it can still observe the arm).
    pub controller: Controller,
    /// The controller's outcome when the loop ended.
    pub outcome: Outcome,
    /// Ticks, overruns, wake-up lateness, compute time and tick-to-command latency.
    pub stats: LoopStats,
    /// Each capacitance sample's age when the tick that used it started (received to start).
    pub sample_age: LatencyHistogram,
    /// Each acknowledged command's time from issue to its write to the arm's socket.
    pub command_to_wire: LatencyHistogram,
    /// What the control thread asked of the OS (core, `SCHED_FIFO`, mlockall) and was granted.
    pub grant: RtGrant,
}

/// Bytes of stack touched before the loop starts, so that it never page-faults on growth.
const PREFAULT_STACK: usize = 256 * 1024;

/// Starts the control thread. It applies `cfg.rt` to itself (refusals are in the returned
/// grant, not errors), then ticks until the pour finishes or `cfg.max_ticks` pass. Setting
/// `interrupt` makes the pour rotate back and abort (the tick's `Fault::Interrupted`); it
/// never leaves the arm tilted.
pub fn spawn_control_thread(
    controller: Controller,
    rings: LoopRings,
    cfg: LoopConfig,
    interrupt: Arc<AtomicBool>,
    counters: Arc<LoopCounters>,
) -> Result<JoinHandle<LoopResult>, robocap_rt::SetupError> {
    cfg.rt.validate()?;
    std::thread::Builder::new()
        .name("robocap-control".into())
        .stack_size(PREFAULT_STACK * 2)
        .spawn(move || {
            let grant = robocap_rt::apply(&cfg.rt).expect("validated before spawning");
            robocap_rt::prefault_stack(PREFAULT_STACK);
            // Subnormal weights and activations would cost a slow path per multiply.
            robocap_rt::flush_denormals();
            run_loop(controller, rings, cfg, &interrupt, &counters, grant)
        })
        .map_err(|source| robocap_rt::SetupError::Spawn {
            name: "robocap-control",
            source,
        })
}

/// Takes up to `N` items off a channel into `buf`, dropping (and counting) the oldest beyond
/// what it held at the start; what arrives meanwhile waits for the next tick.
fn drain<T: Copy, const N: usize>(
    channel: &crossbeam_channel::Receiver<T>,
    buf: &mut heapless::Vec<T, N>,
    dropped: &Counter,
) {
    buf.clear();
    let available = channel.len();
    for _ in N..available {
        if channel.try_recv().is_ok() {
            dropped.add(1);
        }
    }
    while !buf.is_full() {
        match channel.try_recv() {
            Ok(item) => {
                let _ = buf.push(item);
            }
            Err(_) => break,
        }
    }
}

/// Takes up to `N` items off a ring into `buf`, oldest first; the rest wait for the next tick.
fn take_up_to<T: Copy, const N: usize>(
    ring: &mut rtrb::Consumer<T>,
    buf: &mut heapless::Vec<T, N>,
) {
    buf.clear();
    while !buf.is_full() {
        match ring.pop() {
            Ok(item) => {
                let _ = buf.push(item);
            }
            Err(_) => break,
        }
    }
}

/// Ticks with both jaws delivering whose arrival times decide the shift (0.3 s, within the
/// controller's `ready_min_s`).
const PHASE_LOCK_TICKS: usize = 30;

/// The one-time shift of the tick grid onto the sensors' phase.
struct PhaseLock {
    margin_ns: Option<u64>,
    /// The first arrival seen: offsets are taken from it, modulo the period.
    reference_ns: Option<u64>,
    offsets: [i64; PHASE_LOCK_TICKS],
    seen: usize,
    done: bool,
}

impl PhaseLock {
    fn new(margin_ns: Option<u64>) -> PhaseLock {
        PhaseLock {
            margin_ns,
            reference_ns: None,
            offsets: [0; PHASE_LOCK_TICKS],
            seen: 0,
            done: margin_ns.is_none(),
        }
    }

    /// After a tick at `now`: the next deadline of the shifted grid, once, when due.
    ///
    /// Each tick's later-jaw arrival is taken relative to the first, modulo the period (into
    /// `(-P/2, P/2]`); the grid goes `margin` after the 90th percentile of those offsets, so
    /// that a late arrival or two (a burst on the sensors' side) does not place it wrongly.
    fn offer(
        &mut self,
        jaws: &[heapless::Vec<JawSample, DRAIN_SAMPLES>; 2],
        now: u64,
        period: u64,
        lead: u64,
    ) -> Option<u64> {
        if self.done || jaws.iter().any(|j| j.is_empty()) {
            return None;
        }
        let later = jaws
            .iter()
            .filter_map(|j| j.last().map(|s| s.received_ns))
            .max()?;
        let reference = *self.reference_ns.get_or_insert(later);
        let p = period as i64;
        let mut offset = (later as i64 - reference as i64).rem_euclid(p);
        if offset > p / 2 {
            offset -= p;
        }
        self.offsets[self.seen] = offset;
        self.seen += 1;
        if self.seen < PHASE_LOCK_TICKS {
            return None;
        }
        self.done = true;
        self.offsets.sort_unstable();
        let p90 = self.offsets[PHASE_LOCK_TICKS * 9 / 10];
        let phase = reference as i64 + p90 + self.margin_ns.unwrap_or(0) as i64;
        // The first deadline on the new grid far enough ahead to be woken for.
        let earliest = (now + lead + period) as i64;
        let periods = (earliest - phase).div_euclid(p) + 1;
        Some((phase + periods * p) as u64)
    }
}

/// The control thread's feed: the rings on absolute deadlines (see the module docs).
pub struct RealtimeFeed<'a> {
    rings: LoopRings,
    cfg: LoopConfig,
    interrupt: &'a AtomicBool,
    counters: &'a LoopCounters,
    stats: LoopStats,
    sample_age: LatencyHistogram,
    command_to_wire: LatencyHistogram,
    jaws: [heapless::Vec<JawSample, DRAIN_SAMPLES>; 2],
    events: heapless::Vec<ArmEvent, DRAIN_EVENTS>,
    /// The grid wakes this long before each deadline: warm the weights, then spin to it.
    lead: u64,
    periodic: Periodic,
    phase_lock: PhaseLock,
    /// When the current tick started (its samples were drained).
    start: u64,
}

impl<'a> RealtimeFeed<'a> {
    /// The feed of `rings` as `cfg` says; everything it needs is allocated here.
    pub fn new(
        rings: LoopRings,
        cfg: LoopConfig,
        interrupt: &'a AtomicBool,
        counters: &'a LoopCounters,
    ) -> RealtimeFeed<'a> {
        RealtimeFeed {
            rings,
            interrupt,
            counters,
            stats: LoopStats::new(),
            sample_age: LatencyHistogram::new(),
            command_to_wire: LatencyHistogram::new(),
            jaws: Default::default(),
            events: heapless::Vec::new(),
            lead: cfg.warm_ns + cfg.spin_ns,
            periodic: Periodic::new(cfg.period_ns, 0),
            phase_lock: PhaseLock::new(cfg.phase_lock_ns),
            start: 0,
            cfg,
        }
    }
}

impl Feed for RealtimeFeed<'_> {
    fn next(&mut self, controller: &Controller) -> Option<TickInputs<'_>> {
        if self.cfg.max_ticks > 0 && self.stats.ticks() >= self.cfg.max_ticks {
            return None;
        }
        let early = self.periodic.wait();
        let deadline = early.deadline_ns + self.lead;
        if self.cfg.warm_ns > 0 {
            controller.warm();
        }
        while now_ns() < deadline {
            std::hint::spin_loop();
        }
        let start = now_ns();
        self.start = start;
        self.stats.record_wake(&robocap_rt::Wake {
            deadline_ns: deadline,
            woke_ns: start,
            lateness_ns: start - deadline,
            ..early
        });
        for (ring, buf) in self.rings.jaws.iter_mut().zip(self.jaws.iter_mut()) {
            take_up_to(ring, buf);
        }
        drain(
            &self.rings.arm_events,
            &mut self.events,
            &self.counters.events_dropped,
        );
        for s in self.jaws.iter().flat_map(|j| j.iter()) {
            self.sample_age.record(start.saturating_sub(s.received_ns));
        }
        for e in &self.events {
            if let ArmEvent::Ack {
                issued_ns,
                written_ns,
                ..
            } = *e
            {
                self.command_to_wire
                    .record(written_ns.saturating_sub(issued_ns));
            }
        }
        Some(TickInputs {
            now_ns: start,
            jaws: [&self.jaws[0], &self.jaws[1]],
            arm: &self.events,
            interrupt: self.interrupt.load(Ordering::Relaxed),
        })
    }

    fn apply(&mut self, controller: &Controller, out: &TickOutputs) -> ControlFlow<()> {
        let start = self.start;
        if let Some(command) = out.command {
            if self.rings.commands.push(command).is_err() {
                self.counters.commands_dropped.add(1);
            }
            self.stats
                .record_sample_to_command(now_ns().saturating_sub(start));
        }
        if self.rings.telemetry.push(out.record).is_err() {
            self.counters.telemetry_dropped.add(1);
        }
        self.stats.record_compute(now_ns().saturating_sub(start));
        if controller.phase() == Phase::Ready {
            let (period, lead) = (self.cfg.period_ns, self.lead);
            if let Some(next) = self.phase_lock.offer(&self.jaws, start, period, lead) {
                self.periodic = Periodic::starting_at(next - lead, period, 0);
            }
        }
        ControlFlow::Continue(())
    }
}

/// The loop itself, on the calling thread: [`robocap_controller::run`] over a
/// [`RealtimeFeed`].
pub fn run_loop(
    mut controller: Controller,
    rings: LoopRings,
    cfg: LoopConfig,
    interrupt: &AtomicBool,
    counters: &LoopCounters,
    grant: RtGrant,
) -> LoopResult {
    let mut feed = RealtimeFeed::new(rings, cfg, interrupt, counters);
    let outcome = robocap_controller::run(&mut controller, &mut feed);
    LoopResult {
        rings: feed.rings,
        controller,
        outcome,
        stats: feed.stats,
        sample_age: feed.sample_age,
        command_to_wire: feed.command_to_wire,
        grant,
    }
}
