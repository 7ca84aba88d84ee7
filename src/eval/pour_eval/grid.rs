//! Which pours the experiment makes: the grid of [`PourCase`]s (substance x target x repeat,
//! [`GridConfig::cases`]), each with its own simulator seed ([`pour_seed`]) and fill, and
//! which of them keep a trace for plotting ([`mark_traces`]).

use crate::rng::Rng;
use crate::sim::{Substance, WorldConfig};
use anyhow::{anyhow, bail, Result};
use std::collections::BTreeMap;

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
    /// What is poured (sets the simulated world's substance and picks the PWP row and the
    /// overpour calibration).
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
pub(super) fn fmt_g(g: f64) -> String {
    if g.fract() == 0.0 && g.abs() < 1e15 {
        format!("{}", g as i64)
    } else {
        format!("{g}")
    }
}

/// Which pours to make.
#[derive(Debug, Clone, PartialEq)]
pub struct GridConfig {
    /// Substances to pour, in the grid's (substance-major) order; each at most once.
    pub substances: Vec<Substance>,
    /// Targets, g, in the order poured within each substance; each positive and at most once.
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
