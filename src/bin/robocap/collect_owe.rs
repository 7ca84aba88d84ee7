//! `robocap collect-owe`: uncorrected pours on the virtual rig, for an overpour (OWE) fit.

use crate::common::{load_model, parse_stops, progress_bar, Stops};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::control::session::VIRTUAL_RIG_MODEL;
use robocap::eval::owe_collect::{collect_owe, OweCollectConfig};
use robocap::sim::{Container, Substance};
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
rotate-back) and true_g (the simulator's truth).

The overpour, final_g - estimate_at_stop_g, is what `robocap-train owe` fits per substance:
the grams that still arrive after rotate-back begins, for this container, rotate-back speed,
PWP and scale. Each pour has its own simulator seed (boards, content and scale noise differ),
derived from --seed, the substance, the stop value and the repeat.

Stop values span the estimates the controller will stop at: a 100 g target with 20-30 g of
overpour stops near 70-80 g, so cover a little below the smallest and up to the largest target
you intend to pour.

The paper's protocol is the default: stops 30, 40, ..., 100 g, three pours each (24 per
substance). With --config robocap.toml the same pours run live on the lab's arm through the
real-time controller (docs/deployment.md), one at a time: before each, robocap says what to do
(refill the container to --fill g, empty the receiving cup) and waits for Enter; every pour is
kept as a trial in --out, fitted the same way.

Examples:
  robocap collect-owe --substance water --out /tmp/owe-sim
  robocap collect-owe --substance water --stops 30:150:10 --repeats 3 --out /tmp/owe-sim
  robocap collect-owe --substance rice --config robocap.toml --out runs/owe-rice
  robocap collect-owe --substance water,rice --stops 40,60,80 --repeats 2 --out /tmp/owe-sim --append
  robocap-train owe --dataset /tmp/owe-sim --out-dir calibration/sim";

#[derive(Debug, Args)]
pub struct CollectOweArgs {
    /// Substance(s), comma-separated or repeated (water, vinegar, oil, rice, lentils, ...: those
    /// the model knows).
    #[arg(long, value_delimiter = ',', value_name = "S", required = true)]
    pub substance: Vec<String>,
    /// Stop values, g: `start:end:step` (end included) or a comma-separated list.
    #[arg(long, value_name = "G", default_value = "30:100:10", value_parser = parse_stops)]
    pub stops: Stops,
    /// Pours per substance and stop value.
    #[arg(long, default_value_t = 3)]
    pub repeats: u32,
    /// Pour live on the lab's arm with this robocap.toml instead of the virtual rig.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// With --config: do not wait for Enter between pours (an automated refill station).
    #[arg(long)]
    pub no_prompt: bool,
    /// Output dataset folder (must not hold a dataset yet, unless --append).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Add to the dataset at --out (created if missing); repeat numbers continue after the
    /// ones already there, so the new pours get new ids and seeds.
    #[arg(long)]
    pub append: bool,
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
fn parse_fill(s: &str) -> Result<(f64, f64), String> {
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
    let mut cfg = OweCollectConfig::new(substances, a.stops.0.clone(), a.repeats, a.seed);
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
    // Per substance: pours done, sum of overpour.
    let mut tally: BTreeMap<&'static str, (usize, usize, f64)> = BTreeMap::new();
    let n = collect_owe(&model, &cfg, &a.out, a.append, |_, p| {
        let e = tally.entry(p.substance.name()).or_default();
        e.0 += 1;
        if let (true, Some(f), Some(x)) = (p.is_done(), p.final_g, p.estimate_at_stop_g()) {
            e.1 += 1;
            e.2 += f - x;
        }
        if !a.quiet {
            bar.suspend(|| println!("{}", p.summary()));
        }
        bar.set_message(p.id.clone());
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
    println!(
        "wrote {n} pours to {}; fit them with: robocap-train owe --dataset {} --out-dir calibration/sim",
        a.out.display(),
        a.out.display()
    );
    Ok(())
}

/// The same uncorrected pours on the lab's arm, through the real-time controller, one at a
/// time with the operator resetting the cups in between.
fn run_live(a: &CollectOweArgs, config: &std::path::Path) -> Result<()> {
    use robocap::control::deploy::load_setup;
    use robocap::control::session::{run_pour, PourJob};
    use std::io::BufRead;
    let mut setup = load_setup(config)?;
    setup.out_dir = a.out.clone();
    if let Some(v) = a.back_speed {
        setup.control.back_deg_s = v;
    }
    let interrupt = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, interrupt.clone()).context("installing Ctrl-C")?;
    }
    let mut stdin = std::io::stdin().lock();
    for substance in &a.substance {
        for &stop in &a.stops.0 {
            for repeat in 1..=a.repeats {
                if interrupt.load(std::sync::atomic::Ordering::Relaxed) {
                    bail!(
                        "interrupted; the pours so far are kept in {}",
                        a.out.display()
                    );
                }
                let id = format!("owe-{substance}-s{:03}-r{repeat}", stop.round() as i64);
                if !a.no_prompt {
                    println!(
                        "next: {id}. Fill the container with {} g of {substance}, grip it, empty \
                         the receiving cup, then press Enter (Ctrl-C to stop).",
                        a.fill.0
                    );
                    let mut line = String::new();
                    stdin.read_line(&mut line)?;
                }
                let job = PourJob {
                    target_g: stop,
                    substance: substance.clone(),
                    fill_g: Some(a.fill.0),
                    id: Some(id.clone()),
                    stop_at_estimate_g: Some(stop),
                };
                let r = run_pour(&setup, &job, interrupt.clone(), None)
                    .with_context(|| format!("pour {id}"))?;
                let g = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1} g"));
                println!(
                    "{id}: {} | rotate-back at {} | scale {}{}",
                    r.outcome,
                    g(r.estimate_at_stop_g),
                    g(r.measured_g),
                    r.fault.map(|f| format!(" | {f}")).unwrap_or_default()
                );
            }
        }
    }
    println!(
        "fit them with: robocap-train owe --dataset {} --out-dir calibration",
        a.out.display()
    );
    Ok(())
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
