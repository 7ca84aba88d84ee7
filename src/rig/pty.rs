//! Pseudo-terminal endpoints: what a virtual Teensy or scale writes into, and what a reader
//! opens by path as it would open `/dev/ttyACM0`.
//!
//! Each endpoint is one pty pair made with serialport's `TTYPort::pair` (the slave set raw, so
//! binary frames pass unchanged even to a reader that sets nothing, e.g. `cat`), with the
//! rig's copy of the slave closed at once and a stable symlink (`<link_dir>/teensy0`, ...)
//! pointing at the slave (`/dev/pts/N`). It behaves like a USB CDC device on a host:
//!
//! * **Nobody listening, nothing buffered.** Before each unit the master is polled; while no
//!   reader has the slave open (`POLLHUP`) the unit is discarded and counted as unread, so a
//!   reader that opens the port later gets fresh data, not seconds of stale frames.
//! * **Reset on open.** A device can behave like an Arduino, which resets when its port is
//!   opened ([`OnOpen`]): silent for a boot time, then its banner (the scale's
//!   `Initializing the scale`), then data. Opens are noticed within one [`Link::tick`].
//! * **A full buffer drops.** The master is non-blocking; a reader that stops reading makes
//!   writes fail, and what did not fit is counted as overflow, never blocking the device.
//! * **Vanishing.** [`Link::detach`] closes the master (the reader's next read fails or returns
//!   EOF) and removes the symlink; [`Link::reattach`] makes a new pair (maybe another
//!   `/dev/pts/N`) and points the same symlink at it, as a re-enumerated USB device whose
//!   `/dev/serial/by-id` link comes back.

use std::io::{self, Read as _, Write as _};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

use super::link::{add, Link, LinkStats};

/// One pty endpoint (see the module docs).
pub struct PtyLink {
    link_path: PathBuf,
    /// The slave path of the live pair, `None` while detached; shared with the rig handle.
    current: Arc<Mutex<Option<PathBuf>>>,
    master: Option<TTYPort>,
    on_open: OnOpen,
    reader: Reader,
    stats: Arc<LinkStats>,
    scratch: [u8; 256],
}

/// What a device does when a reader opens its port.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OnOpen {
    /// Seconds it stays silent first (rebooting); what it would have sent meanwhile is lost.
    pub boot_s: f64,
    /// Bytes it sends first (a banner), then its data.
    pub greeting: Vec<u8>,
}

/// Whether a reader has the port open.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Reader {
    Absent,
    /// Open, the device booting until this rig time.
    Booting {
        until_s: f64,
    },
    Present,
}

impl PtyLink {
    /// Makes the pair and the symlink `link_path` (replacing a stale one).
    pub fn open(link_path: PathBuf, on_open: OnOpen, stats: Arc<LinkStats>) -> io::Result<Self> {
        let mut link = PtyLink {
            link_path,
            current: Arc::new(Mutex::new(None)),
            master: None,
            on_open,
            reader: Reader::Absent,
            stats,
            scratch: [0; 256],
        };
        link.create()?;
        Ok(link)
    }

    /// The stable symlink readers open.
    pub fn link_path(&self) -> &Path {
        &self.link_path
    }

    /// The slave path of the live pair, shared (it changes when the device comes back).
    pub fn current(&self) -> Arc<Mutex<Option<PathBuf>>> {
        self.current.clone()
    }

    fn create(&mut self) -> io::Result<()> {
        let (mut master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        let slave_path = slave
            .name()
            .map(PathBuf::from)
            .ok_or_else(|| io::Error::other("pty pair without a slave name"))?;
        // Our copy of the slave must go, or the master never sees the reader leave.
        drop(slave);
        set_nonblocking(&master)?;
        master
            .set_timeout(Duration::ZERO)
            .map_err(io::Error::from)?;
        replace_symlink(&slave_path, &self.link_path)?;
        *self.current.lock().expect("pty path lock") = Some(slave_path);
        self.master = Some(master);
        self.reader = Reader::Absent;
        Ok(())
    }

    /// Reads and discards what the reader wrote (a tare command, a terminal's keystrokes).
    fn drain_input(&mut self) {
        let Some(master) = self.master.as_mut() else {
            return;
        };
        for _ in 0..16 {
            match master.read(&mut self.scratch) {
                Ok(n) if n > 0 => continue,
                _ => break,
            }
        }
    }

    /// Writes without blocking; returns the number of bytes written.
    fn write_nonblocking(&mut self, bytes: &[u8]) -> usize {
        let Some(master) = self.master.as_mut() else {
            return 0;
        };
        let mut off = 0;
        while off < bytes.len() {
            match master.write(&bytes[off..]) {
                Ok(0) => break,
                Ok(n) => off += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                // Full (timed out / would block), or the reader just left: the rest is lost.
                Err(_) => break,
            }
        }
        off
    }
}

impl PtyLink {
    /// Notices a reader coming or going at rig time `t_s`, boots and greets for a new one.
    /// Returns whether data may flow to a reader now.
    fn track_reader(&mut self, t_s: f64) -> bool {
        let Some(master) = self.master.as_ref() else {
            return false;
        };
        let present = reader_present(master);
        self.drain_input();
        if !present {
            self.reader = Reader::Absent;
            return false;
        }
        if self.reader == Reader::Absent {
            add(&self.stats.opens, 1);
            self.reader = Reader::Booting {
                until_s: t_s + self.on_open.boot_s,
            };
        }
        match self.reader {
            Reader::Booting { until_s } if t_s >= until_s => {
                let greeting = std::mem::take(&mut self.on_open.greeting);
                let n = self.write_nonblocking(&greeting);
                add(&self.stats.written_bytes, n as u64);
                self.on_open.greeting = greeting;
                self.reader = Reader::Present;
                true
            }
            Reader::Present => true,
            _ => false,
        }
    }
}

impl Link for PtyLink {
    fn send(&mut self, t_s: f64, bytes: &[u8]) -> io::Result<()> {
        if !self.track_reader(t_s) {
            add(&self.stats.unread_bytes, bytes.len() as u64);
            return Ok(());
        }
        let n = self.write_nonblocking(bytes);
        add(&self.stats.written_bytes, n as u64);
        add(&self.stats.overflow_bytes, (bytes.len() - n) as u64);
        Ok(())
    }

    /// Polls for a reader opening or closing the port, so a new reader is greeted at once.
    fn tick(&mut self, t_s: f64) -> io::Result<()> {
        self.track_reader(t_s);
        Ok(())
    }

    fn detach(&mut self) -> io::Result<()> {
        self.master = None;
        self.reader = Reader::Absent;
        *self.current.lock().expect("pty path lock") = None;
        match std::fs::remove_file(&self.link_path) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    fn reattach(&mut self) -> io::Result<()> {
        if self.master.is_none() {
            self.create()?;
        }
        Ok(())
    }
}

impl Drop for PtyLink {
    fn drop(&mut self) {
        let _ = self.detach();
    }
}

/// Points `link` at `target`, atomically replacing whatever `link` was.
fn replace_symlink(target: &Path, link: &Path) -> io::Result<()> {
    let file_name = link
        .file_name()
        .ok_or_else(|| io::Error::other(format!("{}: not a file path", link.display())))?;
    let tmp = link.with_file_name(format!(".{}.new", file_name.to_string_lossy()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, link)
}

/// Whether some process has the slave of `master` open: the master polls `POLLHUP` when not.
fn reader_present(master: &TTYPort) -> bool {
    let mut fds = libc::pollfd {
        fd: master.as_raw_fd(),
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: `fds` is one valid, initialised pollfd that lives across the call, as `nfds = 1`
    // says; a timeout of 0 makes poll return at once.
    let r = unsafe { libc::poll(&mut fds, 1, 0) };
    r >= 0 && fds.revents & libc::POLLHUP == 0
}

/// Sets `O_NONBLOCK` on the master, so a full pty buffer fails a write instead of blocking.
fn set_nonblocking(master: &TTYPort) -> io::Result<()> {
    let fd = master.as_raw_fd();
    // SAFETY: `fd` is the open descriptor `master` owns for the duration of both calls;
    // F_GETFL/F_SETFL take and return plain integers.
    let r = unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags < 0 {
            flags
        } else {
            libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK)
        }
    };
    if r < 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_reader(path: &Path) -> Box<dyn SerialPort> {
        serialport::new(path.to_string_lossy(), 115_200)
            .timeout(Duration::from_millis(200))
            .open()
            .unwrap_or_else(|e| panic!("open {}: {e}", path.display()))
    }

    #[test]
    fn greets_each_reader_and_drops_while_nobody_listens() {
        let dir = tempfile::tempdir().unwrap();
        let stats = Arc::new(LinkStats::default());
        let on_open = OnOpen {
            boot_s: 0.0,
            greeting: b"hello\r\n".to_vec(),
        };
        let mut pty = PtyLink::open(dir.path().join("dev"), on_open, stats.clone()).unwrap();
        pty.send(0.0, b"unheard").unwrap();
        assert_eq!(stats.counts().unread_bytes, 7);
        let mut reader = open_reader(pty.link_path());
        pty.send(0.1, &[0xFF, b'\n', b'\r', 0x00, 0x03]).unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        while got.len() < 12 {
            let n = reader.read(&mut buf).expect("read");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(
            got, b"hello\r\n\xFF\n\r\x00\x03",
            "raw bytes, greeting first"
        );
        drop(reader);
        pty.send(0.2, b"gone").unwrap();
        assert_eq!(stats.counts().unread_bytes, 11);
        let mut reader = open_reader(pty.link_path());
        pty.send(0.3, b"x").unwrap();
        let mut got = Vec::new();
        while got.len() < 8 {
            let n = reader.read(&mut buf).expect("read");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, b"hello\r\nx");
        assert_eq!(stats.counts().opens, 2);
    }

    #[test]
    fn a_rebooting_device_is_silent_then_greets() {
        let dir = tempfile::tempdir().unwrap();
        let stats = Arc::new(LinkStats::default());
        let on_open = OnOpen {
            boot_s: 0.5,
            greeting: b"hi\r\n".to_vec(),
        };
        let mut pty = PtyLink::open(dir.path().join("dev"), on_open, stats.clone()).unwrap();
        let mut reader = open_reader(pty.link_path());
        pty.tick(1.0).unwrap();
        pty.send(1.2, b"lost").unwrap();
        pty.send(1.5, b"x").unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        while got.len() < 5 {
            let n = reader.read(&mut buf).expect("read");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, b"hi\r\nx");
        assert_eq!(stats.counts().unread_bytes, 4);
    }

    #[test]
    fn detach_fails_the_reader_and_reattach_restores_the_link() {
        let dir = tempfile::tempdir().unwrap();
        let stats = Arc::new(LinkStats::default());
        let link = dir.path().join("dev");
        let mut pty = PtyLink::open(link.clone(), OnOpen::default(), stats).unwrap();
        let mut reader = open_reader(&link);
        pty.send(0.0, b"a").unwrap();
        let mut buf = [0u8; 8];
        assert_eq!(reader.read(&mut buf).unwrap(), 1);
        pty.detach().unwrap();
        assert!(!link.exists());
        let r = reader.read(&mut buf);
        assert!(matches!(r, Ok(0) | Err(_)), "read after vanish: {r:?}");
        drop(reader);
        pty.reattach().unwrap();
        let mut reader = open_reader(&link);
        pty.send(1.0, b"b").unwrap();
        assert_eq!(reader.read(&mut buf).unwrap(), 1);
        assert_eq!(buf[0], b'b');
    }
}
