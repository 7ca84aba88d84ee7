//! The container and substance classifier: closings from a grasp dataset, the splits, training
//! both networks on a tiny simulated set, the model files and their checked loading, and the
//! predictor against the trainer's own scores.

use robocap::classify::split::{
    combined_labels, last_day_validation, split_closings, validation_split,
};
use robocap::classify::{
    load_closings, ClassList, ClassifierModel, ClassifierPredictor, ClosingError, LabeledClosing,
    SplitKind,
};
use robocap::dataset::{Dataset, DatasetError, Trial};
use robocap::eval::classify::{evaluate_classifier, EvalSet};
use robocap::pwp::card_path;
use robocap::rng::Rng;
use robocap::sim::dataset::{grasp_configs, write_grasps, GraspVariation};
use robocap::sim::{Container, Substance};
use robocap::train::classify::{
    train_classifier, ClassifyTrainConfig, ClassifyTrainJob, NetworkKind,
};
use serde_json::json;
use std::path::Path;
use std::sync::OnceLock;

const CONTAINERS: [Container; 3] = [Container::Glass, Container::Pp, Container::Ceramic];
const SUBSTANCES: [Substance; 3] = [Substance::Water, Substance::Rice, Substance::Oats];
const DAYS: u32 = 2;
const ITERATIONS: u32 = 8;

/// A tiny grasp set on disk (3 containers x 3 substances x 2 days x 8 closings = 144), written
/// once per test binary.
fn tiny_dataset() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let configs = grasp_configs(
            &CONTAINERS,
            &SUBSTANCES,
            DAYS,
            ITERATIONS,
            3,
            &GraspVariation::default(),
        );
        write_grasps(
            dir.path(),
            &configs,
            json!({"test": "tests/classify.rs"}),
            |_| {},
        )
        .unwrap();
        dir
    })
    .path()
}

fn tiny_closings() -> Vec<LabeledClosing> {
    load_closings(&Dataset::load(tiny_dataset()).unwrap()).unwrap()
}

fn classes_of(closings: &[LabeledClosing]) -> ClassList {
    ClassList::from_labels(
        closings
            .iter()
            .map(|c| (c.container.as_str(), c.substance.as_str())),
    )
}

/// Short runs: enough to be clearly above chance on the tiny set, fast on 2 cores.
fn quick_config() -> ClassifyTrainConfig {
    ClassifyTrainConfig {
        epochs: 150,
        eval_every: 10,
        val_fraction: 0.2,
        threads: 2,
        ..ClassifyTrainConfig::default()
    }
}

/// Models trained once per binary: (network, split) -> (outcome's model, test overall).
fn trained(network: NetworkKind) -> &'static (ClassifierModel, f64, f64) {
    static ROBOCAP: OnceLock<(ClassifierModel, f64, f64)> = OnceLock::new();
    static SLURP: OnceLock<(ClassifierModel, f64, f64)> = OnceLock::new();
    let cell = match network {
        NetworkKind::Robocap => &ROBOCAP,
        NetworkKind::Slurp => &SLURP,
    };
    cell.get_or_init(|| {
        let closings = tiny_closings();
        let out = train_classifier(ClassifyTrainJob {
            closings: &closings,
            dataset_label: "tiny".into(),
            network,
            split: SplitKind::Random,
            config: quick_config(),
            log_path: None,
            progress: false,
        })
        .unwrap();
        let test = out.test.expect("random split has test closings");
        println!(
            "{network:?} on the tiny set: test container {:.3}, substance {:.3}, overall {:.3} (kept epoch {})",
            test.container_accuracy,
            test.substance_accuracy,
            test.overall_accuracy,
            out.model.card.training.best_epoch
        );
        (out.model, test.overall_accuracy, test.container_accuracy)
    })
}

#[test]
fn closings_load_with_labels_and_bad_trials_are_named() {
    let closings = tiny_closings();
    assert_eq!(closings.len(), 3 * 3 * DAYS as usize * ITERATIONS as usize);
    let c = closings.iter().find(|c| c.id == "pp-rice-d1-i03").unwrap();
    assert_eq!((c.container.as_str(), c.substance.as_str()), ("pp", "rice"));
    assert_eq!((c.day, c.iteration), (Some(1), Some(3)));
    assert_eq!(c.rows.len(), 200);

    // A short closing and a pour dataset are refused with the file at fault.
    let dir = tempfile::tempdir().unwrap();
    let mut ds = Dataset::load(tiny_dataset()).unwrap();
    ds.trials.truncate(2);
    let short: &mut Trial = &mut ds.trials[1];
    short.capacitance.t_s.truncate(150);
    short.capacitance.counts.truncate(150);
    let short_id = short.id.clone();
    ds.write(dir.path()).unwrap();
    let err = load_closings(&Dataset::load(dir.path()).unwrap()).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains(&short_id)
            && text.contains("capacitance.csv")
            && text.contains("150 samples"),
        "{text}"
    );
    assert!(matches!(err, DatasetError::BadTrials(ref v) if v.len() == 1));

    let mut pours = Dataset::load(dir.path()).unwrap();
    pours.info.kind = robocap::dataset::TrialKind::Pour;
    let err = load_closings(&pours).unwrap_err().to_string();
    assert!(
        err.contains("dataset.json") && err.contains("kind") && err.contains("grasp"),
        "{err}"
    );
}

#[test]
fn random_split_is_stratified_and_disjoint_day_split_holds_out_the_last_day() {
    let closings = tiny_closings();
    let classes = classes_of(&closings);
    let labels = combined_labels(&closings, &classes);
    let split = split_closings(
        &closings,
        &classes,
        SplitKind::Random,
        0.25,
        &mut Rng::seed_from_u64(1),
    )
    .unwrap();
    let per_class = closings.len() / 9; // 16
    for k in 0..9 {
        let held = split.test.iter().filter(|&&i| labels[i] == k).count();
        assert_eq!(held, per_class / 4, "combination {k}");
    }
    assert!(split.train.iter().all(|i| !split.test.contains(i)));
    assert_eq!(split.train.len() + split.test.len(), closings.len());
    // Seeded: the same seed, the same split; another seed, another.
    let again = split_closings(
        &closings,
        &classes,
        SplitKind::Random,
        0.25,
        &mut Rng::seed_from_u64(1),
    )
    .unwrap();
    assert_eq!(again, split);
    let other = split_closings(
        &closings,
        &classes,
        SplitKind::Random,
        0.25,
        &mut Rng::seed_from_u64(2),
    )
    .unwrap();
    assert_ne!(other.test, split.test);

    let (fit, val) = validation_split(&split.train, &labels, 0.2, &mut Rng::seed_from_u64(3));
    assert!(val
        .iter()
        .all(|i| split.train.contains(i) && !fit.contains(i)));
    assert_eq!(fit.len() + val.len(), split.train.len());
    for k in 0..9 {
        assert!(
            val.iter().any(|&i| labels[i] == k),
            "no validation closing of class {k}"
        );
    }

    let day = split_closings(
        &closings,
        &classes,
        SplitKind::Day,
        0.25,
        &mut Rng::seed_from_u64(1),
    )
    .unwrap();
    assert_eq!(day.held_out_day, Some(DAYS - 1));
    assert!(day.test.iter().all(|&i| closings[i].day == Some(DAYS - 1)));
    assert!(day.train.iter().all(|&i| closings[i].day != Some(DAYS - 1)));
    assert_eq!(day.test.len(), closings.len() / DAYS as usize);

    // Validating on the last day of the training split: with two days, the day split leaves
    // one training day and no other to validate on; the random split's last day validates.
    assert!(last_day_validation(&closings, &day.train).is_err());
    let (fit, val) = last_day_validation(&closings, &split.train).unwrap();
    assert!(val.iter().all(|&i| closings[i].day == Some(DAYS - 1)));
    assert!(fit.iter().all(|&i| closings[i].day != Some(DAYS - 1)));
    assert_eq!(fit.len() + val.len(), split.train.len());

    // Without days in meta the day split names the file and the field.
    let mut no_day = closings.clone();
    no_day[5].day = None;
    let err = split_closings(
        &no_day,
        &classes,
        SplitKind::Day,
        0.25,
        &mut Rng::seed_from_u64(1),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("meta.json") && err.contains("`day`") && err.contains(&no_day[5].id),
        "{err}"
    );
}

#[test]
fn both_networks_learn_the_tiny_set_well_above_chance() {
    // 9 combinations: chance is 11 %. These classes are easy in the simulator.
    let (_, robocap_overall, robocap_container) = trained(NetworkKind::Robocap);
    let (_, slurp_overall, slurp_container) = trained(NetworkKind::Slurp);
    assert!(*robocap_overall >= 0.6, "RoboCAP overall {robocap_overall}");
    assert!(
        *robocap_container >= 0.8,
        "RoboCAP container {robocap_container}"
    );
    assert!(*slurp_overall >= 0.4, "SLURP overall {slurp_overall}");
    assert!(*slurp_container >= 0.6, "SLURP container {slurp_container}");
}

#[test]
fn the_card_round_trips_and_the_predictor_agrees_with_the_trainer() {
    for network in [NetworkKind::Robocap, NetworkKind::Slurp] {
        let (model, test_overall, _) = trained(network);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        model.save(&path).unwrap();
        let back = ClassifierModel::load(&path).unwrap();
        // serde_json's default float parser may be one ulp off (the `float_roundtrip` feature
        // is not enabled), so numbers are compared to a relative 1e-12.
        assert_json_close(
            &serde_json::to_value(&back.card).unwrap(),
            &serde_json::to_value(&model.card).unwrap(),
            "card",
        );
        assert_eq!(back.net.params(), model.net.params());
        // Same bytes for the same model.
        let bytes = std::fs::read(&path).unwrap();
        back.save(&path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), bytes);

        let card = &back.card;
        assert_eq!(card.classes.containers, ["ceramic", "glass", "pp"]);
        assert_eq!(card.classes.substances, ["oats", "rice", "water"]);
        assert_eq!(card.split.kind, SplitKind::Random);
        assert_eq!(card.split.test_trials.len(), 36);
        assert!(card
            .training
            .train_trials
            .iter()
            .all(|t| !card.split.test_trials.contains(t)));
        assert_eq!(card.training.dataset_sha256.len(), 64);
        assert!(card.metrics.contains_key("test") && card.metrics.contains_key("validation"));

        // The live predictor on the card's test closings gives the trainer's test accuracy.
        let closings = tiny_closings();
        let e = evaluate_classifier(back, "m", &closings, EvalSet::TestSplit).unwrap();
        assert_eq!(e.scores.closings, 36);
        assert!(
            (e.scores.overall_accuracy - test_overall).abs() < 1e-9,
            "{network:?}: predictor {} vs trainer {test_overall}",
            e.scores.overall_accuracy
        );
    }
}

#[test]
fn the_predictor_returns_ranked_probabilities_and_refuses_bad_closings() {
    let (model, _, _) = trained(NetworkKind::Robocap);
    let closings = tiny_closings();
    let mut p = ClassifierPredictor::new(model.clone());
    let c = &closings[0];
    let r = p.classify(&c.rows).unwrap();
    let all = r.top(100);
    assert_eq!(all.len(), 9);
    assert!(all.windows(2).all(|w| w[0].probability >= w[1].probability));
    let total: f32 = all.iter().map(|c| c.probability).sum();
    assert!((total - 1.0).abs() < 1e-4, "probabilities sum to {total}");
    let cs: f32 = r.container_probabilities().iter().sum();
    assert!((cs - 1.0).abs() < 1e-4);
    assert_eq!(r.best(), all[0]);
    assert_eq!(r.top(2).len(), 2);
    assert!(r
        .classes()
        .containers
        .contains(&r.container_name(&r.best()).to_string()));

    assert_eq!(
        p.classify(&c.rows[..199]).unwrap_err(),
        ClosingError::WrongLength {
            expected: 200,
            found: 199
        }
    );
    let mut bad = c.rows.clone();
    bad[17][4] = f32::NAN;
    assert_eq!(
        p.classify(&bad).unwrap_err(),
        ClosingError::NonFinite {
            sample: 17,
            electrode: 4
        }
    );
}

/// Asserts two JSON values are equal, numbers to a relative 1e-12; names the first path that
/// differs.
fn assert_json_close(a: &serde_json::Value, b: &serde_json::Value, at: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(y.abs()),
                "{at}: {x} vs {y}"
            );
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}: lengths");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                assert_json_close(x, y, &format!("{at}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}: keys"
            );
            for (k, v) in x {
                assert_json_close(v, &y[k], &format!("{at}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// Edits the card beside `path` with `f` and returns the load error.
fn load_error_after(path: &Path, f: impl FnOnce(&mut serde_json::Value)) -> String {
    let cpath = card_path(path);
    let original = std::fs::read_to_string(&cpath).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&original).unwrap();
    f(&mut v);
    std::fs::write(&cpath, serde_json::to_string(&v).unwrap()).unwrap();
    let err = ClassifierModel::load(path)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    std::fs::write(&cpath, original).unwrap();
    err
}

#[test]
fn loading_rejects_wrong_shapes_names_and_cards_with_a_clear_message() {
    let (model, _, _) = trained(NetworkKind::Robocap);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.safetensors");
    model.save(&path).unwrap();
    assert!(ClassifierModel::load(&path).is_ok());

    let e = load_error_after(&path, |v| {
        v["network"]["architecture"]["hidden"] = json!(128)
    });
    assert!(
        e.contains("`projection.weight`") && e.contains("shape"),
        "{e}"
    );
    let e = load_error_after(&path, |v| v["network"]["architecture"]["blocks"] = json!(5));
    assert!(e.contains("`linears.4.weight` is missing"), "{e}");
    let e = load_error_after(&path, |v| {
        v["classes"]["substances"]
            .as_array_mut()
            .unwrap()
            .push(json!("honey"))
    });
    assert!(
        e.contains("architecture.outputs is 9") && e.contains("4 substances"),
        "{e}"
    );
    let e = load_error_after(&path, |v| v["classes"]["containers"][1] = json!("ceramic"));
    assert!(e.contains("classes.containers lists a name twice"), "{e}");
    let e = load_error_after(&path, |v| v["normalization"]["std"][7] = json!(0.0));
    assert!(e.contains("normalization.std[7]"), "{e}");
    let e = load_error_after(&path, |v| {
        v["normalization"]["mean"].as_array_mut().unwrap().pop();
    });
    assert!(e.contains("1999 means"), "{e}");
    let e = load_error_after(&path, |v| v["model"] = json!("pwp"));
    assert!(e.contains("model is `pwp`, expected `classifier`"), "{e}");
    let e = load_error_after(&path, |v| v["network"]["kind"] = json!("resnet"));
    assert!(e.contains("c.json") && e.contains("resnet"), "{e}");

    // A SLURP card in front of RoboCAP weights: every tensor name is wrong.
    let (slurp, _, _) = trained(NetworkKind::Slurp);
    let spath = dir.path().join("s.safetensors");
    slurp.save(&spath).unwrap();
    std::fs::copy(card_path(&spath), card_path(&path)).unwrap();
    let e = ClassifierModel::load(&path)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("c.safetensors") && e.contains("tensor `"), "{e}");
    std::fs::write(&path, b"not safetensors").unwrap();
    let e = ClassifierModel::load(&path)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a valid safetensors"), "{e}");
}

#[test]
fn the_same_seed_gives_the_same_weights() {
    let closings = tiny_closings();
    let run = |seed| {
        train_classifier(ClassifyTrainJob {
            closings: &closings,
            dataset_label: "tiny".into(),
            network: NetworkKind::Robocap,
            split: SplitKind::Day,
            config: ClassifyTrainConfig {
                epochs: 5,
                eval_every: 5,
                seed,
                ..quick_config()
            },
            log_path: None,
            progress: false,
        })
        .unwrap()
        .model
    };
    let (a, b, c) = (run(1), run(1), run(2));
    assert_eq!(a.net.params(), b.net.params());
    assert_ne!(a.net.params(), c.net.params());
    assert_eq!(a.card.split.held_out_day, Some(DAYS - 1));
}

/// The predictor's time per closing, hot (the same closing over and over, weights in cache)
/// with denormals flushed as on the control thread, against the 10 ms tick. A measurement,
/// not a gate: `cargo test --release --test classify -- --ignored --nocapture
/// classify_time`. Uses the shipped model (`models/classifier.safetensors`), whose weights a
/// decayed training left full of tiny values, when it is there.
#[test]
#[ignore]
fn classify_time_per_closing_hot_with_denormals_flushed() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/classifier.safetensors");
    let mut predictors = Vec::new();
    if shipped.is_file() {
        predictors.push((
            "shipped RoboCAP",
            ClassifierPredictor::load(&shipped).unwrap(),
        ));
    }
    predictors.push((
        "tiny-set RoboCAP",
        ClassifierPredictor::new(trained(NetworkKind::Robocap).0.clone()),
    ));
    predictors.push((
        "tiny-set SLURP",
        ClassifierPredictor::new(trained(NetworkKind::Slurp).0.clone()),
    ));
    let closing = tiny_closings()[0].rows.clone();
    for ftz in [false, true] {
        std::thread::scope(|s| {
            s.spawn(|| {
                if ftz {
                    assert!(robocap_rt::flush_denormals(), "no FTZ on this platform");
                }
                for (name, p) in predictors.iter_mut() {
                    for _ in 0..200 {
                        std::hint::black_box(p.classify(&closing).unwrap().best());
                    }
                    let mut us: Vec<f64> = (0..2000)
                        .map(|_| {
                            let t = std::time::Instant::now();
                            std::hint::black_box(p.classify(std::hint::black_box(&closing)).unwrap().best());
                            t.elapsed().as_secs_f64() * 1e6
                        })
                        .collect();
                    us.sort_by(f64::total_cmp);
                    println!(
                        "{name:>16} ftz={ftz}: median {:.0} us, p99 {:.0} us, max {:.0} us ({:.1} % of a 10 ms tick at the median)",
                        us[1000],
                        us[1980],
                        us[1999],
                        us[1000] / 100.0
                    );
                }
            });
        });
    }
}
