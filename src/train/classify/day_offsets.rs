//! How far the boards' offsets move from one recording day to the next, read off the training
//! closings themselves: the counts while the gripper is still open, averaged over every closing
//! of a day, shift from day to day by what the boards shift by (the containers in front of the
//! open jaws are the same every day). That shift is split into a part shared by all ten
//! electrodes and each electrode's own part, the two sizes the offset augmentation draws from.

use crate::classify::LabeledClosing;
use crate::dataset::ELECTRODES;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Samples at the start of a closing read as the open-gripper level (50 ms: the jaws have
/// moved about 1 mm).
pub const OPEN_SAMPLES: usize = 5;

/// Day-to-day spread of the boards' offsets, in counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DayOffsetSpread {
    /// Standard deviation of each electrode's own offset.
    pub own_counts: f64,
    /// Standard deviation of the offset shared by all electrodes.
    pub common_counts: f64,
    /// Days it was estimated from.
    pub days: usize,
}

/// Why the day-to-day offsets cannot be estimated from a set of closings.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DayOffsetError {
    /// A closing whose `meta.json` gives no recording day.
    #[error(
        "{}: meta.json has no `day`, so the day-to-day offsets cannot be estimated",
        dir.display()
    )]
    Undated {
        /// The closing's trial directory.
        dir: PathBuf,
    },
    /// The closings come from fewer than two days.
    #[error(
        "the training closings come from {days} day(s); estimating how offsets move between days needs at least 2"
    )]
    TooFewDays {
        /// Distinct days among the closings.
        days: usize,
    },
}

/// Estimates the spread from the closings `idx` of `closings`, or says why it cannot (fewer
/// than two days, a closing without a day).
pub fn estimate_day_offsets(
    closings: &[LabeledClosing],
    idx: &[usize],
) -> Result<DayOffsetSpread, DayOffsetError> {
    let mut per_day: BTreeMap<u32, ([f64; ELECTRODES], usize)> = BTreeMap::new();
    for &i in idx {
        let c = &closings[i];
        let day = c
            .day
            .ok_or_else(|| DayOffsetError::Undated { dir: c.dir.clone() })?;
        let (sum, n) = per_day.entry(day).or_insert(([0.0; ELECTRODES], 0));
        for row in c.rows.iter().take(OPEN_SAMPLES) {
            for (s, v) in sum.iter_mut().zip(row) {
                *s += f64::from(*v);
            }
            *n += 1;
        }
    }
    let days = per_day.len();
    if days < 2 {
        return Err(DayOffsetError::TooFewDays { days });
    }
    let means: Vec<[f64; ELECTRODES]> = per_day
        .values()
        .map(|(sum, n)| sum.map(|s| s / *n as f64))
        .collect();
    let centre: [f64; ELECTRODES] =
        std::array::from_fn(|e| means.iter().map(|m| m[e]).sum::<f64>() / days as f64);
    let (mut common_sq, mut own_sq) = (0.0, 0.0);
    for m in &means {
        let dev: [f64; ELECTRODES] = std::array::from_fn(|e| m[e] - centre[e]);
        let common = dev.iter().sum::<f64>() / ELECTRODES as f64;
        common_sq += common * common;
        own_sq += dev.iter().map(|d| (d - common).powi(2)).sum::<f64>();
    }
    // Unbiased for offsets drawn as common + own per day: the residuals lose a degree of
    // freedom to the day centre and one per day to its common part; the day's common part
    // also carries a tenth of the own variance.
    let dof = (days - 1) as f64;
    let own_var = own_sq / (dof * (ELECTRODES - 1) as f64);
    let common_var = (common_sq / dof - own_var / ELECTRODES as f64).max(0.0);
    Ok(DayOffsetSpread {
        own_counts: own_var.sqrt(),
        common_counts: common_var.sqrt(),
        days,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::CLOSING_SAMPLES;
    use crate::rng::Rng;

    fn closing(day: Option<u32>, level: [f64; ELECTRODES], rng: &mut Rng) -> LabeledClosing {
        LabeledClosing {
            id: format!("c-{day:?}"),
            dir: format!("trials/c-{day:?}").into(),
            rows: (0..CLOSING_SAMPLES)
                .map(|_| std::array::from_fn(|e| (level[e] + rng.normal()) as f32))
                .collect(),
            container: "pp".into(),
            substance: "rice".into(),
            day,
            iteration: None,
        }
    }

    #[test]
    fn recovers_the_common_and_own_spreads_it_was_drawn_with() {
        // 60 days of boards drawn as N(0, 3) shared + N(0, 1.5) each, 20 closings a day whose
        // open-gripper counts also carry the container's own level and sample noise.
        let mut rng = Rng::seed_from_u64(9);
        let stray: [f64; ELECTRODES] = std::array::from_fn(|e| 550.0 + 20.0 * e as f64);
        let mut closings = Vec::new();
        for day in 0..60 {
            let common = 3.0 * rng.normal();
            let offset: [f64; ELECTRODES] =
                std::array::from_fn(|e| stray[e] + common + 1.5 * rng.normal());
            for k in 0..20 {
                let container = (k % 4) as f64; // the same mix of containers every day
                closings.push(closing(Some(day), offset.map(|o| o + container), &mut rng));
            }
        }
        let idx: Vec<usize> = (0..closings.len()).collect();
        let s = estimate_day_offsets(&closings, &idx).unwrap();
        assert_eq!(s.days, 60);
        assert!((s.common_counts - 3.0).abs() < 0.75, "{s:?}");
        assert!((s.own_counts - 1.5).abs() < 0.25, "{s:?}");
    }

    #[test]
    fn needs_two_days_and_a_day_on_every_closing() {
        let mut rng = Rng::seed_from_u64(1);
        let one_day = vec![closing(Some(0), [600.0; ELECTRODES], &mut rng)];
        assert_eq!(
            estimate_day_offsets(&one_day, &[0]),
            Err(DayOffsetError::TooFewDays { days: 1 })
        );
        let undated = vec![
            closing(Some(0), [600.0; ELECTRODES], &mut rng),
            closing(None, [600.0; ELECTRODES], &mut rng),
        ];
        let e = estimate_day_offsets(&undated, &[0, 1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("trials/c-None") && e.contains("`day`"), "{e}");
    }
}
