//! `robocap eval-classify`: each classifier on its own test closings (never one it trained on),
//! through the live predictor, as the paper's Table I (container, substance and overall
//! accuracy per model and split) with confusion matrices.

use super::table::TextTable;
use crate::classify::{
    ClassList, ClassifierModel, ClassifierPredictor, ClassifierScores, LabeledClosing, SplitKind,
};
use crate::plot::{confusion_default_size, save_confusion_png, save_confusion_png_sized};
use anyhow::{bail, Result};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Which closings a model is judged on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvalSet {
    /// The test closings its card lists (all must be in the dataset).
    TestSplit,
    /// Every closing of the dataset: for data the model has never seen (another simulated
    /// set, a new recording session).
    AllClosings,
}

/// One model's scores.
#[derive(Debug, Clone, Serialize)]
pub struct ClassifierEvaluation {
    /// How the model is named (its path as given).
    pub label: String,
    /// `RoboCAP` or `SLURP`.
    pub network: String,
    /// The split the model was trained for.
    pub split: SplitKind,
    /// Container and substance names in class order.
    pub classes: ClassList,
    /// Accuracies and confusion matrices.
    pub scores: ClassifierScores,
}

/// Classifies `closings` (those of `set`) with `model` through [`ClassifierPredictor`], the
/// code that runs live. Errors name the trial that cannot be judged.
pub fn evaluate_classifier(
    model: ClassifierModel,
    label: &str,
    closings: &[LabeledClosing],
    set: EvalSet,
) -> Result<ClassifierEvaluation> {
    let card = model.card.clone();
    let by_id: HashMap<&str, &LabeledClosing> =
        closings.iter().map(|c| (c.id.as_str(), c)).collect();
    let chosen: Vec<&LabeledClosing> = match set {
        EvalSet::AllClosings => closings.iter().collect(),
        EvalSet::TestSplit => {
            if card.split.test_trials.is_empty() {
                bail!(
                    "{label}: trained on every closing (split `{}`), so it has no test closings; \
                     judge it on data it has never seen with --all-trials",
                    card.split.kind.as_str()
                );
            }
            let missing: Vec<&str> = card
                .split
                .test_trials
                .iter()
                .map(String::as_str)
                .filter(|id| !by_id.contains_key(id))
                .collect();
            if !missing.is_empty() {
                bail!(
                    "{label}: {} of its {} test trials are not in the dataset (first: {}); is this the dataset it was trained on ({})?",
                    missing.len(),
                    card.split.test_trials.len(),
                    missing[0],
                    card.training.dataset
                );
            }
            card.split
                .test_trials
                .iter()
                .map(|id| by_id[id.as_str()])
                .collect()
        }
    };
    let classes = card.classes.clone();
    let mut predictor = ClassifierPredictor::new(model);
    let mut pairs = Vec::with_capacity(chosen.len());
    for c in chosen {
        let (Some(ci), Some(si)) = (
            classes.container_index(&c.container),
            classes.substance_index(&c.substance),
        ) else {
            bail!(
                "{label}: trial {} is {} with {}, a class the model does not know (containers: {}; substances: {})",
                c.id,
                c.container,
                c.substance,
                classes.containers.join(", "),
                classes.substances.join(", ")
            );
        };
        let result = predictor
            .classify(&c.rows)
            .map_err(|e| anyhow::anyhow!("{label}: trial {}: {e}", c.id))?;
        let best = result.best();
        pairs.push((
            classes.combined(ci, si),
            classes.combined(best.container, best.substance),
        ));
    }
    Ok(ClassifierEvaluation {
        label: label.to_string(),
        network: card.network.name().to_string(),
        split: card.split.kind,
        scores: ClassifierScores::from_pairs(&classes, pairs),
        classes,
    })
}

/// The paper's Table I: one row per model, accuracies in percent.
pub fn table_one(evals: &[ClassifierEvaluation]) -> String {
    let mut t = TextTable::new([
        "model",
        "split",
        "closings",
        "container",
        "substance",
        "overall",
        "weights",
    ]);
    let pct = |v: f64| format!("{:.1} %", 100.0 * v);
    for e in evals {
        t.row([
            e.network.clone(),
            e.split.as_str().to_string(),
            e.scores.closings.to_string(),
            pct(e.scores.container_accuracy),
            pct(e.scores.substance_accuracy),
            pct(e.scores.overall_accuracy),
            e.label.clone(),
        ]);
    }
    t.render()
}

/// Writes `<dir>/<stem>-containers.png` and `-substances.png` (and `-combined.png`, all
/// combinations, when `combined`); returns the paths.
pub fn write_confusion_figures(
    e: &ClassifierEvaluation,
    dir: &Path,
    stem: &str,
    combined: bool,
) -> Result<Vec<PathBuf>> {
    let title = |what: &str| format!("{} ({} split): {what}", e.network, e.split.as_str());
    let mut written = Vec::new();
    let path = dir.join(format!("{stem}-containers.png"));
    save_confusion_png(
        &path,
        &title("containers"),
        &e.classes.containers,
        &e.scores.containers.counts,
    )?;
    written.push(path);
    let path = dir.join(format!("{stem}-substances.png"));
    save_confusion_png(
        &path,
        &title("substances"),
        &e.classes.substances,
        &e.scores.substances.counts,
    )?;
    written.push(path);
    if combined {
        let n = e.classes.combined_len();
        let labels: Vec<String> = (0..n).map(|k| e.classes.combined_name(k)).collect();
        // 81 classes need more room per label than the default size gives.
        let (w, h) = confusion_default_size(n);
        let path = dir.join(format!("{stem}-combined.png"));
        save_confusion_png_sized(
            &path,
            &title("container/substance"),
            &labels,
            &e.scores.combined.counts,
            (w.max(2400), h.max(2200)),
        )?;
        written.push(path);
    }
    Ok(written)
}
