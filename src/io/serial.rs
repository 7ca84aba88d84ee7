//! Serial devices opened by path, as every reader thread opens them.
//!
//! [`open`] is the one way robocap opens a Teensy or the scale: serialport 4.10 by path (a
//! `/dev/ttyACM0`, a `/dev/serial/by-id/...` link, or a pseudo-terminal of the virtual rig),
//! exclusive, with a read timeout, and with the input flushed (`clear(ClearBuffer::Input)`) so
//! that bytes a previous reader left unread are not taken for fresh data. Its error names the
//! device's role and path: `teensy0 /dev/ttyACM0: No such file or directory`.
//!
//! [`SerialIn::read`] waits for bytes with `poll(2)` itself and reads only when some are there,
//! so neither a timeout nor a read allocates (serialport's own timeout path builds a boxed
//! `io::Error` each time). [`supervise`] is the loop every reader runs around it: read until
//! `stop`, and when the device vanishes (a read error, end of file, hang-up), close it and try
//! to reopen it every `reopen_every`, as the one [reconnect policy](super::reconnect) says.

use std::io::{self, Read as _};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, SerialPort as _, TTYPort};

use super::reconnect::{Attempt, Reconnect};

/// Read timeout of every reader: how long a read waits for bytes before the reader looks at
/// its `stop` flag again.
pub const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// A device could not be opened; says which one.
#[derive(Debug, thiserror::Error)]
#[error("{role} {}: {source}", path.display())]
pub struct OpenError {
    /// What the device is to robocap (`teensy0`, `scale`).
    pub role: String,
    /// The path it was opened by.
    pub path: PathBuf,
    /// What serialport said.
    pub source: serialport::Error,
}

/// An open serial device, read side.
#[derive(Debug)]
pub struct SerialIn {
    port: TTYPort,
    timeout: Duration,
}

/// Opens the device `path` for reading, `role` naming it in errors (`teensy0`, `scale`).
///
/// The port is opened exclusive (serialport's default), `baud` set (ignored by USB CDC devices
/// and ptys, honoured by a real UART), every read waiting at most `timeout`, and the input
/// buffer flushed.
pub fn open(role: &str, path: &Path, baud: u32, timeout: Duration) -> Result<SerialIn, OpenError> {
    let err = |source| OpenError {
        role: role.to_owned(),
        path: path.to_owned(),
        source,
    };
    let port = serialport::new(path.to_string_lossy(), baud)
        .timeout(timeout)
        .open_native()
        .map_err(err)?;
    port.clear(ClearBuffer::Input).map_err(err)?;
    Ok(SerialIn { port, timeout })
}

impl SerialIn {
    /// Reads what is there, waiting at most the port's timeout for the first byte.
    ///
    /// `Ok(None)`: nothing arrived in time (or a signal interrupted the wait). `Ok(Some(n))`:
    /// `n > 0` bytes at the start of `buf`. `Err`: the device failed or went away (end of file
    /// is `UnexpectedEof`, a hang-up `BrokenPipe`); the port is of no further use.
    ///
    /// Allocates nothing unless it fails.
    pub fn read(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        if buf.is_empty() {
            return Ok(None);
        }
        let mut fds = libc::pollfd {
            fd: self.port.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = self.timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
        // SAFETY: `fds` is one valid, initialised pollfd that lives across the call, as
        // `nfds = 1` says; its descriptor is owned by `self.port` for the whole call.
        let r = unsafe { libc::poll(&mut fds, 1, ms) };
        if r < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(None)
            } else {
                Err(e)
            };
        }
        if r == 0 {
            return Ok(None);
        }
        if fds.revents & libc::POLLIN == 0 {
            // Hang-up, error or an invalid descriptor, and nothing left to read.
            return Err(if fds.revents & libc::POLLHUP != 0 {
                io::ErrorKind::BrokenPipe.into()
            } else {
                io::Error::other("serial device reports an error (poll)")
            });
        }
        // Bytes are there, so serialport's own wait returns at once and the read does not block.
        match self.port.read(buf) {
            Ok(0) => Err(io::ErrorKind::UnexpectedEof.into()),
            Ok(n) => Ok(Some(n)),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The underlying port (e.g. to write a command to the device).
    pub fn port_mut(&mut self) -> &mut TTYPort {
        &mut self.port
    }
}

/// What [`supervise`] tells its reader.
#[derive(Debug)]
pub enum PortEvent<'a> {
    /// Bytes read.
    Bytes(&'a [u8]),
    /// The device failed or went away; the port is closed, a reopen is due in `reopen_every`.
    Lost(&'a io::Error),
    /// An attempt to reopen it failed; the next is due in `reopen_every`.
    OpenFailed(&'a OpenError),
    /// It was reopened (input flushed): a decoder should forget what it had buffered.
    Reopened,
}

/// What happened to a port under its reader, counted the same way by every reader.
#[derive(Debug, Default)]
pub struct PortHealth {
    /// Times the device failed or vanished under a read.
    pub read_errors: crate::io::Counter,
    /// Attempts to reopen it that failed.
    pub open_failures: crate::io::Counter,
    /// Times it was reopened.
    pub reopens: crate::io::Counter,
    connected: std::sync::atomic::AtomicBool,
    /// Inside a run of failed reopens (logged once per run).
    failing: std::sync::atomic::AtomicBool,
}

impl PortHealth {
    /// Whether the port is open now.
    pub fn connected(&self) -> bool {
        self.connected.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Marks the port open or closed.
    pub fn set_connected(&self, open: bool) {
        self.connected
            .store(open, std::sync::atomic::Ordering::Relaxed);
    }

    /// Counts and logs a lost port, a failed reopen or a reopen (bytes are the reader's).
    pub fn note(&self, role: &str, path: &Path, reopen_every: Duration, event: &PortEvent<'_>) {
        use std::sync::atomic::Ordering::Relaxed;
        match event {
            PortEvent::Bytes(_) => {}
            PortEvent::Lost(e) => {
                self.read_errors.add(1);
                self.set_connected(false);
                tracing::warn!(
                    "{role} {}: {e}; reopening every {reopen_every:?}",
                    path.display()
                );
            }
            PortEvent::OpenFailed(e) => {
                self.open_failures.add(1);
                if !self.failing.swap(true, Relaxed) {
                    tracing::debug!("{e}");
                }
            }
            PortEvent::Reopened => {
                self.reopens.add(1);
                self.set_connected(true);
                self.failing.store(false, Relaxed);
                tracing::info!("{role} {}: reopened", path.display());
            }
        }
    }
}

/// The loop of a reader thread: reads `port` into `buf` until `stop()` says so, handing every
/// chunk to `on`; when the device is lost, closes it and calls `reopen` every `reopen_every`
/// until it gives a port again. `stop` is asked before every read and every reopen attempt, so
/// the loop returns within about [`READ_TIMEOUT`] (or the port's timeout) of it turning true.
///
/// Allocates nothing of its own while the port works.
pub fn supervise(
    port: SerialIn,
    mut reopen: impl FnMut() -> Result<SerialIn, OpenError>,
    reopen_every: Duration,
    stop: impl Fn() -> bool,
    buf: &mut [u8],
    mut on: impl FnMut(PortEvent<'_>),
) {
    let mut port = Some(port);
    let mut schedule = Reconnect::new(reopen_every, Instant::now());
    while !stop() {
        match port.as_mut() {
            Some(p) => match p.read(buf) {
                Ok(None) => {}
                Ok(Some(n)) => on(PortEvent::Bytes(&buf[..n])),
                Err(e) => {
                    port = None;
                    schedule.lost(Instant::now());
                    on(PortEvent::Lost(&e));
                }
            },
            None => match schedule.attempt(Instant::now(), &mut reopen) {
                Attempt::NotDue => {
                    std::thread::sleep(schedule.pause(Instant::now(), READ_TIMEOUT));
                }
                Attempt::Connected(p) => {
                    port = Some(p);
                    on(PortEvent::Reopened);
                }
                Attempt::Failed(e) => on(PortEvent::OpenFailed(&e)),
            },
        }
    }
}
