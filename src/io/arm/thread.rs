//! The arm link: two threads between the control thread's rings and the arm's two TCP ports.
//!
//! ```text
//!  control ─ rtrb<ArmCommand> ─▶ command thread ─ XarmClient (502) ─▶ xArm
//!     ▲                              │  Ack, ErrWarn, Disconnected
//!     └─ crossbeam bounded<ArmEvent> ◀┤
//!                                    │  Report, Disconnected
//!                report thread ◀─ ReportStream (30003) ◀─ xArm
//! ```
//!
//! * **Set-up first.** [`spawn_arm_link`] takes an [`XarmClient`] that the caller has already
//!   prepared on its own thread ([`XarmClient::prepare_for_velocity`],
//!   [`XarmClient::prepare_gripper`]); the command thread owns that socket from then on.
//!   The report stream is connected by [`spawn_arm_link`] itself (so an unreachable report
//!   port is a set-up error).
//! * **Command thread.** Every `command_poll` it drains the command ring. Of several queued
//!   Wrist commands only the newest is sent (the others are counted as coalesced); so is only
//!   the newest Gripper target. A Stop is never coalesced away and goes first: it also
//!   supersedes the Wrist commands queued before it. Each command is one request and one
//!   reply; an [`ArmEvent::Ack`] carries what the reply's status byte says
//!   ([`super::events::ack_status`]), and a status with the error, not-ready or invalid bit
//!   counts as rejected. Every `poll_err_every` it asks
//!   `get_err_warn` and pushes [`ArmEvent::ErrWarn`].
//! * **Timeouts.** A reply later than `io_timeout` is counted and the thread goes on (the
//!   late reply is recognised by its transaction id and dropped). A Stop that timed out or
//!   could not be sent is sent again until the arm acknowledges it, and no Wrist command goes
//!   out meanwhile. A Wrist command is never retried: its duration makes the arm stop by
//!   itself.
//! * **Dropped connections** push [`ArmEvent::Disconnected`]; the thread reconnects every
//!   `reconnect_every`, as the one [reconnect policy](crate::io::reconnect) says. Wrist commands
//!   that arrive meanwhile are discarded (counted); a Stop or a Gripper target waits for the
//!   new connection. Reconnecting does not enable the arm again: whatever state the arm is in
//!   stays.
//! * **Events.** Both threads send into one bounded crossbeam channel (many producers, one
//!   consumer; its slots are allocated when it is made, and `try_send` / `try_recv` take no
//!   lock while nobody blocks on it, which nobody does). The xArm's state numbers and status
//!   bits become typed events here ([`super::events`]). A full channel is counted
//!   (`events_dropped`), never waited on.
//! * **Stop.** When the stop flag is set, the command thread sends any Stop still queued, then
//!   a zero velocity with a [`STOP_VELOCITY_DURATION_S`] duration, so that the arm is not left
//!   moving, and ends; the report thread ends within `io_timeout`.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use robocap_rt::now_ns;
use serde::Serialize;

use crate::io::reader::{ReaderThread, StopFlags, ThreadGrant};
use crate::io::reconnect::{Attempt, Reconnect};
use crate::io::stats::counters;
use crate::proto::xarm::cmd::{state, ReplyBody, Request};
use crate::proto::xarm::modbus::gripper_reg;
use robocap_controller::{ArmCommand, ArmEvent};

use super::client::XarmClient;
use super::error::ArmError;
use super::events::{ack_status, acknowledged_command, arm_state, is_velocity_mode};
use super::reply::{Expect, OwnedReply};
use super::report::ReportStream;
use crate::proto::xarm::{CONTROL_PORT, REPORT_REAL_PORT};

/// Duration of the zero velocity sent when the link stops, s.
pub const STOP_VELOCITY_DURATION_S: f32 = 0.1;

/// How the arm link runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmLinkConfig {
    /// The command port (502 on a real arm). Reconnections go here; it must be the address of
    /// the client handed to [`spawn_arm_link`].
    pub command_addr: SocketAddr,
    /// The real report port (30003 on a real arm).
    pub report_addr: SocketAddr,
    /// Bound on connecting, writing, every reply, and every report read.
    pub io_timeout: Duration,
    /// How often `get_err_warn` is asked.
    pub poll_err_every: Duration,
    /// How often the command thread looks at its ring.
    pub command_poll: Duration,
    /// Pause between reconnection attempts.
    pub reconnect_every: Duration,
}

impl ArmLinkConfig {
    /// Defaults for the given ports: 200 ms I/O timeout, errors polled every 100 ms, the ring
    /// checked every 500 us, reconnecting every 500 ms.
    pub fn new(command_addr: SocketAddr, report_addr: SocketAddr) -> ArmLinkConfig {
        ArmLinkConfig {
            command_addr,
            report_addr,
            io_timeout: Duration::from_millis(200),
            poll_err_every: Duration::from_millis(100),
            command_poll: Duration::from_micros(500),
            reconnect_every: Duration::from_millis(500),
        }
    }

    /// [`ArmLinkConfig::new`] for a real arm at `ip`: ports 502 and 30003.
    pub fn for_arm(ip: std::net::IpAddr) -> ArmLinkConfig {
        ArmLinkConfig::new(
            SocketAddr::new(ip, CONTROL_PORT),
            SocketAddr::new(ip, REPORT_REAL_PORT),
        )
    }
}

counters! {
    /// What the arm link did, counted as it happens (read them any time).
    pub struct ArmLinkStats;
    /// A snapshot of [`ArmLinkStats`].
    pub struct ArmLinkCounts;
    /// The counts so far.
    pub fn snapshot;
    {
        /// Command requests answered (Wrist, Stop, Gripper, and the final zero velocity).
        commands_sent,
        /// Commands replaced by a newer one of their kind before they were sent.
        coalesced,
        /// Commands answered with the error, not-ready or invalid bit (or a Modbus
        /// exception), or refused by the client's own checks.
        rejected,
        /// Requests (commands or error polls) with no reply within `io_timeout`.
        timeouts,
        /// Replies dropped because they came after their request timed out.
        stale_replies,
        /// `get_err_warn` polls answered.
        err_polls,
        /// Connections lost (both ports).
        disconnects,
        /// Connections made again after a loss (both ports).
        reconnects,
        /// Attempts to connect again that failed (both ports).
        reconnect_failures,
        /// Wrist commands discarded while the command port was down.
        discarded_offline,
        /// Other failures on the command port (malformed replies).
        errors,
        /// Reports received and pushed (or dropped, if the ring was full).
        reports,
        /// Report-stream frames that were not real reports.
        bad_reports,
        /// Report reads that waited `io_timeout` for nothing.
        report_timeouts,
        /// Events not pushed because the event ring was full.
        events_dropped,
    }
}

/// What [`ArmLink::stop_and_join`] hands back.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ArmLinkReport {
    /// The command port.
    pub command_addr: String,
    /// The report port.
    pub report_addr: String,
    /// Every counter.
    #[serde(flatten)]
    pub counts: ArmLinkCounts,
    /// Whether the final zero velocity was acknowledged.
    pub stop_velocity_sent: bool,
    /// Whether the command thread was connected when it ended.
    pub connected_at_end: bool,
    /// Whether a thread panicked (a bug; the counts are still those it reached).
    pub panicked: bool,
}

/// The running arm link; [`ArmLink::stop_and_join`] ends it (so does dropping it). Both set
/// the stop flag given to [`spawn_arm_link`], which whoever else shares it will see too.
#[derive(Debug)]
pub struct ArmLink {
    cfg: ArmLinkConfig,
    stop: Arc<AtomicBool>,
    stats: Arc<ArmLinkStats>,
    command: Option<ReaderThread<CommandExit>>,
    report: Option<ReaderThread<()>>,
}

#[derive(Debug, Clone, Copy)]
struct CommandExit {
    stop_velocity_sent: bool,
    connected: bool,
}

impl ArmLink {
    /// The real-time grants of its command and report threads ([`ReaderThread::grant`]).
    pub fn grants(&self) -> Vec<ThreadGrant> {
        let command = self.command.as_ref().and_then(|t| t.grant());
        let report = self.report.as_ref().and_then(|t| t.grant());
        command.into_iter().chain(report).collect()
    }

    /// The counters, live.
    pub fn stats(&self) -> &ArmLinkStats {
        &self.stats
    }

    /// A handle on the counters that outlives the link.
    pub fn stats_handle(&self) -> Arc<ArmLinkStats> {
        self.stats.clone()
    }

    /// Sets the stop flag, waits for both threads (the command thread first sends a zero
    /// velocity) and reports what they did.
    pub fn stop_and_join(mut self) -> ArmLinkReport {
        let (exit, panicked) = self.join();
        ArmLinkReport {
            command_addr: self.cfg.command_addr.to_string(),
            report_addr: self.cfg.report_addr.to_string(),
            counts: self.stats.snapshot(),
            stop_velocity_sent: exit.is_some_and(|e| e.stop_velocity_sent),
            connected_at_end: exit.is_some_and(|e| e.connected),
            panicked,
        }
    }

    fn join(&mut self) -> (Option<CommandExit>, bool) {
        // Both threads are told at once; the command thread is waited for first (it sends
        // the zero velocity while the report thread still listens).
        self.stop.store(true, Ordering::SeqCst);
        let exit = self.command.take().map(ReaderThread::join);
        let report = self.report.take().map(ReaderThread::join);
        let panicked = matches!(exit, Some(None)) || matches!(report, Some(None));
        (exit.flatten(), panicked)
    }
}

impl Drop for ArmLink {
    fn drop(&mut self) {
        if self.command.is_some() || self.report.is_some() {
            self.join();
        }
    }
}

type Events = crossbeam_channel::Sender<ArmEvent>;

fn push(events: &Events, stats: &ArmLinkStats, ev: ArmEvent) {
    if events.try_send(ev).is_err() {
        stats.events_dropped.add(1);
    }
}

/// Starts the arm link on a prepared client (see the module docs). `stop` ends both threads
/// when set (by the caller, or by [`ArmLink::stop_and_join`]).
///
/// Fails when `cfg.command_addr` is not the client's address, when the report port cannot
/// be connected, or when a thread cannot be spawned.
pub fn spawn_arm_link(
    cfg: ArmLinkConfig,
    client: XarmClient,
    commands: rtrb::Consumer<ArmCommand>,
    events: crossbeam_channel::Sender<ArmEvent>,
    stop: Arc<AtomicBool>,
) -> Result<ArmLink, ArmError> {
    if client.addr() != cfg.command_addr {
        return Err(ArmError::Config {
            what: format!(
                "command_addr {} is not the client's address {}",
                cfg.command_addr,
                client.addr()
            ),
        });
    }
    let reports = ReportStream::connect(cfg.report_addr, cfg.io_timeout)?;
    let stats = Arc::new(ArmLinkStats::default());
    let now = Instant::now();
    let command_thread = CommandThread {
        cfg,
        client: Some(client),
        commands,
        events: events.clone(),
        stats: stats.clone(),
        pending: Pending::default(),
        next_err_poll: now,
        reconnect: Reconnect::new(cfg.reconnect_every, now),
    };
    let command = ReaderThread::spawn("arm-command".into(), stop.clone(), move |stop| {
        command_thread.run(&stop)
    })
    .map_err(|source| ArmError::Spawn {
        what: "cannot spawn the arm command thread",
        source,
    })?;
    let report_thread = ReportThread {
        cfg,
        stream: Some(reports),
        events,
        stats: stats.clone(),
    };
    let report = match ReaderThread::spawn("arm-report".into(), stop.clone(), move |stop| {
        report_thread.run(&stop)
    }) {
        Ok(h) => h,
        Err(source) => {
            stop.store(true, Ordering::SeqCst);
            let _ = command.join();
            return Err(ArmError::Spawn {
                what: "cannot spawn the arm report thread",
                source,
            });
        }
    };
    Ok(ArmLink {
        cfg,
        stop,
        stats,
        command: Some(command),
        report: Some(report),
    })
}

/// Commands drained from the ring and not sent yet.
#[derive(Debug, Default)]
struct Pending {
    /// The earliest unacknowledged Stop's issue time.
    stop: Option<u64>,
    /// The newest Gripper target: (mm, issued_ns).
    gripper: Option<(f32, u64)>,
    /// The newest Wrist command: (rad/s, duration s, issued_ns).
    wrist: Option<(f32, f32, u64)>,
}

struct CommandThread {
    cfg: ArmLinkConfig,
    client: Option<XarmClient>,
    commands: rtrb::Consumer<ArmCommand>,
    events: Events,
    stats: Arc<ArmLinkStats>,
    pending: Pending,
    next_err_poll: Instant,
    reconnect: Reconnect,
}

/// What came of one request.
// The reply is kept inline: boxing it would allocate on every command.
#[allow(clippy::large_enum_variant)]
enum RequestResult {
    Done(OwnedReply),
    /// Not answered (timeout) or not sent (refused, malformed); counted already.
    Failed,
    /// The connection is gone; counted and reported already.
    Lost,
}

impl CommandThread {
    fn run(mut self, stop: &StopFlags) -> CommandExit {
        while !stop.is_set() {
            self.drain();
            if self.client.is_none() {
                self.try_reconnect();
            }
            if self.client.is_some() {
                self.send_pending();
                if self.client.is_some() && Instant::now() >= self.next_err_poll {
                    self.poll_err_warn();
                }
            } else if self.pending.wrist.take().is_some() {
                self.stats.discarded_offline.add(1);
            }
            std::thread::sleep(self.cfg.command_poll);
        }
        // Last words: any Stop still queued, then a zero velocity that expires by itself.
        self.drain();
        if self.pending.stop.is_some() && self.client.is_some() {
            self.send_stop();
        }
        let mut stop_velocity_sent = false;
        if self.client.is_some() {
            if let RequestResult::Done(reply) =
                self.request(|c| c.send_joint7_velocity(0.0, STOP_VELOCITY_DURATION_S))
            {
                self.stats.commands_sent.add(1);
                stop_velocity_sent = true;
                self.sent_event(reply, now_ns());
            }
        }
        CommandExit {
            stop_velocity_sent,
            connected: self.client.is_some(),
        }
    }

    fn drain(&mut self) {
        let p = &mut self.pending;
        while let Ok(c) = self.commands.pop() {
            match c {
                ArmCommand::Wrist {
                    velocity_rad_s,
                    duration_s,
                    issued_ns,
                } => {
                    if p.wrist
                        .replace((velocity_rad_s, duration_s, issued_ns))
                        .is_some()
                    {
                        self.stats.coalesced.add(1);
                    }
                }
                ArmCommand::Stop { issued_ns } => {
                    if p.wrist.take().is_some() {
                        self.stats.coalesced.add(1);
                    }
                    if p.stop.is_some() {
                        self.stats.coalesced.add(1);
                    } else {
                        p.stop = Some(issued_ns);
                    }
                }
                ArmCommand::Gripper {
                    opening_mm,
                    issued_ns,
                } => {
                    if p.gripper.replace((opening_mm, issued_ns)).is_some() {
                        self.stats.coalesced.add(1);
                    }
                }
            }
        }
    }

    fn send_pending(&mut self) {
        if self.pending.stop.is_some() {
            self.send_stop();
            if self.pending.stop.is_some() {
                // Not acknowledged yet: no velocity goes out before it.
                if self.pending.wrist.take().is_some() {
                    self.stats.coalesced.add(1);
                }
                return;
            }
        }
        if let Some((mm, issued_ns)) = self.pending.gripper {
            match self.request(|c| c.send_gripper_opening_mm(mm)) {
                RequestResult::Done(reply) => {
                    self.pending.gripper = None;
                    self.stats.commands_sent.add(1);
                    if let Some(c) = &self.client {
                        if let Err(e) = c.check_gripper_write(&reply, gripper_reg::TARGET_POS, 2) {
                            self.stats.rejected.add(1);
                            tracing::warn!(error = %e, "gripper target refused");
                        }
                    }
                    self.sent_event(reply, issued_ns);
                }
                // A refused or unanswered target is not retried; a lost connection keeps it.
                RequestResult::Failed => self.pending.gripper = None,
                RequestResult::Lost => {}
            }
        }
        if let Some((v, d, issued_ns)) = self.pending.wrist.take() {
            if let RequestResult::Done(reply) = self.request(|c| c.send_joint7_velocity(v, d)) {
                self.stats.commands_sent.add(1);
                if !Expect::Motion.accepts(reply.status()) {
                    self.stats.rejected.add(1);
                }
                self.sent_event(reply, issued_ns);
            }
        }
    }

    fn send_stop(&mut self) {
        let Some(issued_ns) = self.pending.stop else {
            return;
        };
        if let RequestResult::Done(reply) = self.request(|c| c.call(Request::SetState(state::STOP)))
        {
            self.pending.stop = None;
            self.stats.commands_sent.add(1);
            if reply.status().invalid() {
                self.stats.rejected.add(1);
            }
            self.sent_event(reply, issued_ns);
        }
    }

    fn poll_err_warn(&mut self) {
        self.next_err_poll = Instant::now() + self.cfg.poll_err_every;
        if let RequestResult::Done(reply) = self.request(|c| c.call(Request::GetErrWarn)) {
            if let ReplyBody::ErrWarn { error, warn } = reply.reply().body {
                self.stats.err_polls.add(1);
                push(
                    &self.events,
                    &self.stats,
                    ArmEvent::ErrWarn {
                        received_ns: reply.received_ns,
                        error,
                        warn,
                    },
                );
            } else {
                self.stats.errors.add(1);
            }
        }
    }

    fn sent_event(&self, reply: OwnedReply, issued_ns: u64) {
        let Some(command) = acknowledged_command(reply.register()) else {
            return;
        };
        push(
            &self.events,
            &self.stats,
            ArmEvent::Ack {
                command,
                issued_ns,
                written_ns: reply.written_ns,
                status: ack_status(reply.status().0),
            },
        );
    }

    /// One request on the connected client, its failures counted and a lost connection
    /// handled.
    fn request(
        &mut self,
        f: impl FnOnce(&mut XarmClient) -> Result<OwnedReply, ArmError>,
    ) -> RequestResult {
        let Some(client) = self.client.as_mut() else {
            return RequestResult::Lost;
        };
        let result = f(client);
        self.stats.stale_replies.add(client.take_stale_replies());
        match result {
            Ok(reply) => RequestResult::Done(reply),
            Err(e) if e.is_timeout() => {
                self.stats.timeouts.add(1);
                tracing::debug!(error = %e, "xArm reply timed out");
                RequestResult::Failed
            }
            Err(e) if e.is_connection_lost() => {
                tracing::warn!(error = %e, "xArm command connection lost");
                self.lost();
                RequestResult::Lost
            }
            Err(e @ ArmError::Refused { .. }) => {
                self.stats.rejected.add(1);
                tracing::warn!(error = %e, "command not sent");
                RequestResult::Failed
            }
            Err(e) => {
                self.stats.errors.add(1);
                tracing::warn!(error = %e, "xArm request failed");
                RequestResult::Failed
            }
        }
    }

    fn lost(&mut self) {
        self.client = None;
        self.stats.disconnects.add(1);
        self.reconnect.lost(Instant::now());
        push(
            &self.events,
            &self.stats,
            ArmEvent::Disconnected {
                at_ns: now_ns(),
                command_port: true,
            },
        );
    }

    fn try_reconnect(&mut self) {
        let (addr, timeout) = (self.cfg.command_addr, self.cfg.io_timeout);
        match self
            .reconnect
            .attempt(Instant::now(), || XarmClient::connect(addr, timeout))
        {
            Attempt::NotDue => {}
            Attempt::Connected(c) => {
                tracing::info!(addr = %self.cfg.command_addr, "xArm command port reconnected");
                self.client = Some(c);
                self.stats.reconnects.add(1);
                self.next_err_poll = Instant::now();
            }
            Attempt::Failed(e) => {
                tracing::debug!(error = %e, "xArm command port: reconnect failed");
                self.stats.reconnect_failures.add(1);
            }
        }
    }
}

struct ReportThread {
    cfg: ArmLinkConfig,
    stream: Option<ReportStream>,
    events: Events,
    stats: Arc<ArmLinkStats>,
}

/// How long the report thread sleeps at most while its stream is down, so that it still sees
/// its stop flag.
const REPORT_RECONNECT_NAP: Duration = Duration::from_millis(20);

impl ReportThread {
    fn run(mut self, stop: &StopFlags) {
        let mut reconnect = Reconnect::new(self.cfg.reconnect_every, Instant::now());
        while !stop.is_set() {
            let Some(stream) = self.stream.as_mut() else {
                let (addr, timeout) = (self.cfg.report_addr, self.cfg.io_timeout);
                match reconnect.attempt(Instant::now(), || ReportStream::connect(addr, timeout)) {
                    Attempt::NotDue => {
                        std::thread::sleep(reconnect.pause(Instant::now(), REPORT_RECONNECT_NAP));
                    }
                    Attempt::Connected(s) => {
                        tracing::info!(addr = %self.cfg.report_addr, "xArm report stream reconnected");
                        self.stream = Some(s);
                        self.stats.reconnects.add(1);
                    }
                    Attempt::Failed(e) => {
                        tracing::debug!(error = %e, "xArm report stream: reconnect failed");
                        self.stats.reconnect_failures.add(1);
                    }
                }
                continue;
            };
            let (events, stats) = (&self.events, &*self.stats);
            let result = stream.read_reports(|r| {
                stats.reports.add(1);
                push(
                    events,
                    stats,
                    ArmEvent::Report {
                        received_ns: now_ns(),
                        state: arm_state(r.state),
                        velocity_mode: is_velocity_mode(r.mode),
                        joint7_rad: r.joint_angles[6],
                    },
                );
            });
            stats.bad_reports.add(stream.take_bad_reports());
            match result {
                Ok(_) => {}
                Err(e) if e.is_timeout() => stats.report_timeouts.add(1),
                Err(e) => {
                    tracing::warn!(error = %e, "xArm report stream lost");
                    self.stream = None;
                    self.stats.disconnects.add(1);
                    reconnect.lost(Instant::now());
                    push(
                        &self.events,
                        &self.stats,
                        ArmEvent::Disconnected {
                            at_ns: now_ns(),
                            command_port: false,
                        },
                    );
                }
            }
        }
    }
}
