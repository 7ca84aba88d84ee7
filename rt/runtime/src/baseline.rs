//! A cyclictest-style baseline: a thread that only wakes on its grid and records how late.
//!
//! The control loop's wake-up lateness mixes the OS's latency with the loop's own effects
//! (cache misses after the PWP forward, overruns). Running this empty loop under the same
//! [`RtRequest`] in the same run gives the floor the machine imposes, so a benchmark reports
//! the control loop against it rather than against numbers from another day. The optional
//! busy load puts the other core under pressure, as other processes would.

use std::hint::black_box;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::{self, JoinHandle};

use crate::periodic::Periodic;
use crate::setup::{apply_validated, prefault_stack, RtGrant, RtRequest, SetupError};
use crate::stats::LatencyHistogram;

/// Stack the baseline thread touches before its loop (see [`prefault_stack`]).
const PREFAULT_STACK_BYTES: usize = 64 * 1024;

/// What the baseline thread measured.
#[derive(Clone, Debug)]
pub struct BaselineResult {
    /// Wake-up lateness of every tick.
    pub lateness: LatencyHistogram,
    /// What the thread was granted.
    pub grant: RtGrant,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose deadline had already passed when the loop came back to wait: the OS held
    /// the thread (wake-up plus recording) past the next deadline. 0 on a healthy machine.
    pub overruns: u64,
    /// Periods skipped after those.
    pub skipped: u64,
}

/// Starts the baseline thread: `request` applied to it, then a [`Periodic`] at `period_ns`
/// without spinning, recording only wake-up lateness, until `stop` is set. Join the handle
/// for the result.
///
/// # Errors
/// An invalid `request` (checked here, before the thread starts; see
/// [`RtRequest::validate`]), or a failure to start the thread.
///
/// # Panics
/// If `period_ns` is 0.
#[track_caller]
pub fn spawn_baseline(
    period_ns: u64,
    request: RtRequest,
    stop: Arc<AtomicBool>,
) -> Result<JoinHandle<BaselineResult>, SetupError> {
    assert!(period_ns > 0, "period must be positive");
    request.validate()?;
    let name = "rt-baseline";
    thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            let grant = apply_validated(&request);
            prefault_stack(PREFAULT_STACK_BYTES);
            let mut lateness = LatencyHistogram::new();
            let mut periodic = Periodic::new(period_ns, 0);
            let mut ticks = 0;
            while !stop.load(Ordering::Relaxed) {
                let wake = periodic.wait();
                lateness.record(wake.lateness_ns);
                ticks += 1;
            }
            BaselineResult {
                lateness,
                grant,
                ticks,
                overruns: periodic.overruns(),
                skipped: periodic.skipped(),
            }
        })
        .map_err(|source| SetupError::Spawn { name, source })
}

/// Starts a thread that keeps a core busy with arithmetic (pinned to `core` if given, at
/// `nice` niceness: 0 competes evenly with other ordinary threads, 19 takes only the cycles
/// they leave) until `stop` is set; joining returns the number of iterations, which shows how
/// much of the core it actually got.
///
/// # Errors
/// A `core` that does not exist, or a failure to start the thread.
pub fn spawn_busy_load(
    core: Option<usize>,
    nice: i32,
    stop: Arc<AtomicBool>,
) -> Result<JoinHandle<u64>, SetupError> {
    let request = RtRequest {
        core,
        ..RtRequest::default()
    };
    request.validate()?;
    let name = "rt-busy-load";
    thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            let _grant = apply_validated(&request);
            // SAFETY: gettid takes no arguments; setpriority on one thread id (Linux applies
            // PRIO_PROCESS with a tid to that thread only) with a niceness; a refusal (raising
            // priority without privilege) leaves the thread as it was.
            unsafe {
                let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
                libc::setpriority(libc::PRIO_PROCESS, tid, nice.clamp(-20, 19));
            }
            let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
            let mut iterations = 0u64;
            while !stop.load(Ordering::Relaxed) {
                // A few thousand xorshift steps between looks at the flag: pure ALU work.
                for _ in 0..4096 {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                }
                black_box(x);
                iterations += 4096;
            }
            iterations
        })
        .map_err(|source| SetupError::Spawn { name, source })
}

/// Busy threads that keep a host under load for as long as the value lives (a lab PC running
/// other work during a pour): [`spawn_busy_load`] `threads` times, pinned round-robin over the
/// online cores so that every core, the control thread's included, gets its share.
#[derive(Debug)]
pub struct BusyLoad {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<u64>>,
}

impl BusyLoad {
    /// Starts `threads` busy threads at `nice` (0: competing evenly with ordinary threads).
    ///
    /// # Errors
    /// A failure to start a thread (those already started are stopped).
    pub fn start(threads: usize, nice: i32) -> Result<BusyLoad, SetupError> {
        let cores: Vec<usize> = core_affinity::get_core_ids()
            .map(|ids| ids.into_iter().map(|c| c.id).collect())
            .unwrap_or_default();
        let mut load = BusyLoad {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::with_capacity(threads),
        };
        for i in 0..threads {
            let core = (!cores.is_empty()).then(|| cores[i % cores.len()]);
            load.threads
                .push(spawn_busy_load(core, nice, load.stop.clone())?);
        }
        Ok(load)
    }

    /// How many busy threads run.
    pub fn threads(&self) -> usize {
        self.threads.len()
    }

    /// Stops the threads; returns the iterations each made (how much of its core it got).
    pub fn stop(mut self) -> Vec<u64> {
        self.halt()
    }

    fn halt(&mut self) -> Vec<u64> {
        self.stop.store(true, Ordering::Relaxed);
        self.threads
            .drain(..)
            .map(|h| h.join().unwrap_or(0))
            .collect()
    }
}

impl Drop for BusyLoad {
    fn drop(&mut self) {
        self.halt();
    }
}
