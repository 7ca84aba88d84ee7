//! The paper's closed-loop pour experiment in virtual time (`robocap eval-pour`).
//!
//! RoboCAP's pour evaluation: 5 substances x 4 targets (50, 75, 100, 125 g) x 10 pours, each
//! judged by the weight that ends up on the scale (the paper: 3.2 g mean absolute error, against
//! 23.9 g for behaviour cloning). Here every pour is the real decision code
//! ([`Controller::tick`](robocap_controller::Controller::tick), driven by
//! [`lockstep::run`](crate::feed::lockstep::run)) against the simulator, in virtual time.
//!
//! - [`GridConfig::cases`]: the grid of [`PourCase`]s (substance x target x repeat). Each pour
//!   has its own simulator seed, a function of the grid's seed, the substance, the target and
//!   the repeat ([`pour_seed`]), so a pour's numbers do not depend on which other pours were
//!   asked for, and its own fill, drawn uniformly from the grid's range and raised to at least
//!   the target plus a margin.
//! - [`run_cases`]: the pours on a few threads, a callback as each finishes, the results in
//!   case order. A pour that could not be set up or panicked is a [`PourStatus::Error`] result,
//!   not a lost one.
//! - [`summarize`]: mean and max absolute error per substance x target, per substance, per
//!   target and overall, on the scale's settled weight and on the simulator's truth. Aborted,
//!   unfinished and failed pours are counted in every group (`failed`) and left out of its
//!   error statistics; pours that rotated back at the maximum angle or the time limit instead
//!   of at the stop weight count in the errors and are counted (`limit_stops`).
//! - Files: [`results_csv`] (one row per pour), [`summary_table`] (the paper's table as text),
//!   [`save_fig8`] (final weight against target, one panel per substance) and
//!   [`save_trace_png`] (one pour over time, like Fig. 7, with the truth).
//!
//! The final weight of a pour is [`PourLog::settled_scale_g`]: the median scale reading over
//! the last 0.5 s of the run, which ends `settle_s` after the wrist is back upright.

use super::table::TextTable;
use crate::feed::lockstep::{self, LockstepConfig};
use crate::feed::log::PourLog;
use crate::plot::{save_grid_png, LinePlot, Series};
use crate::pwp::{PwpModel, PwpPredictor};
use crate::rng::Rng;
use crate::sim::{Substance, World, WorldConfig};
use crate::stop::owe::{self, OweCalibration};
use anyhow::{anyhow, bail, Context, Result};
use robocap_controller::{ControlConfig, Controller, Outcome, Phase, Reason};
use robocap_controller::{StopPlan, TickRecord};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The paper's substances.
pub const PAPER_SUBSTANCES: [Substance; 5] = [
    Substance::Water,
    Substance::Vinegar,
    Substance::Oil,
    Substance::Rice,
    Substance::Lentils,
];

/// The paper's targets, g.
pub const PAPER_TARGETS_G: [f64; 4] = [50.0, 75.0, 100.0, 125.0];

/// One pour of the experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct PourCase {
    pub substance: Substance,
    /// Grams to pour.
    pub target_g: f64,
    /// Repeat number, from 1 (also the simulated boards' iteration of the day).
    pub repeat: u32,
    /// The simulator's seed for this pour ([`pour_seed`]).
    pub seed: u64,
    /// Grams in the container at the start.
    pub fill_g: f64,
    /// Recording day of the simulated boards.
    pub day: u32,
    /// Keep the pour's log and truth curve in its result (for a trace plot).
    pub keep_trace: bool,
}

impl PourCase {
    /// `<substance>-<target>-<repeat>`, e.g. `water-50-3` (`oil-72.5-1` for a fraction).
    pub fn id(&self) -> String {
        format!(
            "{}-{}-{}",
            self.substance.name(),
            fmt_g(self.target_g),
            self.repeat
        )
    }

    /// The simulated world of this pour: the PP cup of the paper, the case's substance, fill,
    /// day, seed and iteration, everything else at its default.
    pub fn world_config(&self) -> WorldConfig {
        WorldConfig {
            substance: self.substance,
            fill_g: self.fill_g,
            day: self.day,
            seed: self.seed,
            iteration: self.repeat,
            ..WorldConfig::default()
        }
    }
}

/// A number of grams without a trailing `.0`.
fn fmt_g(g: f64) -> String {
    if g.fract() == 0.0 && g.abs() < 1e15 {
        format!("{}", g as i64)
    } else {
        format!("{g}")
    }
}

/// Which pours to make.
#[derive(Debug, Clone, PartialEq)]
pub struct GridConfig {
    pub substances: Vec<Substance>,
    pub targets_g: Vec<f64>,
    /// Pours per substance and target.
    pub repeats: u32,
    /// Seed of the experiment; each pour's seed and fill derive from it.
    pub seed: u64,
    /// Fills are drawn uniformly from this range, g (inclusive; equal ends: one fill).
    pub fill_g: (f64, f64),
    /// A pour's fill is raised to at least its target plus this, g (a container must hold
    /// more than the target).
    pub fill_margin_g: f64,
    /// Recording day of the simulated boards.
    pub day: u32,
}

impl Default for GridConfig {
    /// The paper's grid: 5 substances x 4 targets x 10 pours, fills 149-151 g (the authors'
    /// 150 g cup, which their 40 recordings hold to within about 1 g).
    fn default() -> Self {
        GridConfig {
            substances: PAPER_SUBSTANCES.to_vec(),
            targets_g: PAPER_TARGETS_G.to_vec(),
            repeats: 10,
            seed: 0,
            fill_g: (149.0, 151.0),
            fill_margin_g: 20.0,
            day: 0,
        }
    }
}

impl GridConfig {
    /// Every pour, substance-major, then target, then repeat. Fails on an empty or repeated
    /// axis, a non-positive target or a fill the PP cup cannot hold (naming the pour).
    pub fn cases(&self) -> Result<Vec<PourCase>> {
        if self.substances.is_empty() {
            bail!("no substance to pour");
        }
        if self.targets_g.is_empty() {
            bail!("no target");
        }
        if self.repeats == 0 {
            bail!("repeats must be at least 1");
        }
        if let Some(t) = self
            .targets_g
            .iter()
            .find(|t| !(t.is_finite() && **t > 0.0))
        {
            bail!("target {t} g is not a positive number of grams");
        }
        for (i, s) in self.substances.iter().enumerate() {
            if self.substances[..i].contains(s) {
                bail!("substance `{s}` is named twice");
            }
        }
        for (i, t) in self.targets_g.iter().enumerate() {
            if self.targets_g[..i].contains(t) {
                bail!("target {t} g is named twice");
            }
        }
        let (lo, hi) = self.fill_g;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
            bail!("fill range {lo}..{hi} g is not a range of positive grams");
        }
        if !(self.fill_margin_g.is_finite() && self.fill_margin_g >= 0.0) {
            bail!("fill margin {} g must be >= 0", self.fill_margin_g);
        }
        let mut cases = Vec::new();
        for &substance in &self.substances {
            for &target_g in &self.targets_g {
                for repeat in 1..=self.repeats {
                    let seed = pour_seed(self.seed, substance, target_g, repeat);
                    let u = Rng::seed_from_u64(seed ^ FILL_STREAM).uniform_f64();
                    let drawn = lo + u * (hi - lo);
                    let case = PourCase {
                        substance,
                        target_g,
                        repeat,
                        seed,
                        fill_g: drawn.max(target_g + self.fill_margin_g),
                        day: self.day,
                        keep_trace: false,
                    };
                    case.world_config()
                        .validate()
                        .map_err(|e| anyhow!("pour {}: {e}", case.id()))?;
                    cases.push(case);
                }
            }
        }
        Ok(cases)
    }
}

/// Salt of the fill's random stream (apart from the world's own use of the seed).
const FILL_STREAM: u64 = 0xF111_F111_0000_0001;

/// The simulator seed of one pour: a mix of the experiment's seed, the substance, the target
/// and the repeat.
pub fn pour_seed(seed: u64, substance: Substance, target_g: f64, repeat: u32) -> u64 {
    let target_mg = (target_g * 1000.0).round() as u64;
    let parts = [substance.index() as u64, target_mg, u64::from(repeat)];
    crate::rng::mix_seed(seed, 0x0E7A_1F00_7E5E_0000, &parts)
}

/// Marks `per_substance` pours of each substance to keep their traces: repeat 1 at every
/// target first (in the targets' order), then repeat 2, and so on. Clears every other mark.
pub fn mark_traces(cases: &mut [PourCase], per_substance: usize) {
    let mut order: Vec<usize> = (0..cases.len()).collect();
    // Stable: within a substance and repeat, the targets keep their grid order.
    order.sort_by_key(|&i| (cases[i].substance, cases[i].repeat));
    let mut taken: BTreeMap<Substance, usize> = BTreeMap::new();
    for c in cases.iter_mut() {
        c.keep_trace = false;
    }
    for i in order {
        let n = taken.entry(cases[i].substance).or_default();
        if *n < per_substance {
            cases[i].keep_trace = true;
            *n += 1;
        }
    }
}

/// Makes each pour's controller: the PWP, each substance's overpour calibration, the control
/// settings. Everything that can be checked before pouring is checked when it is made.
#[derive(Debug, Clone)]
pub struct ControllerFactory {
    pub model: PwpModel,
    /// Per substance name.
    pub calibrations: BTreeMap<String, OweCalibration>,
    pub control: ControlConfig,
}

impl ControllerFactory {
    /// Loads the PWP at `model` and `<calibration_dir>/owe-<substance>.toml` for each
    /// substance; fails when the model does not know one or its calibration is missing or
    /// malformed.
    pub fn load(
        model: &Path,
        calibration_dir: &Path,
        substances: &[Substance],
        control: ControlConfig,
    ) -> Result<ControllerFactory> {
        let model = PwpModel::load(model)
            .with_context(|| format!("loading the PWP {}", model.display()))?;
        let mut calibrations = BTreeMap::new();
        for s in substances {
            let cal = owe::load_for(calibration_dir, s.name()).with_context(|| {
                format!(
                    "the overpour calibration of {s} in {}",
                    calibration_dir.display()
                )
            })?;
            calibrations.insert(s.name().to_owned(), cal);
        }
        let f = ControllerFactory {
            model,
            calibrations,
            control,
        };
        f.check(substances)?;
        Ok(f)
    }

    /// Checks that the model knows every substance and the settings are valid.
    pub fn check(&self, substances: &[Substance]) -> Result<()> {
        self.control
            .validate()
            .map_err(|e| anyhow!("control settings: {e}"))?;
        for s in substances {
            if self.model.card.substance_row(s.name()).is_none() {
                bail!(
                    "the PWP knows no substance `{s}` (it knows: {})",
                    self.model.card.substances.join(", ")
                );
            }
            if !self.calibrations.contains_key(s.name()) {
                bail!("no overpour calibration for `{s}`");
            }
        }
        Ok(())
    }

    /// The stop plan for `target_g` of `substance` (fails when the calibration has no stop
    /// weight for it, e.g. far outside the estimates it was fitted on).
    pub fn plan(&self, substance: Substance, target_g: f64) -> Result<StopPlan> {
        let cal = self
            .calibrations
            .get(substance.name())
            .ok_or_else(|| anyhow!("no overpour calibration for `{substance}`"))?;
        Ok(cal.plan(target_g)?)
    }

    /// The controller of one pour.
    pub fn make(&self, case: &PourCase) -> Result<Controller> {
        let name = case.substance.name();
        let row = self
            .model
            .card
            .substance_row(name)
            .ok_or_else(|| anyhow!("the PWP knows no substance `{name}`"))?;
        let plan = self.plan(case.substance, case.target_g)?;
        crate::stop::owe_controller(
            self.control.clone(),
            plan,
            PwpPredictor::new(self.model.clone(), 1),
            row,
        )
        .map_err(|e| anyhow!("controller: {e}"))
    }
}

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
    MaxAngle,
    TimeLimit,
}

impl StopReason {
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
    pub log: PourLog,
    /// (seconds on the ticks' clock, true grams that left the container).
    pub truth: Vec<(f64, f64)>,
    pub outcome: Outcome,
}

/// One finished pour.
#[derive(Debug, Clone)]
pub struct PourResult {
    pub case: PourCase,
    pub status: PourStatus,
    /// The controller's final phase (`None` for [`PourStatus::Error`]).
    pub phase: Option<Phase>,
    /// `Fault::kind` of the fault that aborted it.
    pub fault: Option<&'static str>,
    /// The fault's or the error's message.
    pub message: Option<String>,
    pub stop_reason: Option<StopReason>,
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

/// Error statistics of a group of pours, g. `None` where no pour counted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Pours in the group.
    pub pours: usize,
    /// Pours whose errors count ([`PourResult::counted`]).
    pub counted: usize,
    /// Pours that did not finish normally (aborted, unfinished, error, no scale reading).
    pub failed: usize,
    /// Counted pours that rotated back at the maximum angle or the time limit.
    pub limit_stops: usize,
    /// Mean and max of |final_g - target| over the counted pours.
    pub mean_abs_g: Option<f64>,
    pub max_abs_g: Option<f64>,
    /// Mean of final_g - target (over- is positive).
    pub mean_error_g: Option<f64>,
    /// The same on the simulator's truth, over the same pours.
    pub mean_abs_true_g: Option<f64>,
    pub max_abs_true_g: Option<f64>,
}

impl ErrorStats {
    /// The statistics of `results`.
    pub fn of<'a>(results: impl IntoIterator<Item = &'a PourResult>) -> ErrorStats {
        let mut s = ErrorStats {
            pours: 0,
            counted: 0,
            failed: 0,
            limit_stops: 0,
            mean_abs_g: None,
            max_abs_g: None,
            mean_error_g: None,
            mean_abs_true_g: None,
            max_abs_true_g: None,
        };
        let (mut abs, mut err, mut tabs) = (Vec::new(), Vec::new(), Vec::new());
        for r in results {
            s.pours += 1;
            if !r.counted() {
                s.failed += 1;
                continue;
            }
            s.counted += 1;
            if r.status == PourStatus::Limit {
                s.limit_stops += 1;
            }
            if let Some(e) = r.error_g {
                abs.push(e.abs());
                err.push(e);
            }
            if let Some(e) = r.true_error_g {
                tabs.push(e.abs());
            }
        }
        s.mean_abs_g = mean(&abs);
        s.max_abs_g = max(&abs);
        s.mean_error_g = mean(&err);
        s.mean_abs_true_g = mean(&tabs);
        s.max_abs_true_g = max(&tabs);
        s
    }
}

/// The mean of `v` summed in order; `None` when empty.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The largest of `v`; `None` when empty.
pub fn max(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::max)
}

/// One substance x target cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellSummary {
    pub substance: String,
    pub target_g: f64,
    #[serde(flatten)]
    pub stats: ErrorStats,
}

/// One substance over all targets.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubstanceSummary {
    pub substance: String,
    #[serde(flatten)]
    pub stats: ErrorStats,
}

/// One target over all substances.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetSummary {
    pub target_g: f64,
    #[serde(flatten)]
    pub stats: ErrorStats,
}

/// A pour that did not count, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailureNote {
    pub id: String,
    pub status: PourStatus,
    pub fault: Option<&'static str>,
    pub message: Option<String>,
}

/// The experiment's numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PourEvalSummary {
    pub overall: ErrorStats,
    /// In the order the substances first appear among the results.
    pub by_substance: Vec<SubstanceSummary>,
    /// In the order the targets first appear.
    pub by_target: Vec<TargetSummary>,
    /// Substance-major, then target.
    pub cells: Vec<CellSummary>,
    /// Every pour that did not count.
    pub failures: Vec<FailureNote>,
}

/// Groups `results` and computes every group's [`ErrorStats`].
pub fn summarize(results: &[PourResult]) -> PourEvalSummary {
    let mut substances: Vec<Substance> = Vec::new();
    let mut targets: Vec<f64> = Vec::new();
    for r in results {
        if !substances.contains(&r.case.substance) {
            substances.push(r.case.substance);
        }
        if !targets.contains(&r.case.target_g) {
            targets.push(r.case.target_g);
        }
    }
    let of_substance = |s: Substance| results.iter().filter(move |r| r.case.substance == s);
    let mut cells = Vec::new();
    for &s in &substances {
        for &t in &targets {
            let group: Vec<&PourResult> =
                of_substance(s).filter(|r| r.case.target_g == t).collect();
            if group.is_empty() {
                continue;
            }
            cells.push(CellSummary {
                substance: s.name().into(),
                target_g: t,
                stats: ErrorStats::of(group),
            });
        }
    }
    PourEvalSummary {
        overall: ErrorStats::of(results),
        by_substance: substances
            .iter()
            .map(|&s| SubstanceSummary {
                substance: s.name().into(),
                stats: ErrorStats::of(of_substance(s)),
            })
            .collect(),
        by_target: targets
            .iter()
            .map(|&t| TargetSummary {
                target_g: t,
                stats: ErrorStats::of(results.iter().filter(|r| r.case.target_g == t)),
            })
            .collect(),
        cells,
        failures: results
            .iter()
            .filter(|r| !r.counted())
            .map(|r| FailureNote {
                id: r.case.id(),
                status: r.status,
                fault: r.fault,
                message: r
                    .message
                    .clone()
                    .or_else(|| r.final_g.is_none().then(|| "no scale reading".to_owned())),
            })
            .collect(),
    }
}

/// The columns of [`results_csv`].
pub const RESULTS_COLUMNS: &str = "id,substance,target_g,repeat,seed,fill_g,day,status,phase,\
fault,stop_reason,stop_weight_g,stop_extrapolated,estimate_at_stop_g,stop_s,final_g,true_g,\
landed_g,error_g,abs_error_g,true_error_g,seconds";

/// One row per pour (header [`RESULTS_COLUMNS`]); numbers in Rust's shortest round-trip form,
/// an empty cell where a value is missing. Fault kinds, not messages (those are in the
/// summary's failures).
pub fn results_csv(results: &[PourResult]) -> String {
    let g = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    let mut out = String::from(RESULTS_COLUMNS);
    out.push('\n');
    for r in results {
        let c = &r.case;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.id(),
            c.substance.name(),
            c.target_g,
            c.repeat,
            c.seed,
            c.fill_g,
            c.day,
            r.status.name(),
            r.phase.map_or("", Phase::name),
            r.fault.unwrap_or(""),
            r.stop_reason.map_or("", StopReason::name),
            g(r.stop_weight_g),
            u8::from(r.stop_extrapolated),
            g(r.estimate_at_stop_g),
            g(r.stop_s),
            g(r.final_g),
            g(r.true_g),
            g(r.landed_g),
            g(r.error_g),
            g(r.abs_error_g),
            g(r.true_error_g),
            r.seconds,
        );
    }
    out
}

/// Which error a table shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableBasis {
    /// The scale's settled weight (what the paper reports).
    Scale,
    /// The simulator's truth.
    Truth,
}

/// The paper's table: one row per substance and `all`, one column per target and `all`;
/// cells `mean|max` absolute error in g, followed by ` !k` when k pours of the group failed
/// (aborted, unfinished or errors: left out of its numbers).
pub fn summary_table(summary: &PourEvalSummary, basis: TableBasis) -> String {
    let cell = |s: &ErrorStats| {
        let (mean, max) = match basis {
            TableBasis::Scale => (s.mean_abs_g, s.max_abs_g),
            TableBasis::Truth => (s.mean_abs_true_g, s.max_abs_true_g),
        };
        let mut text = match (mean, max) {
            (Some(a), Some(b)) => format!("{a:.1}|{b:.1}"),
            _ => "-".into(),
        };
        if s.failed > 0 {
            let _ = write!(text, " !{}", s.failed);
        }
        text
    };
    let mut headers = vec!["substance".to_string()];
    headers.extend(
        summary
            .by_target
            .iter()
            .map(|t| format!("{} g", fmt_g(t.target_g))),
    );
    headers.push("all".into());
    let mut table = TextTable::new(headers);
    for s in &summary.by_substance {
        let mut row = vec![s.substance.clone()];
        for t in &summary.by_target {
            row.push(
                summary
                    .cells
                    .iter()
                    .find(|c| c.substance == s.substance && c.target_g == t.target_g)
                    .map_or("".into(), |c| cell(&c.stats)),
            );
        }
        row.push(cell(&s.stats));
        table.row(row);
    }
    let mut row = vec!["all".to_string()];
    row.extend(summary.by_target.iter().map(|t| cell(&t.stats)));
    row.push(cell(&summary.overall));
    table.row(row);
    table.render()
}

/// Fig. 8 of the paper: per substance, the scale's final weight of every counted pour against
/// its target, the mean per target and the line y = x; failed pours that have a reading as
/// their own series.
pub fn fig8_plots(results: &[PourResult]) -> Vec<LinePlot> {
    let mut substances: Vec<Substance> = Vec::new();
    for r in results {
        if !substances.contains(&r.case.substance) {
            substances.push(r.case.substance);
        }
    }
    let (lo, hi) = results
        .iter()
        .map(|r| r.case.target_g)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t), b.max(t))
        });
    let pad = ((hi - lo) * 0.1).max(5.0);
    let ideal = vec![(lo - pad, lo - pad), (hi + pad, hi + pad)];
    substances
        .iter()
        .map(|&s| {
            let mine: Vec<&PourResult> = results.iter().filter(|r| r.case.substance == s).collect();
            let stats = ErrorStats::of(mine.iter().copied());
            let points: Vec<(f64, f64)> = mine
                .iter()
                .filter(|r| r.counted())
                .filter_map(|r| Some((r.case.target_g, r.final_g?)))
                .collect();
            let mut targets: Vec<f64> = mine.iter().map(|r| r.case.target_g).collect();
            targets.sort_by(f64::total_cmp);
            targets.dedup();
            let means: Vec<(f64, f64)> = targets
                .iter()
                .filter_map(|&t| {
                    let v: Vec<f64> = points.iter().filter(|p| p.0 == t).map(|p| p.1).collect();
                    Some((t, mean(&v)?))
                })
                .collect();
            let failed: Vec<(f64, f64)> = mine
                .iter()
                .filter(|r| !r.counted())
                .filter_map(|r| Some((r.case.target_g, r.final_g?)))
                .collect();
            let title = format!(
                "{s}: mean |error| {} g, max {} g{}",
                stats.mean_abs_g.map_or("-".into(), |v| format!("{v:.1}")),
                stats.max_abs_g.map_or("-".into(), |v| format!("{v:.1}")),
                if stats.failed > 0 {
                    format!(", {} failed", stats.failed)
                } else {
                    String::new()
                }
            );
            let mut plot = LinePlot::new(title, "target (g)", "scale, settled (g)")
                .series(Series::points("pours", points))
                .series(Series::line("mean", means))
                .series(Series::dashed("y = x", ideal.clone()));
            if !failed.is_empty() {
                plot = plot.series(Series::points("failed", failed));
            }
            plot
        })
        .collect()
}

/// Writes [`fig8_plots`] as one PNG, three panels a row.
pub fn save_fig8(path: &Path, results: &[PourResult]) -> Result<()> {
    let plots = fig8_plots(results);
    let columns = plots.len().min(3);
    let rows = plots.len().div_ceil(columns.max(1));
    save_grid_png(
        path,
        &plots,
        columns,
        (500 * columns.max(1) as u32, 420 * rows.max(1) as u32),
    )
}

/// One kept pour over time, like Fig. 7: the PWP estimate, the scale, the simulator's truth,
/// the target, the stop weight and rotate-back above; the wrist's tilt and command below.
/// Fails when the result kept no trace.
pub fn save_trace_png(path: &Path, result: &PourResult) -> Result<()> {
    let trace = result
        .trace
        .as_ref()
        .ok_or_else(|| anyhow!("pour {} kept no trace", result.case.id()))?;
    let framed = || trace.log.ticks.iter().filter(|r| r.newest_sample_ns != 0);
    let o = &trace.outcome;
    let title = format!(
        "{} g of {} (repeat {}, fill {:.0} g): {}, scale {} g, true {} g",
        fmt_g(result.case.target_g),
        result.case.substance,
        result.case.repeat,
        result.case.fill_g,
        result.status.name(),
        result.final_g.map_or("-".into(), |g| format!("{g:.1}")),
        result.true_g.map_or("-".into(), |g| format!("{g:.1}")),
    );
    let mut grams = LinePlot::new(title, "time (s)", "grams")
        .series(Series::line(
            "PWP estimate",
            framed().map(|r| (r.t_s, r.estimate_g)).collect(),
        ))
        .series(Series::points("scale", trace.log.scale.clone()))
        .series(Series::line("true (left the cup)", trace.truth.clone()))
        .hline(o.plan.target_g, "target")
        .hline(o.plan.stop_weight_g, "stop weight");
    if let Some(s) = o.stop_s {
        let top = o.plan.target_g.max(o.plan.stop_weight_g) * 1.1;
        grams = grams.series(Series::dashed("rotate-back", vec![(s, 0.0), (s, top)]));
    }
    let arm = LinePlot::new("wrist", "time (s)", "deg, deg/s")
        .series(Series::line(
            "tilt (deg)",
            framed()
                .filter(|r| r.tilt_deg.is_finite())
                .map(|r| (r.t_s, r.tilt_deg))
                .collect(),
        ))
        .series(Series::dashed(
            "command (deg/s)",
            framed().map(|r| (r.t_s, r.command_deg_s)).collect(),
        ));
    save_grid_png(path, &[grams, arm], 1, (1000, 900))
}

/// Writes `<dir>/traces/<id>.png` for every result that kept a trace; returns the paths.
pub fn save_traces(dir: &Path, results: &[PourResult]) -> Result<Vec<PathBuf>> {
    let traces = dir.join("traces");
    let mut out = Vec::new();
    for r in results.iter().filter(|r| r.trace.is_some()) {
        std::fs::create_dir_all(&traces)
            .with_context(|| format!("creating {}", traces.display()))?;
        let path = traces.join(format!("{}.png", r.case.id()));
        save_trace_png(&path, r).with_context(|| format!("writing {}", path.display()))?;
        out.push(path);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_seeds_fills_and_ids() {
        let g = GridConfig {
            fill_g: (100.0, 120.0),
            ..GridConfig::default()
        };
        let cases = g.cases().unwrap();
        assert_eq!(cases.len(), 200);
        assert_eq!(cases[0].id(), "water-50-1");
        for c in &cases {
            assert!(c.fill_g >= c.target_g + 20.0, "{c:?}");
            assert!(c.fill_g >= 100.0 && c.fill_g <= 145.0, "{c:?}");
        }
        let mut seeds: Vec<u64> = cases.iter().map(|c| c.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), 200, "every pour has its own seed");
        // A pour's seed does not depend on the rest of the grid.
        let one = GridConfig {
            substances: vec![Substance::Rice],
            targets_g: vec![100.0],
            repeats: 3,
            ..g.clone()
        };
        let c = &one.cases().unwrap()[2];
        let same = cases.iter().find(|x| x.id() == "rice-100-3").unwrap();
        assert_eq!(c, same);
        assert!(GridConfig {
            targets_g: vec![50.0, 50.0],
            ..g.clone()
        }
        .cases()
        .is_err());
    }

    #[test]
    fn traces_take_one_per_target_first() {
        let mut cases = GridConfig {
            substances: vec![Substance::Water, Substance::Oil],
            repeats: 3,
            ..GridConfig::default()
        }
        .cases()
        .unwrap();
        mark_traces(&mut cases, 5);
        let kept: Vec<String> = cases
            .iter()
            .filter(|c| c.keep_trace)
            .map(PourCase::id)
            .collect();
        assert_eq!(
            kept,
            [
                "water-50-1",
                "water-50-2",
                "water-75-1",
                "water-100-1",
                "water-125-1",
                "oil-50-1",
                "oil-50-2",
                "oil-75-1",
                "oil-100-1",
                "oil-125-1"
            ]
        );
        assert_eq!(fmt_g(72.5), "72.5");
    }
}
