//! The clock baseline of a dataset recorded under one protocol: how well time alone tracks
//! the poured weight, with no capacitance at all.
//!
//! For each pour, the estimate at time `t` is the mean measured weight of the *other* pours of
//! its substance at the same `t` (leave-one-out), and its error the mean `|estimate - w(t)|`
//! over the pour's capacitance times whose measured `w` lies in [`TRACKING_BAND_G`], the band
//! of the tracking error. The authors' 40 pours were tilted alike from a cup filled alike, and
//! their flows begin within 0.15 s of each other per substance: on them the clock is a strong
//! predictor, and a PWP that reads the wrist angle can lean on it. A PWP's tracking error is
//! worth most where it beats this line; a pour whose clock error is large is one that did not
//! go like the others.

use super::pwp::{in_band, TRACKING_BAND_G};
use crate::dataset::{Dataset, Trial};
use serde::Serialize;
use std::collections::BTreeMap;

/// One substance's clock baseline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClockBaseline {
    /// The substance.
    pub substance: String,
    /// Pours judged (those with a weight series and at least one other pour of the substance).
    pub pours: usize,
    /// Mean over them of each pour's tracking error against the others' mean curve, g.
    pub tracking_g: f64,
    /// Each judged pour's error, g, by trial id.
    pub per_pour_g: BTreeMap<String, f64>,
}

/// The clock baseline of every substance of `dataset` (sorted by substance), over the pours
/// that have a weight series.
pub fn clock_baseline(dataset: &Dataset) -> Vec<ClockBaseline> {
    let mut by_substance: BTreeMap<&str, Vec<&Trial>> = BTreeMap::new();
    for t in dataset.trials.iter().filter(|t| t.weight.is_some()) {
        by_substance.entry(&t.meta.substance).or_default().push(t);
    }
    let mut out = Vec::new();
    for (substance, trials) in by_substance {
        let mut per_pour_g = BTreeMap::new();
        for (i, judged) in trials.iter().enumerate() {
            let others: Vec<&Trial> = trials
                .iter()
                .enumerate()
                .filter_map(|(j, t)| (j != i).then_some(*t))
                .collect();
            if others.is_empty() {
                continue;
            }
            let (mut sum, mut n) = (0.0, 0usize);
            for &t in &judged.capacitance.t_s {
                let Some(w) = judged.weight_at(t).filter(|w| in_band(*w)) else {
                    continue;
                };
                let clock: f64 =
                    others.iter().filter_map(|o| o.weight_at(t)).sum::<f64>() / others.len() as f64;
                sum += (clock - w).abs();
                n += 1;
            }
            if n > 0 {
                per_pour_g.insert(judged.id.clone(), sum / n as f64);
            }
        }
        if per_pour_g.is_empty() {
            continue;
        }
        let tracking_g = per_pour_g.values().sum::<f64>() / per_pour_g.len() as f64;
        out.push(ClockBaseline {
            substance: substance.to_string(),
            pours: per_pour_g.len(),
            tracking_g,
            per_pour_g,
        });
    }
    out
}

/// The baselines as one line per substance, plus the mean over pours.
pub fn clock_lines(baselines: &[ClockBaseline]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "clock baseline (no capacitance: each pour against the mean curve of its substance's \
         other pours at the same time, measured {:.0}-{:.0} g), tracking g:\n",
        TRACKING_BAND_G.0, TRACKING_BAND_G.1
    );
    let (mut sum, mut n) = (0.0, 0);
    for b in baselines {
        let _ = writeln!(
            s,
            "  {:<10} {:>6.2}  ({} pours)",
            b.substance, b.tracking_g, b.pours
        );
        sum += b.per_pour_g.values().sum::<f64>();
        n += b.pours;
    }
    if n > 0 {
        let _ = writeln!(
            s,
            "  {:<10} {:>6.2}  ({n} pours)",
            "overall",
            sum / n as f64
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::pwp::tests::ramp_trial;

    fn dataset(trials: Vec<Trial>) -> Dataset {
        Dataset {
            root: "mem".into(),
            info: crate::dataset::DatasetInfo::new(crate::dataset::TrialKind::Pour),
            trials,
        }
    }

    #[test]
    fn pours_that_go_alike_have_a_small_clock_error_and_a_late_one_a_large_one() {
        // Three water pours at 30 g/s from 5 s, one from 6 s: the late one is 30 g off the
        // others' mean wherever both pour, the others half as far (the mean includes it).
        let mut trials: Vec<Trial> = (0..3)
            .map(|i| ramp_trial(&format!("w{i}"), "water", 30.0, 5.0))
            .collect();
        trials.push(ramp_trial("late", "water", 30.0, 6.0));
        trials.push(ramp_trial("alone", "oil", 30.0, 5.0));
        let b = clock_baseline(&dataset(trials));
        assert_eq!(b.len(), 1, "oil has no other pour to compare with");
        let water = &b[0];
        assert_eq!(water.pours, 4);
        let late = water.per_pour_g["late"];
        let early = water.per_pour_g["w0"];
        assert!(late > 20.0 && late < 31.0, "{late}");
        assert!(early > 5.0 && early < 11.0, "{early}");
        assert!(clock_lines(&b).contains("overall"));
    }
}
