//! `robocap classify`: one live grasp, classified (robocap::live::grasp).

use crate::common::project_dir;
use anyhow::{Context, Result};
use clap::Args;
use robocap::live::deploy::load_setup;
use robocap::live::grasp::{run_grasp, GraspJob, GraspReport, GraspSetup};
use robocap::live::session::PourSetup;
use robocap::rig::virtual_rig_setup;
use robocap::rig::{Rig, RigConfig, RigHandle, WorldSettings};
use robocap::sim::gripper::MAX_OPENING_MM;
use robocap::sim::{Container, Substance, WorldConfig};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

pub const ABOUT: &str =
    "Close the gripper on a container and name its material and contents (81 classes)";

pub const LONG_ABOUT: &str = "\
Close the gripper on a container and name its material and contents.

robocap opens the gripper if it is not open (the container stands between the jaws), closes it
through the arm's gripper commands, records both jaws' 10 capacitance signals for the 2 s the
closing takes (200 samples at 100 Hz, each jaw's samples from the close command on), and runs
the classifier (RoboCAP's residual MLP, models/classifier.safetensors, trained on the simulated
9 x 9 grasp set: docs/classify.md) on them. It prints the five most probable container and
substance combinations with their probabilities, the most probable container and substance
(each summed over the other), and keeps the closing as a trial of a robocap-dataset/1 grasp
dataset (--out, default runs/grasps). The gripper stays closed, holding the container.

The trial's labels are --container/--substance when given (recording a labelled set for
training), else the prediction's, marked label_source = \"predicted\" in meta.json.

Without --config the grasp runs on the virtual rig, started in-process with the gripper open
and --rig-container holding --rig-substance (the truth, which the output compares with).
With --config robocap.toml it uses the lab's Teensys and arm (docs/deployment.md; the
[classify] section names the model).

Examples:
  robocap classify
  robocap classify --rig-container glass --rig-substance rice
  robocap classify --config robocap.toml --container glass --substance rice --out runs/grasps";

#[derive(Debug, Args)]
pub struct ClassifyArgs {
    /// The lab's robocap.toml. Without it the grasp runs on the virtual rig.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The classifier (default: the config's [classify] model, or models/classifier.safetensors).
    #[arg(long, value_name = "M")]
    pub model: Option<PathBuf>,
    /// The grasp dataset the closing is kept in (default: <output dir>/grasps).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Trial id (default grasp-<unix seconds>).
    #[arg(long)]
    pub id: Option<String>,
    /// The container really gripped, if known: the trial's label.
    #[arg(long)]
    pub container: Option<String>,
    /// The substance really in it, if known: the trial's label.
    #[arg(long)]
    pub substance: Option<String>,
    /// Virtual rig: the container standing between the jaws.
    #[arg(long, default_value = "pp")]
    pub rig_container: String,
    /// Virtual rig: what is in it.
    #[arg(long, default_value = "water")]
    pub rig_substance: String,
    /// Virtual rig: grams in it (default: half the container's volume, as the grasp set).
    #[arg(long, value_name = "G")]
    pub rig_fill: Option<f64>,
    /// Virtual rig: the recording day of the simulated boards.
    #[arg(long, default_value_t = 0)]
    pub rig_day: u32,
    /// Virtual rig: the simulator's seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: ClassifyArgs) -> Result<()> {
    let interrupt = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, interrupt.clone()).context("installing Ctrl-C")?;
    }
    let job = GraspJob {
        id: args.id.clone(),
        container: args.container.clone(),
        substance: args.substance.clone(),
    };
    match &args.config {
        Some(path) => {
            let setup = load_setup(path)?;
            let grasp = grasp_setup(&setup, &args);
            println!(
                "robocap classify: closing the gripper of the arm at {}",
                setup.devices.arm.command_addr
            );
            let report = run_grasp(&grasp, &job, &interrupt)?;
            print_report(&report, None);
        }
        None => {
            let rig = start_grasp_rig(
                &args.rig_container,
                &args.rig_substance,
                args.rig_fill,
                args.rig_day,
                args.seed,
            )?;
            let setup = virtual_rig_setup(&rig, &project_dir()?, "runs".into());
            let grasp = grasp_setup(&setup, &args);
            println!(
                "robocap classify: closing the gripper on the virtual rig ({} with {}; teensy {} and {}, arm {})",
                args.rig_container,
                args.rig_substance,
                rig.teensy_path(0).display(),
                rig.teensy_path(1).display(),
                rig.command_addr()
            );
            let report = run_grasp(&grasp, &job, &interrupt);
            rig.stop().context("stopping the virtual rig")?;
            print_report(&report?, Some((&args.rig_container, &args.rig_substance)));
        }
    }
    Ok(())
}

/// The grasp setup of a pour setup: its devices, its classifier unless --model, and the
/// grasp dataset beside its pours unless --out.
pub fn grasp_setup(setup: &PourSetup, args: &ClassifyArgs) -> GraspSetup {
    GraspSetup::new(
        setup.devices.clone(),
        args.model.clone().unwrap_or(setup.classify.model.clone()),
        args.out.clone().unwrap_or(setup.out_dir.join("grasps")),
    )
}

/// A virtual rig whose gripper starts fully open around `container` holding `substance`:
/// `fill_g` grams, by default half the container's volume (as the simulated grasp set).
pub fn start_grasp_rig(
    container: &str,
    substance: &str,
    fill_g: Option<f64>,
    day: u32,
    seed: u64,
) -> Result<RigHandle> {
    let c: Container = container.parse()?;
    let s: Substance = substance.parse()?;
    let fill = fill_g.unwrap_or_else(|| {
        0.5 * WorldConfig {
            container: c,
            substance: s,
            ..WorldConfig::default()
        }
        .capacity_g()
    });
    let cfg = RigConfig {
        seed,
        world: WorldSettings {
            container: Some(container.into()),
            substance: Some(substance.into()),
            fill_g: Some(fill),
            day: Some(day),
            seed: Some(seed),
            initial_opening_mm: Some(MAX_OPENING_MM),
            ..WorldSettings::default()
        },
        ..RigConfig::default()
    };
    Rig::start(cfg).context("starting the virtual rig")
}

/// Prints the classification; `truth` (the virtual rig's) is compared with it.
pub fn print_report(r: &GraspReport, truth: Option<(&str, &str)>) {
    println!(
        "  closing from {:.1} mm; frames read per Teensy: {}",
        r.start_opening_mm,
        r.teensy
            .iter()
            .map(|t| t.counts.frames.to_string())
            .collect::<Vec<_>>()
            .join(" / ")
    );
    println!("  most probable (container, substance):");
    for c in &r.top {
        println!(
            "    {:>5.1} %  {} with {}",
            100.0 * c.probability,
            c.container,
            c.substance
        );
    }
    println!(
        "  container {} ({:.1} %), substance {} ({:.1} %)",
        r.container,
        100.0 * r.container_probability,
        r.substance,
        100.0 * r.substance_probability
    );
    if let Some((container, substance)) = truth {
        let verdict = |ok: bool| if ok { "right" } else { "wrong" };
        println!(
            "  the rig holds {container} with {substance}: container {}, substance {}",
            verdict(r.container == container),
            verdict(r.substance == substance)
        );
    }
    println!("  kept as {}", r.trial_dir.display());
}
