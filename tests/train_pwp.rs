//! The PWP trainer end to end on small synthetic pours: reproducibility, the substance filter,
//! fine-tuning with a new substance, and that training actually lowers the loss.

use robocap::dataset::{
    Capacitance, Dataset, DatasetInfo, Trial, TrialKind, TrialMeta, WeightSeries, ELECTRODES,
};
use robocap::pwp::PwpModel;
use robocap::train::pwp::{train_pwp, PwpTrainConfig, PwpTrainJob};
use std::path::Path;

/// A pour whose flow starts at a trial-dependent time: the scale weight ramps up while the
/// lower electrodes' counts fall as the liquid leaves them.
fn synthetic_pour(id: &str, substance: &str, seed: u64) -> Trial {
    let n = 400;
    let start = 120 + (seed as usize * 17) % 60;
    let rate = 0.4 + 0.05 * (seed % 5) as f64; // grams per sample
    let t_s: Vec<f64> = (0..n).map(|i| i as f64 / 100.0).collect();
    let poured = |i: usize| ((i as f64 - start as f64).max(0.0) * rate).min(150.0);
    let counts = (0..n)
        .map(|i| {
            let remaining = 150.0 - poured(i);
            let mut c = [0.0f32; ELECTRODES];
            for (e, v) in c.iter_mut().enumerate() {
                let wiggle = ((i * 7 + e * 13 + seed as usize) % 5) as f32;
                // Whole counts, as the board sends them (the dataset reader refuses others).
                *v = (600.0
                    + 10.0 * e as f32
                    + (remaining as f32) * (0.5 + 0.1 * (e % 5) as f32)
                    + wiggle)
                    .round();
            }
            c
        })
        .collect();
    // The scale sees the flow 0.2 s later.
    let grams = (0..n).map(|i| poured(i.saturating_sub(20))).collect();
    let mut meta = TrialMeta::new(substance, "pp");
    meta.fill_g = Some(150.0);
    Trial {
        id: id.into(),
        meta,
        capacitance: Capacitance::new(t_s.clone(), counts),
        weight: Some(WeightSeries::new(t_s, grams)),
        arm: None,
    }
}

fn synthetic_dataset(root: &Path) -> Dataset {
    let mut trials = Vec::new();
    for (k, s) in ["water", "rice"].iter().enumerate() {
        for i in 0..4 {
            trials.push(synthetic_pour(
                &format!("{s}-{i:02}"),
                s,
                (k * 4 + i) as u64,
            ));
        }
    }
    Dataset {
        root: root.to_owned(),
        info: DatasetInfo::new(TrialKind::Pour),
        trials,
    }
}

fn quick_config(seed: u64) -> PwpTrainConfig {
    PwpTrainConfig {
        epochs: 2,
        seed,
        val_fraction: 0.25,
        ..PwpTrainConfig::default()
    }
}

fn job(dataset: &Dataset, config: PwpTrainConfig) -> PwpTrainJob<'_> {
    PwpTrainJob {
        dataset,
        dataset_label: "synthetic".into(),
        substance: None,
        exclude: Vec::new(),
        init: None,
        config,
        log_path: None,
        progress: false,
    }
}

#[test]
fn same_seed_same_data_gives_an_identical_weight_file() {
    let dir = tempfile::tempdir().unwrap();
    let ds = synthetic_dataset(dir.path());
    let paths: Vec<_> = ["a", "b", "c"]
        .iter()
        .map(|n| dir.path().join(format!("{n}.safetensors")))
        .collect();
    for (p, seed) in paths.iter().zip([7, 7, 8]) {
        train_pwp(job(&ds, quick_config(seed)))
            .unwrap()
            .model
            .save(p)
            .unwrap();
    }
    let bytes: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert_eq!(
        bytes[0], bytes[1],
        "same seed must give the same weight file"
    );
    assert_ne!(bytes[0], bytes[2], "another seed must give other weights");
    // The card is identical too, and names the held-out validation trials.
    let cards: Vec<String> = paths[..2]
        .iter()
        .map(|p| std::fs::read_to_string(p.with_extension("json")).unwrap())
        .collect();
    assert_eq!(cards[0], cards[1]);
    let model = PwpModel::load(&paths[0]).unwrap();
    assert_eq!(
        model.card.training.validation_trials.len(),
        2,
        "one per substance"
    );
    assert_eq!(model.card.training.train_trials.len(), 6);
    assert_eq!(model.card.substances, vec!["rice", "water"]);
}

#[test]
fn training_lowers_the_weight_loss() {
    let dir = tempfile::tempdir().unwrap();
    let ds = synthetic_dataset(dir.path());
    let config = PwpTrainConfig {
        epochs: 6,
        ..quick_config(3)
    };
    let out = train_pwp(job(&ds, config)).unwrap();
    let first = out.epochs.first().unwrap().train;
    let last = out.epochs.last().unwrap().train;
    assert!(
        last.total < 0.5 * first.total,
        "train loss {} -> {}",
        first.total,
        last.total
    );
    let (v0, v1) = (
        out.epochs[0].val.unwrap(),
        out.epochs.last().unwrap().val.unwrap(),
    );
    assert!(
        v1.total < v0.total,
        "validation loss {} -> {}",
        v0.total,
        v1.total
    );
}

#[test]
fn substance_filter_and_fine_tuning_add_a_substance() {
    let dir = tempfile::tempdir().unwrap();
    let ds = synthetic_dataset(dir.path());
    let mut j = job(&ds, quick_config(5));
    j.substance = Some("water".into());
    let water = train_pwp(j).unwrap().model;
    assert_eq!(water.card.substances, vec!["water"]);
    assert!(water
        .card
        .training
        .train_trials
        .iter()
        .chain(&water.card.training.validation_trials)
        .all(|id| id.starts_with("water")));

    // Fine-tune on rice from the water model: rice gets a second embedding row, water keeps its
    // row and the normalization is the water model's.
    let mut j = job(&ds, quick_config(5));
    j.substance = Some("rice".into());
    j.init = Some(water.clone());
    let both = train_pwp(j).unwrap().model;
    assert_eq!(both.card.substances, vec!["water", "rice"]);
    assert_eq!(both.card.kind.normalization, water.card.kind.normalization);
    assert_eq!(both.mlp.spec().embedding.unwrap().rows, 2);
    assert!(both.card.training.fine_tuned_from.is_some());

    let mut j = job(&ds, quick_config(5));
    j.substance = Some("honey".into());
    let err = train_pwp(j).err().expect("no honey trials").to_string();
    assert!(err.contains("honey"), "{err}");
}
