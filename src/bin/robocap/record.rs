//! `robocap record`: PWP training pours by the paper's protocol, on the virtual rig or the
//! lab's arm, kept as a robocap-dataset/1 dataset like the authors' recordings.

use crate::collect_owe::parse_fill;
use crate::common::progress_bar;
use crate::exit::{self, Exit};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::eval::record::{highest_number, open_recording, record_one, trial_id, RecordConfig};
use robocap::live::record::write_keeping_what_it_can;
use robocap::sim::{Container, Substance};
use robocap::stop::protocol::ProtocolMotion;
use std::path::PathBuf;

pub const ABOUT: &str =
    "Record PWP training pours by the paper's protocol (virtual rig, or the lab's arm with --config)";

pub const LONG_ABOUT: &str = "\
Record pours to train a Poured Weight Predictor on, the way the authors recorded theirs: the
wrist tilts forward at --forward-speed (9 deg/s) to --max-angle (123.5 deg), holds there for
--hold seconds while the rest flows out, and rotates back; the capacitance (100 Hz), the scale
(10 Hz) and the wrist's angle and phase are kept, each pour a trial of a robocap-dataset/1 pour
dataset at --out (ids <substance>-01, -02, ...; a dataset already there gets the next numbers).
Nothing decides when to stop and no model runs: the scale is the record's truth.

Without --config the pours run on the virtual rig in virtual time (the simulator through the
same control tick as the arm; a pour takes well under a second), each with its own simulator
seed (derived from --seed, the substance and the pour's number) and, with --fill lo:hi, its own
fill. The simulator knows water, vinegar, oil, rice, lentils and, beyond the shipped PWPs,
honey, sugar, oats and starch.

With --config robocap.toml the pours run live on the lab's arm through the real-time
controller (docs/deployment.md), one at a time: before each, robocap says what to do (fill the
container to --fill g, empty the receiving cup) and waits for Enter, or goes straight on with
--no-prompt (an automated refill station). Ctrl-C rotates the pour back, keeps it, and ends.

Then train on them: robocap-train pwp --dataset DIR (fine-tune the shipped model for a new
substance with --substance S --init models/pwp.safetensors); docs/new-substance.md walks through
the whole path to a calibrated pour.

Examples:
  robocap record --substance honey --trials 8 --out runs/honey-pours
  robocap record --substance sugar --trials 8 --fill 130:170 --seed 3 --out runs/sugar-pours
  robocap record --substance honey --trials 8 --config robocap.toml --out runs/honey-pours";

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// What the container holds (on the virtual rig, a substance the simulator knows).
    #[arg(long, value_name = "S")]
    pub substance: String,
    /// Pours to record.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub trials: u32,
    /// Output dataset folder (created, or added to).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Record live on the lab's arm with this robocap.toml instead of the virtual rig.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// With --config: do not wait for Enter between pours.
    #[arg(long)]
    pub no_prompt: bool,
    /// Grams in the container at the start: a value, or `lo:hi` to draw each virtual pour's
    /// fill from (on the arm: the value asked for, lo of a range).
    #[arg(long, value_name = "G", default_value = "150", value_parser = parse_fill)]
    pub fill: (f64, f64),
    /// Virtual rig: the container (default pp; on the arm, the config's [model] container).
    #[arg(long, default_value = "pp")]
    pub container: String,
    /// Virtual rig: the boards' recording day.
    #[arg(long, default_value_t = 0)]
    pub day: u32,
    /// Virtual rig: seed of the recording.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Forward tilt speed, deg/s.
    #[arg(long, value_name = "DEG_S", default_value_t = ProtocolMotion::default().forward_deg_s)]
    pub forward_speed: f64,
    /// Largest tilt, deg.
    #[arg(long, value_name = "DEG", default_value_t = ProtocolMotion::default().max_angle_deg)]
    pub max_angle: f64,
    /// Seconds held at the largest tilt.
    #[arg(long, value_name = "S", default_value_t = ProtocolMotion::default().hold_s)]
    pub hold: f64,
    /// Rotate-back speed, deg/s.
    #[arg(long, value_name = "DEG_S", default_value_t = ProtocolMotion::default().back_deg_s)]
    pub back_speed: f64,
    /// No line per pour.
    #[arg(long)]
    pub quiet: bool,
}

fn motion(a: &RecordArgs) -> ProtocolMotion {
    ProtocolMotion {
        forward_deg_s: a.forward_speed,
        max_angle_deg: a.max_angle,
        hold_s: a.hold,
        back_deg_s: a.back_speed,
    }
}

const DESCRIPTION: &str = "PWP training pours recorded by `robocap record` with the paper's \
    protocol: tilt at a set speed to the largest angle, hold, rotate back (meta.json protocol)";

pub fn run(a: RecordArgs) -> Result<()> {
    if a.trials == 0 {
        bail!("--trials must be at least 1");
    }
    let motion = motion(&a);
    // The controller's own checks name the field (forward_deg_s, hold_at_max_s, ...).
    motion
        .control(&robocap_controller::ControlConfig::default())
        .validate()
        .context("the protocol's --forward-speed, --max-angle, --hold or --back-speed")?;
    match &a.config {
        Some(config) => run_live(&a, config, motion),
        None => run_virtual(&a, motion),
    }
}

fn run_virtual(a: &RecordArgs, motion: ProtocolMotion) -> Result<()> {
    let substance: Substance = a.substance.parse()?;
    let container: Container = a.container.parse()?;
    let mut cfg = RecordConfig::new(substance, a.trials, a.seed);
    cfg.world.container = container;
    cfg.world.fill_g = a.fill.0;
    cfg.world.day = a.day;
    if a.fill.1 > a.fill.0 {
        cfg.fill_range_g = Some(a.fill);
    }
    cfg.motion = motion;
    let mut writer = open_recording(&a.out, DESCRIPTION)?;
    let first = highest_number(substance.name(), writer.trial_ids()) + 1;
    let bar = progress_bar(u64::from(a.trials), "pours");
    let mut not_done = Vec::new();
    for number in first..first + a.trials {
        let trial = record_one(&cfg, number)
            .with_context(|| format!("pour {}", trial_id(substance.name(), number)))?;
        let done = trial.meta.extra.get("outcome").and_then(|v| v.as_str()) == Some("done");
        let line = summary_line(&trial);
        let kept = write_keeping_what_it_can(&mut writer, trial);
        for p in &kept.problems {
            bar.suspend(|| println!("{}: not kept: {p}", trial_id(substance.name(), number)));
        }
        if !done {
            not_done.push(trial_id(substance.name(), number));
        }
        if !a.quiet {
            bar.suspend(|| println!("{line}"));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    finish(a, &not_done)
}

/// `<id>: <outcome>, <grams> g on the scale, fill <g> g, <seconds> s`.
fn summary_line(t: &robocap::dataset::Trial) -> String {
    let outcome = t
        .meta
        .extra
        .get("outcome")
        .and_then(|v| v.as_str())
        .unwrap_or("?");
    let g = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1} g"));
    format!(
        "{}: {outcome}, {} on the scale, fill {}, {:.1} s recorded",
        t.id,
        g(t.meta.final_g),
        g(t.meta.fill_g),
        t.capacitance.t_s.last().copied().unwrap_or(0.0)
    )
}

fn finish(a: &RecordArgs, not_done: &[String]) -> Result<()> {
    println!(
        "{}: {} pours of {} recorded; train on them with: robocap-train pwp --dataset {}",
        a.out.display(),
        a.trials as usize - not_done.len(),
        a.substance,
        a.out.display()
    );
    if not_done.is_empty() {
        Ok(())
    } else {
        Err(Exit::new(
            exit::ABORTED,
            format!(
                "{} pours did not end done (kept, with their outcome in meta.json): {}",
                not_done.len(),
                not_done.join(", ")
            ),
        )
        .into())
    }
}

fn run_live(a: &RecordArgs, config: &std::path::Path, motion: ProtocolMotion) -> Result<()> {
    use robocap::dataset::DatasetWriter;
    use robocap::live::deploy::load_setup;
    use robocap::live::session::{run_pour_with, PourJob, PourPolicy, PourStatus};
    use std::sync::atomic::Ordering;
    let mut setup = load_setup(config)?;
    setup.out_dir = a.out.clone();
    let interrupt = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, interrupt.clone()).context("installing Ctrl-C")?;
    }
    let first = if a.out.join("dataset.json").exists() {
        let w = DatasetWriter::open_existing(&a.out)
            .with_context(|| format!("opening {}", a.out.display()))?;
        highest_number(&a.substance, w.trial_ids()) + 1
    } else {
        1
    };
    let policy = PourPolicy::Protocol(motion);
    let mut stdin = std::io::stdin().lock();
    let mut not_done = Vec::new();
    for number in first..first + a.trials {
        if interrupt.load(Ordering::Relaxed) {
            break;
        }
        let id = trial_id(&a.substance, number);
        crate::common::prompt_next(&mut stdin, a.no_prompt, &id, a.fill.0, &a.substance)?;
        let job = PourJob {
            target_g: a.fill.0,
            substance: a.substance.clone(),
            fill_g: Some(a.fill.0),
            id: Some(id.clone()),
            stop_at_estimate_g: None,
        };
        let r = run_pour_with(&setup, &job, &policy, interrupt.clone(), None)
            .with_context(|| format!("pour {id}"))?;
        let g = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1} g"));
        println!(
            "{id}: {}, {} on the scale{}",
            r.outcome,
            g(r.measured_g),
            r.fault
                .as_deref()
                .map_or(String::new(), |f| format!(" ({f})"))
        );
        for p in &r.save_problems {
            println!("{id}: not kept: {p}");
        }
        if r.status() != PourStatus::Done {
            not_done.push(id);
        }
    }
    finish(a, &not_done)
}
