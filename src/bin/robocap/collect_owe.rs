//! `robocap collect-owe`: uncorrected pours on the virtual rig, for an overpour (OWE) fit.

use crate::common::{load_model, parse_stops, progress_bar, Stops};
use crate::exit::{self, Exit};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::eval::owe_collect::{
    collect_owe, plan_pours, stops_for_targets, write_summary, CollectMode, Collected, FailedPour,
    OweCollectConfig, OweCollectSummary,
};
use robocap::rig::VIRTUAL_RIG_MODEL;
use robocap::sim::{Container, Substance};
use robocap::stop::provenance::file_sha256;
use std::collections::BTreeMap;
use std::path::PathBuf;

pub const ABOUT: &str =
    "Pour without overpour correction (virtual rig, or the lab's arm with --config) to fit overpour";

pub const LONG_ABOUT: &str = "\
Pour on the virtual rig (the simulator, in virtual time, through the same control tick as the
arm) without any overpour correction: the controller rotates back as soon as its PWP estimate
reaches the stop value, at every stop value of --stops, --repeats times each. Every pour is
written as a trial of a robocap-dataset/1 pour dataset, id owe-<substance>-s<stop>-r<repeat>,
whose meta.json has final_g (the scale's settled reading), estimate_at_stop_g (the estimate at
rotate-back), flow_at_stop_g_s (the controller's flow then: its estimate's rise over the last
0.2 s, for a flow-aware fit) and true_g (the simulator's truth).

The overpour, final_g - estimate_at_stop_g, is what `robocap-train owe` fits per substance:
the grams that still arrive after rotate-back begins, for this container, rotate-back speed,
PWP and scale. Each pour has its own simulator seed (boards, content and scale noise differ),
derived from --seed, the substance, the stop value and the repeat.

Stop values must span the estimates the controller will stop at for the targets you will pour:
a 100 g target with 20-30 g of overpour stops near 70-80 g, and where the estimate runs ahead of
the scale (the virtual rig) above the target. So by default they are derived from --targets
(default 50,75,100,125 g): every 10 g from half the smallest target to 1.2 times the largest,
rounded out to 10 g (20, 30, ..., 150 g for the default targets), three pours each (42 per
substance). `robocap pour` refuses a target whose stop weight lies too far outside the
estimates fitted. --stops sets them by hand (the paper's protocol: --stops 30:100:10). With --config robocap.toml the same pours run live on the lab's arm through the
real-time controller (docs/deployment.md), one at a time: before each, robocap says what to do
(refill the container to --fill g, empty the receiving cup) and waits for Enter; every pour is
kept as a trial in --out, fitted the same way.

A collection does not stop at a pour that goes wrong. A pour that aborts (a fault, on the arm)
is kept with outcome `aborted` in its meta.json and skipped by `robocap-train owe`; a pour that
cannot run or be written is said (`<id>: failed: ...`), left out, and the next goes on. At the
end it prints the counts (asked, already there, done, aborted by kind, failed), keeps them in
<out>/reports/collect-owe.json, and exits 0 only if every pour asked for is in the dataset and
done. Ctrl-C during a live pour rotates it back, keeps it, and ends the collection.

--resume finishes a collection that stopped part-way (a crash, Ctrl-C, a failed pour fixed):
pours whose id is in --out already are skipped, the others are poured with the seeds they would
have had; the seed, container, fill and day must be those the dataset was made with. --append
instead adds new pours after the highest repeat already there. Without either, --out must not
hold a dataset yet.

Examples:
  robocap collect-owe --substance water --out /tmp/owe-sim
  robocap collect-owe --substance water --stops 30:150:10 --repeats 3 --out /tmp/owe-sim
  robocap collect-owe --substance rice --config robocap.toml --out runs/owe-rice
  robocap collect-owe --substance water,rice --stops 40,60,80 --repeats 2 --out /tmp/owe-sim --append
  robocap collect-owe --substance water --stops 30:150:10 --repeats 3 --out /tmp/owe-sim --resume
  robocap-train owe --dataset /tmp/owe-sim --out-dir calibration/sim";

#[derive(Debug, Args)]
pub struct CollectOweArgs {
    /// Substance(s), comma-separated or repeated (water, vinegar, oil, rice, lentils, ...: those
    /// the model knows).
    #[arg(long, value_delimiter = ',', value_name = "S", required = true)]
    pub substance: Vec<String>,
    /// Stop values, g: `start:end:step` (end included) or a comma-separated list (default:
    /// derived from --targets).
    #[arg(long, value_name = "G", value_parser = parse_stops)]
    pub stops: Option<Stops>,
    /// The targets the calibration is for, g: the default stops span their stop weights
    /// (every 10 g from half the smallest to 1.2 times the largest).
    #[arg(
        long,
        value_name = "G",
        value_delimiter = ',',
        default_value = "50,75,100,125",
        conflicts_with = "stops"
    )]
    pub targets: Vec<f64>,
    /// Pours per substance and stop value.
    #[arg(long, default_value_t = 3)]
    pub repeats: u32,
    /// Pour live on the lab's arm with this robocap.toml instead of the virtual rig.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// With --config: do not wait for Enter between pours (an automated refill station).
    #[arg(long)]
    pub no_prompt: bool,
    /// Output dataset folder (must not hold a dataset yet, unless --append or --resume).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Add to the dataset at --out (created if missing); repeat numbers continue after the
    /// ones already there, so the new pours get new ids and seeds.
    #[arg(long, conflicts_with = "resume")]
    pub append: bool,
    /// Finish the collection at --out (created if missing): the pours asked for whose id is
    /// there already are not poured again; the others are, with the seeds they would have had.
    #[arg(long)]
    pub resume: bool,
    /// The PWP whose estimate the controller acts on (default: the virtual rig's).
    #[arg(long, value_name = "M", default_value = VIRTUAL_RIG_MODEL)]
    pub model: PathBuf,
    /// Seed of the collection.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Container.
    #[arg(long, default_value = "pp")]
    pub container: String,
    /// Grams in the container at the start: a value, or `lo:hi` to draw each pour's fill
    /// uniformly (virtual rig only; live pours use the lower value as the instruction).
    #[arg(long, default_value = "150", value_parser = parse_fill)]
    pub fill: (f64, f64),
    /// Recording day of the simulated boards.
    #[arg(long, default_value_t = 0)]
    pub day: u32,
    /// Rotate-back speed, deg/s (the fit holds for this speed only).
    #[arg(long, value_name = "DEG_S")]
    pub back_speed: Option<f64>,
    /// No line per pour.
    #[arg(long)]
    pub quiet: bool,
}

/// `150` or `130:170`, grams.
pub fn parse_fill(s: &str) -> Result<(f64, f64), String> {
    let num = |v: &str| -> Result<f64, String> {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|g| g.is_finite() && *g > 0.0)
            .ok_or_else(|| format!("`{v}` is not a positive number of grams"))
    };
    match s.split_once(':') {
        Some((a, b)) => {
            let (a, b) = (num(a)?, num(b)?);
            if b < a {
                return Err(format!("the fill range {s} ends below its start"));
            }
            Ok((a, b))
        }
        None => num(s).map(|g| (g, g)),
    }
}

pub fn run(a: CollectOweArgs) -> Result<()> {
    if let Some(config) = &a.config {
        return run_live(&a, config);
    }
    let substances = a
        .substance
        .iter()
        .map(|n| n.parse::<Substance>().map_err(anyhow::Error::new))
        .collect::<Result<Vec<_>>>()?;
    if let Some(s) = substances
        .iter()
        .enumerate()
        .find_map(|(i, s)| substances[..i].contains(s).then_some(s))
    {
        bail!("--substance names `{s}` twice");
    }
    let container: Container = a.container.parse()?;
    let model = load_model(&a.model)?;
    let mut cfg = OweCollectConfig::new(substances, stops(&a)?, a.repeats, a.seed);
    cfg.pwp_sha256 =
        Some(file_sha256(&a.model).with_context(|| format!("reading {}", a.model.display()))?);
    cfg.world.container = container;
    cfg.world.fill_g = a.fill.0;
    if a.fill.1 > a.fill.0 {
        cfg.fill_range_g = Some(a.fill);
    }
    cfg.world.day = a.day;
    if let Some(v) = a.back_speed {
        cfg.control.back_deg_s = v;
    }
    let bar = progress_bar(cfg.pours() as u64, "pours");
    // Per substance: pours written, done, sum of overpour over the done.
    let mut tally: BTreeMap<&'static str, (usize, usize, f64)> = BTreeMap::new();
    let summary = collect_owe(&model, &cfg, &a.out, mode(&a), |_, c| {
        match c {
            Collected::Poured { pour: p, problems } => {
                let e = tally.entry(p.substance.name()).or_default();
                e.0 += 1;
                if let (true, Some(f), Some(x)) = (p.is_done(), p.final_g, p.estimate_at_stop_g()) {
                    e.1 += 1;
                    e.2 += f - x;
                }
                if !a.quiet {
                    bar.suspend(|| println!("{}", p.summary()));
                }
                for problem in problems {
                    bar.suspend(|| println!("{}: not kept: {problem}", p.id));
                }
                bar.set_message(p.id.clone());
            }
            Collected::Failed { id, error, .. } => {
                bar.suspend(|| println!("{id}: failed: {error}"));
            }
        }
        bar.inc(1);
    })
    .with_context(|| format!("collecting overpour pours into {}", a.out.display()))?;
    bar.finish_and_clear();
    for (s, (pours, done, sum)) in &tally {
        println!(
            "{s}: {pours} pours, {done} done, mean overpour {:.1} g",
            sum / (*done).max(1) as f64
        );
    }
    println!("{}", summary.line());
    println!(
        "{}; fit them with: robocap-train owe --dataset {} --out-dir calibration/sim",
        a.out.display(),
        a.out.display()
    );
    ending(&summary, &a.out)
}

/// `--stops`, or the stops that cover `--targets`.
fn stops(a: &CollectOweArgs) -> Result<Vec<f64>> {
    match &a.stops {
        Some(s) => Ok(s.0.clone()),
        None => stops_for_targets(&a.targets).map_err(|e| anyhow::anyhow!("--targets: {e}")),
    }
}

/// `--append`, `--resume` or neither.
fn mode(a: &CollectOweArgs) -> CollectMode {
    match (a.append, a.resume) {
        (true, _) => CollectMode::Append,
        (_, true) => CollectMode::Resume,
        _ => CollectMode::New,
    }
}

/// The exit of a collection: done when every pour is, otherwise the code of the worst.
fn ending(s: &OweCollectSummary, out: &std::path::Path) -> Result<()> {
    let resume = format!(
        "the pours kept are in {}; --resume pours the missing ones",
        out.display()
    );
    if !s.failed.is_empty() {
        let ids: Vec<&str> = s.failed.iter().map(|f| f.id.as_str()).collect();
        return Err(Exit::new(
            exit::SETUP,
            format!("{} pours failed ({}); {resume}", ids.len(), ids.join(", ")),
        )
        .into());
    }
    if !s.aborted.is_empty() {
        return Err(Exit::new(
            exit::ABORTED,
            format!(
                "{} pours did not end done (kept, skipped by the fit)",
                s.aborted_total()
            ),
        )
        .into());
    }
    if !s.incomplete.is_empty() {
        return Err(Exit::new(
            exit::INCOMPLETE,
            format!(
                "{} pours were kept without a series the writer refused",
                s.incomplete.len()
            ),
        )
        .into());
    }
    Ok(())
}

/// The same uncorrected pours on the lab's arm, through the real-time controller, one at a
/// time with the operator resetting the cups in between. Goes on after a pour that aborts or
/// fails; stops after Ctrl-C (that pour rotated back and was kept).
fn run_live(a: &CollectOweArgs, config: &std::path::Path) -> Result<()> {
    use robocap::dataset::DatasetWriter;
    use robocap::live::deploy::load_setup;
    use robocap::live::session::{run_pour, PourJob, PourStatus};
    use std::sync::atomic::Ordering;
    let mut setup = load_setup(config)?;
    setup.out_dir = a.out.clone();
    if let Some(v) = a.back_speed {
        setup.control.back_deg_s = v;
    }
    let interrupt = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, interrupt.clone()).context("installing Ctrl-C")?;
    }
    let existing: Vec<String> = if a.out.join("dataset.json").exists() {
        DatasetWriter::open_existing(&a.out)
            .with_context(|| format!("opening {}", a.out.display()))?
            .trial_ids()
            .map(str::to_owned)
            .collect()
    } else {
        Vec::new()
    };
    let names: Vec<&str> = a.substance.iter().map(String::as_str).collect();
    let plan = plan_pours(&names, &stops(a)?, a.repeats, &existing, mode(a));
    if mode(a) == CollectMode::New {
        if let Some(p) = plan.iter().find(|p| p.already_there) {
            bail!(
                "{} holds {} already: --resume to skip the pours already there, --append to add \
                 more, or another --out",
                a.out.display(),
                p.id
            );
        }
    }
    let mut summary = OweCollectSummary {
        asked: plan.len(),
        ..OweCollectSummary::default()
    };
    let mut stdin = std::io::stdin().lock();
    for p in &plan {
        if p.already_there {
            summary.already_there += 1;
            continue;
        }
        if interrupt.load(Ordering::Relaxed) {
            break;
        }
        let id = &p.id;
        crate::common::prompt_next(&mut stdin, a.no_prompt, id, a.fill.0, &p.substance)?;
        let job = PourJob {
            target_g: p.stop_g,
            substance: p.substance.clone(),
            fill_g: Some(a.fill.0),
            id: Some(id.clone()),
            stop_at_estimate_g: Some(p.stop_g),
        };
        let r = match run_pour(&setup, &job, interrupt.clone(), None) {
            Ok(r) => r,
            Err(e) => {
                let error = format!("{e:#}");
                println!("{id}: failed: {error}");
                summary.failed.push(FailedPour {
                    id: id.clone(),
                    error,
                });
                continue;
            }
        };
        let g = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1} g"));
        let flow = r
            .flow_at_stop_g_s
            .map_or("-".into(), |v| format!("{v:.1} g/s"));
        println!(
            "{id}: {} | rotate-back at {} ({flow}) | scale {}{}",
            r.outcome,
            g(r.estimate_at_stop_g),
            g(r.measured_g),
            r.fault
                .as_ref()
                .map(|f| format!(" | {f}"))
                .unwrap_or_default()
        );
        for problem in &r.save_problems {
            println!("{id}: not kept: {problem}");
        }
        if r.trial_dir.is_none() {
            summary.failed.push(FailedPour {
                id: id.clone(),
                error: format!("no trial kept ({})", r.outcome),
            });
            continue;
        }
        summary.written += 1;
        match r.status() {
            PourStatus::Done => summary.done += 1,
            PourStatus::DoneIncomplete => {
                summary.done += 1;
                summary
                    .incomplete
                    .insert(id.clone(), r.save_problems.clone());
            }
            PourStatus::Aborted | PourStatus::Refused => {
                let kind = r
                    .outcome_detail
                    .as_ref()
                    .and_then(|o| o.fault)
                    .map_or(r.outcome.clone(), |f| f.kind().to_owned());
                *summary.aborted.entry(kind).or_insert(0) += 1;
            }
        }
    }
    write_summary(&a.out, &summary);
    println!("{}", summary.line());
    if interrupt.load(Ordering::Relaxed) {
        return Err(Exit::new(
            exit::ABORTED,
            format!(
                "interrupted; the pours so far are kept in {}, --resume goes on",
                a.out.display()
            ),
        )
        .into());
    }
    println!(
        "fit them with: robocap-train owe --dataset {} --out-dir calibration",
        a.out.display()
    );
    ending(&summary, &a.out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stops_parse() {
        let s = parse_stops("30:110:10").unwrap().0;
        assert_eq!(s.len(), 9);
        assert_eq!((s[0], s[8]), (30.0, 110.0));
        assert_eq!(parse_stops("40,60").unwrap().0, vec![40.0, 60.0]);
        assert_eq!(parse_stops("70").unwrap().0, vec![70.0]);
        assert!(parse_stops("110:30:10").is_err());
        assert!(parse_stops("a:b").is_err());
        assert!(parse_stops("-5").is_err());
    }
}
