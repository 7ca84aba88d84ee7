//! A reader of the xArm's "real" report stream (port 30003): the controller pushes one
//! [`RealReport`] (87 or 135 bytes, `u32` size first) every few milliseconds (10 ms on the
//! rig). Frames are cut by [`StreamSplitter::report`] and read by [`RealReport::parse`]; a
//! frame that is not a real report is counted and skipped. Nothing is allocated per read.

use std::io::{self, Read as _};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use crate::proto::xarm::frame::StreamSplitter;
use crate::proto::xarm::report::{RealReport, RealReportView};

use super::error::{ArmError, Site};

/// A connection to the report port.
#[derive(Debug)]
pub struct ReportStream {
    addr: SocketAddr,
    stream: TcpStream,
    timeout: Duration,
    splitter: StreamSplitter<1024>,
    buf: [u8; 2048],
    bad_reports: u64,
}

impl ReportStream {
    /// Connects within `timeout`; every read then waits at most `timeout`.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<ReportStream, ArmError> {
        let stream =
            TcpStream::connect_timeout(&addr, timeout).map_err(|source| ArmError::Connect {
                addr,
                timeout,
                source,
            })?;
        let setup = || -> io::Result<()> {
            stream.set_nodelay(true)?;
            stream.set_read_timeout(Some(timeout))
        };
        setup().map_err(|source| ArmError::Socket { addr, source })?;
        Ok(ReportStream {
            addr,
            stream,
            timeout,
            splitter: StreamSplitter::report(),
            buf: [0; 2048],
            bad_reports: 0,
        })
    }

    /// The arm's report address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Frames skipped since the last call of this: a size out of range, or not a real report.
    pub fn take_bad_reports(&mut self) -> u64 {
        std::mem::take(&mut self.bad_reports)
    }

    /// One read from the socket: `on_report` gets every report it completes, in order;
    /// returns how many. [`ArmError::Timeout`] when nothing came within the timeout (the
    /// connection may be fine), [`ArmError::Closed`] / [`ArmError::Io`] when it is gone.
    pub fn read_reports(
        &mut self,
        mut on_report: impl FnMut(RealReport),
    ) -> Result<usize, ArmError> {
        let (addr, at) = (self.addr, Site::ReportStream);
        let got = loop {
            match self.stream.read(&mut self.buf) {
                Ok(0) => return Err(ArmError::Closed { addr, at }),
                Ok(n) => break n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Err(ArmError::Timeout {
                        addr,
                        at,
                        timeout: self.timeout,
                    })
                }
                Err(source) => {
                    return Err(ArmError::Io {
                        addr,
                        at,
                        op: "read",
                        source,
                    })
                }
            }
        };
        let mut count = 0;
        let mut bad = 0;
        self.splitter.feed(&self.buf[..got], |frame| {
            let parsed = frame
                .ok()
                .and_then(|b| RealReportView::new_checked(b).ok())
                .and_then(|v| RealReport::parse(&v).ok());
            match parsed {
                Some(r) => {
                    count += 1;
                    on_report(r);
                }
                None => bad += 1,
            }
        });
        self.bad_reports += bad;
        Ok(count)
    }
}
