//! A recorded pour as the controller's feed: one recorded frame per tick in virtual time,
//! until the controller leaves Forward or the recording ends.
//!
//! A closed-loop pour cannot be re-run on a recording (the recorded wrist kept tilting where a
//! controller would have rotated back), but the stop decision can: each tick gets both jaws'
//! samples of one `capacitance.csv` row (e0-e4 jaw 0, e5-e9 jaw 1, received at the row's
//! `t_s`), an arm report (ready, joint-velocity mode, the wrist at the recording's angle) and
//! the acknowledgement of the previous tick's wrist command, as the arm thread delivers it.
//! Counts are rounded to whole touchRead counts (they are integers in the recordings).
//! `robocap eval-replay` ([`crate::eval::replay`]) judges where the stop would have landed.

pub use crate::dataset::wrist::{TiltProfile, WristAngle};
use crate::dataset::Trial;
use robocap_controller::{
    ArmCommand, ArmEvent, ArmState, Controller, Feed, JawSample, Phase, Reason, TickInputs,
    TickOutputs, ELECTRODES,
};
use serde::Serialize;
use std::ops::ControlFlow;

/// How far below 123.5 deg the replay's maximum angle lies: the f32 wrist angle of a report
/// holding at exactly 123.5 deg reads 123.499997 deg.
pub const MAX_ANGLE_SLACK_DEG: f64 = 1e-3;

/// How the forward phase of a replayed pour ended: why the controller began rotating back, or
/// why it never did.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopKind {
    /// The estimate reached the stop weight.
    StopWeight,
    /// The wrist reached the maximum angle first.
    MaxAngle,
    /// The forward pour reached the time limit first.
    TimeLimit,
    /// The recording ended while the controller was still pouring forward.
    NoDecision,
    /// The controller faulted (the message) or never began pouring.
    Fault(String),
    /// The overpour calibration gives no stop weight for the target (the message).
    NoPlan(String),
}

impl StopKind {
    /// Whether the controller began rotating back as a normal pour does.
    pub fn is_stop(&self) -> bool {
        matches!(
            self,
            StopKind::StopWeight | StopKind::MaxAngle | StopKind::TimeLimit
        )
    }

    /// Short name (the CSV's `stop` column).
    pub fn label(&self) -> String {
        match self {
            StopKind::StopWeight => "stop_weight".into(),
            StopKind::MaxAngle => "max_angle".into(),
            StopKind::TimeLimit => "time_limit".into(),
            StopKind::NoDecision => "no_decision".into(),
            StopKind::Fault(m) => format!("fault: {m}"),
            StopKind::NoPlan(m) => format!("no stop weight: {m}"),
        }
    }
}

/// The controller's side of one replayed pour.
#[derive(Debug, Clone, PartialEq)]
pub struct StopReplay {
    /// How Forward ended.
    pub kind: StopKind,
    /// Capacitance sample of the tick that began rotate-back.
    pub stop_sample: Option<usize>,
    /// Its time on the recording's clock (`capacitance.csv`'s `t_s`), s.
    pub stop_s: Option<f64>,
    /// The estimate when rotate-back began, g.
    pub estimate_at_stop_g: Option<f64>,
    /// The flow the controller saw when rotate-back began, g/s: the decision's own
    /// ([`Reason::StopWeight`]'s `flow_g_s`, the stop query's), or for a stop at a limit the
    /// controller's [`robocap_controller::Outcome::flow_at_stop_g_s`] of the same tick.
    pub flow_at_stop_g_s: Option<f64>,
    /// The stop weight the estimate reached ([`Reason::StopWeight`]'s: the plan's, or a
    /// flow-aware rule's at that flow), g; `None` for a stop at a limit.
    pub stop_weight_at_stop_g: Option<f64>,
    /// `(t_s, estimate_g)` of every tick in Forward, the stop tick included.
    pub trace: Vec<(f64, f64)>,
    /// Ticks run.
    pub ticks: usize,
}

/// The feed of one recording: see the module documentation.
pub struct ReplayFeed<'a> {
    trial: &'a Trial,
    angle: &'a WristAngle<'a>,
    /// The next row of `capacitance.csv`.
    row: usize,
    t0: f64,
    /// The wrist command of the previous tick, to be acknowledged on this one.
    unacked: Option<u64>,
    jaws: [[JawSample; 1]; 2],
    events: heapless::Vec<ArmEvent, 2>,
    replay: StopReplay,
}

impl<'a> ReplayFeed<'a> {
    /// The feed of `trial`, its wrist at `angle`.
    pub fn new(trial: &'a Trial, angle: &'a WristAngle<'a>) -> ReplayFeed<'a> {
        ReplayFeed {
            trial,
            angle,
            row: 0,
            t0: trial.capacitance.t_s.first().copied().unwrap_or(0.0),
            unacked: None,
            jaws: [[JawSample::default(); 1]; 2],
            events: heapless::Vec::new(),
            replay: StopReplay {
                kind: StopKind::NoDecision,
                stop_sample: None,
                stop_s: None,
                estimate_at_stop_g: None,
                flow_at_stop_g_s: None,
                stop_weight_at_stop_g: None,
                trace: Vec::with_capacity(trial.capacitance.len()),
                ticks: 0,
            },
        }
    }

    /// What the controller decided, once the run is over.
    pub fn finish(mut self, controller: &Controller) -> StopReplay {
        if self.replay.kind == StopKind::NoDecision && controller.phase() == Phase::Ready {
            self.replay.kind = StopKind::Fault("the controller never began pouring".into());
        }
        self.replay
    }

    /// The recording's time of the row last fed, s.
    fn t_s(&self) -> f64 {
        self.trial.capacitance.t_s[self.row - 1]
    }
}

impl Feed for ReplayFeed<'_> {
    fn next(&mut self, _controller: &Controller) -> Option<TickInputs<'_>> {
        let cap = &self.trial.capacitance;
        let (&t, row) = (cap.t_s.get(self.row)?, cap.counts.get(self.row)?);
        self.row += 1;
        let now = ((t - self.t0).max(0.0) * 1e9).round() as u64;
        let counts: [u16; ELECTRODES] =
            core::array::from_fn(|e| row[e].round().clamp(0.0, 65_535.0) as u16);
        self.jaws = JawSample::pair_at(&counts, now).map(|s| [s]);
        self.events.clear();
        let joint7_rad = self.angle.deg(t).to_radians() as f32;
        let _ = self
            .events
            .push(ArmEvent::velocity_report(now, ArmState::Moving, joint7_rad));
        if let Some(issued_ns) = self.unacked.take() {
            let _ = self
                .events
                .push(ArmEvent::wrist_accepted(issued_ns, issued_ns));
        }
        Some(TickInputs {
            now_ns: now,
            jaws: [&self.jaws[0], &self.jaws[1]],
            arm: &self.events,
            interrupt: false,
        })
    }

    fn apply(&mut self, controller: &Controller, out: &TickOutputs) -> ControlFlow<()> {
        self.replay.ticks += 1;
        let (i, t) = (self.row - 1, self.t_s());
        if let Some(ArmCommand::Wrist { issued_ns, .. }) = out.command {
            self.unacked = Some(issued_ns);
        }
        let transition = out.record.transition;
        if out.record.phase == Phase::Forward
            || transition.is_some_and(|tr| tr.from == Phase::Forward)
        {
            self.replay.trace.push((t, out.record.estimate_g));
        }
        let Some(tr) = transition else {
            return ControlFlow::Continue(());
        };
        let as_fault = |reason: Reason| match reason {
            Reason::Fault(f) => StopKind::Fault(f.to_string()),
            other => StopKind::Fault(other.to_string()),
        };
        if tr.from == Phase::Forward {
            self.replay.kind = match tr.reason {
                Reason::StopWeight { .. } => StopKind::StopWeight,
                Reason::MaxAngle { .. } => StopKind::MaxAngle,
                Reason::TimeLimit { .. } => StopKind::TimeLimit,
                other => as_fault(other),
            };
            if self.replay.kind.is_stop() {
                self.replay.stop_sample = Some(i);
                self.replay.stop_s = Some(t);
                self.replay.estimate_at_stop_g = Some(out.record.estimate_g);
                (
                    self.replay.flow_at_stop_g_s,
                    self.replay.stop_weight_at_stop_g,
                ) = match tr.reason {
                    Reason::StopWeight {
                        flow_g_s,
                        stop_weight_g,
                        ..
                    } => (Some(flow_g_s), Some(stop_weight_g)),
                    _ => (controller.outcome().flow_at_stop_g_s, None),
                };
            }
            return ControlFlow::Break(());
        }
        if tr.to != Phase::Forward {
            self.replay.kind = as_fault(tr.reason);
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    }
}

/// Feeds `trial`'s capacitance through `controller`, one tick per sample in virtual time,
/// until it leaves Forward or the recording ends ([`ReplayFeed`]). Call
/// [`robocap_rt::flush_denormals`] first on the thread to match the control thread.
pub fn replay_stop(mut controller: Controller, trial: &Trial, angle: &WristAngle) -> StopReplay {
    let mut feed = ReplayFeed::new(trial, angle);
    robocap_controller::run(&mut controller, &mut feed);
    feed.finish(&controller)
}
