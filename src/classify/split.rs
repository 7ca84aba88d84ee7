//! Splits of a grasp set into training and test closings, seeded: a random 75/25 split
//! stratified by combined class, leave-the-last-day-out, or everything for training (the
//! shipped model). Whole closings only, so no trial is ever on both sides.

use super::classes::ClassList;
use super::closing::{meta_error, LabeledClosing};
use crate::dataset::DatasetError;
use crate::rng::Rng;
use crate::train::pwp::split::holdout_split;
use serde::{Deserialize, Serialize};

/// How the test closings are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitKind {
    /// A share of every container x substance combination, drawn at random (seeded).
    Random,
    /// Every closing of the last recording day (the highest `day`).
    Day,
    /// No test closings: all train (the model shipped for live use).
    All,
}

impl SplitKind {
    /// Name as on the command line and in tables.
    pub fn as_str(self) -> &'static str {
        match self {
            SplitKind::Random => "random",
            SplitKind::Day => "day",
            SplitKind::All => "all",
        }
    }
}

/// Training and test closings (indices into the closings, sorted) and what chose them.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    /// The kind of split.
    pub kind: SplitKind,
    /// Training closings.
    pub train: Vec<usize>,
    /// Test closings (empty for [`SplitKind::All`]).
    pub test: Vec<usize>,
    /// The day held out by [`SplitKind::Day`].
    pub held_out_day: Option<u32>,
}

/// Combined class of every closing.
pub fn combined_labels(closings: &[LabeledClosing], classes: &ClassList) -> Vec<usize> {
    closings
        .iter()
        .map(|c| {
            let ci = classes
                .container_index(&c.container)
                .expect("listed container");
            let si = classes
                .substance_index(&c.substance)
                .expect("listed substance");
            classes.combined(ci, si)
        })
        .collect()
}

/// Splits `closings`: [`SplitKind::Random`] holds out `round(test_fraction x n)` of every
/// combination's `n` closings (at least one, and never all, when it has two or more), drawn by
/// `rng`; [`SplitKind::Day`] holds out the highest day and needs `day` in every trial's meta
/// (the error names every trial without one) and at least two days.
pub fn split_closings(
    closings: &[LabeledClosing],
    classes: &ClassList,
    kind: SplitKind,
    test_fraction: f64,
    rng: &mut Rng,
) -> Result<Split, DatasetError> {
    let all: Vec<usize> = (0..closings.len()).collect();
    match kind {
        SplitKind::All => Ok(Split {
            kind,
            train: all,
            test: Vec::new(),
            held_out_day: None,
        }),
        SplitKind::Random => {
            let (train, test) =
                holdout_split(&combined_labels(closings, classes), test_fraction, rng);
            Ok(Split {
                kind,
                train,
                test,
                held_out_day: None,
            })
        }
        SplitKind::Day => {
            let (train, test, last) = hold_out_last_day(closings, &all)?;
            Ok(Split {
                kind,
                train,
                test,
                held_out_day: Some(last),
            })
        }
    }
}

/// Splits `idx` into (other days, the highest day) and names that day; needs `day` in every
/// closing's meta (the error names each trial without one) and two days at least.
fn hold_out_last_day(
    closings: &[LabeledClosing],
    idx: &[usize],
) -> Result<(Vec<usize>, Vec<usize>, u32), DatasetError> {
    let mut errors = Vec::new();
    for &i in idx {
        if closings[i].day.is_none() {
            errors.push(meta_error(
                &closings[i],
                "day",
                "no `day`: holding out the last recording day needs every trial's day".into(),
            ));
        }
    }
    if !errors.is_empty() {
        return Err(DatasetError::BadTrials(errors));
    }
    let day = |i: usize| closings[i].day.expect("checked");
    let last = idx
        .iter()
        .map(|&i| day(i))
        .max()
        .expect("closings are not empty");
    if idx.iter().all(|&i| day(i) == last) {
        return Err(DatasetError::BadTrials(vec![meta_error(
            &closings[idx[0]],
            "day",
            format!(
                "every trial is from day {last}; holding out the last day needs two days or more"
            ),
        )]));
    }
    let (held, rest) = idx.iter().partition(|&&i| day(i) == last);
    Ok((rest, held, last))
}

/// The closings of the last day among `train` as validation (for a model that must work on a
/// day it has not seen): returns (fit, validation).
pub fn last_day_validation(
    closings: &[LabeledClosing],
    train: &[usize],
) -> Result<(Vec<usize>, Vec<usize>), DatasetError> {
    hold_out_last_day(closings, train).map(|(fit, val, _)| (fit, val))
}

/// Holds out `fraction` of every combination's training closings for validation (early
/// stopping): returns (fit, validation), both subsets of `train`, sorted.
pub fn validation_split(
    train: &[usize],
    labels: &[usize],
    fraction: f64,
    rng: &mut Rng,
) -> (Vec<usize>, Vec<usize>) {
    if fraction <= 0.0 {
        return (train.to_vec(), Vec::new());
    }
    let groups: Vec<usize> = train.iter().map(|&i| labels[i]).collect();
    let (fit, val) = holdout_split(&groups, fraction, rng);
    (
        fit.into_iter().map(|j| train[j]).collect(),
        val.into_iter().map(|j| train[j]).collect(),
    )
}
