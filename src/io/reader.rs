//! The one shape of robocap's I/O threads, and the serial reader built on it.
//!
//! * [`ReaderThread`]: a thread named after its device, that asks for
//!   [`robocap_rt::IO_PRIORITY`] (below the control thread, above ordinary work: starved last
//!   on a busy host), watches two stop flags ([`StopFlags`]: one shared with the other I/O
//!   threads of a session, one its own), and is joined into what its body returned, a panic
//!   logged and said. Dropping the handle stops and joins the thread, so that none outlives
//!   its owner. The Teensy and scale readers and both threads of the arm link are these.
//! * [`SerialReader`]: a [`ReaderThread`] reading one serial device through
//!   [`serial::supervise`] (reopening it under the [reconnect policy](super::reconnect)),
//!   with its live counters and a report at the end. What differs between devices (decoding,
//!   counters, report) is a [`SerialDevice`]: the Teensy's and the scale's configurations.

use std::io;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;

use robocap_rt::RtGrant;
use std::time::Duration;

use super::serial::{self, OpenError, PortEvent, PortHealth, SerialIn, READ_TIMEOUT};

/// The flags an I/O thread's body watches: the session's, shared with the other I/O threads,
/// and its own (set by [`ReaderThread::halt`] and when its handle is joined or dropped).
#[derive(Debug, Clone)]
pub struct StopFlags {
    shared: Arc<AtomicBool>,
    own: Arc<AtomicBool>,
}

impl StopFlags {
    /// Whether the thread should end.
    #[inline]
    pub fn is_set(&self) -> bool {
        self.shared.load(Ordering::Relaxed) || self.own.load(Ordering::Relaxed)
    }
}

/// A running I/O thread whose body returns `T`; see the module docs.
#[derive(Debug)]
pub struct ReaderThread<T> {
    name: String,
    own: Arc<AtomicBool>,
    /// `None` once joined.
    handle: Option<JoinHandle<T>>,
    /// What the OS answered the thread's priority request, once the thread has asked.
    grant: Arc<OnceLock<RtGrant>>,
}

impl<T: Send + 'static> ReaderThread<T> {
    /// Starts `body` on a thread called `name` that first asks for
    /// [`robocap_rt::IO_PRIORITY`] (a refusal is not an error: the thread then runs at the
    /// ordinary priority). `body` should return soon after its [`StopFlags`] are set: within
    /// a read timeout.
    pub fn spawn(
        name: String,
        shared_stop: Arc<AtomicBool>,
        body: impl FnOnce(StopFlags) -> T + Send + 'static,
    ) -> io::Result<ReaderThread<T>> {
        let own = Arc::new(AtomicBool::new(false));
        let flags = StopFlags {
            shared: shared_stop,
            own: own.clone(),
        };
        let grant = Arc::new(OnceLock::new());
        let answered = grant.clone();
        let handle = std::thread::Builder::new()
            .name(name.clone())
            .spawn(move || {
                let _ = answered.set(robocap_rt::request_priority(robocap_rt::IO_PRIORITY));
                body(flags)
            })?;
        Ok(ReaderThread {
            name,
            own,
            handle: Some(handle),
            grant,
        })
    }
}

impl<T> ReaderThread<T> {
    /// The thread's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether the thread has ended.
    pub fn is_finished(&self) -> bool {
        self.handle.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// What the OS granted of the thread's request for `SCHED_FIFO`
    /// [`robocap_rt::IO_PRIORITY`] (granted, or refused with the reason and how to grant it),
    /// as the control thread's grant is reported; `None` until the thread has asked.
    pub fn grant(&self) -> Option<ThreadGrant> {
        self.grant.get().map(|grant| ThreadGrant {
            thread: self.name.clone(),
            grant: grant.clone(),
        })
    }

    /// Asks this thread (not the others sharing its session's flag) to end; does not wait.
    pub fn halt(&self) {
        self.own.store(true, Ordering::Relaxed);
    }

    /// Asks the thread to end and waits for it: what its body returned, or `None` if it
    /// panicked (a bug; logged here).
    pub fn join(mut self) -> Option<T> {
        self.halt_and_join()
    }

    fn halt_and_join(&mut self) -> Option<T> {
        self.halt();
        let result = self.handle.take()?.join();
        if result.is_err() {
            tracing::error!("{} thread panicked", self.name);
        }
        result.ok()
    }
}

impl<T> Drop for ReaderThread<T> {
    fn drop(&mut self) {
        if self.handle.is_some() {
            self.halt_and_join();
        }
    }
}

/// What one I/O thread asked of the OS and was granted, for a session's report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ThreadGrant {
    /// The thread's name (`teensy0-reader`, `arm-command`, ...).
    pub thread: String,
    /// Its `SCHED_FIFO` request and the answer (no pinning, no mlockall: those are the
    /// control thread's).
    pub grant: RtGrant,
}

/// A reader thread could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    /// The device could not be opened (the message names role and path).
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The system would not start the thread.
    #[error("{role}: cannot start its reader thread: {source}")]
    Thread {
        /// The device's role (`teensy0`, `scale`).
        role: String,
        /// The system's reason.
        source: io::Error,
    },
}

/// What a [`SerialReader`] needs to know of its device: implemented by each device's reader
/// configuration. The reader thread owns a clone of it.
pub trait SerialDevice: Clone + Send + 'static {
    /// What it pushes into its ring.
    type Sample: Send + 'static;
    /// Its live counters.
    type Stats: Default + Send + Sync + 'static;
    /// Its decoding state, made on the reader thread and kept across reopens.
    type Decoder;
    /// What the reader hands back when joined.
    type Report;

    /// The device's name in errors, logs and the thread's name (`teensy0`, `scale`).
    fn role(&self) -> String;
    /// Its path.
    fn path(&self) -> &Path;
    /// The baud rate it is opened at.
    fn baud(&self) -> u32;
    /// Pause between attempts to reopen it.
    fn reopen_every(&self) -> Duration;
    /// The counters of its port, within its counters.
    fn health(stats: &Self::Stats) -> &PortHealth;
    /// A fresh decoding state.
    fn decoder(&self) -> Self::Decoder;
    /// Bytes one read returned at `read_ns` ([`robocap_rt::now_ns`]): decode, count, push.
    fn bytes(
        &self,
        decoder: &mut Self::Decoder,
        bytes: &[u8],
        read_ns: u64,
        stats: &Self::Stats,
        out: &mut rtrb::Producer<Self::Sample>,
    );
    /// The port was reopened (its input flushed): forget partial input.
    fn reopened(&self, decoder: &mut Self::Decoder, stats: &Self::Stats);
    /// The thread is ending: publish what is left to count.
    fn finish(&self, decoder: &mut Self::Decoder, stats: &Self::Stats);
    /// The report, from the counters at the end.
    fn report(self, stats: &Self::Stats, panicked: bool) -> Self::Report;
}

/// A running serial reader thread; see the module docs.
#[derive(Debug)]
pub struct SerialReader<D: SerialDevice> {
    cfg: D,
    stats: Arc<D::Stats>,
    thread: ReaderThread<()>,
}

impl<D: SerialDevice> SerialReader<D> {
    /// Opens the device and starts its reader thread (named `<role>-reader`), which pushes into
    /// `producer` until `stop` is set (or [`SerialReader::stop_and_join`]).
    ///
    /// Fails, naming role and path, if the device cannot be opened now; once running, a device
    /// that vanishes is reopened instead.
    pub fn spawn(
        cfg: D,
        mut producer: rtrb::Producer<D::Sample>,
        stop: Arc<AtomicBool>,
    ) -> Result<SerialReader<D>, SpawnError> {
        let role = cfg.role();
        let port = serial::open(&role, cfg.path(), cfg.baud(), READ_TIMEOUT)?;
        let stats = Arc::new(D::Stats::default());
        D::health(&stats).set_connected(true);
        let body = {
            let (cfg, stats, role) = (cfg.clone(), stats.clone(), role.clone());
            move |flags: StopFlags| run(&cfg, &role, port, &mut producer, &stats, &flags)
        };
        let thread = ReaderThread::spawn(format!("{role}-reader"), stop, body)
            .map_err(|source| SpawnError::Thread { role, source })?;
        Ok(SerialReader { cfg, stats, thread })
    }

    /// Its counters, live.
    pub fn stats(&self) -> &Arc<D::Stats> {
        &self.stats
    }

    /// Its configuration.
    pub fn config(&self) -> &D {
        &self.cfg
    }

    /// Whether its thread has ended (the shared stop flag was set).
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Its thread's real-time grant ([`ReaderThread::grant`]).
    pub fn grant(&self) -> Option<ThreadGrant> {
        self.thread.grant()
    }

    /// Stops this reader (not others watching the same `stop` flag), waits for its thread
    /// (at most about one read timeout, 20 ms) and reports what it did.
    pub fn stop_and_join(self) -> D::Report {
        let panicked = self.thread.join().is_none();
        self.cfg.report(&self.stats, panicked)
    }
}

/// The reader thread's body.
fn run<D: SerialDevice>(
    cfg: &D,
    role: &str,
    port: SerialIn,
    producer: &mut rtrb::Producer<D::Sample>,
    stats: &D::Stats,
    stop: &StopFlags,
) {
    let health = D::health(stats);
    let mut decoder = cfg.decoder();
    let mut buf = [0u8; 256];
    serial::supervise(
        port,
        || serial::open(role, cfg.path(), cfg.baud(), READ_TIMEOUT),
        cfg.reopen_every(),
        || stop.is_set(),
        &mut buf,
        |event| match event {
            PortEvent::Bytes(bytes) => {
                cfg.bytes(&mut decoder, bytes, robocap_rt::now_ns(), stats, producer)
            }
            PortEvent::Lost(_) | PortEvent::OpenFailed(_) => {
                health.note(role, cfg.path(), cfg.reopen_every(), &event)
            }
            PortEvent::Reopened => {
                health.note(role, cfg.path(), cfg.reopen_every(), &event);
                cfg.reopened(&mut decoder, stats);
            }
        },
    );
    cfg.finish(&mut decoder, stats);
    health.set_connected(false);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_ends_on_either_flag_and_is_joined_into_its_result() {
        let shared = Arc::new(AtomicBool::new(false));
        let spin = |flags: StopFlags| {
            let mut spins = 0u64;
            while !flags.is_set() {
                spins += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
            spins
        };
        let a = ReaderThread::spawn("io-test-a".into(), shared.clone(), spin).unwrap();
        let b = ReaderThread::spawn("io-test-b".into(), shared.clone(), spin).unwrap();
        assert_eq!(a.name(), "io-test-a");
        // Its own flag ends one thread only.
        assert!(a.join().is_some());
        assert!(!b.is_finished());
        shared.store(true, Ordering::Relaxed);
        while !b.is_finished() {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(b.join().is_some());
    }

    #[test]
    fn a_thread_keeps_its_priority_answer_and_runs_whether_granted_or_refused() {
        let shared = Arc::new(AtomicBool::new(false));
        let t = ReaderThread::spawn("io-test-grant".into(), shared, |_| 7u8).unwrap();
        while !t.is_finished() {
            std::thread::sleep(Duration::from_millis(1));
        }
        let g = t.grant().expect("the thread asks before its body runs");
        assert_eq!(g.thread, "io-test-grant");
        // Granted as root, refused (with how to grant it) otherwise: both are reported.
        let text = g.grant.to_string();
        assert!(
            text.contains(&format!("SCHED_FIFO {}", robocap_rt::IO_PRIORITY)),
            "{text}"
        );
        assert_eq!(t.join(), Some(7), "the body ran either way");
    }

    #[test]
    fn a_panic_is_reported_not_propagated() {
        let shared = Arc::new(AtomicBool::new(false));
        let t = ReaderThread::spawn("io-test-panic".into(), shared, |_| -> u8 {
            panic!("on purpose")
        })
        .unwrap();
        assert_eq!(t.join(), None);
    }
}
