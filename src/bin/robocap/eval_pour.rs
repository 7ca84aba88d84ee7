//! `robocap eval-pour`: the paper's closed-loop pour experiment on the simulator, in virtual
//! time, through the same control tick as the arm.

use crate::common::{create_dir, progress_bar};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::eval::pour_eval::{
    mark_traces, results_csv, run_cases, save_fig8, save_traces, summarize, summary_table,
    ControllerFactory, GridConfig, PourCase, PourStatus, TableBasis,
};
use robocap::feed::lockstep::LockstepConfig;
use robocap::rig::{VIRTUAL_RIG_CALIBRATION, VIRTUAL_RIG_MODEL};
use robocap::sim::Substance;
use robocap_controller::{ControlConfig, Controller};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

pub const ABOUT: &str =
    "The paper's pour experiment on the simulator: substances x targets x repeats, closed loop";

pub const LONG_ABOUT: &str = "\
The RoboCAP paper's closed-loop pour experiment on the simulator: every substance of
--substances poured to every target of --targets, --repeats times each (by default 5 x 4 x 10
= 200 pours; the paper reports 3.2 g mean absolute error, behaviour cloning 23.9 g).

Each pour is the real controller (the same tick as `robocap pour` on the arm: jaw alignment,
the PWP on every 10 ms window, the overpour stop rule, the state machine) driven by the
simulator in virtual time, lockstep: a 20 s pour takes about 0.2 s of CPU. Every pour has its
own simulator seed, a function of --seed, the substance, the target and the repeat (boards,
content and scale noise differ from pour to pour; the same seed repeats the same pours), and
its own fill, drawn uniformly from --fill and raised to at least target + 20 g. The default,
149-151 g, is the paper's condition: the authors' 150 g cup, which their recordings hold to
within about 1 g, and the fill calibration/sim was fitted at. --fill 130:170 is a harder test;
it wants a calibration fitted over the same fills (robocap collect-owe --fill 130:170).

What is measured: the final weight is what the simulated scale settles at (the median reading
over the last 0.5 s, settle_s after the wrist is back upright), as a lab would read it; the
error is that weight minus the target. The simulator's truth (the grams that left the cup) is
reported beside it. Aborted and unfinished pours are failures: they are listed, counted in
every cell (`!k`) and left out of its error numbers. Pours that rotated back at the maximum
tilt or the time limit instead of the stop weight (the cup ran dry) still count, and are
counted as limit stops.

The overpour calibration must belong to this rig and this PWP: what still flows after
rotate-back depends on both. calibration/sim is the virtual rig's, fitted for
its PWP (models/sim/pwp.safetensors, trained on simulated pours) with `robocap collect-owe` + `robocap-train owe`
(calibration/README.md); the files in calibration/ are the authors' real rig and do not hold
on the simulator. A new model needs a new calibration.

Writes <OUT>/results.csv (one row per pour), <OUT>/summary.json (per substance x target, per
substance, per target and overall: mean and max |error| on the scale and on the truth, the
failures), <OUT>/fig8.png (final weight against target, one panel per substance) and
<OUT>/traces/<substance>-<target>-<repeat>.png for --traces pours per substance (repeat 1 at
each target first): estimate, scale, truth, stop weight and wrist over time.

Examples:
  robocap eval-pour
  robocap eval-pour --substances water,rice --targets 50,100 --repeats 3 --out /tmp/ep
  robocap eval-pour --model models/pwp.safetensors --calibration /tmp/owe-real-model";

/// The stop rule under evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalPolicy {
    /// PWP + overpour calibration.
    Owe,
    /// Behaviour cloning.
    Bc,
}

#[derive(Debug, Args)]
pub struct EvalPourArgs {
    /// Substances to pour, comma-separated (those the PWP knows and --calibration has).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "S",
        default_value = "water,vinegar,oil,rice,lentils"
    )]
    pub substances: Vec<String>,
    /// Targets, g, comma-separated, each in (0, 10000] (a negative one is refused as a target,
    /// not taken for an unknown argument).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "G",
        default_value = "50,75,100,125",
        allow_negative_numbers = true
    )]
    pub targets: Vec<f64>,
    /// Pours per substance and target.
    #[arg(long, default_value_t = 10)]
    pub repeats: u32,
    /// How the controller decides to rotate back: `owe` (the PWP's estimate reaching the
    /// overpour calibration's stop weight, the paper's method) or `bc` (the behaviour-cloning
    /// baseline's policy, --bc-model).
    #[arg(long, value_enum, default_value = "owe")]
    pub policy: EvalPolicy,
    /// The behaviour-cloning model, for --policy bc.
    #[arg(long, value_name = "M", default_value = "models/bc.safetensors")]
    pub bc_model: PathBuf,
    /// The PWP whose estimate the controller acts on (default: the virtual rig's).
    #[arg(long, value_name = "M", default_value = VIRTUAL_RIG_MODEL)]
    pub model: PathBuf,
    /// Folder of owe-<substance>.toml: the overpour calibration of this rig and this PWP.
    #[arg(long, value_name = "DIR", default_value = VIRTUAL_RIG_CALIBRATION)]
    pub calibration: PathBuf,
    /// Seed of the experiment; every pour's seed and fill derive from it.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fill range, g: `lo:hi` (uniform per pour) or one value.
    #[arg(long, value_name = "LO:HI", default_value = "149:151", value_parser = parse_fill)]
    pub fill: Fill,
    /// Recording day of the simulated boards.
    #[arg(long, default_value_t = 0)]
    pub day: u32,
    /// Pours running at once (each on its own thread).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out/eval-pour")]
    pub out: PathBuf,
    /// Trace plots per substance (repeat 1 at each target first; 0: none).
    #[arg(long, value_name = "N", default_value_t = 4)]
    pub traces: usize,
    /// A line for every pour, not only the failed ones.
    #[arg(long)]
    pub verbose: bool,
}

/// A fill range, g.
#[derive(Debug, Clone, Copy)]
pub struct Fill(pub f64, pub f64);

fn parse_fill(s: &str) -> Result<Fill, String> {
    let num = |v: &str| -> Result<f64, String> {
        let g: f64 = v
            .trim()
            .parse()
            .map_err(|_| format!("`{v}` is not a number of grams"))?;
        if g.is_finite() && g > 0.0 {
            Ok(g)
        } else {
            Err(format!("{g} is not a positive number of grams"))
        }
    };
    match s.split_once(':') {
        None => num(s).map(|g| Fill(g, g)),
        Some((a, b)) => {
            let (a, b) = (num(a)?, num(b)?);
            if b < a {
                return Err(format!("the fill range {s} ends below its start"));
            }
            Ok(Fill(a, b))
        }
    }
}

pub fn run(a: EvalPourArgs) -> Result<()> {
    let substances = a
        .substances
        .iter()
        .map(|n| n.parse::<Substance>().map_err(anyhow::Error::new))
        .collect::<Result<Vec<_>>>()?;
    if a.threads == 0 {
        bail!("--threads must be at least 1");
    }
    super::common::check_targets("--targets", &a.targets)?;
    let grid = GridConfig {
        substances: substances.clone(),
        targets_g: a.targets.clone(),
        repeats: a.repeats,
        seed: a.seed,
        fill_g: (a.fill.0, a.fill.1),
        day: a.day,
        ..GridConfig::default()
    };
    let mut cases = grid.cases()?;
    mark_traces(&mut cases, a.traces);
    let control = ControlConfig::default();
    if a.policy == EvalPolicy::Bc {
        let bc = robocap::bc::BcModel::load(&a.bc_model)
            .with_context(|| format!("loading the BC model {}", a.bc_model.display()))?;
        let run = RunSettings {
            model_trained_on: bc.card.training.dataset.clone(),
            fill_margin_g: grid.fill_margin_g,
            control: control.clone(),
        };
        return finish(a, cases, &substances, &run, &|c| {
            Ok(robocap::stop::bc_controller(
                &bc,
                c.substance.name(),
                c.target_g,
                control.clone(),
            )?)
        });
    }
    let factory = ControllerFactory::load(&a.model, &a.calibration, &substances, control.clone())?;
    for s in &substances {
        for &t in &a.targets {
            match factory.plan(*s, t) {
                Ok(p) => tracing::info!(
                    substance = %s,
                    target_g = t,
                    stop_weight_g = format!("{:.1}", p.stop_weight_g),
                    extrapolated = p.extrapolated,
                    "stop plan"
                ),
                Err(e) => {
                    tracing::warn!("{s} at {t} g: no stop weight ({e}); its pours will be failures")
                }
            }
        }
    }
    let run = RunSettings {
        model_trained_on: factory.model.card.training.dataset.clone(),
        fill_margin_g: grid.fill_margin_g,
        control: control.clone(),
    };
    finish(a, cases, &substances, &run, &|c| factory.make(c))
}

/// What the summary records of the run besides the arguments.
struct RunSettings {
    model_trained_on: String,
    fill_margin_g: f64,
    control: ControlConfig,
}

/// Runs the cases with `make` and writes everything.
fn finish(
    a: EvalPourArgs,
    cases: Vec<PourCase>,
    substances: &[Substance],
    run: &RunSettings,
    make: &(dyn Fn(&PourCase) -> Result<Controller> + Sync),
) -> Result<()> {
    create_dir(&a.out)?;
    let lockstep = LockstepConfig::default();
    println!(
        "eval-pour: {} pours ({} substances x {} targets x {}), model {}, calibration {}, seed {}, {} threads, virtual time",
        cases.len(),
        substances.len(),
        a.targets.len(),
        a.repeats,
        a.model.display(),
        a.calibration.display(),
        a.seed,
        a.threads
    );
    let bar = progress_bar(cases.len() as u64, "pours");
    let started = Instant::now();
    let results = run_cases(&cases, make, &lockstep, a.threads, |_, r| {
        // Setup errors repeat one message per pour: they are listed once, at the end.
        if a.verbose || (!r.counted() && r.status != PourStatus::Error) {
            bar.suspend(|| println!("{}", r.summary_line()));
        }
        bar.set_message(r.case.id());
        bar.inc(1);
    });
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let virtual_s: f64 = results.iter().map(|r| r.seconds).sum();

    let summary = summarize(&results);
    let csv = a.out.join("results.csv");
    robocap::output::write_atomic(&csv, results_csv(&results))
        .with_context(|| format!("writing {}", csv.display()))?;
    let mut doc = serde_json::to_value(&summary).context("serializing the summary")?;
    doc.as_object_mut().expect("the summary is an object").insert(
        "settings".into(),
        json!({
            "command": "robocap eval-pour",
            "policy": format!("{:?}", a.policy).to_lowercase(),
            "model": match a.policy {
                EvalPolicy::Owe => a.model.display().to_string(),
                EvalPolicy::Bc => a.bc_model.display().to_string(),
            },
            "model_trained_on": run.model_trained_on,
            "calibration": a.calibration.display().to_string(),
            "substances": substances.iter().map(|s| s.name()).collect::<Vec<_>>(),
            "targets_g": a.targets,
            "repeats": a.repeats,
            "seed": a.seed,
            "fill_g": [a.fill.0, a.fill.1],
            "fill_margin_g": run.fill_margin_g,
            "day": a.day,
            "container": "pp",
            "final_weight": "the scale's settled reading (median over the last 0.5 s)",
            "control": serde_json::to_value(&run.control)?,
            "lockstep": {"max_s": lockstep.max_s, "command_latency_ticks": lockstep.command_latency_ticks},
            "virtual_s": virtual_s,
            "wall_s": wall_s,
        }),
    );
    let json_path = a.out.join("summary.json");
    robocap::output::write_atomic(&json_path, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    let fig = a.out.join("fig8.png");
    save_fig8(&fig, &results).with_context(|| format!("writing {}", fig.display()))?;
    let traces = save_traces(&a.out, &results)?;

    println!();
    println!("|error| of the scale's settled weight, g (mean|max; !k: k pours failed, left out):");
    print!("{}", summary_table(&summary, TableBasis::Scale));
    println!();
    println!("|error| of the simulator's truth (grams that left the cup), g:");
    print!("{}", summary_table(&summary, TableBasis::Truth));
    let o = &summary.overall;
    let g = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.2}"));
    println!();
    println!(
        "overall: mean |error| {} g (max {}, mean signed {:+}) on the scale, {} g (max {}) true, \
         over {} of {} pours; {} failed, {} rotated back at a limit",
        g(o.mean_abs_g),
        g(o.max_abs_g),
        o.mean_error_g.map_or("-".into(), |v| format!("{v:.2}")),
        g(o.mean_abs_true_g),
        g(o.max_abs_true_g),
        o.counted,
        o.pours,
        o.failed,
        o.limit_stops
    );
    // Failures with the same status and message on one line.
    let mut groups: Vec<(PourStatus, Option<&str>, Vec<&str>)> = Vec::new();
    for f in &summary.failures {
        let key = (f.status, f.message.as_deref());
        match groups.iter_mut().find(|g| (g.0, g.1) == key) {
            Some(g) => g.2.push(&f.id),
            None => groups.push((key.0, key.1, vec![&f.id])),
        }
    }
    for (status, message, ids) in groups {
        println!(
            "  {} {}{}",
            status.name(),
            ids.join(", "),
            message.map_or(String::new(), |m| format!(": {m}"))
        );
    }
    println!(
        "{:.0} s of virtual time in {:.1} s on {} threads",
        virtual_s, wall_s, a.threads
    );
    println!(
        "wrote {}, {}, {} and {} trace plots under {}",
        csv.display(),
        json_path.display(),
        fig.display(),
        traces.len(),
        a.out.join("traces").display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_parses() {
        let f = parse_fill("130:170").unwrap();
        assert_eq!((f.0, f.1), (130.0, 170.0));
        let f = parse_fill("150").unwrap();
        assert_eq!((f.0, f.1), (150.0, 150.0));
        assert!(parse_fill("170:130").is_err());
        assert!(parse_fill("a:b").is_err());
        assert!(parse_fill("-3").is_err());
    }
}
