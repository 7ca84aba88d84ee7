//! The arm client and the arm link against the virtual rig over loopback TCP: set-up,
//! velocity commands with their duration, stop, gripper, coalescing, injected errors, dropped
//! connections, stalls; and the client's errors against a scripted fake arm.

mod rig_support;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_support::{start, wait_until};
use robocap::io::arm::{
    spawn_arm_link, ArmError, ArmLink, ArmLinkConfig, ArmLinkReport, XarmClient,
};
use robocap::proto::xarm::cmd::{reg, Reply, ReplyBody, Request};
use robocap::proto::xarm::frame::{Frame, Header, StreamSplitter};
use robocap::rig::{RigConfig, RigHandle};
use robocap_controller::{AckStatus, ArmCommand, ArmEvent, ArmState, CommandKind, Refusal};
use robocap_rt::now_ns;

fn link_config(rig: &RigHandle) -> ArmLinkConfig {
    let mut c = ArmLinkConfig::new(rig.command_addr(), rig.report_addr());
    c.reconnect_every = Duration::from_millis(100);
    c
}

/// An arm link on the rig, with the control thread's ends of both rings.
struct Harness {
    link: Option<ArmLink>,
    commands: rtrb::Producer<ArmCommand>,
    events: crossbeam_channel::Receiver<ArmEvent>,
    /// Every event popped so far, with when it was popped.
    seen: Vec<(Instant, ArmEvent)>,
}

impl Harness {
    /// Connects, optionally runs `prepare_for_velocity` (and `setup`) on this thread, then
    /// hands the client to the link.
    fn start(
        rig: &RigHandle,
        cfg: ArmLinkConfig,
        prepare: bool,
        setup: impl FnOnce(&mut XarmClient),
    ) -> Harness {
        let mut client = XarmClient::connect(rig.command_addr(), cfg.io_timeout).expect("connect");
        if prepare {
            client.prepare_for_velocity().expect("prepare_for_velocity");
        }
        setup(&mut client);
        let (commands, cmd_rx) = rtrb::RingBuffer::new(64);
        let (ev_tx, events) = crossbeam_channel::bounded(8192);
        let stop = Arc::new(AtomicBool::new(false));
        let link = spawn_arm_link(cfg, client, cmd_rx, ev_tx, stop).expect("spawn the arm link");
        Harness {
            link: Some(link),
            commands,
            events,
            seen: Vec::new(),
        }
    }

    fn pump(&mut self) {
        while let Ok(e) = self.events.try_recv() {
            self.seen.push((Instant::now(), e));
        }
    }

    fn push(&mut self, c: ArmCommand) {
        self.commands.push(c).expect("command ring has room");
    }

    fn wrist(&mut self, velocity_rad_s: f32, duration_s: f32) -> u64 {
        let issued_ns = now_ns();
        self.push(ArmCommand::Wrist {
            velocity_rad_s,
            duration_s,
            issued_ns,
        });
        issued_ns
    }

    /// Pumps events until one satisfies `pred` (among those seen so far) or `timeout`.
    fn wait_event(&mut self, timeout: Duration, pred: impl Fn(&ArmEvent) -> bool) -> bool {
        let end = Instant::now() + timeout;
        loop {
            self.pump();
            if self.seen.iter().any(|(_, e)| pred(e)) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn acks(&self, command: CommandKind) -> Vec<(u64, AckStatus)> {
        self.seen
            .iter()
            .filter_map(|(_, e)| match *e {
                ArmEvent::Ack {
                    command: c,
                    issued_ns,
                    status,
                    ..
                } if c == command => Some((issued_ns, status)),
                _ => None,
            })
            .collect()
    }

    fn reports(&self) -> Vec<(Instant, ArmState, f32)> {
        self.seen
            .iter()
            .filter_map(|(t, e)| match *e {
                ArmEvent::Report {
                    state, joint7_rad, ..
                } => Some((*t, state, joint7_rad)),
                _ => None,
            })
            .collect()
    }

    fn link(&self) -> &ArmLink {
        self.link.as_ref().expect("running")
    }

    fn stop(&mut self) -> ArmLinkReport {
        let report = self.link.take().expect("running").stop_and_join();
        self.pump();
        report
    }
}

#[test]
fn velocity_commands_move_the_wrist_and_reports_follow() {
    let rig = start(RigConfig::default());
    let mut h = Harness::start(&rig, link_config(&rig), true, |_| {});
    let a0 = rig.truth().wrist_angle_rad;
    let t0 = Instant::now();
    let mut n = 0;
    while t0.elapsed() < Duration::from_secs(1) {
        h.wrist(0.3, 0.1);
        n += 1;
        h.pump();
        let next = t0 + Duration::from_millis(10 * n);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let elapsed = t0.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(250));
    h.pump();
    let truth = rig.truth();
    let moved = truth.wrist_angle_rad - a0;
    assert_eq!(truth.wrist_velocity_rad_s, 0.0, "stopped by the duration");
    assert!(
        moved > 0.3 * elapsed * 0.75 && moved < 0.3 * (elapsed + 0.1) * 1.25,
        "moved {moved} rad in {elapsed} s at 0.3 rad/s"
    );

    let sent = h.acks(CommandKind::Wrist);
    let counts = h.link().stats().snapshot();
    assert_eq!(
        sent.len() as u64 + counts.coalesced,
        n,
        "every command sent or coalesced"
    );
    assert!(sent.len() as u64 > n / 2, "{} of {n} sent", sent.len());
    assert!(
        sent.iter().all(|(_, s)| *s == AckStatus::Accepted),
        "all accepted: {sent:?}"
    );
    assert!(h
        .seen
        .iter()
        .any(|(_, e)| matches!(e, ArmEvent::ErrWarn { error: 0, .. })));

    let reports = h.reports();
    let span = reports.last().unwrap().0 - reports[0].0;
    let rate = reports.len() as f64 / span.as_secs_f64();
    assert!(
        rate > 60.0 && rate < 140.0,
        "{} reports, {rate}/s",
        reports.len()
    );
    assert!(
        reports.windows(2).all(|w| w[1].2 >= w[0].2 - 1e-6),
        "joint 7 only rises"
    );
    let last = reports.last().unwrap();
    assert!(
        (f64::from(last.2) - truth.wrist_angle_rad).abs() < 0.01,
        "report {} vs truth {}",
        last.2,
        truth.wrist_angle_rad
    );
    assert_eq!(
        last.1,
        ArmState::Ready,
        "ready again once the duration expired"
    );

    let report = h.stop();
    assert!(report.stop_velocity_sent && !report.panicked);
    assert_eq!(report.counts.rejected, 0);
    assert_eq!(report.counts.timeouts, 0);
    assert_eq!(report.counts.events_dropped, 0);
    assert!(serde_json::to_string(&report)
        .unwrap()
        .contains("\"coalesced\""));
    rig.stop().unwrap();
}

#[test]
fn a_wrist_command_stops_by_itself_when_nothing_follows() {
    let rig = start(RigConfig::default());
    let mut h = Harness::start(&rig, link_config(&rig), true, |_| {});
    let a0 = rig.truth().wrist_angle_rad;
    let issued = h.wrist(0.5, 0.1);
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Ack { issued_ns, status: AckStatus::Accepted, .. } if *issued_ns == issued
    )));
    std::thread::sleep(Duration::from_millis(200));
    let t = rig.truth();
    assert_eq!(t.wrist_velocity_rad_s, 0.0);
    let moved = t.wrist_angle_rad - a0;
    assert!((moved - 0.05).abs() < 0.02, "moved {moved} rad");
    h.stop();
    rig.stop().unwrap();
}

#[test]
fn stop_stops_the_arm_and_later_velocities_are_rejected() {
    let rig = start(RigConfig::default());
    let mut h = Harness::start(&rig, link_config(&rig), true, |_| {});
    h.wrist(0.2, 0.5);
    assert!(wait_until(Duration::from_secs(1), || rig
        .truth()
        .wrist_velocity_rad_s
        > 0.0));
    h.push(ArmCommand::Stop {
        issued_ns: now_ns(),
    });
    assert!(wait_until(Duration::from_secs(1), || {
        let t = rig.truth();
        t.arm_state == 4 && t.wrist_velocity_rad_s == 0.0
    }));
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Ack {
            command: CommandKind::Stop,
            ..
        }
    )));
    h.wrist(0.2, 0.1);
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Ack {
            command: CommandKind::Wrist,
            status: AckStatus::Refused(Refusal::NotReady),
            ..
        }
    )));
    assert_eq!(
        rig.truth().wrist_velocity_rad_s,
        0.0,
        "the arm stays stopped"
    );
    assert!(h.link().stats().rejected.get() >= 1);
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Report {
            state: ArmState::Stopped,
            ..
        }
    )));
    h.stop();
    rig.stop().unwrap();
}

#[test]
fn gripper_commands_move_the_gripper() {
    let rig = start(RigConfig::default());
    let mut h = Harness::start(&rig, link_config(&rig), false, |c| {
        c.prepare_gripper().expect("prepare_gripper");
        let mm = c.gripper_opening_mm().unwrap();
        assert!((f64::from(mm) - rig.truth().gripper_opening_mm).abs() < 0.5);
    });
    let initial = rig.truth().gripper_opening_mm;
    let target = (initial + 20.0).min(85.0) as f32;
    h.push(ArmCommand::Gripper {
        opening_mm: target,
        issued_ns: now_ns(),
    });
    assert!(
        wait_until(Duration::from_secs(3), || rig.truth().gripper_opening_mm
            > initial + 5.0),
        "opening {} from {initial} towards {target}",
        rig.truth().gripper_opening_mm
    );
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Ack {
            command: CommandKind::Gripper,
            ..
        }
    )));
    let report = h.stop();
    assert_eq!(report.counts.rejected, 0);
    rig.stop().unwrap();
}

#[test]
fn queued_wrist_commands_coalesce_and_the_newest_wins() {
    let rig = start(RigConfig::default());
    let mut h = Harness::start(&rig, link_config(&rig), true, |_| {});
    let base = now_ns();
    let batch: Vec<ArmCommand> = (1..=10)
        .map(|i| ArmCommand::Wrist {
            velocity_rad_s: 0.02 * i as f32,
            duration_s: 0.3,
            issued_ns: base + i,
        })
        .collect();
    h.commands.push_entire_slice(&batch).unwrap();
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Ack {
            command: CommandKind::Wrist,
            ..
        }
    )));
    let v = rig.truth().wrist_velocity_rad_s;
    assert!((v - 0.2).abs() < 1e-6, "the last command is in force: {v}");
    std::thread::sleep(Duration::from_millis(50));
    h.pump();
    assert_eq!(
        h.acks(CommandKind::Wrist),
        vec![(base + 10, AckStatus::Accepted)]
    );
    let c = h.link().stats().snapshot();
    assert_eq!((c.commands_sent, c.coalesced), (1, 9));
    h.stop();
    rig.stop().unwrap();
}

#[test]
fn an_injected_arm_error_is_reported_and_motion_refused() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.error_code = Some(31);
    cfg.faults.arm.error_after_motion_s = 0.2;
    let rig = start(cfg);
    let mut h = Harness::start(&rig, link_config(&rig), true, |_| {});
    let t0 = Instant::now();
    let mut got = false;
    while t0.elapsed() < Duration::from_secs(2) && !got {
        h.wrist(0.3, 0.1);
        std::thread::sleep(Duration::from_millis(10));
        h.pump();
        got = h
            .seen
            .iter()
            .any(|(_, e)| matches!(e, ArmEvent::ErrWarn { error: 31, .. }));
    }
    assert!(got, "ErrWarn with error 31");
    h.wrist(0.3, 0.1);
    assert!(h.wait_event(Duration::from_secs(1), |e| matches!(
        e,
        ArmEvent::Ack {
            command: CommandKind::Wrist,
            status: AckStatus::Refused(Refusal::ArmError),
            ..
        }
    )));
    let report = h.stop();
    assert!(report.counts.rejected >= 1);
    assert_eq!(rig.truth().error_code, 31);

    // A new start refuses to clear the error by itself.
    let mut c = XarmClient::connect(rig.command_addr(), Duration::from_millis(200)).unwrap();
    let e = c.prepare_for_velocity().unwrap_err();
    assert!(matches!(e, ArmError::ArmInError { error: 31, .. }), "{e}");
    assert!(
        e.to_string().contains(&rig.command_addr().to_string()),
        "{e}"
    );
    rig.stop().unwrap();
}

#[test]
fn dropped_connections_are_reported_and_reconnected() {
    let mut cfg = RigConfig::default();
    cfg.faults.arm.drop_after_s = Some(0.4);
    cfg.faults.arm.drop_count = 1;
    let rig = start(cfg);
    let mut h = Harness::start(&rig, link_config(&rig), true, |_| {});
    let t0 = Instant::now();
    let dropped = |e: &ArmEvent, port: bool| matches!(e, ArmEvent::Disconnected { command_port, .. } if *command_port == port);
    while t0.elapsed() < Duration::from_millis(1800) {
        h.wrist(0.1, 0.05);
        std::thread::sleep(Duration::from_millis(20));
        h.pump();
    }
    let pos = |port: bool| {
        h.seen
            .iter()
            .position(|(_, e)| dropped(e, port))
            .unwrap_or_else(|| panic!("Disconnected (command port: {port})"))
    };
    let (cmd_drop, rep_drop) = (pos(true), pos(false));
    let after = |i: usize, f: &dyn Fn(&ArmEvent) -> bool| h.seen[i..].iter().any(|(_, e)| f(e));
    assert!(
        after(cmd_drop, &|e| matches!(e, ArmEvent::Ack { .. })),
        "commands flow again after the command port reconnected"
    );
    assert!(
        after(rep_drop, &|e| matches!(e, ArmEvent::Report { .. })),
        "reports flow again"
    );
    let c = h.link().stats().snapshot();
    assert_eq!((c.disconnects, c.reconnects), (2, 2), "{c:?}");
    h.stop();
    rig.stop().unwrap();
}

#[test]
fn a_stalling_arm_costs_timeouts_not_the_thread() {
    let mut cfg = RigConfig {
        seed: 3,
        ..RigConfig::default()
    };
    // About two stalls a second at ~110 requests/s: a stalling arm, not a dead one.
    cfg.faults.arm.stall_p = 0.02;
    cfg.faults.arm.stall_ms = 150.0;
    let rig = start(cfg);
    let mut lc = link_config(&rig);
    lc.io_timeout = Duration::from_millis(40);
    // Set-up with a patient client (stalls may hit set-up too), then the link's impatient one.
    XarmClient::connect(rig.command_addr(), Duration::from_millis(500))
        .unwrap()
        .prepare_for_velocity()
        .unwrap();
    let mut h = Harness::start(&rig, lc, false, |_| {});
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1200) {
        h.wrist(0.1, 0.1);
        std::thread::sleep(Duration::from_millis(10));
        h.pump();
    }
    let c = h.link().stats().snapshot();
    assert!(c.timeouts >= 1, "{c:?}");
    assert!(
        c.stale_replies >= 1,
        "late replies recognised and dropped: {c:?}"
    );
    assert!(c.commands_sent >= 5, "{c:?}");
    assert_eq!(c.disconnects, 0, "{c:?}");
    let last_sent = h
        .seen
        .iter()
        .rposition(|(_, e)| matches!(e, ArmEvent::Ack { .. }))
        .unwrap();
    assert!(
        h.seen[last_sent].0 > t0 + Duration::from_millis(800),
        "still sending at the end: last at {:?}, {c:?} {:?}",
        h.seen[last_sent].0 - t0,
        rig.link_stats(robocap::rig::Device::ArmCommand)
    );
    let report = h.stop();
    assert!(!report.panicked);
    assert!(rig.link_stats(robocap::rig::Device::ArmCommand).stalls >= 1);
    rig.stop().unwrap();
}

#[test]
fn client_errors_name_the_address_and_register() {
    // Nothing listens.
    let addr = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap()
    };
    let e = XarmClient::connect(addr, Duration::from_millis(200)).unwrap_err();
    assert!(matches!(e, ArmError::Connect { .. }), "{e}");
    assert!(e.to_string().contains(&addr.to_string()), "{e}");

    // Replies slower than the timeout.
    let mut cfg = RigConfig::default();
    cfg.faults.arm.reply_delay_ms = 300.0;
    let rig = start(cfg);
    let mut c = XarmClient::connect(rig.command_addr(), Duration::from_millis(100)).unwrap();
    let e = c.get_state().unwrap_err();
    assert!(e.is_timeout(), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains(&rig.command_addr().to_string()) && msg.contains("register 13 (get_state)"),
        "{msg}"
    );
    // Velocity without a usable duration is not even sent.
    let e = c.set_joint7_velocity(0.3, 0.0).unwrap_err();
    assert!(matches!(e, ArmError::Refused { register: 81, .. }), "{e}");
    assert!(e.to_string().contains("register 81"), "{e}");
    rig.stop().unwrap();

    // A rig that is not ready: velocity refused with the status bits' meaning.
    let rig = start(RigConfig::default());
    let mut c = XarmClient::connect(rig.command_addr(), Duration::from_millis(200)).unwrap();
    assert_eq!(c.get_version().unwrap(), robocap::rig::arm::VERSION);
    let reply = c.call(Request::GetState).unwrap();
    assert_eq!(
        reply.header().protocol,
        2,
        "protocol id 2, accepted by the rig"
    );
    assert!(reply.status().not_ready(), "powered up stopped");
    let e = c.set_joint7_velocity(0.3, 0.1).unwrap_err();
    assert!(e.to_string().contains("not ready"), "{e}");
    let ew = c.get_err_warn().unwrap();
    assert_eq!((ew.error, ew.warn), (0, 0));
    c.prepare_for_velocity().unwrap();
    c.set_joint7_velocity(0.2, 0.1).unwrap();
    c.emergency_stop().unwrap();
    assert_eq!(c.get_state().unwrap().0, 4);
    rig.stop().unwrap();
}

/// A scripted arm: answers each request as `script` says, with frames from the protocol's
/// own encoder.
fn fake_arm(script: Vec<Script>) -> SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        let mut splitter = StreamSplitter::<1024>::command();
        let mut buf = [0u8; 1024];
        let mut script = script.into_iter();
        loop {
            let n = match s.read(&mut buf) {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            let mut frames = Vec::new();
            splitter.feed(&buf[..n], |f| frames.push(f.unwrap().to_vec()));
            for f in frames {
                let req = Frame::new_unchecked(&f[..]);
                let h = req.header();
                let Some(step) = script.next() else { return };
                let state = |trans_id, register| {
                    let mut out = [0u8; 64];
                    let body = if register == reg::GET_STATE {
                        ReplyBody::State(2)
                    } else {
                        ReplyBody::ErrWarn { error: 0, warn: 0 }
                    };
                    let n = Reply::ok(body)
                        .emit(
                            Header {
                                trans_id,
                                protocol: h.protocol,
                            },
                            &mut out,
                        )
                        .unwrap();
                    out[..n].to_vec()
                };
                let bytes = match step {
                    Script::StaleThenRight => {
                        let mut b = state(h.trans_id.wrapping_sub(1), req.register());
                        b.extend(state(h.trans_id, req.register()));
                        b
                    }
                    Script::WrongRegister => state(h.trans_id, reg::GET_ERROR),
                    Script::Close => return,
                };
                if s.write_all(&bytes).is_err() {
                    return;
                }
            }
        }
    });
    addr
}

enum Script {
    StaleThenRight,
    WrongRegister,
    Close,
}

#[test]
fn replies_must_echo_the_request() {
    let addr = fake_arm(vec![
        Script::StaleThenRight,
        Script::WrongRegister,
        Script::Close,
    ]);
    let mut c = XarmClient::connect(addr, Duration::from_millis(300)).unwrap();
    let reply = c.call(Request::GetState).unwrap();
    assert_eq!(reply.header().protocol, 2, "protocol id 2");
    assert_eq!(reply.reply().body, ReplyBody::State(2));
    assert_eq!(c.take_stale_replies(), 1, "the stale reply was skipped");
    let e = c.get_state().unwrap_err();
    assert!(
        matches!(
            e,
            ArmError::WrongEcho {
                register: 13,
                got_register: 15,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.is_connection_lost());
    assert!(e.to_string().contains("register 13"), "{e}");
    let e = c.get_state().unwrap_err();
    assert!(matches!(e, ArmError::Closed { .. }), "{e}");
    assert!(e.to_string().contains(&addr.to_string()), "{e}");
}
