//! The pours themselves: one [`PourCase`] through the real tick against the simulator in
//! virtual time ([`run_case`], driven by [`lockstep::run`]), many on a few threads
//! ([`run_cases`]), and what each yields ([`PourResult`]: status, stop, final weight, truth).

use super::grid::PourCase;
use crate::feed::lockstep::{self, LockstepConfig};
use crate::feed::log::PourLog;
use crate::sim::World;
use anyhow::Result;
use robocap_controller::{Controller, Outcome, Phase, Reason, TickRecord};
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};

/// How a pour ended, for the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PourStatus {
    /// Rotated back at the stop weight (or when a behaviour-cloning policy said so) and
    /// settled.
    Done,
    /// Settled, but rotated back at the maximum angle or the time limit, not the stop weight
    /// (the container ran dry or the flow was too slow): its weight still counts.
    Limit,
    /// A fault ended it (a failure).
    Aborted,
    /// Still going when the runner's `max_s` ran out (a failure).
    Unfinished,
    /// No controller or world could be made for it, or the run panicked (a failure).
    Error,
}

impl PourStatus {
    /// The snake_case name, as in `results.csv`'s `status` column and the log lines: `done`,
    /// `limit`, `aborted`, `unfinished` or `error`.
    pub fn name(self) -> &'static str {
        match self {
            PourStatus::Done => "done",
            PourStatus::Limit => "limit",
            PourStatus::Aborted => "aborted",
            PourStatus::Unfinished => "unfinished",
            PourStatus::Error => "error",
        }
    }
}

/// Why the wrist began rotating back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The estimate reached the stop weight.
    StopWeight,
    /// A behaviour-cloning policy said rotate back.
    Policy,
    /// The wrist reached the control settings' maximum tilt (`max_angle_deg`) before the
    /// stop weight.
    MaxAngle,
    /// The forward pour lasted the control settings' `pour_time_limit_s` before the stop
    /// weight.
    TimeLimit,
}

impl StopReason {
    /// The snake_case name, as in `results.csv`'s `stop_reason` column: `stop_weight`,
    /// `policy`, `max_angle` or `time_limit`.
    pub fn name(self) -> &'static str {
        match self {
            StopReason::StopWeight => "stop_weight",
            StopReason::Policy => "policy",
            StopReason::MaxAngle => "max_angle",
            StopReason::TimeLimit => "time_limit",
        }
    }
}

/// What a kept pour looked like over time.
#[derive(Debug, Clone)]
pub struct PourTrace {
    /// The run's log from [`lockstep::run`]: every tick's record and the scale readings
    /// (s on the ticks' clock, g).
    pub log: PourLog,
    /// (seconds on the ticks' clock, true grams that left the container).
    pub truth: Vec<(f64, f64)>,
    /// The controller's outcome: final phase, fault, stop plan, estimate and time at
    /// rotate-back.
    pub outcome: Outcome,
}

/// One finished pour.
#[derive(Debug, Clone)]
pub struct PourResult {
    /// The pour that was made (substance, target, repeat, seed, fill, day).
    pub case: PourCase,
    /// How it ended; [`PourStatus::Done`] and [`PourStatus::Limit`] with a scale reading
    /// count in the statistics ([`PourResult::counted`]).
    pub status: PourStatus,
    /// The controller's final phase (`None` for [`PourStatus::Error`]).
    pub phase: Option<Phase>,
    /// `Fault::kind` of the fault that aborted it.
    pub fault: Option<&'static str>,
    /// The fault's or the error's message.
    pub message: Option<String>,
    /// Why the wrist began rotating back (the reason of the Forward -> Back transition);
    /// `None` when it never did or the pour was not run.
    pub stop_reason: Option<StopReason>,
    /// The stop plan's stop weight, g: rotate back once the estimate reaches it (from the
    /// substance's overpour calibration for the target; `None` for [`PourStatus::Error`]).
    pub stop_weight_g: Option<f64>,
    /// The stop weight lies outside the estimates the calibration was fitted on.
    pub stop_extrapolated: bool,
    /// The estimate when rotate-back began, g.
    pub estimate_at_stop_g: Option<f64>,
    /// Seconds since the first tick when rotate-back began.
    pub stop_s: Option<f64>,
    /// The scale's settled weight at the end, g: what is judged.
    pub final_g: Option<f64>,
    /// The simulator's truth: grams that left the container (landed plus in flight).
    pub true_g: Option<f64>,
    /// Grams on the receiver at the end.
    pub landed_g: Option<f64>,
    /// `final_g - target_g`.
    pub error_g: Option<f64>,
    /// `|error_g|`.
    pub abs_error_g: Option<f64>,
    /// `true_g - target_g`.
    pub true_error_g: Option<f64>,
    /// Virtual seconds simulated.
    pub seconds: f64,
    /// Kept when the case asked for it.
    pub trace: Option<PourTrace>,
}

impl PourResult {
    /// Whether the pour's errors count (done or limit, with a scale reading).
    pub fn counted(&self) -> bool {
        matches!(self.status, PourStatus::Done | PourStatus::Limit) && self.final_g.is_some()
    }

    fn error(case: &PourCase, message: String) -> PourResult {
        PourResult {
            case: case.clone(),
            status: PourStatus::Error,
            phase: None,
            fault: None,
            message: Some(message),
            stop_reason: None,
            stop_weight_g: None,
            stop_extrapolated: false,
            estimate_at_stop_g: None,
            stop_s: None,
            final_g: None,
            true_g: None,
            landed_g: None,
            error_g: None,
            abs_error_g: None,
            true_error_g: None,
            seconds: 0.0,
            trace: None,
        }
    }

    /// One line for a log.
    pub fn summary_line(&self) -> String {
        let g = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        let err = self.error_g.map_or("-".to_owned(), |e| format!("{e:+.1}"));
        let why = self
            .message
            .as_deref()
            .map_or(String::new(), |m| format!(" ({m})"));
        format!(
            "{:<16} {:<10} stop {:>6} g at {:>6} g  final {:>6} g  error {:>6} g  true {:>6} g  {:>5.1} s{why}",
            self.case.id(),
            self.status.name(),
            g(self.stop_weight_g),
            g(self.estimate_at_stop_g),
            g(self.final_g),
            err,
            g(self.true_g),
            self.seconds,
        )
    }
}

/// The reason of the tick that left the forward phase for rotate-back.
fn stop_reason(ticks: &[TickRecord]) -> Option<StopReason> {
    ticks.iter().filter_map(|r| r.transition).find_map(|t| {
        if t.from != Phase::Forward || t.to != Phase::Back {
            return None;
        }
        match t.reason {
            Reason::StopWeight { .. } => Some(StopReason::StopWeight),
            Reason::PolicyBack { .. } => Some(StopReason::Policy),
            Reason::MaxAngle { .. } => Some(StopReason::MaxAngle),
            Reason::TimeLimit { .. } => Some(StopReason::TimeLimit),
            _ => None,
        }
    })
}

/// Runs one pour.
pub fn run_case(
    case: &PourCase,
    make_controller: &(dyn Fn(&PourCase) -> Result<Controller> + Sync),
    cfg: &LockstepConfig,
) -> PourResult {
    let controller = match make_controller(case) {
        Ok(c) => c,
        Err(e) => return PourResult::error(case, format!("{e:#}")),
    };
    let world = match World::try_new(case.world_config()) {
        Ok(w) => w,
        Err(e) => return PourResult::error(case, format!("world: {e}")),
    };
    let run = lockstep::run(controller, world, cfg);
    let o = run.outcome;
    let reason = stop_reason(&run.log.ticks);
    let status = match o.phase {
        Phase::Done if matches!(reason, Some(StopReason::StopWeight | StopReason::Policy)) => {
            PourStatus::Done
        }
        Phase::Done => PourStatus::Limit,
        Phase::Aborted => PourStatus::Aborted,
        _ => PourStatus::Unfinished,
    };
    let final_g = run.log.settled_scale_g();
    let target = case.target_g;
    let message = match (o.fault, status) {
        (Some(f), _) => Some(f.to_string()),
        (None, PourStatus::Unfinished) => Some(format!(
            "still {} after {:.1} s of virtual time",
            o.phase, run.seconds
        )),
        _ => None,
    };
    PourResult {
        case: case.clone(),
        status,
        phase: Some(o.phase),
        fault: o.fault.map(|f| f.kind()),
        message,
        stop_reason: reason,
        stop_weight_g: Some(o.plan.stop_weight_g),
        stop_extrapolated: o.plan.extrapolated,
        estimate_at_stop_g: o.estimate_at_stop_g,
        stop_s: o.stop_s,
        final_g,
        true_g: Some(run.true_g),
        landed_g: Some(run.landed_g),
        error_g: final_g.map(|f| f - target),
        abs_error_g: final_g.map(|f| (f - target).abs()),
        true_error_g: Some(run.true_g - target),
        seconds: run.seconds,
        trace: case.keep_trace.then_some(PourTrace {
            log: run.log,
            truth: run.truth,
            outcome: o,
        }),
    }
}

/// Runs every case on `threads` threads (at least 1), calling `on_done(finished, result)` on
/// the calling thread as each pour finishes (`finished` counts from 1, in completion order),
/// and returns the results in the cases' order.
///
/// A case whose controller or world cannot be made, or whose run panics, gives a
/// [`PourStatus::Error`] result with the message; nothing is dropped.
pub fn run_cases(
    cases: &[PourCase],
    make_controller: &(dyn Fn(&PourCase) -> Result<Controller> + Sync),
    cfg: &LockstepConfig,
    threads: usize,
    mut on_done: impl FnMut(usize, &PourResult),
) -> Vec<PourResult> {
    let threads = threads.clamp(1, cases.len().max(1));
    let next = AtomicUsize::new(0);
    let mut out: Vec<Option<PourResult>> = vec![None; cases.len()];
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::channel::<(usize, PourResult)>();
        for w in 0..threads {
            let tx = tx.clone();
            let next = &next;
            std::thread::Builder::new()
                .name(format!("eval-pour-{w}"))
                .spawn_scoped(scope, move || loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(case) = cases.get(i) else { break };
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        run_case(case, make_controller, cfg)
                    }))
                    .unwrap_or_else(|p| {
                        let what = p
                            .downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| p.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "unknown".into());
                        PourResult::error(case, format!("the pour panicked: {what}"))
                    });
                    if tx.send((i, r)).is_err() {
                        break;
                    }
                })
                .expect("spawning an evaluation thread");
        }
        drop(tx);
        let mut finished = 0;
        for (i, r) in rx {
            finished += 1;
            on_done(finished, &r);
            out[i] = Some(r);
        }
    });
    out.into_iter()
        .zip(cases)
        .map(|(r, c)| {
            r.unwrap_or_else(|| PourResult::error(c, "the pour never reported back".into()))
        })
        .collect()
}
