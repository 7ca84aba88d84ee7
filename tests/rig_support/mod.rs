//! What the rig's end-to-end tests share: opening the rig's ptys with serialport, reading for a
//! while, and a raw xArm client built on `robocap::proto::xarm` (no second encoder).
#![allow(dead_code)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use robocap::proto::scale::{ScaleLine, ScaleLineDecoder};
use robocap::proto::teensy::{TeensyDecoder, TeensyFrame};
use robocap::proto::xarm::cmd::{Reply, ReplyBody, Request, Status};
use robocap::proto::xarm::frame::{Frame, Header, StreamSplitter};
use robocap::proto::xarm::report::{RealReport, RealReportView};
use robocap::rig::{Rig, RigConfig, RigHandle};
use serialport::SerialPort;

/// A robocap.toml in `dir` for the devices of `rig`, the PWP `pwp` and the calibration folder
/// `calibration`, then `extra` (more sections, or keys of `[model]`).
pub fn robocap_toml(
    rig: &RigHandle,
    dir: &Path,
    pwp: &Path,
    calibration: &Path,
    extra: &str,
) -> std::path::PathBuf {
    let config = dir.join("robocap.toml");
    std::fs::write(
        &config,
        format!(
            "[devices]\nteensy0 = {:?}\nteensy1 = {:?}\nscale = {:?}\narm = \"{}\"\n\
             arm_report_port = {}\n[model]\npwp = {pwp:?}\ncalibration = {calibration:?}\n\
             {extra}",
            rig.teensy_path(0),
            rig.teensy_path(1),
            rig.scale_path(),
            rig.command_addr(),
            rig.report_addr().port(),
        ),
    )
    .unwrap();
    config
}

/// Starts a rig on free ports with a private symlink folder.
pub fn start(cfg: RigConfig) -> RigHandle {
    Rig::start(cfg).expect("start the rig")
}

/// Opens a pty by path as the controller would, input flushed (stale bytes of an earlier
/// reader are not ours).
pub fn open_serial(path: &Path, baud: u32) -> Box<dyn SerialPort> {
    let port = serialport::new(path.to_string_lossy(), baud)
        .timeout(Duration::from_millis(50))
        .open()
        .unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    port.clear(serialport::ClearBuffer::Input)
        .expect("flush input");
    port
}

/// Everything `port` yields for `dur`; stops early at a read error (returned with the bytes).
pub fn read_for(port: &mut dyn SerialPort, dur: Duration) -> (Vec<u8>, Option<std::io::Error>) {
    let end = Instant::now() + dur;
    let mut out = Vec::new();
    let mut buf = [0u8; 1024];
    while Instant::now() < end {
        match port.read(&mut buf) {
            Ok(0) => return (out, Some(std::io::ErrorKind::UnexpectedEof.into())),
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => return (out, Some(e)),
        }
    }
    (out, None)
}

/// [`read_for`], also returning how many 1 ms steps the world took meanwhile: what the
/// devices could send in that time, even on a machine too loaded to keep real time.
pub fn read_counting_steps(
    rig: &RigHandle,
    port: &mut dyn SerialPort,
    dur: Duration,
) -> (Vec<u8>, Option<std::io::Error>, u64) {
    let s0 = rig.world_stats().steps;
    let (bytes, err) = read_for(port, dur);
    let steps = rig.world_stats().steps - s0;
    (bytes, err, steps)
}

/// Decodes Teensy bytes with the protocol's decoder.
pub fn decode_teensy(bytes: &[u8]) -> (Vec<TeensyFrame>, TeensyDecoder) {
    let mut dec = TeensyDecoder::default();
    let mut frames = Vec::new();
    dec.feed(bytes, |d| frames.push(d.frame));
    (frames, dec)
}

/// Classifies scale bytes with the protocol's decoder.
pub fn decode_scale(bytes: &[u8]) -> (Vec<ScaleLine>, ScaleLineDecoder) {
    let mut dec = ScaleLineDecoder::new();
    let mut lines = Vec::new();
    dec.feed(bytes, |l| lines.push(l));
    (lines, dec)
}

/// Polls `pred` every 10 ms until it holds or `timeout` passes; returns whether it held.
pub fn wait_until(timeout: Duration, mut pred: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    loop {
        if pred() {
            return true;
        }
        if Instant::now() >= end {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A raw client of the arm's command port.
pub struct ArmClient {
    pub stream: TcpStream,
    splitter: StreamSplitter<1024>,
    trans_id: u16,
    /// Protocol id sent (2, or 3 like the SDK after its first report).
    pub protocol: u16,
    pending: std::collections::VecDeque<Vec<u8>>,
}

impl ArmClient {
    pub fn connect(addr: SocketAddr) -> ArmClient {
        let stream = TcpStream::connect(addr).expect("connect to the command port");
        stream.set_nodelay(true).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(3)))
            .unwrap();
        ArmClient {
            stream,
            splitter: StreamSplitter::command(),
            trans_id: 0,
            protocol: 2,
            pending: Default::default(),
        }
    }

    /// Sends a request; returns the reply frame's bytes, or the read error.
    pub fn try_call(&mut self, req: Request<'_>) -> std::io::Result<Vec<u8>> {
        self.trans_id = self.trans_id % 65535 + 1;
        let header = Header {
            trans_id: self.trans_id,
            protocol: self.protocol,
        };
        let mut buf = [0u8; 256];
        let n = req.emit(header, &mut buf).expect("emit request");
        self.stream.write_all(&buf[..n])?;
        loop {
            if let Some(frame) = self.pending.pop_front() {
                let f = Frame::new_checked(&frame[..]).expect("reply frame");
                assert_eq!(f.header(), header, "the reply echoes both ids");
                assert_eq!(f.register(), req.register());
                return Ok(frame);
            }
            let mut input = [0u8; 1024];
            let got = self.stream.read(&mut input)?;
            if got == 0 {
                return Err(std::io::ErrorKind::UnexpectedEof.into());
            }
            let pending = &mut self.pending;
            self.splitter.feed(&input[..got], |f| {
                pending.push_back(f.expect("well-sized reply").to_vec())
            });
        }
    }

    /// [`ArmClient::try_call`] that panics on I/O errors.
    pub fn call(&mut self, req: Request<'_>) -> Vec<u8> {
        self.try_call(req)
            .unwrap_or_else(|e| panic!("{req:?}: {e}"))
    }

    /// Sends a request, returns the reply's status and an owned copy of its body via `f`.
    pub fn ask<R>(&mut self, req: Request<'_>, f: impl FnOnce(Status, ReplyBody<'_>) -> R) -> R {
        let bytes = self.call(req);
        let frame = Frame::new_unchecked(&bytes[..]);
        let reply = Reply::parse(&frame).expect("parse reply");
        f(reply.status, reply.body)
    }

    /// The status of an acknowledging command.
    pub fn ack(&mut self, req: Request<'_>) -> Status {
        self.ask(req, |s, body| {
            assert!(matches!(body, ReplyBody::Ack { .. }), "{body:?}");
            s
        })
    }

    pub fn state(&mut self) -> u8 {
        self.ask(Request::GetState, |_, b| match b {
            ReplyBody::State(s) => s,
            other => panic!("{other:?}"),
        })
    }

    pub fn err_warn(&mut self) -> (Status, u8, u8) {
        self.ask(Request::GetErrWarn, |s, b| match b {
            ReplyBody::ErrWarn { error, warn } => (s, error, warn),
            other => panic!("{other:?}"),
        })
    }

    pub fn joints(&mut self) -> [f32; 7] {
        self.ask(Request::GetJointPos, |_, b| match b {
            ReplyBody::JointPos(j) => j,
            other => panic!("{other:?}"),
        })
    }

    /// motion_enable(8, 1), set_mode(4), set_state(0): ready for joint velocities.
    pub fn ready_for_velocity(&mut self) {
        assert!(!self
            .ack(Request::MotionEnable {
                servo: 8,
                enable: true
            })
            .invalid());
        assert!(!self
            .ack(Request::SetMode {
                mode: 4,
                detection: Some(0)
            })
            .invalid());
        let s = self.ack(Request::SetState(0));
        assert!(!s.not_ready() && !s.error(), "{s:?}");
        assert_eq!(self.state(), 2, "ready (sleeping)");
    }

    /// A joint-7 velocity command.
    pub fn joint7(&mut self, rad_s: f32, duration: Option<f32>) -> Status {
        let mut speeds = [0.0; 7];
        speeds[6] = rad_s;
        self.ack(Request::VcSetJointVelocity {
            speeds,
            sync: true,
            duration,
        })
    }
}

/// Reports received on the report port, with their arrival times, collected by a thread.
pub struct ReportReader {
    pub reports: Arc<Mutex<Vec<(Instant, RealReport)>>>,
    closed: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ReportReader {
    pub fn connect(addr: SocketAddr) -> ReportReader {
        let mut stream = TcpStream::connect(addr).expect("connect to the report port");
        stream
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let reports = Arc::new(Mutex::new(Vec::new()));
        let closed = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (r, c, s) = (reports.clone(), closed.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut splitter = StreamSplitter::<1024>::report();
            let mut buf = [0u8; 4096];
            while !s.load(Ordering::Relaxed) {
                match stream.read(&mut buf) {
                    Ok(0) => break,
                    Ok(n) => {
                        let now = Instant::now();
                        splitter.feed(&buf[..n], |f| {
                            let view = RealReportView::new_checked(f.expect("report size"))
                                .expect("report");
                            let rep = RealReport::parse(&view).expect("parse report");
                            r.lock().unwrap().push((now, rep));
                        });
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) => {}
                    Err(_) => break,
                }
            }
            c.store(true, Ordering::SeqCst);
        });
        ReportReader {
            reports,
            closed,
            stop,
            thread: Some(thread),
        }
    }

    pub fn last(&self) -> Option<RealReport> {
        self.reports.lock().unwrap().last().map(|(_, r)| *r)
    }

    pub fn count(&self) -> usize {
        self.reports.lock().unwrap().len()
    }

    /// Whether the server closed the connection.
    pub fn closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }
}

impl Drop for ReportReader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
