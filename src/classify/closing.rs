//! Labeled closings from a grasp dataset (`robocap-dataset/1`, kind `grasp`): each trial's
//! 200 x 10 counts with its container, substance, day and iteration, checked so that a bad
//! trial is refused with the file, line and field at fault, never half-used.

use super::CLOSING_SAMPLES;
use crate::dataset::{
    Dataset, DatasetError, Trial, TrialError, TrialKind, CAPACITANCE_FILE, ELECTRODES, INFO_FILE,
    META_FILE, TRIALS_DIR,
};
use std::path::PathBuf;

/// Sample period the classifier was built for (100 Hz), s.
const SAMPLE_PERIOD_S: f64 = 0.01;

/// One closing of the gripper with its labels.
#[derive(Debug, Clone, PartialEq)]
pub struct LabeledClosing {
    /// Trial id.
    pub id: String,
    /// The trial's directory (for messages).
    pub dir: PathBuf,
    /// `CLOSING_SAMPLES` rows of e0..e9.
    pub rows: Vec<[f32; ELECTRODES]>,
    /// Container name.
    pub container: String,
    /// Substance name.
    pub substance: String,
    /// Recording day, if `meta.json` has one.
    pub day: Option<u32>,
    /// Iteration within the day, if `meta.json` has one.
    pub iteration: Option<u32>,
}

/// The closing of one trial: exactly [`CLOSING_SAMPLES`] finite samples 10 ms apart. The error
/// names `capacitance.csv` and, where there is one, the line and electrode.
pub fn closing_of(trial: &Trial, dir: PathBuf) -> Result<LabeledClosing, TrialError> {
    let file = dir.join(CAPACITANCE_FILE);
    let cap = &trial.capacitance;
    if cap.len() != CLOSING_SAMPLES {
        return Err(TrialError::file(
            &file,
            format!(
                "{} samples; a closing is exactly {CLOSING_SAMPLES} (2 s at 100 Hz, from the \
                 gripper starting to close)",
                cap.len()
            ),
        ));
    }
    let span = trial.duration_s();
    let want = (CLOSING_SAMPLES - 1) as f64 * SAMPLE_PERIOD_S;
    if (span - want).abs() > 0.05 * want {
        return Err(TrialError::file(
            &file,
            format!(
                "the samples span {span:.3} s; {CLOSING_SAMPLES} samples at 100 Hz span {want:.2} s"
            ),
        )
        .with_column("t_s"));
    }
    for (k, row) in cap.counts.iter().enumerate() {
        if let Some(e) = row.iter().position(|v| !v.is_finite()) {
            // Line 1 is the header.
            return Err(TrialError::at(
                &file,
                k as u64 + 2,
                Some(&format!("e{e}")),
                "not a finite count",
            ));
        }
    }
    Ok(LabeledClosing {
        id: trial.id.clone(),
        dir,
        rows: cap.counts.clone(),
        container: trial.meta.container.clone(),
        substance: trial.meta.substance.clone(),
        day: trial.meta.day,
        iteration: trial.meta.iteration,
    })
}

/// Every closing of a grasp dataset, in trial order. Refuses a dataset of another kind, and
/// reports every bad trial at once ([`DatasetError::BadTrials`]).
pub fn load_closings(dataset: &Dataset) -> Result<Vec<LabeledClosing>, DatasetError> {
    if dataset.info.kind != TrialKind::Grasp {
        return Err(DatasetError::BadInfo(
            TrialError::file(
                dataset.root.join(INFO_FILE),
                format!(
                    "kind is `{}`; the classifier reads closings of the gripper (kind `grasp`)",
                    dataset.info.kind.as_str()
                ),
            )
            .with_column("kind"),
        ));
    }
    let trials_dir = dataset.root.join(TRIALS_DIR);
    let mut closings = Vec::with_capacity(dataset.trials.len());
    let mut errors = Vec::new();
    for t in &dataset.trials {
        match closing_of(t, trials_dir.join(&t.id)) {
            Ok(c) => closings.push(c),
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        return Err(DatasetError::BadTrials(errors));
    }
    if closings.is_empty() {
        return Err(DatasetError::BadInfo(TrialError::file(
            trials_dir,
            "no trials: nothing to classify",
        )));
    }
    Ok(closings)
}

/// An error about one field of a closing's `meta.json` (a split needs a field it lacks, ...).
pub fn meta_error(closing: &LabeledClosing, field: &str, message: String) -> TrialError {
    TrialError::file(closing.dir.join(META_FILE), message).with_column(field)
}
