//! One live pour, end to end: the I/O threads, the control thread, the recorder, and what is
//! kept afterwards (a trial in the dataset layout, a plot, the latencies).
//!
//! ```text
//!  teensy reader ×2 ─ rtrb ─┐                          ┌─ rtrb ─▶ arm link (command + report threads) ─ TCP
//!                           ├─▶ control thread (pinned) ┤
//!  arm link events ─ rtrb ──┘                          └─ rtrb ─▶ recorder ◀─ rtrb ─ scale reader
//! ```
//!
//! [`run_pour`] sets the arm up (motion enable, mode 4, state 0) on the calling thread, starts
//! everything, waits for the pour to finish, and stops everything in the reverse order. The
//! same code runs against the lab's devices and against the virtual rig: only the paths and
//! addresses in [`Devices`] differ.

use super::record::{write_keeping_what_it_can, PourFacts};
use super::refusal::Refused;
use crate::dataset::{DatasetInfo, DatasetWriter, TrialKind};
use crate::feed::log::PourLog;
use crate::feed::realtime::{
    spawn_control_thread, LoopConfig, LoopCounters, LoopResult, LoopRings,
};
use crate::io::arm::{spawn_arm_link, ArmLinkConfig, ArmLinkReport, XarmClient};
use crate::io::reader::ThreadGrant;
use crate::io::scale_reader::{spawn_scale_reader, ScaleReaderConfig, ScaleReaderReport};
use crate::io::teensy_reader::{
    spawn_teensy_reader, TeensyFormat, TeensyReaderConfig, TeensyReaderReport,
};
use crate::io::ScaleSample;
use crate::pwp::{PwpModel, PwpPredictor};
use crate::stop::owe;
use crate::stop::protocol::{protocol_controller, ProtocolMotion};
use crate::stop::provenance::{self, Difference, PourConditions};
use anyhow::{Context, Result};
use robocap_controller::{ArmCommand, ArmEvent, JawSample};
use robocap_controller::{ControlConfig, Controller, Outcome, StopPlan, TickRecord};
use robocap_rt::{now_ns, LatencyHistogram, Percentiles, RtGrant, StatsSummary};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Where the devices are.
#[derive(Debug, Clone)]
pub struct Devices {
    /// Jaw 0's and jaw 1's Teensy.
    pub teensy: [PathBuf; 2],
    /// What both Teensys send: the authors' binary frames or text lines.
    pub teensy_format: TeensyFormat,
    /// The scale under the receiver (ground truth for the record, never for the stop).
    pub scale: Option<PathBuf>,
    /// Its baud rate (the HX711 sketch: 57600; a lab balance: its setting).
    pub scale_baud: u32,
    /// The arm's command and report ports, and the link's timing.
    pub arm: ArmLinkConfig,
}

/// Everything a pour needs besides its target.
#[derive(Debug, Clone)]
pub struct PourSetup {
    /// Serial paths and arm addresses.
    pub devices: Devices,
    /// Period, spin, core, priority, mlockall.
    pub realtime: LoopConfig,
    /// The PWP's weights (the card beside them).
    pub model: PathBuf,
    /// Folder of `owe-<substance>.toml`.
    pub calibration_dir: PathBuf,
    /// The container being poured from (kept in the trial).
    pub container: String,
    /// Speeds, limits and fault thresholds of the controller (`[control]`).
    pub control: ControlConfig,
    /// Where trials, plots and latency reports go (a robocap-dataset/1 pour dataset).
    pub out_dir: PathBuf,
    /// Classifying before pouring (`robocap classify`, `robocap pour --substance auto`).
    pub classify: ClassifySettings,
    /// The rig's name (robocap.toml `[rig] name`; the virtual rig's own): recorded with every
    /// pour and compared with a calibration's provenance.
    pub rig: Option<String>,
    /// Whether a calibration fitted for another setup is refused (the default) or used anyway.
    pub calibration_check: CalibrationCheck,
}

/// What a pour does with an overpour calibration whose provenance differs from its setup
/// ([`crate::stop::provenance`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum CalibrationCheck {
    /// Refuse before anything moves, naming what differs.
    #[default]
    Enforce,
    /// Pour anyway and record in the trial what differed (`robocap pour --override-calibration`).
    Override,
}

/// The classifier a setup uses, and how sure it must be before a pour acts on it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassifySettings {
    /// The classifier's weights (the card beside them).
    pub model: PathBuf,
    /// `pour --substance auto` refuses to pour when the recognized substance's probability
    /// (summed over containers) is below this.
    pub min_probability: f64,
}

impl Default for ClassifySettings {
    fn default() -> Self {
        ClassifySettings {
            model: CLASSIFIER_MODEL.into(),
            min_probability: 0.9,
        }
    }
}

/// The shipped classifier, relative to the project (trained on the simulated grasp set).
pub const CLASSIFIER_MODEL: &str = "models/classifier.safetensors";

/// One pour to make.
#[derive(Debug, Clone)]
pub struct PourJob {
    /// Grams to land in the receiver.
    pub target_g: f64,
    /// What is poured: picks the PWP's substance row and the overpour calibration.
    pub substance: String,
    /// Grams in the container, if known (kept in the trial).
    pub fill_g: Option<f64>,
    /// Trial id; `None`: `pour-<substance>-<unix seconds>`.
    pub id: Option<String>,
    /// Rotate back at this estimate instead of the calibration's stop weight (uncorrected
    /// pours for an overpour fit, benchmarks).
    pub stop_at_estimate_g: Option<f64>,
}

/// How a pour decides to rotate back.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum PourPolicy {
    /// The PWP's estimate against the stop weight of the substance's overpour calibration.
    #[default]
    Owe,
    /// The behaviour-cloning baseline (`crate::bc`): this model (safetensors, card beside it)
    /// on the current window; no PWP runs and no calibration is read.
    Bc {
        /// The BC weight file.
        model: PathBuf,
    },
    /// The paper's training protocol (`robocap record`): tilt to the largest angle, hold,
    /// rotate back; nothing decides and no model runs.
    Protocol(ProtocolMotion),
}

impl PourPolicy {
    /// `owe`, `bc` or `protocol`.
    pub fn name(&self) -> &'static str {
        match self {
            PourPolicy::Owe => "owe",
            PourPolicy::Bc { .. } => "bc",
            PourPolicy::Protocol(_) => "protocol",
        }
    }
}

/// What a pour did.
#[derive(Debug, Clone, Serialize)]
pub struct PourReport {
    /// The trial id (also the report's and plot's file stem).
    pub id: String,
    /// The stop rule: `owe` or `bc`.
    pub policy: String,
    /// The substance poured.
    pub substance: String,
    /// Requested grams.
    pub target_g: f64,
    /// The estimate at which rotate-back was to begin, g (the target itself under `bc`).
    pub stop_weight_g: f64,
    /// Whether the stop weight lay outside the calibration's fitted range (but near enough to
    /// be used).
    pub stop_extrapolated: bool,
    /// The phase the pour ended in (`done`, `aborted`, ...), as [`robocap_controller::Phase::name`].
    pub outcome: String,
    /// The fault that aborted or refused the pour, as displayed; `None` when it finished.
    pub fault: Option<String>,
    /// Every phase transition of the controller, in order, as displayed.
    pub transitions: Vec<String>,
    /// The PWP's estimate when rotate-back began, g; `None` if it never began.
    pub estimate_at_stop_g: Option<f64>,
    /// The flow the controller saw when rotate-back began (its estimate's rise over the last
    /// 0.2 s), g/s; `None` if it never began.
    pub flow_at_stop_g_s: Option<f64>,
    /// The scale's settled reading, g.
    pub measured_g: Option<f64>,
    /// On the simulator: the true grams poured.
    pub true_g: Option<f64>,
    /// The control loop's ticks, overruns and latency percentiles (wake-up lateness, compute,
    /// tick start to command queued).
    pub latency: StatsSummary,
    /// Age of each capacitance sample when the tick that used it woke (received to tick start).
    pub sample_age: Percentiles,
    /// Command issued by a tick to command written to the arm's socket.
    pub command_to_wire: Percentiles,
    /// What the control thread asked of the OS (core, `SCHED_FIFO`, mlockall) and was granted.
    pub realtime: RtGrant,
    /// What each I/O thread (the Teensy and scale readers, the arm link's command and report
    /// threads) asked of the OS (`SCHED_FIFO` [`robocap_rt::IO_PRIORITY`], below the control
    /// thread's) and was granted.
    pub io_realtime: Vec<ThreadGrant>,
    /// Each Teensy reader's device, format and counters at the end, jaw 0 then jaw 1.
    pub teensy: Vec<TeensyReaderReport>,
    /// The scale reader's device, baud rate and counters; `None` without a scale.
    pub scale: Option<ScaleReaderReport>,
    /// The arm link's ports, counters, and whether the final zero velocity was acknowledged.
    pub arm: ArmLinkReport,
    /// What the loop could not pass on: `{"samples", "events", "commands", "telemetry"}`
    /// counts of [`LoopCounters`].
    pub loop_drops: serde_json::Value,
    /// The trial and its plot; `None` when not one frame was recorded (nothing to keep).
    pub trial_dir: Option<PathBuf>,
    /// The pour's plot (`reports/<id>.png`); `None` when not drawn.
    pub plot: Option<PathBuf>,
    /// Where this report is written as JSON (`reports/<id>.json`).
    pub report: PathBuf,
    /// What of the pour's record could not be kept, and why (a series the dataset writer
    /// refused, a plot that could not be drawn, a file that could not be written); empty when
    /// everything was kept. The pour's outcome does not depend on it.
    pub save_problems: Vec<String>,
    /// The latency histograms themselves, for plots (not in the JSON).
    #[serde(skip)]
    pub histograms: Option<LoopHistograms>,
    /// The stop plan the controller ran with (not in the JSON).
    #[serde(skip)]
    pub plan: Option<StopPlan>,
    /// The controller's outcome, typed (not in the JSON); [`PourReport::status`] reads it.
    #[serde(skip)]
    pub outcome_detail: Option<Outcome>,
}

/// How a pour ended, for a caller that acts on it (a script, `robocap pour`'s exit code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PourStatus {
    /// Rotated back on its stop rule (or at the tilt or time limit) and settled; everything kept.
    Done,
    /// Done, but part of the record could not be kept (see [`PourReport::save_problems`]).
    DoneIncomplete,
    /// A fault (or Ctrl-C) ended it after it started: rotated back or stopped safely.
    Aborted,
    /// The controller refused to start it before the wrist moved (not upright, devices not
    /// ready): [`Fault::is_refusal`](robocap_controller::Fault::is_refusal).
    Refused,
}

impl PourReport {
    /// How the pour ended.
    pub fn status(&self) -> PourStatus {
        let fault = self.outcome_detail.as_ref().and_then(|o| o.fault);
        if fault.is_some_and(|f| f.is_refusal()) {
            PourStatus::Refused
        } else if self.outcome != robocap_controller::Phase::Done.name() {
            PourStatus::Aborted
        } else if self.save_problems.is_empty() {
            PourStatus::Done
        } else {
            PourStatus::DoneIncomplete
        }
    }
}

/// The loop's latency histograms themselves (for plots).
#[derive(Debug, Clone)]
pub struct LoopHistograms {
    /// Wake-up lateness, woke - deadline.
    pub lateness: LatencyHistogram,
    /// Tick compute time.
    pub compute: LatencyHistogram,
    /// Tick start to its command pushed into the arm's ring.
    pub sample_to_command: LatencyHistogram,
    /// Sample received to the tick that used it woke.
    pub sample_age: LatencyHistogram,
    /// Command issued to command written to the arm's socket.
    pub command_to_wire: LatencyHistogram,
}

/// Ring capacities: a few seconds of each stream, so a slow consumer is absorbed, not felt.
const JAW_RING: usize = 256;
const SCALE_RING: usize = 256;
const COMMAND_RING: usize = 64;
const EVENT_RING: usize = 1024;
const TELEMETRY_RING: usize = 8192;
/// How often the recorder empties its rings.
const RECORDER_EVERY: Duration = Duration::from_millis(20);
/// After the loop, how long arm events are still listened to (an error code polled just after
/// an unexpected stop).
const AFTER_LOOP_LISTEN: Duration = Duration::from_millis(250);

/// A controller built for one pour, and what the trial records of how it was built.
pub struct BuiltController {
    /// The controller, ready for the loop.
    pub controller: Controller,
    /// The stop plan it acts on.
    pub plan: StopPlan,
    /// The setup the overpour depends on (OWE pours only), kept in `meta.json`'s `setup`.
    pub conditions: Option<PourConditions>,
    /// How the calibration's provenance compared with the setup (OWE pours with a
    /// calibration), kept in `meta.json`'s `calibration_check`.
    pub calibration_check: Option<serde_json::Value>,
}

/// Builds the controller: model, substance row, calibration, stop plan.
pub fn build_controller(setup: &PourSetup, job: &PourJob) -> Result<BuiltController> {
    build_controller_with(setup, job, &PourPolicy::Owe)
}

/// [`build_controller`] with the stop rule `policy`.
pub fn build_controller_with(
    setup: &PourSetup,
    job: &PourJob,
    policy: &PourPolicy,
) -> Result<BuiltController> {
    if let PourPolicy::Protocol(motion) = policy {
        let fill_g = job.fill_g.unwrap_or(job.target_g);
        let controller = protocol_controller(motion, &setup.control, fill_g)
            .context("the training protocol's settings")?;
        return Ok(BuiltController {
            controller,
            plan: StopPlan::at_target(fill_g),
            conditions: None,
            calibration_check: None,
        });
    }
    if let PourPolicy::Bc { model } = policy {
        anyhow::ensure!(
            job.stop_at_estimate_g.is_none(),
            "a stop at a given estimate is the OWE rule's; the BC policy decides by itself"
        );
        let bc_model = crate::bc::BcModel::load(model)
            .with_context(|| format!("loading the BC model {}", model.display()))?;
        let controller = crate::stop::bc_controller(
            &bc_model,
            &job.substance,
            job.target_g,
            setup.control.clone(),
        )
        .with_context(|| format!("the BC model {}", model.display()))?;
        return Ok(BuiltController {
            controller,
            plan: StopPlan::at_target(job.target_g),
            conditions: None,
            calibration_check: None,
        });
    }
    let model = PwpModel::load(&setup.model)
        .with_context(|| format!("loading the PWP {}", setup.model.display()))?;
    let unknown = || Refused::UnknownSubstance {
        what: "PWP",
        model: setup.model.clone(),
        substance: job.substance.clone(),
        known: model.card.substances.clone(),
    };
    let row = model
        .card
        .substance_row(&job.substance)
        .ok_or_else(unknown)?;
    let sha = provenance::pwp_identity(&setup.model, &model.card)
        .with_context(|| format!("reading the PWP {}", setup.model.display()))?;
    let conditions = PourConditions::new(sha, &setup.control, setup.rig.clone());
    let Some(stop_at) = job.stop_at_estimate_g else {
        let cal = owe::load_for(&setup.calibration_dir, &job.substance)
            .map_err(refused_by_calibration)?;
        let path = owe::calibration_path(&setup.calibration_dir, &job.substance);
        let check = check_calibration(&cal, &path, &conditions, setup, job)?;
        let plan = cal.plan(job.target_g).map_err(refused_by_calibration)?;
        // A flow-aware calibration moves the stop weight with the flow it sees.
        let controller = crate::stop::owe_controller_with(
            setup.control.clone(),
            plan,
            &cal,
            PwpPredictor::new(model, 1),
            row,
        )?;
        return Ok(BuiltController {
            controller,
            plan,
            conditions: Some(conditions),
            calibration_check: Some(check),
        });
    };
    // A stop at a given estimate: uncorrected, whatever the flow (an OWE collection).
    let mut plan = owe::OweCalibration::new(&job.substance, [0.0; 3])
        .plan(stop_at)
        .map_err(refused_by_calibration)?;
    plan.target_g = job.target_g;
    let controller = crate::stop::owe_controller(
        setup.control.clone(),
        plan,
        PwpPredictor::new(model, 1),
        row,
    )?;
    Ok(BuiltController {
        controller,
        plan,
        conditions: Some(conditions),
        calibration_check: None,
    })
}

/// The training protocol's motion as `meta.json` keeps it.
pub fn protocol_json(m: &ProtocolMotion) -> serde_json::Value {
    json!({
        "forward_deg_s": m.forward_deg_s,
        "max_angle_deg": m.max_angle_deg,
        "hold_s": m.hold_s,
        "back_deg_s": m.back_deg_s,
    })
}

/// Compares the calibration's provenance with the pour's setup: a refusal naming every
/// difference, unless the setup overrides the check; what was found, for the trial.
fn check_calibration(
    cal: &owe::OweCalibration,
    path: &Path,
    conditions: &PourConditions,
    setup: &PourSetup,
    job: &PourJob,
) -> Result<serde_json::Value> {
    let (differences, unchecked) = match &cal.provenance {
        Some(p) => (
            p.differences(conditions, &setup.container, job.fill_g),
            p.unchecked(job.fill_g),
        ),
        None => (
            vec![Difference {
                part: "provenance",
                fitted: "nothing recorded (no [provenance] table)".into(),
                here: "no way to tell whether it fits".into(),
            }],
            Vec::new(),
        ),
    };
    for u in &unchecked {
        tracing::warn!("{}: not checked: {u}", path.display());
    }
    let status = match (differences.is_empty(), setup.calibration_check) {
        (true, _) => "matched",
        (false, CalibrationCheck::Override) => {
            for d in &differences {
                tracing::warn!("{}: overridden: {d}", path.display());
            }
            "overridden"
        }
        (false, CalibrationCheck::Enforce) => {
            return Err(Refused::CalibrationMismatch {
                path: path.to_owned(),
                differences,
            }
            .into())
        }
    };
    Ok(json!({
        "status": status,
        "calibration": path.display().to_string(),
        "differences": differences.iter().map(ToString::to_string).collect::<Vec<_>>(),
        "unchecked": unchecked,
    }))
}

/// A calibration error as a refusal when it is one (no calibration for the substance, no stop
/// weight for the target), as a set-up error otherwise (a damaged file).
fn refused_by_calibration(e: owe::OweError) -> anyhow::Error {
    match Refused::calibration(e) {
        Ok(r) => r.into(),
        Err(e) => e.into(),
    }
}

/// The scale reader's configuration for `devices`, if there is a scale: its path and baud
/// rate (`[devices] scale_baud`).
pub fn scale_reader_config(devices: &Devices) -> Option<ScaleReaderConfig> {
    devices.scale.as_ref().map(|path| {
        let mut cfg = ScaleReaderConfig::new(path.clone());
        cfg.baud = devices.scale_baud;
        cfg
    })
}

/// The recorder thread: empties the telemetry and scale rings into a [`PourLog`] until
/// `stop`, placing scale readings on the ticks' clock.
fn spawn_recorder(
    mut telemetry: rtrb::Consumer<TickRecord>,
    mut scale: Option<rtrb::Consumer<ScaleSample>>,
    stop: Arc<AtomicBool>,
    expected_s: f64,
) -> std::io::Result<std::thread::JoinHandle<PourLog>> {
    std::thread::Builder::new()
        .name("robocap-recorder".into())
        .spawn(move || {
            let mut log = PourLog::with_capacity_s(expected_s);
            // Scale readings wait here until the first tick fixes the clock's origin.
            let mut early: Vec<ScaleSample> = Vec::new();
            let mut origin_ns: Option<u64> = None;
            loop {
                let last_round = stop.load(Ordering::Acquire);
                while let Ok(r) = telemetry.pop() {
                    origin_ns.get_or_insert(r.at_ns - (r.t_s * 1e9) as u64);
                    log.ticks.push(r);
                }
                if let Some(ring) = scale.as_mut() {
                    while let Ok(s) = ring.pop() {
                        early.push(s);
                    }
                }
                if let Some(t0) = origin_ns {
                    for s in early.drain(..) {
                        let t = (s.received_ns as f64 - t0 as f64) * 1e-9;
                        log.scale.push((t, s.grams));
                    }
                }
                if last_round {
                    return log;
                }
                std::thread::sleep(RECORDER_EVERY);
            }
        })
}

/// A fresh trial id.
fn default_id(substance: &str) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("pour-{substance}-{secs}")
}

/// Runs one pour; see the module documentation. `truth` (the simulator's) gives the true
/// grams poured at the end. `interrupt` set (Ctrl-C) makes the pour rotate back and abort.
pub fn run_pour(
    setup: &PourSetup,
    job: &PourJob,
    interrupt: Arc<AtomicBool>,
    truth: Option<&dyn Fn() -> f64>,
) -> Result<PourReport> {
    run_pour_with(setup, job, &PourPolicy::Owe, interrupt, truth)
}

/// [`run_pour`] with the stop rule `policy` (`robocap pour --policy bc`).
pub fn run_pour_with(
    setup: &PourSetup,
    job: &PourJob,
    policy: &PourPolicy,
    interrupt: Arc<AtomicBool>,
    truth: Option<&dyn Fn() -> f64>,
) -> Result<PourReport> {
    let BuiltController {
        controller,
        plan,
        conditions,
        calibration_check,
    } = build_controller_with(setup, job, policy)?;
    let id = job.id.clone().unwrap_or_else(|| default_id(&job.substance));
    // An existing dataset is checked now (the id must be free); a new one is created only once
    // the devices are up, so that a pour that cannot start leaves no empty dataset behind.
    if setup.out_dir.join("dataset.json").exists()
        && open_dataset(&setup.out_dir, TrialKind::Pour)?.contains(&id)
    {
        return Err(Refused::IdTaken {
            dir: setup.out_dir.clone(),
            id,
        }
        .into());
    }

    // The arm first: if it cannot be made ready, nothing else starts.
    let arm_cfg = setup.devices.arm;
    let mut client = XarmClient::connect(arm_cfg.command_addr, arm_cfg.io_timeout)?;
    client.prepare_for_velocity()?;

    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::<ArmCommand>::new(COMMAND_RING);
    let (ev_tx, ev_rx) = crossbeam_channel::bounded::<ArmEvent>(EVENT_RING);
    let (tel_tx, tel_rx) = rtrb::RingBuffer::<TickRecord>::new(TELEMETRY_RING);
    let io_stop = Arc::new(AtomicBool::new(false));
    let arm_stop = Arc::new(AtomicBool::new(false));
    let recorder_stop = Arc::new(AtomicBool::new(false));

    let arm = spawn_arm_link(arm_cfg, client, cmd_rx, ev_tx, arm_stop)?;
    let mut jaw_rx = Vec::new();
    let mut readers = Vec::new();
    for (jaw, path) in setup.devices.teensy.iter().enumerate() {
        let (tx, rx) = rtrb::RingBuffer::<JawSample>::new(JAW_RING);
        let mut cfg = TeensyReaderConfig::new(jaw as u8, path.clone());
        cfg.format = setup.devices.teensy_format;
        readers.push(spawn_teensy_reader(cfg, tx, io_stop.clone())?);
        jaw_rx.push(rx);
    }
    let (scale_reader, scale_rx) = match scale_reader_config(&setup.devices) {
        Some(cfg) => {
            let (tx, rx) = rtrb::RingBuffer::<ScaleSample>::new(SCALE_RING);
            let reader = spawn_scale_reader(cfg, tx, io_stop.clone())?;
            (Some(reader), Some(rx))
        }
        None => (None, None),
    };
    let mut writer = open_dataset(&setup.out_dir, TrialKind::Pour)?;
    let expected_s = setup.control.pour_time_limit_s + setup.control.settle_s + 20.0;
    let recorder = spawn_recorder(tel_rx, scale_rx, recorder_stop.clone(), expected_s)?;

    let jaw1 = jaw_rx.pop().expect("two jaws");
    let jaw0 = jaw_rx.pop().expect("two jaws");
    let rings = LoopRings {
        jaws: [jaw0, jaw1],
        arm_events: ev_rx,
        commands: cmd_tx,
        telemetry: tel_tx,
    };
    let counters = Arc::new(LoopCounters::default());
    let control = spawn_control_thread(
        controller,
        rings,
        setup.realtime,
        interrupt,
        counters.clone(),
    )?;
    let joined = control.join();

    // Whatever happened in the loop, stop the I/O and keep what was recorded.
    let mut result: Option<LoopResult> = joined.ok();
    if let Some(r) = result.as_mut() {
        let until = now_ns() + AFTER_LOOP_LISTEN.as_nanos() as u64;
        while now_ns() < until {
            let mut events = Vec::new();
            while let Ok(e) = r.rings.arm_events.try_recv() {
                events.push(e);
            }
            r.controller.observe_arm(&events);
            std::thread::sleep(Duration::from_millis(10));
        }
        r.outcome = r.controller.outcome();
    }
    // Every I/O thread asked for its priority first thing; by now each has its answer.
    let mut io_realtime = Vec::new();
    io_realtime.extend(readers.iter().filter_map(|r| r.grant()));
    io_realtime.extend(scale_reader.as_ref().and_then(|r| r.grant()));
    io_realtime.extend(arm.grants());
    let arm_report = arm.stop_and_join();
    io_stop.store(true, Ordering::Release);
    let teensy: Vec<TeensyReaderReport> = readers.into_iter().map(|r| r.stop_and_join()).collect();
    let scale = scale_reader.map(|r| r.stop_and_join());
    recorder_stop.store(true, Ordering::Release);
    // From here on the pour has run: whatever cannot be kept is said in the report, which is
    // returned in every case but a panicked control thread.
    let mut save_problems: Vec<String> = Vec::new();
    let log = recorder.join().unwrap_or_else(|_| {
        save_problems.push("the recorder thread panicked: no tick or reading was kept".into());
        PourLog::default()
    });
    let true_g = truth.map(|f| f());

    let Some(result) = result else {
        // The control thread panicked: keep the record, then say so. The arm stops by itself
        // (every command carries a short duration) and the link sent a zero velocity.
        let dir = write_partial(&mut writer, &log, &id, job, setup, true_g)?;
        anyhow::bail!(
            "the control thread panicked; the arm was stopped and the trial kept in {}",
            dir.display()
        );
    };

    let outcome = result.outcome;
    let measured_g = log.settled_scale_g();
    let summary = result.stats.summary();
    let mut extra = serde_json::Map::new();
    extra.insert("policy".into(), json!(policy.name()));
    match policy {
        PourPolicy::Owe => {
            extra.insert("model".into(), json!(setup.model.display().to_string()));
            extra.insert(
                "calibration".into(),
                json!(
                    owe::calibration_path(&setup.calibration_dir, &job.substance)
                        .display()
                        .to_string()
                ),
            );
        }
        PourPolicy::Bc { model } => {
            extra.insert("model".into(), json!(model.display().to_string()));
        }
        PourPolicy::Protocol(motion) => {
            extra.insert("protocol".into(), protocol_json(motion));
        }
    }
    if let Some(c) = &conditions {
        extra.insert(provenance::SETUP_KEY.into(), c.to_json());
    }
    if let Some(check) = calibration_check {
        extra.insert("calibration_check".into(), check);
    }
    extra.insert(
        "latency".into(),
        serde_json::to_value(summary).unwrap_or_default(),
    );
    let facts = PourFacts {
        substance: job.substance.clone(),
        container: setup.container.clone(),
        fill_g: job.fill_g,
        outcome,
        measured_g,
        true_g,
        extra,
    };
    let reports = writer.root().join("reports");
    if let Err(e) = std::fs::create_dir_all(&reports) {
        save_problems.push(format!("creating {}: {e}", reports.display()));
    }
    let (trial_dir, plot) = if log.has_frames() {
        let kept = write_keeping_what_it_can(&mut writer, log.to_trial(&id, &facts));
        save_problems.extend(kept.problems);
        let plot = reports.join(format!("{id}.png"));
        let title = format!(
            "{}: {} g of {} ({})",
            id,
            plan.target_g,
            job.substance,
            outcome.phase.name()
        );
        let plot = match log.save_plot(&plot, &title, &outcome) {
            Ok(()) => Some(plot),
            Err(e) => {
                save_problems.push(format!("the plot {}: {e:#}", plot.display()));
                None
            }
        };
        (kept.dir, plot)
    } else {
        // Not one frame from both jaws: a trial needs capacitance, so only the report is kept.
        (None, None)
    };

    let mut report = PourReport {
        id: id.clone(),
        policy: policy.name().into(),
        substance: job.substance.clone(),
        target_g: plan.target_g,
        stop_weight_g: plan.stop_weight_g,
        stop_extrapolated: plan.extrapolated,
        outcome: outcome.phase.name().into(),
        fault: outcome.fault.map(|f| f.to_string()),
        transitions: result
            .controller
            .transitions()
            .iter()
            .map(|t| t.to_string())
            .collect(),
        estimate_at_stop_g: outcome.estimate_at_stop_g,
        flow_at_stop_g_s: outcome.flow_at_stop_g_s,
        measured_g,
        true_g,
        latency: summary,
        sample_age: result.sample_age.percentiles(),
        command_to_wire: result.command_to_wire.percentiles(),
        realtime: result.grant.clone(),
        io_realtime,
        teensy,
        scale,
        arm: arm_report,
        loop_drops: json!({
            "samples": counters.samples_dropped.get(),
            "events": counters.events_dropped.get(),
            "commands": counters.commands_dropped.get(),
            "telemetry": counters.telemetry_dropped.get(),
        }),
        trial_dir,
        plot,
        report: reports.join(format!("{id}.json")),
        histograms: Some(LoopHistograms {
            lateness: result.stats.lateness().clone(),
            compute: result.stats.compute().clone(),
            sample_to_command: result.stats.sample_to_command().clone(),
            sample_age: result.sample_age.clone(),
            command_to_wire: result.command_to_wire.clone(),
        }),
        plan: Some(plan),
        outcome_detail: Some(outcome),
        save_problems,
    };
    let written = serde_json::to_string_pretty(&report)
        .map_err(std::io::Error::other)
        .and_then(|text| crate::output::write_atomic(&report.report, text));
    if let Err(e) = written {
        report
            .save_problems
            .push(format!("writing {}: {e}", report.report.display()));
    }
    for p in &report.save_problems {
        tracing::warn!("pour {}: {p}", report.id);
    }
    Ok(report)
}

/// Opens (or creates) the pour dataset the trials go to.
/// Opens the dataset of `kind` at `dir`, creating it if missing; one of another kind is an
/// error that says so (pours and grasps go to different datasets).
pub(crate) fn open_dataset(dir: &Path, kind: TrialKind) -> Result<DatasetWriter> {
    if dir.join("dataset.json").exists() {
        let w = DatasetWriter::open_existing(dir)?;
        anyhow::ensure!(
            w.info().kind == kind,
            "{} holds a dataset of {:?} trials, not {kind:?}; give another output folder",
            dir.display(),
            w.info().kind
        );
        Ok(w)
    } else {
        Ok(DatasetWriter::create(dir, &DatasetInfo::new(kind))?)
    }
}

/// Keeps what was recorded when the loop did not return normally.
fn write_partial(
    writer: &mut DatasetWriter,
    log: &PourLog,
    id: &str,
    job: &PourJob,
    setup: &PourSetup,
    true_g: Option<f64>,
) -> Result<PathBuf> {
    let last = log.ticks.last();
    let outcome = Outcome {
        phase: last.map_or(robocap_controller::Phase::Ready, |r| r.phase),
        fault: None,
        plan: StopPlan {
            target_g: job.target_g,
            stop_weight_g: last.map_or(f64::NAN, |r| r.stop_weight_g),
            expected_overpour_g: f64::NAN,
            extrapolated: false,
        },
        estimate_at_stop_g: None,
        flow_at_stop_g_s: None,
        stop_s: None,
        final_estimate_g: last.map_or(0.0, |r| r.estimate_g),
        arm_error: 0,
        ticks: log.ticks.len() as u64,
        jaws: Default::default(),
        lagging_ticks: 0,
        max_lag_ms: 0.0,
        late_fault: None,
    };
    let mut extra = serde_json::Map::new();
    extra.insert("control_thread".into(), json!("panicked"));
    let facts = PourFacts {
        substance: job.substance.clone(),
        container: setup.container.clone(),
        fill_g: job.fill_g,
        outcome,
        measured_g: log.settled_scale_g(),
        true_g,
        extra,
    };
    anyhow::ensure!(
        log.has_frames(),
        "not one frame was recorded, so there is no trial to keep"
    );
    writer.write_trial(&log.to_trial(id, &facts))?;
    Ok(writer.root().join("trials").join(id))
}
