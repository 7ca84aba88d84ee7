//! `robocap collect-owe`: uncorrected pours on the virtual rig, for an overpour (OWE) fit.

use crate::common::{load_model, progress_bar};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::eval::owe_collect::{collect_owe, OweCollectConfig};
use robocap::sim::{Container, Substance};
use std::collections::BTreeMap;
use std::path::PathBuf;

pub const ABOUT: &str =
    "Pour on the virtual rig without overpour correction, to fit its overpour polynomials";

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

Examples:
  robocap collect-owe --substance water --stops 30:110:10 --repeats 3 --out /tmp/owe-sim
  robocap collect-owe --substance water,rice --stops 40,60,80 --repeats 2 --out /tmp/owe-sim --append
  robocap-train owe --dataset /tmp/owe-sim --out-dir calibration/sim";

#[derive(Debug, Args)]
pub struct CollectOweArgs {
    /// Substance(s), comma-separated or repeated (water, vinegar, oil, rice, lentils, ...: those
    /// the model knows).
    #[arg(long, value_delimiter = ',', value_name = "S", required = true)]
    pub substance: Vec<String>,
    /// Stop values, g: `start:end:step` (end included) or a comma-separated list.
    #[arg(long, value_name = "G", default_value = "30:110:10", value_parser = parse_stops)]
    pub stops: Stops,
    /// Pours per substance and stop value.
    #[arg(long, default_value_t = 2)]
    pub repeats: u32,
    /// Output dataset folder (must not hold a dataset yet, unless --append).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Add to the dataset at --out (created if missing); repeat numbers continue after the
    /// ones already there, so the new pours get new ids and seeds.
    #[arg(long)]
    pub append: bool,
    /// The PWP whose estimate the controller acts on.
    #[arg(long, value_name = "M", default_value = "models/pwp.safetensors")]
    pub model: PathBuf,
    /// Seed of the collection.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Container.
    #[arg(long, default_value = "pp")]
    pub container: String,
    /// Grams in the container at the start.
    #[arg(long, default_value_t = 150.0)]
    pub fill: f64,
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

/// Stop values, g.
#[derive(Debug, Clone)]
pub struct Stops(pub Vec<f64>);

fn parse_stops(s: &str) -> Result<Stops, String> {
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
    let parts: Vec<&str> = s.split(':').collect();
    let stops = match parts.as_slice() {
        [one] => one.split(',').map(num).collect::<Result<Vec<_>, _>>()?,
        [a, b, step] => {
            let (a, b, step) = (num(a)?, num(b)?, num(step)?);
            if b < a {
                return Err(format!("the range {s} ends below its start"));
            }
            let n = ((b - a) / step + 1e-9).floor() as usize;
            if n > 10_000 {
                return Err(format!("{s} makes {n} stop values"));
            }
            (0..=n).map(|i| a + i as f64 * step).collect()
        }
        _ => {
            return Err(format!(
                "`{s}`: expected start:end:step or a comma-separated list"
            ))
        }
    };
    Ok(Stops(stops))
}

pub fn run(a: CollectOweArgs) -> Result<()> {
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
    cfg.world.fill_g = a.fill;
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
