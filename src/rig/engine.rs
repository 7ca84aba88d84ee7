//! The rig's threads that are not TCP: the world stepper and the serial devices.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use robocap_controller::JAW_ELECTRODES;

use super::clock::{Pacer, RigClock};
use super::link::{add, Link};
use super::plant::{Plant, DT_S};
use super::scale::ScaleDevice;
use super::teensy::TeensyDevice;
use super::WorldStats;

/// Steps taken under one lock before letting the device threads at the world.
const BURST: u64 = 20;
/// A step more than this late counts as late, milliseconds.
const LATE_MS: u64 = 5;

/// Where the world thread's samples go.
pub(super) struct Outputs {
    /// `(t_s, counts)` per jaw.
    pub teensy: [SyncSender<(f64, [u16; JAW_ELECTRODES])>; 2],
    /// `(t_s, grams)`.
    pub scale: SyncSender<(f64, f64)>,
}

/// Steps the world every millisecond on absolute deadlines until `stop`.
pub(super) fn run_world(
    shared: Arc<Mutex<Plant>>,
    clock: RigClock,
    stop: Arc<AtomicBool>,
    out: Outputs,
    stats: Arc<WorldStats>,
) {
    let pacer = Pacer::new(clock, Duration::from_secs_f64(DT_S));
    let mut k: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let due = pacer.periods_due();
        if due > k {
            let lag_us = ((due - k - 1) as f64 * DT_S * 1e6) as u64;
            stats.max_lag_us.fetch_max(lag_us, Ordering::Relaxed);
            let n = (due - k).min(BURST);
            // Step k + i is due at (k + i + 1) ms and is taken about (due - k - i - 1) ms late.
            let late = (due - k).saturating_sub(1 + LATE_MS).min(n);
            add(&stats.late_steps, late);
            {
                let mut g = shared.lock().unwrap_or_else(|p| p.into_inner());
                for _ in 0..n {
                    step(&mut g, &out, &stats);
                    k += 1;
                }
            }
            add(&stats.steps, n);
            if k < due {
                continue;
            }
        }
        pacer.wait_for(k + 1);
    }
}

/// One plant step; its samples go to the device threads.
fn step(plant: &mut Plant, out: &Outputs, stats: &WorldStats) {
    let step = plant.step();
    let t = step.t_s;
    if let Some(counts) = step.counts {
        for (jaw, tx) in out.teensy.iter().enumerate() {
            let half: [u16; JAW_ELECTRODES] =
                core::array::from_fn(|i| counts[jaw * JAW_ELECTRODES + i]);
            if let Err(TrySendError::Full(_)) = tx.try_send((t, half)) {
                add(&stats.sample_overflows, 1);
            }
        }
    }
    if let Some(grams) = step.scale_g {
        if let Err(TrySendError::Full(_)) = out.scale.try_send((t, grams)) {
            add(&stats.sample_overflows, 1);
        }
    }
}

/// Logs a link error once per run of errors.
struct ErrorLog {
    device: &'static str,
    failing: bool,
}

impl ErrorLog {
    fn check(&mut self, r: std::io::Result<()>) {
        match r {
            Ok(()) => self.failing = false,
            Err(e) if !self.failing => {
                self.failing = true;
                tracing::warn!(device = self.device, error = %e, "rig device link failed");
            }
            Err(_) => {}
        }
    }
}

/// How often a device thread with nothing to send lets its link look around (a reader
/// opening the port, a vanish window ending).
const IDLE: Duration = Duration::from_millis(5);

/// Frames and sends one Teensy's samples until the world thread ends.
pub(super) fn run_teensy(
    rx: Receiver<(f64, [u16; JAW_ELECTRODES])>,
    mut dev: TeensyDevice,
    mut link: impl Link,
    clock: RigClock,
) {
    let mut log = ErrorLog {
        device: "teensy",
        failing: false,
    };
    loop {
        match rx.recv_timeout(IDLE) {
            Ok((t, counts)) => {
                let frame = dev.frame(t, counts);
                // The link's time is when the unit goes out (fault windows are in rig time),
                // the frame's is when it was sampled.
                log.check(link.send(clock.now_s(), &frame));
            }
            Err(RecvTimeoutError::Timeout) => log.check(link.tick(clock.now_s())),
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

/// Prints and sends the scale's readings until the world thread ends.
pub(super) fn run_scale(
    rx: Receiver<(f64, f64)>,
    mut dev: ScaleDevice,
    mut link: impl Link,
    clock: RigClock,
) {
    let mut log = ErrorLog {
        device: "scale",
        failing: false,
    };
    let mut line = Vec::with_capacity(48);
    loop {
        match rx.recv_timeout(IDLE) {
            Ok((t, grams)) => {
                dev.line(t, grams, &mut line);
                log.check(link.send(clock.now_s(), &line));
            }
            Err(RecvTimeoutError::Timeout) => log.check(link.tick(clock.now_s())),
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}
