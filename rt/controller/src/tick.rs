//! The control tick: one function of (state, inputs) -> (state, outputs), called every 10 ms.
//!
//! [`Controller::tick`] takes what arrived since the last tick (each jaw's samples, the arm's
//! events, whether the operator asked to stop) and the time, and returns at most one arm
//! command and one telemetry record. It reads no clock, touches no device and allocates
//! nothing: every driver ([`crate::Feed`]: the real-time thread on the wall clock, the
//! simulator in lockstep, a recording's replay, the tests) gets the very same decisions.
//!
//! Read top to bottom, a tick ([`Controller::tick`]) is:
//!
//! 1. **Arm.** Take the arm's events (`ArmView::update`); between reports, keep the wrist's
//!    angle by dead reckoning from the commanded velocity (`Controller::dead_reckon`).
//! 2. **Frames.** Judge each jaw's new samples by their own stamps and plausibility and join
//!    the jaws slot by slot into 10-electrode frames ([`JawStreams`]: late deliveries are
//!    caught up, rejected or lost samples bridged). For every frame completed (at most
//!    [`MAX_FRAMES_PER_TICK`], so that a backlog after a stall is caught up over a few ticks
//!    at a bounded cost) slide the 0.1 s window and, while the wrist moves, hand it to the
//!    [`StopRule`] (`Controller::take_frame`); a PWP's grams, scaled by sample / window
//!    (0.01 s / 0.1 s, [`accumulate`]), grow the estimate in Forward, and the estimate after
//!    each forward frame goes into a fixed ring whose rise over the last 0.2 s is the flow
//!    the rule sees ([`EstimateFlow`], [`StopQuery::flow_g_s`]).
//! 3. **Lag.** While a delivery is stalled, the grams the current flow pours over the lag
//!    ([`JawStreams::lag_ns`]) are what the stop decision adds.
//! 4. **Faults** (`Controller::detect_fault`), by what they demand:
//!    - a jaw silent for `jaw_timeout_s`, a run of rejected samples or a hole in a jaw's
//!      stamps longer than `max_gap_s`, a stuck electrode, a non-finite model output: rotate
//!      back and abort, while pouring; after rotate-back began they no longer change the pour
//!      (the estimate is frozen, the wrist goes back on the arm's reports) and are kept in
//!      [`Outcome::late_fault`];
//!    - an arm that stops reporting but still acknowledges commands: rotate back on the last
//!      report plus the commanded motion since (dead reckoning);
//!    - an arm that errs, refuses, changes state, drops its command connection or
//!      acknowledges nothing: stopped where it stands ([`ArmCommand::Stop`]); the next pour
//!      refuses to start until the wrist is back upright (`robocap home`);
//!    - before moving: a wrist not within `start_tolerance_deg` of `upright_deg` refuses the
//!      pour ([`Fault::NotUpright`]).
//! 5. **State machine** (`Controller::step_phase`, the phases in [`crate::phase`]): in
//!    Forward the rule decides ([`StopRule::decide`]: the overpour rule's stop weight, the
//!    behaviour-cloning policy, ...), then the largest tilt and the time limit; the command
//!    of the phase entered or continued (`Controller::command`).

use crate::config::{ConfigError, ControlConfig};
use crate::fault::Fault;
use crate::flow::EstimateFlow;
use crate::frames::{
    AlignedFrame, ElectrodeHealth, Implausible, JawCounts, JawStreams, Plausibility, SampleWindow,
};
use crate::messages::{AckStatus, ArmCommand, ArmEvent, ArmState, CommandKind, JawSample, Refusal};
use crate::phase::{Phase, Reason, Transition};
use crate::plan::StopPlan;
use crate::stop::{accumulate, Decision, PwpOutput, StopQuery, StopRule, Window};
use crate::{ELECTRODES, SAMPLE_PERIOD_NS, WINDOW_LEN, WINDOW_SAMPLES};
/// Samples per frame (the window slides by one sample).
const STRIDE_SAMPLES: usize = 1;
/// Frames one tick makes at most: a backlog after a delivery stall is caught up at this rate
/// (8 forwards of the PWP, about 0.4 ms), so that no tick overruns its period.
pub const MAX_FRAMES_PER_TICK: usize = 8;

/// One frame as the window received it, with what the PWP made of it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameRecord {
    /// Slot number on the boards' 10 ms grid, from the pour's first frame.
    pub slot: u64,
    /// e0-e9.
    pub counts: [u16; ELECTRODES],
    /// Which jaws' samples are real (not bridged over a gap).
    pub fresh: [bool; 2],
    /// Arrival of the newest sample in the frame, ns.
    pub newest_ns: u64,
    /// The PWP's output on the window ending with this frame, if it ran.
    pub pwp: Option<PwpOutput>,
    /// The estimate after this frame, g.
    pub estimate_g: f64,
}

/// The frames one tick made, in a fixed buffer (so that records stay `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameBatch {
    frames: [FrameRecord; MAX_FRAMES_PER_TICK],
    /// Frames in use: `0..=MAX_FRAMES_PER_TICK`.
    len: u8,
}

impl FrameBatch {
    /// The frames, oldest first.
    pub fn as_slice(&self) -> &[FrameRecord] {
        &self.frames[..usize::from(self.len)]
    }

    fn push(&mut self, f: FrameRecord) {
        debug_assert!(usize::from(self.len) < MAX_FRAMES_PER_TICK);
        self.frames[usize::from(self.len)] = f;
        self.len += 1;
    }

    fn is_full(&self) -> bool {
        usize::from(self.len) == MAX_FRAMES_PER_TICK
    }
}

/// What arrived since the last tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInputs<'a> {
    /// Now, ns on the loop's clock (the runtime's monotonic clock, or virtual time).
    pub now_ns: u64,
    /// Each jaw's new samples, oldest first.
    pub jaws: [&'a [JawSample]; 2],
    /// The arm's new events, oldest first.
    pub arm: &'a [ArmEvent],
    /// The operator asked to stop.
    pub interrupt: bool,
}

/// What one tick decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutputs {
    /// A command for the arm thread.
    pub command: Option<ArmCommand>,
    /// Telemetry for the recorder.
    pub record: TickRecord,
}

/// One tick as the recorder keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Seconds since the first tick.
    pub t_s: f64,
    /// The tick's time on the loop's clock, ns (to place other streams, e.g. the scale).
    pub at_ns: u64,
    /// Phase after the tick.
    pub phase: Phase,
    /// Every frame this tick made, oldest first (none while a jaw is stalled, several while
    /// catching up): what the trial's capacitance rows are made of.
    pub frames: FrameBatch,
    /// The newest frame the window received (zeros before both jaws spoke).
    pub counts: [u16; ELECTRODES],
    /// Which jaws' samples in the newest frame are real.
    pub fresh: [bool; 2],
    /// Arrival of the newest frame's newest sample, ns (0 before the first frame).
    pub newest_sample_ns: u64,
    /// The PWP's output on the newest window, if it ran this tick.
    pub pwp: Option<PwpOutput>,
    /// Estimated grams poured since the forward tilt began.
    pub estimate_g: f64,
    /// How far the frames lag the boards' present beyond one period, ms (a stalled delivery).
    pub lag_ms: f64,
    /// Grams the stop decision added for the lag at the current flow.
    pub extrapolated_g: f64,
    /// Rotate back once the estimate reaches this.
    pub stop_weight_g: f64,
    /// Wrist tilt from the start angle (the arm's last report), deg; NaN before a report.
    pub tilt_deg: f64,
    /// Commanded wrist velocity, deg/s (0 when stopped or not commanding).
    pub command_deg_s: f64,
    /// The transition this tick made.
    pub transition: Option<Transition>,
}

/// The arm as the controller last heard of it.
#[derive(Debug, Clone, Copy, Default)]
struct ArmView {
    last_report_ns: Option<u64>,
    state: ArmState,
    velocity_mode: bool,
    joint7_rad: f32,
    error: u8,
    disconnected: Option<bool>,
    rejected: Option<(CommandKind, Refusal)>,
    /// Issue time of the newest acknowledged velocity command.
    last_ack_issued_ns: Option<u64>,
}

impl ArmView {
    fn update(&mut self, events: &[ArmEvent]) {
        for ev in events {
            match *ev {
                ArmEvent::Report {
                    received_ns,
                    state,
                    velocity_mode,
                    joint7_rad,
                } => {
                    self.last_report_ns = Some(received_ns);
                    self.state = state;
                    self.velocity_mode = velocity_mode;
                    self.joint7_rad = joint7_rad;
                }
                ArmEvent::ErrWarn { error, .. } => self.error = error,
                ArmEvent::Ack {
                    command: CommandKind::Wrist,
                    status,
                    issued_ns,
                    ..
                } => {
                    self.last_ack_issued_ns = Some(
                        self.last_ack_issued_ns
                            .map_or(issued_ns, |t| t.max(issued_ns)),
                    );
                    if let AckStatus::Refused(refusal) = status {
                        self.rejected.get_or_insert((CommandKind::Wrist, refusal));
                    }
                }
                ArmEvent::Ack { .. } => {}
                ArmEvent::Disconnected { command_port, .. } => {
                    self.disconnected.get_or_insert(command_port);
                }
            }
        }
    }

    /// Whether the arm may move: state ready or moving, joint-velocity mode.
    fn ready(&self) -> bool {
        self.state.may_move() && self.velocity_mode
    }
}

/// The result of a pour, once [`Controller::is_finished`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Done or Aborted (or where it stands, if asked early).
    pub phase: Phase,
    /// The fault that aborted it.
    pub fault: Option<Fault>,
    /// Target and stop weight.
    pub plan: StopPlan,
    /// The estimate when rotate-back began, g.
    pub estimate_at_stop_g: Option<f64>,
    /// The flow the controller saw when rotate-back began, g/s (the [`StopQuery::flow_g_s`]
    /// of that tick, whatever ended the forward pour).
    pub flow_at_stop_g_s: Option<f64>,
    /// Seconds since the first tick when rotate-back began.
    pub stop_s: Option<f64>,
    /// The estimate at the end, g.
    pub final_estimate_g: f64,
    /// The arm's error code as last polled (0 = none); after an arm fault the runners keep
    /// listening briefly ([`Controller::observe_arm`]) so that a stop is explained by its code.
    pub arm_error: u8,
    /// Ticks run.
    pub ticks: u64,
    /// What happened to each jaw's samples: received, rejected as implausible, missing from
    /// the stamps, bridged, dropped.
    pub jaws: [JawCounts; 2],
    /// Ticks at which the frames lagged the boards by more than a period (stalled delivery).
    pub lagging_ticks: u64,
    /// The longest lag, ms.
    pub max_lag_ms: f64,
    /// A sensor fault after rotate-back began: kept, but it no longer changed the pour.
    pub late_fault: Option<Fault>,
}

/// Transitions kept for the outcome (a pour makes at most five).
const LOG_CAP: usize = 8;

/// The controller of one pour: everything the tick needs, allocated before the first tick.
pub struct Controller {
    cfg: ControlConfig,
    plan: StopPlan,
    /// What decides rotate-back (and runs the PWP, if the rule has one).
    rule: Box<dyn StopRule>,
    streams: JawStreams,
    window: SampleWindow,
    health: ElectrodeHealth,
    stuck_samples: u32,
    arm: ArmView,
    input: Window,
    phase: Phase,
    phase_since_ns: u64,
    /// When the wrist was first commanded (the pour began).
    moving_since_ns: Option<u64>,
    /// When the wrist reached `max_angle_deg` and began holding there (`hold_at_max_s`).
    holding_since_ns: Option<u64>,
    first_ns: Option<u64>,
    /// Joint 7 at upright, rad: every tilt is measured from it.
    upright_rad: f32,
    /// Wrist motion commanded since the arm's newest report, rad (dead reckoning while the
    /// reports are late), and the velocity in force.
    reckoned_rad: f32,
    velocity_rad_s: f32,
    last_tick_ns: u64,
    /// The flow of the newest window, g/s (for the stop decision across a stall).
    window_flow_g_s: f64,
    /// The estimate after each of the last frames in Forward: the flow a rule sees.
    flow: EstimateFlow,
    lagging_ticks: u64,
    max_lag_ns: u64,
    late_fault: Option<Fault>,
    max_gap_frames: u64,
    estimate_g: f64,
    estimate_at_stop_g: Option<f64>,
    flow_at_stop_g_s: Option<f64>,
    stop_s: Option<f64>,
    fault: Option<Fault>,
    log: heapless::Vec<Transition, LOG_CAP>,
    ticks: u64,
}

impl Controller {
    /// A controller for one pour, stopping as `rule` decides on `plan`. Fails when the
    /// settings are inconsistent.
    pub fn new(
        cfg: ControlConfig,
        plan: StopPlan,
        rule: Box<dyn StopRule>,
    ) -> Result<Controller, ConfigError> {
        cfg.validate()?;
        let stuck_samples = (cfg.stuck_s * 1e9 / SAMPLE_PERIOD_NS as f64).ceil() as u32;
        let max_gap_frames = (cfg.max_gap_s * 1e9 / SAMPLE_PERIOD_NS as f64).round() as u64;
        let upright_rad = cfg.upright_deg.to_radians() as f32;
        let limits = Plausibility {
            counts_min: cfg.counts_min,
            counts_max: cfg.counts_max,
            max_step_counts: cfg.max_step_counts,
        };
        Ok(Controller {
            cfg,
            plan,
            rule,
            streams: JawStreams::new(limits),
            window: SampleWindow::default(),
            health: ElectrodeHealth::default(),
            stuck_samples,
            arm: ArmView::default(),
            input: [0.0; WINDOW_LEN],
            phase: Phase::Ready,
            phase_since_ns: 0,
            moving_since_ns: None,
            holding_since_ns: None,
            first_ns: None,
            upright_rad,
            reckoned_rad: 0.0,
            velocity_rad_s: 0.0,
            last_tick_ns: 0,
            window_flow_g_s: 0.0,
            flow: EstimateFlow::new(),
            lagging_ticks: 0,
            max_lag_ns: 0,
            late_fault: None,
            max_gap_frames,
            estimate_g: 0.0,
            estimate_at_stop_g: None,
            flow_at_stop_g_s: None,
            stop_s: None,
            fault: None,
            log: heapless::Vec::new(),
            ticks: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    /// Where the pour is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Whether the pour is over (Done or Aborted).
    pub fn is_finished(&self) -> bool {
        self.phase.is_final()
    }

    /// Every transition so far, in order.
    pub fn transitions(&self) -> &[Transition] {
        &self.log
    }

    /// The result so far.
    pub fn outcome(&self) -> Outcome {
        Outcome {
            phase: self.phase,
            fault: self.fault,
            plan: self.plan,
            estimate_at_stop_g: self.estimate_at_stop_g,
            flow_at_stop_g_s: self.flow_at_stop_g_s,
            stop_s: self.stop_s,
            final_estimate_g: self.estimate_g,
            arm_error: self.arm.error,
            ticks: self.ticks,
            jaws: self.streams.counts(),
            lagging_ticks: self.lagging_ticks,
            max_lag_ms: self.max_lag_ns as f64 * 1e-6,
            late_fault: self.late_fault,
        }
    }

    /// Pulls the rule's weights into the cache ahead of a tick ([`StopRule::warm`]).
    pub fn warm(&self) -> f32 {
        self.rule.warm()
    }

    /// Takes arm events without ticking: after the pour ends, so that an error code polled
    /// just after an unexpected stop still reaches the outcome.
    pub fn observe_arm(&mut self, events: &[ArmEvent]) {
        self.arm.update(events);
    }

    /// One tick; see the module documentation.
    pub fn tick(&mut self, inputs: &TickInputs<'_>) -> TickOutputs {
        let now = inputs.now_ns;
        let first = *self.first_ns.get_or_insert_with(|| {
            // The Ready phase's clock starts at the first tick, on whatever clock `now` is.
            self.phase_since_ns = now;
            self.last_tick_ns = now;
            now
        });
        let t_s = now.saturating_sub(first) as f64 * 1e-9;
        self.ticks += 1;
        self.dead_reckon(now, inputs.arm);
        self.arm.update(inputs.arm);

        self.streams.push(inputs.jaws);
        let mut frames = FrameBatch::default();
        let mut stuck = None;
        let mut model_fault = false;
        while !frames.is_full() {
            let Some(frame) = self.streams.next_frame() else {
                break;
            };
            let (record, verdict, fault) = self.take_frame(&frame);
            stuck = stuck.or(verdict);
            model_fault |= fault;
            frames.push(record);
        }

        // While a delivery is stalled, the decision carries on at the flow last seen.
        let lag_ns = self.streams.lag_ns(now);
        if lag_ns > 0 {
            self.lagging_ticks += 1;
            self.max_lag_ns = self.max_lag_ns.max(lag_ns);
        }
        let extrapolated_g = if self.phase == Phase::Forward {
            self.window_flow_g_s * lag_ns as f64 * 1e-9
        } else {
            0.0
        };

        let fault = self.detect_fault(now, inputs.interrupt, stuck, model_fault);
        let (transition, command) = self.step_phase(now, t_s, fault, extrapolated_g);
        if let Some(ArmCommand::Wrist { velocity_rad_s, .. }) = command {
            self.velocity_rad_s = velocity_rad_s;
        } else if matches!(command, Some(ArmCommand::Stop { .. })) {
            self.velocity_rad_s = 0.0;
        }

        let tilt_deg = if self.arm.last_report_ns.is_some() {
            self.tilt_deg()
        } else {
            f64::NAN
        };
        let command_deg_s = match command {
            Some(ArmCommand::Wrist { velocity_rad_s, .. }) => {
                f64::from(velocity_rad_s).to_degrees()
            }
            _ => 0.0,
        };
        let newest = frames.as_slice().last().copied();
        TickOutputs {
            command,
            record: TickRecord {
                t_s,
                at_ns: now,
                phase: self.phase,
                frames,
                counts: newest.map_or([0; ELECTRODES], |f| f.counts),
                fresh: newest.map_or([false; 2], |f| f.fresh),
                newest_sample_ns: newest.map_or(0, |f| f.newest_ns),
                pwp: newest.and_then(|f| f.pwp),
                estimate_g: self.estimate_g,
                lag_ms: lag_ns as f64 * 1e-6,
                extrapolated_g,
                stop_weight_g: self.plan.stop_weight_g,
                tilt_deg,
                command_deg_s,
                transition,
            },
        }
    }

    /// One frame into the window, the rule and the estimate: its record, whether an
    /// electrode is stuck, and whether the rule's model gave a non-finite number.
    fn take_frame(&mut self, frame: &AlignedFrame) -> (FrameRecord, Option<Implausible>, bool) {
        self.window.push(frame.counts);
        let stuck = self.health.check(frame, self.stuck_samples);
        // The rule reads while the wrist moves; the estimate grows in Forward only. It is the
        // stop decision's variable, and what flows after rotate-back is the overpour
        // calibration's business (the model never saw a cup rotating back).
        let mut pwp = None;
        let mut model_fault = false;
        if self.phase.is_moving() && self.window.is_full() {
            self.window.write_to(&mut self.input);
            let reading = self
                .rule
                .read(&self.input, self.phase, self.tilt_deg() as f32);
            model_fault = reading.not_finite;
            if let Some(out) = reading.pwp {
                if !out.is_finite() {
                    model_fault = true;
                } else if self.phase == Phase::Forward {
                    self.estimate_g =
                        accumulate(self.estimate_g, out.dw_g, STRIDE_SAMPLES, WINDOW_SAMPLES);
                    let window_s = (WINDOW_SAMPLES as u64 * SAMPLE_PERIOD_NS) as f64 * 1e-9;
                    self.window_flow_g_s = f64::from(out.dw_g).max(0.0) / window_s;
                }
                pwp = Some(out);
            }
        }
        if self.phase == Phase::Forward {
            self.flow.push(self.estimate_g);
        }
        let record = FrameRecord {
            slot: frame.slot,
            counts: frame.counts,
            fresh: frame.fresh,
            newest_ns: frame.newest_ns,
            pwp,
            estimate_g: self.estimate_g,
        };
        (record, stuck, model_fault)
    }

    /// Keeps the wrist's angle known between the arm's reports: the motion commanded since
    /// the newest report, at the velocity in force (a report resets it).
    fn dead_reckon(&mut self, now: u64, events: &[ArmEvent]) {
        let dt_s = now.saturating_sub(self.last_tick_ns) as f64 * 1e-9;
        self.last_tick_ns = now;
        if events.iter().any(|e| matches!(e, ArmEvent::Report { .. })) {
            self.reckoned_rad = 0.0;
        } else if self.arm.last_report_ns.is_some() {
            self.reckoned_rad += self.velocity_rad_s * dt_s as f32;
        }
    }

    /// The wrist's tilt from upright, deg: the newest report, plus the motion commanded since
    /// when reports are late.
    fn tilt_deg(&self) -> f64 {
        f64::from(self.arm.joint7_rad + self.reckoned_rad - self.upright_rad).to_degrees()
    }

    /// The first fault visible this tick, if any matters in the current phase.
    fn detect_fault(
        &mut self,
        now: u64,
        interrupt: bool,
        stuck: Option<Implausible>,
        model_fault: bool,
    ) -> Option<Fault> {
        if self.phase.is_final() {
            return None;
        }
        if interrupt {
            return Some(Fault::Interrupted);
        }
        // Arm faults first: they decide whether the arm can still be rotated back.
        if let Some(f) = self.arm_fault(now) {
            if matches!(f, Fault::ArmSilent { .. }) && self.phase != Phase::Forward {
                // Rotating back goes on by dead reckoning, and a settling arm does not move.
                self.late_fault.get_or_insert(f);
                return None;
            }
            return Some(f);
        }
        let sensor = self.sensor_fault(now, stuck, model_fault)?;
        if matches!(self.phase, Phase::Back | Phase::Settling) {
            // The decision is made and the wrist goes back on the arm's reports: the sensors
            // no longer change the pour. Kept, not acted on.
            self.late_fault.get_or_insert(sensor);
            return None;
        }
        Some(sensor)
    }

    /// An arm fault, if any.
    fn arm_fault(&self, now: u64) -> Option<Fault> {
        if self.arm.error != 0 {
            return Some(Fault::ArmError {
                code: self.arm.error,
            });
        }
        if let Some(command_port) = self.arm.disconnected {
            return Some(Fault::ArmDisconnected { command_port });
        }
        if let Some((command, refusal)) = self.arm.rejected {
            return Some(Fault::CommandRejected { command, refusal });
        }
        if self.phase == Phase::Ready {
            if let Some(tilt_deg) = self
                .arm
                .last_report_ns
                .map(|_| self.tilt_deg())
                .filter(|t| t.abs() > self.cfg.start_tolerance_deg)
            {
                return Some(Fault::NotUpright {
                    tilt_deg,
                    tolerance_deg: self.cfg.start_tolerance_deg,
                });
            }
            return None;
        }
        let ms_since = |since: Option<u64>| {
            since.map_or(f64::INFINITY, |t| now.saturating_sub(t) as f64 * 1e-6)
        };
        if let Some(since) = self.moving_since_ns.filter(|_| self.phase.is_moving()) {
            let reference = self.arm.last_ack_issued_ns.map_or(since, |t| t.max(since));
            let ms = now.saturating_sub(reference) as f64 * 1e-6;
            if ms > self.cfg.arm_ack_timeout_s * 1e3 {
                return Some(Fault::ArmStalled {
                    unacknowledged_ms: ms,
                });
            }
        }
        let arm_ms = ms_since(self.arm.last_report_ns);
        if arm_ms > self.cfg.arm_timeout_s * 1e3 {
            return Some(Fault::ArmSilent { silent_ms: arm_ms });
        }
        if self.phase.is_moving() && !self.arm.state.may_move() {
            return Some(Fault::ArmState {
                state: self.arm.state,
            });
        }
        None
    }

    /// A fault of the jaws or the model, if any (outside Ready: there the start timeout
    /// speaks for silent jaws).
    fn sensor_fault(
        &self,
        now: u64,
        stuck: Option<Implausible>,
        model_fault: bool,
    ) -> Option<Fault> {
        if self.phase == Phase::Ready {
            // Nothing pours yet: a silence, a hole or a burst of garbage costs nothing but a
            // bridged gap in the window; a jaw that does not recover ends in `NotReady`.
            return None;
        }
        for (jaw, since) in self.streams.last_arrival_ns().into_iter().enumerate() {
            let ms = since.map_or(f64::INFINITY, |t| now.saturating_sub(t) as f64 * 1e-6);
            if ms > self.cfg.jaw_timeout_s * 1e3 {
                return Some(Fault::JawSilent {
                    jaw: jaw as u8,
                    silent_ms: ms,
                });
            }
        }
        for (jaw, (rejected, hole)) in self.streams.runs().into_iter().enumerate() {
            if rejected > self.max_gap_frames {
                return Some(match self.streams.last_cause(jaw) {
                    Some(Implausible::OutOfRange { electrode, count }) => {
                        Fault::CountsOutOfRange { electrode, count }
                    }
                    Some(Implausible::Jump {
                        electrode, count, ..
                    }) => Fault::CountsImplausible {
                        electrode,
                        count,
                        frames: rejected,
                    },
                    _ => Fault::CountsImplausible {
                        electrode: (jaw * 5) as u8,
                        count: 0,
                        frames: rejected,
                    },
                });
            }
            if hole > self.max_gap_frames {
                return Some(Fault::FramesLost {
                    jaw: jaw as u8,
                    frames: hole,
                });
            }
        }
        if let Some(Implausible::Stuck {
            electrode,
            count,
            samples,
        }) = stuck
        {
            return Some(Fault::ElectrodeStuck {
                electrode,
                count,
                seconds: samples as f64 * SAMPLE_PERIOD_NS as f64 * 1e-9,
            });
        }
        model_fault.then_some(Fault::ModelNotFinite)
    }

    /// Moves the state machine and picks this tick's command. `extrapolated_g` is what the
    /// stop decision adds to the estimate for a stalled delivery.
    fn step_phase(
        &mut self,
        now: u64,
        t_s: f64,
        fault: Option<Fault>,
        extrapolated_g: f64,
    ) -> (Option<Transition>, Option<ArmCommand>) {
        let in_phase_s = now.saturating_sub(self.phase_since_ns) as f64 * 1e-9;
        let tilt_deg = self.tilt_deg();
        let flow_g_s = self.flow.g_s();
        // Rotating back is already what a sensor fault asks for: only an arm fault changes it.
        let fault = fault.filter(|f| self.phase != Phase::Aborting || f.stops_the_arm());
        let (next, reason) = match (self.phase, fault) {
            (Phase::Done | Phase::Aborted, _) => return (None, None),
            (_, Some(f)) if f.stops_the_arm() || self.phase == Phase::Ready => {
                (Phase::Aborted, Reason::Fault(f))
            }
            (Phase::Settling, Some(f)) => (Phase::Aborted, Reason::Fault(f)),
            (_, Some(f)) => (Phase::Aborting, Reason::Fault(f)),
            (Phase::Ready, None) => {
                // Both jaws speaking now: their newest samples arrived within two periods and
                // were believed.
                let runs = self.streams.runs();
                let arrivals = self.streams.last_arrival_ns();
                let jaws_ready = [0, 1].map(|j| {
                    runs[j].0 == 0
                        && arrivals[j]
                            .is_some_and(|t| now.saturating_sub(t) <= 2 * SAMPLE_PERIOD_NS)
                });
                let arm_ready = self.arm.last_report_ns.is_some() && self.arm.ready();
                if jaws_ready == [true, true]
                    && arm_ready
                    && self.window.is_full()
                    && in_phase_s >= self.cfg.ready_min_s
                {
                    (Phase::Forward, Reason::Ready)
                } else if in_phase_s > self.cfg.start_timeout_s {
                    let f = Fault::NotReady {
                        jaws_ready,
                        arm_ready,
                    };
                    (Phase::Aborted, Reason::Fault(f))
                } else {
                    (Phase::Ready, Reason::Ready)
                }
            }
            (Phase::Forward, None) => {
                let decision = self.rule.decide(&StopQuery {
                    plan: self.plan,
                    estimate_g: self.estimate_g,
                    extrapolated_g,
                    flow_g_s,
                });
                if let Decision::RotateBack { reason, estimate_g } = decision {
                    // What the rule decided on (with an extrapolation over a stalled delivery,
                    // if it counted one) is the estimate at rotate-back.
                    self.estimate_g = estimate_g;
                    (Phase::Back, reason)
                } else if self.max_angle_held(now, tilt_deg) {
                    (Phase::Back, Reason::MaxAngle { tilt_deg })
                } else if in_phase_s >= self.cfg.pour_time_limit_s {
                    (
                        Phase::Back,
                        Reason::TimeLimit {
                            seconds: in_phase_s,
                        },
                    )
                } else {
                    (Phase::Forward, Reason::Ready)
                }
            }
            (Phase::Back | Phase::Aborting, None) if tilt_deg <= self.cfg.back_tolerance_deg => {
                let to = if self.phase == Phase::Back {
                    Phase::Settling
                } else {
                    Phase::Aborted
                };
                (to, Reason::BackAtStart { tilt_deg })
            }
            (Phase::Aborting, None) if in_phase_s > self.cfg.abort_back_limit_s => (
                Phase::Aborted,
                Reason::BackTooLong {
                    seconds: in_phase_s,
                },
            ),
            (Phase::Settling, None) if in_phase_s >= self.cfg.settle_s => {
                (Phase::Done, Reason::Settled)
            }
            (phase, None) => (phase, Reason::Settled),
        };

        let from = self.phase;
        let transition = (next != from).then(|| {
            self.phase = next;
            self.phase_since_ns = now;
            if let Reason::Fault(f) = reason {
                self.fault.get_or_insert(f);
            }
            if from == Phase::Forward {
                self.estimate_at_stop_g = Some(self.estimate_g);
                self.flow_at_stop_g_s = Some(flow_g_s);
                self.stop_s = Some(t_s);
            }
            if next == Phase::Forward {
                self.estimate_g = 0.0;
                self.flow.clear();
                self.streams.forget_holes();
                self.moving_since_ns = Some(now);
                self.holding_since_ns = None;
                // The cup still stands: the last window is the pour's resting level, what a
                // rest-referenced PWP reads every later window against.
                self.window.write_to(&mut self.input);
                self.rule.begin(&self.input);
            }
            let t = Transition {
                t_s,
                from,
                to: next,
                reason,
            };
            // Capacity covers the longest path through the machine; a full log drops nothing
            // that matters (the fault and the stop are kept in their own fields).
            let _ = self.log.push(t);
            t
        });
        if from == Phase::Ready && next == Phase::Forward {
            // The tick that starts the pour restarts the clock of the Ready phase too.
            self.phase_since_ns = now;
        }
        (transition, self.command(now, transition.is_some()))
    }

    /// Whether the wrist has reached `max_angle_deg` and held there for `hold_at_max_s`; the
    /// hold begins (and the forward command becomes zero) on the first tick at the angle.
    fn max_angle_held(&mut self, now: u64, tilt_deg: f64) -> bool {
        if self.holding_since_ns.is_none() && tilt_deg < self.cfg.max_angle_deg {
            return false;
        }
        let since = *self.holding_since_ns.get_or_insert(now);
        now.saturating_sub(since) as f64 * 1e-9 >= self.cfg.hold_at_max_s
    }

    /// The command of the phase just entered or continued.
    fn command(&self, now: u64, entered: bool) -> Option<ArmCommand> {
        let wrist = |deg_s: f64| ArmCommand::Wrist {
            velocity_rad_s: deg_s.to_radians() as f32,
            duration_s: self.cfg.command_duration_s as f32,
            issued_ns: now,
        };
        match self.phase {
            Phase::Ready => None,
            Phase::Forward if self.holding_since_ns.is_some() => Some(wrist(0.0)),
            Phase::Forward => Some(wrist(self.cfg.forward_deg_s)),
            Phase::Back | Phase::Aborting => Some(wrist(-self.cfg.back_deg_s)),
            Phase::Settling | Phase::Done => entered.then(|| wrist(0.0)),
            Phase::Aborted => {
                let stop_arm = self.fault.is_some_and(|f| f.stops_the_arm())
                    || self
                        .log
                        .last()
                        .is_some_and(|t| matches!(t.reason, Reason::BackTooLong { .. }));
                if !entered {
                    None
                } else if stop_arm {
                    Some(ArmCommand::Stop { issued_ns: now })
                } else {
                    Some(wrist(0.0))
                }
            }
        }
    }
}
