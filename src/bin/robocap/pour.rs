//! `robocap pour`: one pour of a requested weight, on the lab's arm or on the virtual rig.

use crate::classify::print_report as print_grasp;
use crate::common::project_dir;
use crate::exit::{self, Exit};
use anyhow::{Context, Result};
use clap::Args;
use robocap::bc::BcModel;
use robocap::live::deploy::load_setup;
use robocap::live::grasp::{run_grasp, substance_to_pour, GraspJob, GraspSetup};
use robocap::live::refusal::Refused;
use robocap::live::session::{
    run_pour_with, CalibrationCheck, PourJob, PourPolicy, PourReport, PourSetup, PourStatus,
};
use robocap::pwp::PwpModel;
use robocap::rig::virtual_rig_setup;
use robocap::rig::{Rig, RigConfig, RigHandle, WorldSettings};
use robocap::sim::gripper::MAX_OPENING_MM;
use robocap_rt::{write_table, RtRequest};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

pub const ABOUT: &str =
    "Pour a requested weight: on the lab's arm (--config) or on the virtual rig";

pub const LONG_ABOUT: &str = "\
Pour a requested weight of a substance. The control thread runs every 10 ms on its own core:
it aligns both Teensys' samples into 10-electrode frames, runs the Poured Weight Predictor on
the last 0.1 s, adds a tenth of the window's grams to the estimate, and rotates back once the
estimate reaches the stop weight that the substance's overpour polynomial gives for the target
(calibration/owe-<substance>.toml). Any fault (a jaw silent for 50 ms, implausible counts, an
arm error or stall, a non-finite model output, Ctrl-C) rotates back or stops the arm and says
why. Every velocity command carries a 0.1 s duration, so a stalled robocap stops the arm.

Without --config it starts the virtual rig in-process (pty Teensys, pty scale, the simulated
xArm 7 on loopback TCP) and pours through the very same serial and TCP code, with the
virtual rig's own PWP and calibration (models/sim/pwp.safetensors, trained on simulated pours,
and calibration/sim). With --config robocap.toml it uses the lab's
devices; see docs/deployment.md for the file, udev names, real-time limits and cabling.

With --policy bc the paper's behaviour-cloning baseline decides instead: a network of the PWP's
shape reads the current window, the substance and the target, and the wrist rotates back once
its probability of 'rotate back now' exceeds 0.5 (--bc-model, default models/bc.safetensors;
trained with robocap-train bc). No PWP runs and no overpour calibration is needed.

It prints the target, the estimate at rotate-back, the scale's settled weight (and on the
simulator the true weight), the error, the outcome, and the loop's latency percentiles, and
writes the pour as a trial of a robocap-dataset/1 dataset (--out, default runs/) with a plot and
a JSON report under <out>/reports/. Once the pour has run, the outcome is printed whatever
could or could not be saved: what was not kept is listed (`not kept: ...`, `save_problems` in
the report) and the rest is kept. The exit code says how it ended (below).

Examples:
  robocap pour --target 100 --substance water
  robocap pour --target 60 --substance rice --seed 4 --out /tmp/pours
  robocap pour --target 100 --substance water --config robocap.toml
  robocap pour --target 75 --substance rice --policy bc
  robocap pour --target 80 --substance oil --rig-config faults.toml   # virtual rig with faults
  robocap pour --target 80 --substance oil --load 4   # with 4 busy threads competing";

#[derive(Debug, Args)]
pub struct PourArgs {
    /// Grams to pour (0 < G <= 10000). Negative numbers are taken as values, so `--target -5`
    /// is refused as a target, not as an unknown argument.
    #[arg(long, value_name = "G", allow_negative_numbers = true)]
    pub target: f64,
    /// What is in the container (a substance the PWP knows and calibration/ has a file for), or
    /// `auto`: close the gripper first, classify (as `robocap classify`), and pour the
    /// recognized substance; robocap refuses to pour when the classifier's probability for it
    /// is below the setup's classify.min_probability (default 0.9) or the PWP does not know it.
    #[arg(long, value_name = "S|auto")]
    pub substance: String,
    /// Virtual rig with --substance auto: what the container really holds (the rig starts
    /// with the gripper open around it; the classifier has to find out).
    #[arg(long, value_name = "S", default_value = "water")]
    pub rig_substance: String,
    /// With --substance auto: the least probability of the recognized substance that robocap
    /// pours on (default: the config's classify.min_probability, 0.9).
    #[arg(long, value_name = "P", value_parser = parse_probability)]
    pub min_probability: Option<f64>,
    /// The lab's robocap.toml (devices, real-time settings, model, calibration). Without it the
    /// pour runs on the virtual rig.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Where trials and reports go (default: the config's [output] dir, or runs/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Trial id (default pour-<substance>-<unix seconds>).
    #[arg(long)]
    pub id: Option<String>,
    /// Grams in the container (recorded; on the virtual rig, its fill).
    #[arg(long, value_name = "G")]
    pub fill: Option<f64>,
    /// Virtual rig: the simulator's seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Virtual rig: a rig TOML (faults, world), as `robocap rig --config` takes.
    #[arg(long, value_name = "FILE")]
    pub rig_config: Option<PathBuf>,
    /// Virtual rig: pin the control thread to this core (default: the last core).
    #[arg(long)]
    pub core: Option<usize>,
    /// Virtual rig: SCHED_FIFO priority of the control thread (0: none).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// What decides to rotate back: `owe` (the PWP's estimate against the overpour
    /// calibration's stop weight) or `bc` (the behaviour-cloning baseline).
    #[arg(long, value_enum, default_value_t = Policy::Owe)]
    pub policy: Policy,
    /// Busy threads at nice 0 (pinned round-robin over every core, the control thread's
    /// included) running for the whole pour: a lab PC busy with other work. 0: none.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub load: usize,
    /// The BC model for --policy bc (default models/bc.safetensors: here, or where robocap was
    /// built from).
    #[arg(long, value_name = "FILE")]
    pub bc_model: Option<PathBuf>,
    /// Pour even though the overpour calibration's [provenance] differs from this setup (another
    /// PWP, speed, container, fill or rig) or is missing. Without it robocap refuses before the
    /// arm moves and names what differs; with it the trial's meta.json records what differed
    /// (`calibration_check`).
    #[arg(long)]
    pub override_calibration: bool,
}

/// `--policy`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Policy {
    /// PWP + overpour calibration (RoboCAP).
    Owe,
    /// The behaviour-cloning baseline.
    Bc,
}

fn pour_policy(args: &PourArgs) -> Result<PourPolicy> {
    Ok(match args.policy {
        Policy::Owe => {
            anyhow::ensure!(args.bc_model.is_none(), "--bc-model is for --policy bc");
            PourPolicy::Owe
        }
        Policy::Bc => PourPolicy::Bc {
            model: match &args.bc_model {
                Some(p) => p.clone(),
                None => project_dir()?.join("models/bc.safetensors"),
            },
        },
    })
}

pub fn run(args: PourArgs) -> Result<()> {
    if let Some(problem) = super::common::target_problem("--target", args.target) {
        return Err(Refused::Target(problem).into());
    }
    let interrupt = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, interrupt.clone()).context("installing Ctrl-C")?;
    }
    let policy = pour_policy(&args)?;
    // Runs until the pour returns (dropped at the end of this function).
    let _load = start_load(args.load)?;
    let mut job = PourJob {
        target_g: args.target,
        substance: args.substance.clone(),
        fill_g: args.fill,
        id: args.id.clone(),
        stop_at_estimate_g: None,
    };
    let report = match &args.config {
        Some(path) => {
            let mut setup = load_setup(path)?;
            setup.calibration_check = calibration_check(&args);
            if let Some(out) = &args.out {
                setup.out_dir = out.clone();
            }
            if let Some(p) = args.min_probability {
                setup.classify.min_probability = p;
            }
            println!(
                "robocap pour: {} g of {} on the arm at {} (policy {})",
                args.target,
                substance_label(&args.substance),
                setup.devices.arm.command_addr,
                policy.name()
            );
            if job.substance == AUTO {
                job.substance = classify_first(&setup, &policy, &interrupt, None)?;
            }
            run_pour_with(&setup, &job, &policy, interrupt, None)?
        }
        None => pour_on_virtual_rig(&args, &mut job, &policy, interrupt)?,
    };
    print_report(&report);
    ending(&report)
}

/// The exit of a pour that ran: `Ok` when done and kept, an [`Exit`] with the code otherwise.
fn ending(r: &PourReport) -> Result<()> {
    let fault = r.fault.as_deref().unwrap_or("no fault recorded");
    let (code, message) = match r.status() {
        PourStatus::Done => return Ok(()),
        PourStatus::DoneIncomplete => (
            exit::INCOMPLETE,
            format!(
                "pour {} is done, but part of its record was not kept: {}",
                r.id,
                r.save_problems.join("; ")
            ),
        ),
        PourStatus::Aborted => (exit::ABORTED, format!("pour {} aborted: {fault}", r.id)),
        PourStatus::Refused => (exit::REFUSED, format!("pour {} refused: {fault}", r.id)),
    };
    Err(Exit::new(code, message).into())
}

/// `--substance auto`.
const AUTO: &str = "auto";

/// `--override-calibration`.
fn calibration_check(args: &PourArgs) -> CalibrationCheck {
    if args.override_calibration {
        CalibrationCheck::Override
    } else {
        CalibrationCheck::Enforce
    }
}

fn parse_probability(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(format!("`{s}`: expected a probability between 0 and 1")),
    }
}

/// The substance as the first line names it.
fn substance_label(substance: &str) -> &str {
    if substance == AUTO {
        "whatever the classifier finds"
    } else {
        substance
    }
}

/// Closes the gripper, classifies, and names the substance to pour, or refuses (an error that
/// says why). `truth` is the virtual rig's (container, substance).
fn classify_first(
    setup: &PourSetup,
    policy: &PourPolicy,
    interrupt: &AtomicBool,
    truth: Option<(&str, &str)>,
) -> Result<String> {
    let grasp = GraspSetup::new(
        setup.devices.clone(),
        setup.classify.model.clone(),
        setup.out_dir.join("grasps"),
    );
    println!("  classifying first (--substance auto):");
    let report = run_grasp(&grasp, &GraspJob::default(), interrupt)?;
    print_grasp(&report, truth);
    // The substances the stop rule's model was trained on.
    let known = match policy {
        PourPolicy::Owe => {
            PwpModel::load(&setup.model)
                .with_context(|| format!("loading {}", setup.model.display()))?
                .card
                .substances
        }
        PourPolicy::Bc { model } => {
            BcModel::load(model)
                .with_context(|| format!("loading {}", model.display()))?
                .card
                .substances
        }
        PourPolicy::Protocol(_) => anyhow::bail!("the training protocol pours what it is told"),
    };
    let substance = substance_to_pour(&report, &known, setup.classify.min_probability)?;
    println!(
        "  pouring {substance} ({:.1} % sure)",
        100.0 * report.substance_probability
    );
    Ok(substance)
}

fn pour_on_virtual_rig(
    args: &PourArgs,
    job: &mut PourJob,
    policy: &PourPolicy,
    interrupt: Arc<AtomicBool>,
) -> Result<PourReport> {
    let auto = job.substance == AUTO;
    let VirtualRig {
        rig,
        mut setup,
        container,
    } = start_virtual_rig(VirtualRigSpec {
        rig_config: load_rig_config(args.rig_config.as_deref())?,
        seed: args.seed,
        substance: if auto {
            args.rig_substance.clone()
        } else {
            args.substance.clone()
        },
        fill_g: args.fill,
        // To classify, the gripper starts open around the standing container.
        initial_opening_mm: auto.then_some(MAX_OPENING_MM),
        core: args.core,
        priority: args.priority,
        out: args.out.clone().unwrap_or("runs".into()),
    })?;
    if let Some(p) = args.min_probability {
        setup.classify.min_probability = p;
    }
    setup.calibration_check = calibration_check(args);
    // The rig knows its fill (nothing has left the container yet): the calibration's fills are
    // checked against it, and the trial records it.
    if job.fill_g.is_none() {
        let t = rig.truth();
        job.fill_g = Some(t.remaining_g + t.in_flight_g + t.poured_g);
    }
    println!(
        "robocap pour: {} g of {} on the virtual rig (teensy {} and {}, arm {}; policy {})",
        args.target,
        substance_label(&args.substance),
        rig.teensy_path(0).display(),
        rig.teensy_path(1).display(),
        rig.command_addr(),
        policy.name()
    );
    if auto {
        let container = container.as_deref().unwrap_or("pp");
        let classified = classify_first(
            &setup,
            policy,
            &interrupt,
            Some((container, &args.rig_substance)),
        );
        match classified {
            Ok(s) => job.substance = s,
            Err(e) => {
                rig.stop().context("stopping the virtual rig")?;
                return Err(e);
            }
        }
    }
    let truth = || {
        let t = rig.truth();
        t.poured_g + t.in_flight_g
    };
    let report = run_pour_with(&setup, job, policy, interrupt, Some(&truth));
    if let Err(e) = rig.stop() {
        // The pour's report matters more than the rig's shutdown.
        tracing::warn!("stopping the virtual rig: {e:#}");
    }
    report
}

/// What [`start_virtual_rig`] starts the virtual rig with (`robocap pour` without --config,
/// and `robocap soak` once per pour).
pub struct VirtualRigSpec {
    /// Faults and world settings (`--rig-config`); the fields below override its world.
    pub rig_config: RigConfig,
    /// The rig's and the world's seed.
    pub seed: u64,
    /// What the container really holds.
    pub substance: String,
    pub fill_g: Option<f64>,
    /// Gripper opening at the start (a grasp first); `None`: the config's, else closed.
    pub initial_opening_mm: Option<f64>,
    /// The control thread's core (default: the last) and SCHED_FIFO priority (0: none).
    pub core: Option<usize>,
    pub priority: i32,
    /// Where trials and reports go.
    pub out: PathBuf,
}

/// A started virtual rig and the pour setup that points at its devices.
pub struct VirtualRig {
    pub rig: RigHandle,
    pub setup: PourSetup,
    /// The world's container as configured (`None`: the simulator's default, pp).
    pub container: Option<String>,
}

/// A rig TOML (`--rig-config`), or the default rig.
pub fn load_rig_config(path: Option<&Path>) -> Result<RigConfig> {
    Ok(match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            RigConfig::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        }
        None => RigConfig::default(),
    })
}

/// Starts the virtual rig in-process with the shipped virtual-rig model and calibration, the
/// control thread's core kept for it (with 3 or more cores), and the real-time request.
pub fn start_virtual_rig(spec: VirtualRigSpec) -> Result<VirtualRig> {
    let mut cfg = spec.rig_config;
    cfg.seed = spec.seed;
    cfg.world = WorldSettings {
        substance: Some(spec.substance),
        fill_g: spec.fill_g.or(cfg.world.fill_g),
        seed: Some(spec.seed),
        initial_opening_mm: spec.initial_opening_mm.or(cfg.world.initial_opening_mm),
        ..cfg.world
    };
    let last_core = core_affinity::get_core_ids().and_then(|ids| ids.last().map(|c| c.id));
    let control_core = spec.core.or(last_core);
    // With cores to spare, the rig's and the I/O threads stay off the control thread's core
    // (as `isolcpus` keeps a lab PC's other work off it). On two cores that would crowd the
    // whole simulated rig and every reader onto one; there they share both.
    let cores = core_affinity::get_core_ids().map_or(0, |c| c.len());
    if let Some(c) = control_core.filter(|_| cores >= 3) {
        robocap_rt::keep_off_core(c);
    }
    let container = cfg.world.container.clone();
    let rig = Rig::start(cfg).context("starting the virtual rig")?;
    // The shipped model and calibration: here, or where robocap was built from.
    let project = project_dir()?;
    let mut setup = virtual_rig_setup(&rig, &project, spec.out);
    setup.realtime.rt = RtRequest {
        core: control_core,
        priority: (spec.priority > 0).then_some(spec.priority),
        lock_memory: true,
    };
    Ok(VirtualRig {
        rig,
        setup,
        container,
    })
}

/// `--load N`: N busy threads at nice 0 for as long as the value lives (`None` for 0).
pub fn start_load(threads: usize) -> Result<Option<robocap_rt::BusyLoad>> {
    if threads == 0 {
        return Ok(None);
    }
    let load = robocap_rt::BusyLoad::start(threads, 0).context("starting the busy load")?;
    eprintln!("  load: {threads} busy threads at nice 0 on every core");
    Ok(Some(load))
}

fn print_report(r: &PourReport) {
    if r.policy == "bc" {
        println!("  stop rule: the BC policy (rotate back when its probability exceeds 0.5)");
    } else {
        println!(
            "  stop weight {:.1} g{}",
            r.stop_weight_g,
            if r.stop_extrapolated {
                " (outside the calibration's fitted range)"
            } else {
                ""
            }
        );
    }
    for t in &r.transitions {
        println!("  {t}");
    }
    let g = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1} g"));
    println!(
        "  target {:.1} g | estimate at stop {} | scale {} | true {}",
        r.target_g,
        // The BC policy runs no PWP: it has no estimate.
        g(r.estimate_at_stop_g.filter(|_| r.policy != "bc")),
        g(r.measured_g),
        g(r.true_g)
    );
    if let Some(m) = r.measured_g {
        println!("  error {:+.1} g (scale - target)", m - r.target_g);
    }
    if let Some(t) = r.true_g {
        println!("  error {:+.1} g (true - target)", t - r.target_g);
    }
    match &r.fault {
        Some(f) => println!("  outcome: {} ({f})", r.outcome),
        None => println!("  outcome: {}", r.outcome),
    }
    let mut table = String::new();
    let _ = write_table(
        &mut table,
        &[
            ("wake-up lateness", &r.latency.wake_lateness),
            ("tick compute", &r.latency.compute),
            ("sample-to-command", &r.latency.sample_to_command),
            ("sample age", &r.sample_age),
            ("command-to-wire", &r.command_to_wire),
        ],
    );
    println!(
        "  loop: {} ticks, {} overruns, {} periods skipped",
        r.latency.ticks, r.latency.overruns, r.latency.skipped_periods
    );
    for line in table.lines() {
        println!("  {line}");
    }
    for line in r.realtime.to_string().lines() {
        println!("  {line}");
    }
    for g in &r.io_realtime {
        for line in g.grant.to_string().lines() {
            println!("  {}: {line}", g.thread);
        }
    }
    match &r.trial_dir {
        Some(trial) => println!("  trial  {}", trial.display()),
        None if r.save_problems.is_empty() => {
            println!("  no frame from both jaws was recorded: no trial written")
        }
        None => println!("  no trial written"),
    }
    if let Some(plot) = &r.plot {
        println!("  plot   {}", plot.display());
    }
    println!("  report {}", r.report.display());
    for p in &r.save_problems {
        println!("  not kept: {p}");
    }
}

#[cfg(test)]
mod tests {
    use super::PourArgs;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        pour: PourArgs,
    }

    #[test]
    fn a_negative_target_is_a_value_not_an_unknown_argument() {
        // Issue 15.6: clap said `unexpected argument '-5'`; now run() refuses it as a target.
        let cli = Cli::try_parse_from(["pour", "--target", "-5", "--substance", "water"])
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cli.pour.target, -5.0);
    }
}
