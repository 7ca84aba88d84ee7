//! The simulated xArm controller's TCP side: the private protocol's command port and the
//! real-report port, one thread per connection. Frames are cut, parsed and written by
//! [`crate::proto::xarm`]; the semantics live in [`super::arm::ArmModel`].
//!
//! Command port: each request gets one reply, the request's transaction and protocol ids
//! echoed (the SDK checks both). Replies go through the link chain
//! `Tracer → Cutoff → Delay → socket`, so the arm faults (delays, stalls, dropped connections)
//! act on exactly what a client sees. Requests the rig does not simulate (unknown registers,
//! standard Modbus TCP with protocol id 0) get no reply, and are logged once per register.
//!
//! Report port: a real report (state, mode, joint angles, pose, torques; 87 bytes) right away
//! and then every 10 ms on absolute deadlines, through `Tracer → Cutoff → socket`.

use std::collections::HashSet;
use std::io::{self, Read as _};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::proto::xarm::cmd::{CmdError, Reply, ReplyBody, Request, Status};
use crate::proto::xarm::frame::{Frame, StreamSplitter, PROTOCOL_PRIVATE, PROTOCOL_PRIVATE_V3};
use crate::proto::xarm::modbus::{RtuRequest, RtuResponse, FN_READ_HOLDING, FN_WRITE_MULTIPLE};
use crate::proto::xarm::report::RealReport;
use crate::rng::Rng;

use super::arm::{status, GripperSense, REPORT_POSE, VERSION};
use super::clock::RigClock;
use super::config::ArmFaults;
use super::link::{Cutoff, Delay, Link, LinkStats, TcpLink, Tracer};
use super::Shared;

/// What every connection thread needs.
pub(super) struct ServerCtx {
    pub shared: Arc<Mutex<Shared>>,
    pub clock: RigClock,
    pub stop: Arc<AtomicBool>,
    pub faults: ArmFaults,
    /// Parent of every connection's delay stream (forked by connection number).
    pub rng: Rng,
    pub command_stats: Arc<LinkStats>,
    pub report_stats: Arc<LinkStats>,
}

impl ServerCtx {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// When connection `n` (1-based, per port) accepted at `t_s` is to be dropped.
    fn cut_at(&self, n: u64, t_s: f64) -> Option<f64> {
        let a = &self.faults;
        a.drop_after_s
            .filter(|_| n <= u64::from(a.drop_count))
            .map(|d| t_s + d)
    }
}

const POLL: Duration = Duration::from_millis(20);
/// Report period.
const REPORT_PERIOD_S: f64 = 0.01;

/// Accepts connections until stop; `conn(stream, n)` runs each on its own thread.
fn accept_loop(
    listener: TcpListener,
    ctx: Arc<ServerCtx>,
    what: &'static str,
    conn: fn(TcpStream, u64, Arc<ServerCtx>),
) {
    if let Err(e) = listener.set_nonblocking(true) {
        tracing::error!(port = what, error = %e, "rig: cannot poll the listener");
        return;
    }
    let mut conns: Vec<JoinHandle<()>> = Vec::new();
    let mut n = 0u64;
    while !ctx.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                n += 1;
                tracing::debug!(port = what, %peer, n, "rig: connection");
                if stream.set_nonblocking(false).is_err() {
                    continue;
                }
                let c = ctx.clone();
                match std::thread::Builder::new()
                    .name(format!("rig-{what}-{n}"))
                    .spawn(move || {
                        let _ = robocap_rt::request_priority(super::RIG_PRIORITY);
                        conn(stream, n, c)
                    }) {
                    Ok(h) => conns.push(h),
                    Err(e) => tracing::warn!(error = %e, "rig: cannot spawn a connection thread"),
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(e) => {
                tracing::warn!(port = what, error = %e, "rig: accept failed");
                std::thread::sleep(POLL);
            }
        }
        conns.retain(|h| !h.is_finished());
    }
    for h in conns {
        let _ = h.join();
    }
}

/// The command port's accept loop.
pub(super) fn serve_command(listener: TcpListener, ctx: Arc<ServerCtx>) {
    accept_loop(listener, ctx, "arm-command", command_conn);
}

/// The report port's accept loop.
pub(super) fn serve_report(listener: TcpListener, ctx: Arc<ServerCtx>) {
    accept_loop(listener, ctx, "arm-report", report_conn);
}

fn command_conn(stream: TcpStream, n: u64, ctx: Arc<ServerCtx>) {
    let t0 = ctx.clock.now_s();
    let setup = (|| {
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(POLL))?;
        let writer = stream.try_clone()?;
        writer.set_write_timeout(Some(Duration::from_secs(2)))?;
        Ok::<_, io::Error>(writer)
    })();
    let Ok(writer) = setup else { return };
    let a = &ctx.faults;
    let schedule = a.reply_schedule();
    let stats = &ctx.command_stats;
    let mut link = Tracer::new(
        Cutoff::new(
            Delay::new(
                TcpLink::new(writer, stats.clone()),
                ctx.rng.clone().fork(n),
                schedule,
                stats.clone(),
            ),
            ctx.cut_at(n, t0),
            stats.clone(),
        ),
        "arm-command",
        stats.clone(),
    );
    let mut splitter = StreamSplitter::<1024>::command();
    let mut input = [0u8; 2048];
    let mut out = [0u8; 512];
    let mut unknown = HashSet::new();
    let mut reader = &stream;
    'conn: while !ctx.stop.load(Ordering::Relaxed) {
        if link.tick(ctx.clock.now_s()).is_err() {
            break;
        }
        let got = match reader.read(&mut input) {
            Ok(0) => break,
            Ok(got) => got,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(_) => break,
        };
        let mut broken = false;
        splitter.feed(&input[..got], |frame| {
            if broken {
                return;
            }
            let Ok(frame) = frame else {
                tracing::debug!("rig: bad frame size on the command port");
                return;
            };
            if let Some(len) = handle(frame, &ctx, &mut out, &mut unknown) {
                if link.send(ctx.clock.now_s(), &out[..len]).is_err() {
                    broken = true;
                }
            }
        });
        if broken {
            break 'conn;
        }
    }
    let _ = stream.shutdown(Shutdown::Both);
}

/// The reply to one request frame, written into `out`; `None`: no reply.
fn handle(
    bytes: &[u8],
    ctx: &ServerCtx,
    out: &mut [u8],
    unknown: &mut HashSet<u8>,
) -> Option<usize> {
    let frame = Frame::new_unchecked(bytes);
    if frame.is_heartbeat() {
        return None;
    }
    let header = frame.header();
    if header.protocol != PROTOCOL_PRIVATE && header.protocol != PROTOCOL_PRIVATE_V3 {
        if unknown.insert(0) {
            tracing::warn!(
                protocol = header.protocol,
                "rig: protocol not simulated, no reply"
            );
        }
        return None;
    }
    let request = match Request::parse(&frame) {
        Ok(r) => r,
        Err(e) => {
            let register = frame.register();
            if unknown.insert(register) {
                tracing::warn!(register, error = %e, "rig: request not simulated, no reply");
            }
            return invalid_ack(register, e, header, out);
        }
    };
    let t = ctx.clock.now_s();
    let mut rtu = [0u8; 256];
    let mut g = ctx.lock();
    let s = &mut *g;
    let mut extra = 0u8;
    let note = |extra: &mut u8, r: Result<(), u8>| {
        if let Err(bits) = r {
            *extra |= bits;
        }
    };
    let ack = ReplyBody::Ack {
        register: request.register(),
    };
    let body = match request {
        Request::GetVersion => ReplyBody::Version(VERSION.as_bytes()),
        Request::MotionEnable { servo, enable } => {
            note(&mut extra, s.arm.motion_enable(servo, enable));
            ack
        }
        Request::SetState(state) => {
            note(&mut extra, s.arm.set_state(state));
            ack
        }
        Request::GetState => ReplyBody::State(s.arm.state()),
        Request::GetCmdNum => ReplyBody::CmdNum(s.arm.cmd_num()),
        Request::GetErrWarn => {
            let (error, warn) = s.arm.err_warn();
            ReplyBody::ErrWarn { error, warn }
        }
        Request::CleanError => {
            s.arm.clean_error();
            ack
        }
        Request::CleanWarn => {
            s.arm.clean_warn();
            ack
        }
        Request::SetMode { mode, .. } => {
            note(&mut extra, s.arm.set_mode(mode));
            ack
        }
        Request::GetJointPos => ReplyBody::JointPos(s.joints()),
        Request::VcSetJointVelocity {
            speeds, duration, ..
        } => {
            note(&mut extra, s.arm.set_joint_velocity(t, speeds, duration));
            ack
        }
        Request::ToolWrite16 { addr, value, .. } => {
            if !s.arm.tgpio_write16(addr, value) {
                extra |= status::INVALID;
            }
            ack
        }
        Request::ToolRead16 { addr, .. } => match s.arm.tgpio_read16(addr) {
            Some(v) => ReplyBody::ToolRead16(v),
            None => {
                extra |= status::INVALID;
                ReplyBody::ToolRead16(0)
            }
        },
        Request::Rs485Rtu { host_id, pdu } => {
            let sense = GripperSense {
                opening_mm: s.world.gripper_opening_mm(),
                force_n: s.world.grip_force_n(),
            };
            match gripper_bus(&mut s.arm, pdu, sense, &mut rtu) {
                Some(n) => ReplyBody::Rs485Rtu {
                    host_id,
                    pdu: &rtu[..n],
                },
                None => {
                    // Nothing answered on the bus: the controller reports a failed command.
                    extra |= status::INVALID;
                    ReplyBody::Rs485Rtu {
                        host_id,
                        pdu: &[0, 0],
                    }
                }
            }
        }
    };
    let reply = Reply {
        status: Status(s.arm.status_byte() | extra),
        body,
    };
    drop(g);
    match reply.emit(header, out) {
        Ok(n) => Some(n),
        Err(e) => {
            tracing::warn!(error = %e, "rig: cannot emit a reply");
            None
        }
    }
}

/// A no-parameter reply with the INVALID bit for a malformed request to an acknowledging
/// register; `None` for anything else.
fn invalid_ack(
    register: u8,
    e: CmdError,
    header: crate::proto::xarm::frame::Header,
    out: &mut [u8],
) -> Option<usize> {
    if matches!(e, CmdError::UnknownRegister(_) | CmdError::Frame(_)) {
        return None;
    }
    Reply {
        status: Status(Status::INVALID),
        body: ReplyBody::Ack { register },
    }
    .emit(header, out)
    .ok()
}

/// The gripper's answer to an RTU request tunnelled through register 124, into `out`;
/// `None` when no device answers (another slave id, a malformed request).
fn gripper_bus(
    arm: &mut super::arm::ArmModel,
    pdu: &[u8],
    sense: GripperSense,
    out: &mut [u8],
) -> Option<usize> {
    let request = RtuRequest::parse(pdu).ok()?;
    let mut values = [0u8; 250];
    let response = match request {
        RtuRequest::ReadHolding { slave, addr, count } => {
            if slave != crate::proto::xarm::modbus::GRIPPER_ID {
                return None;
            }
            match arm.gripper_read(addr, count, sense) {
                Ok(regs) => {
                    for (i, r) in regs.iter().enumerate() {
                        values[2 * i..2 * i + 2].copy_from_slice(&r.to_be_bytes());
                    }
                    RtuResponse::ReadHolding {
                        slave,
                        values: &values[..2 * regs.len()],
                    }
                }
                Err(code) => RtuResponse::Exception {
                    slave,
                    function: FN_READ_HOLDING,
                    code,
                },
            }
        }
        RtuRequest::WriteMultiple {
            slave,
            addr,
            values: bytes,
        } => {
            if slave != crate::proto::xarm::modbus::GRIPPER_ID {
                return None;
            }
            let regs: Vec<u16> = bytes
                .chunks_exact(2)
                .map(|c| u16::from_be_bytes([c[0], c[1]]))
                .collect();
            match arm.gripper_write(addr, &regs) {
                Ok(()) => RtuResponse::WriteMultiple {
                    slave,
                    addr,
                    count: regs.len() as u16,
                },
                Err(code) => RtuResponse::Exception {
                    slave,
                    function: FN_WRITE_MULTIPLE,
                    code,
                },
            }
        }
    };
    response.emit(out).ok()
}

fn report_conn(stream: TcpStream, n: u64, ctx: Arc<ServerCtx>) {
    let t0 = ctx.clock.now_s();
    if stream.set_nodelay(true).is_err()
        || stream
            .set_write_timeout(Some(Duration::from_secs(1)))
            .is_err()
    {
        return;
    }
    let Ok(writer) = stream.try_clone() else {
        return;
    };
    let stats = &ctx.report_stats;
    let mut link = Tracer::new(
        Cutoff::new(
            TcpLink::new(writer, stats.clone()),
            ctx.cut_at(n, t0),
            stats.clone(),
        ),
        "arm-report",
        stats.clone(),
    );
    let mut buf = [0u8; 160];
    let mut k = 0u64;
    while !ctx.stop.load(Ordering::Relaxed) {
        let t = t0 + k as f64 * REPORT_PERIOD_S;
        ctx.clock.sleep_until(t);
        k += 1;
        let report = {
            let s = ctx.lock();
            RealReport {
                state: s.arm.state(),
                mode: s.arm.mode(),
                cmd_num: s.arm.cmd_num(),
                joint_angles: s.joints(),
                tcp_pose: REPORT_POSE,
                joint_torques: [0.0; 7],
                force_torque: None,
            }
        };
        let Ok(len) = report.emit(&mut buf) else {
            tracing::warn!("rig: cannot emit a report");
            break;
        };
        if link.send(t, &buf[..len]).is_err() {
            break;
        }
    }
    let _ = stream.shutdown(Shutdown::Both);
}
