//! End to end through the real `robocap` binary: `predict` (CSV contract, row counts of both
//! window modes, a monotone estimate) and `eval-pwp` (cross-validated model choice, metrics.json,
//! one PNG per trial), on a tiny dataset written with the dataset API and a randomly
//! initialized PWP saved with its card.

use robocap::dataset::{Capacitance, Dataset, DatasetInfo, Trial, TrialKind, TrialMeta};
use robocap::dataset::{WeightSeries, ELECTRODES};
use robocap::nn::{EmbeddingSpec, MlpSpec, ResidualMlp};
use robocap::pwp::{Normalization, PwpCard, PwpModel, TrainingInfo};
use robocap::rng::Rng;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Samples per trial (2.55 s): 25 non-overlapping windows, 246 sliding ones.
const SAMPLES: usize = 255;

/// A pour of `SAMPLES` samples: counts that drift with the pour, a scale that ramps from 0 to
/// 150 g between 0.3 s and 2.3 s.
fn trial(id: &str, substance: &str, phase: f64) -> Trial {
    let t: Vec<f64> = (0..SAMPLES).map(|i| i as f64 / 100.0).collect();
    let counts = t
        .iter()
        .map(|&t| {
            let mut c = [0.0f32; ELECTRODES];
            for (e, v) in c.iter_mut().enumerate() {
                // Whole counts, as the board sends them (the dataset reader refuses others).
                *v = (600.0 + 40.0 * (t * 2.0 + e as f64 * 0.3 + phase).sin() - 20.0 * t).round()
                    as f32;
            }
            c
        })
        .collect();
    let grams = t
        .iter()
        .map(|&t| ((t - 0.3) * 75.0).clamp(0.0, 150.0))
        .collect();
    Trial {
        id: id.into(),
        meta: TrialMeta::new(substance, "pp"),
        capacitance: Capacitance::new(t.clone(), counts),
        weight: Some(WeightSeries::new(t, grams)),
        arm: None,
    }
}

fn write_dataset(root: &Path) {
    let dataset = Dataset {
        root: root.to_path_buf(),
        info: DatasetInfo::new(TrialKind::Pour),
        trials: vec![
            trial("rice-00", "rice", 0.5),
            trial("water-00", "water", 0.0),
            trial("water-01", "water", 1.0),
        ],
    };
    dataset.write(root).expect("dataset written");
}

/// A small randomly initialized PWP (the output bias nudged so that most windows pour
/// something), saved to `path` with its card.
fn write_model(path: &Path, substances: &[&str], train: &[&str], seed: u64) {
    let spec = MlpSpec {
        inputs: 10 * ELECTRODES,
        embedding: Some(EmbeddingSpec {
            rows: substances.len(),
            dim: 8,
        }),
        hidden: 32,
        blocks: 2,
        outputs: 3,
        output_relu: true,
        dropout: 0.05,
    };
    let mut mlp = ResidualMlp::init(spec, &mut Rng::seed_from_u64(seed));
    let bias = spec
        .tensors()
        .into_iter()
        .find(|s| s.name == "out.bias")
        .unwrap();
    mlp.params_mut()[bias.range()].copy_from_slice(&[1.0, 20.0, 20.0]);
    let card = PwpCard::new(
        spec,
        substances.iter().map(|s| s.to_string()).collect(),
        Normalization {
            mean: vec![590.0; ELECTRODES],
            std: vec![30.0; ELECTRODES],
        },
        TrainingInfo {
            dataset: "tiny".into(),
            dataset_sha256: String::new(),
            train_trials: train.iter().map(|s| s.to_string()).collect(),
            validation_trials: vec![],
            trial_sha256: Default::default(),
            seed,
            epochs: 0,
            best_epoch: 0,
            hyperparameters: serde_json::Value::Null,
            fine_tuned_from: None,
            containers: Vec::new(),
            fill_g: None,
        },
    );
    PwpModel { mlp, card }.save(path).expect("model saved");
}

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    dataset: PathBuf,
    model: PathBuf,
}

/// Dataset with rice-00, water-00, water-01; model trained on water-00.
fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let dataset = root.join("data");
    write_dataset(&dataset);
    let model = root.join("pwp.safetensors");
    write_model(&model, &["water", "rice"], &["water-00"], 7);
    Fixture {
        _dir: dir,
        root,
        dataset,
        model,
    }
}

fn robocap(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .expect("robocap runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Parses a predictions CSV into its header and numeric rows.
fn read_csv(path: &Path) -> (String, Vec<[f64; 5]>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3], v[4]]
        })
        .collect();
    (header, rows)
}

fn check_predictions(dir: &Path, expected_rows: usize, step_s: f64, scale: f64) {
    for id in ["rice-00", "water-00", "water-01"] {
        let (header, rows) = read_csv(&dir.join(format!("{id}.csv")));
        assert_eq!(header, "t_s,dw_g,o_start_s,o_end_s,w_hat_g");
        assert_eq!(rows.len(), expected_rows, "{id}");
        let mut w_hat = 0.0;
        for (k, r) in rows.iter().enumerate() {
            assert!(
                (r[0] - k as f64 * step_s).abs() < 1e-9,
                "{id} row {k}: t_s {}",
                r[0]
            );
            assert!(
                r[1] >= 0.0 && r[2] >= 0.0 && r[3] >= 0.0,
                "ReLU outputs: {r:?}"
            );
            w_hat += r[1] * scale;
            assert!(
                (r[4] - w_hat).abs() < 1e-3 * (1.0 + w_hat),
                "{id} row {k}: {r:?}"
            );
        }
        assert!(
            rows.windows(2).all(|w| w[1][4] >= w[0][4]),
            "{id}: w_hat decreases"
        );
        assert!(
            w_hat > 0.0,
            "{id}: the model poured nothing, the test checks little"
        );
    }
}

#[test]
fn predict_writes_one_csv_per_trial_in_both_window_modes() {
    let f = fixture();
    let out = f.root.join("pred");
    let run = robocap(&[
        "predict",
        "--model",
        s(&f.model),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&out),
    ]);
    assert_ok(&run);
    check_predictions(&out, SAMPLES / 10, 0.1, 1.0);

    let out = f.root.join("pred-sliding");
    let run = robocap(&[
        "predict",
        "--model",
        s(&f.model),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&out),
        "--stride",
        "0.01",
    ]);
    assert_ok(&run);
    check_predictions(&out, SAMPLES - 9, 0.01, 0.1);
}

#[test]
fn predict_rejects_a_stride_off_the_sample_grid() {
    let f = fixture();
    let run = robocap(&[
        "predict",
        "--model",
        s(&f.model),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&f.root.join("p")),
        "--stride",
        "0.015",
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("--stride") && err.contains("0.015"), "{err}");
}

#[test]
fn eval_pwp_writes_metrics_and_a_plot_per_trial() {
    let f = fixture();
    let out = f.root.join("eval");
    let run = robocap(&[
        "eval-pwp",
        "--model",
        s(&f.model),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&out),
    ]);
    assert_ok(&run);
    let stdout = String::from_utf8_lossy(&run.stdout);
    for word in ["substance", "tracking", "rice", "water", "overall"] {
        assert!(stdout.contains(word), "table lacks {word}:\n{stdout}");
    }

    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let trials = json["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 3);
    for t in trials {
        let id = t["id"].as_str().unwrap();
        assert_eq!(t["in_sample"], id == "water-00", "{id}");
        assert_eq!(t["model_path"], s(&f.model));
        assert_eq!(t["metrics"]["rows"], SAMPLES - 9);
        let png = std::fs::read(out.join("plots").join(format!("{id}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{id}.png");
        assert!(out.join("predictions").join(format!("{id}.csv")).is_file());
    }
    assert_eq!(json["stride_samples"], 1);
    assert_eq!(json["in_sample_trials"], serde_json::json!(["water-00"]));
    // The in-sample trial is out of the headline: 2 trials overall, 1 water.
    assert_eq!(json["aggregates"]["overall"]["trials"], 2);
    assert_eq!(json["aggregates"]["by_substance"]["water"]["trials"], 1);
    // Water is calibrated on the model's training trial water-00; rice has none.
    let cals = json["calibrations"].as_array().unwrap();
    let cal = |sub: &str| cals.iter().find(|c| c["substance"] == sub).unwrap();
    assert_eq!(cal("water")["trials"], serde_json::json!(["water-00"]));
    assert!(cal("rice")["coefficients"].is_null());

    // With --allow-in-sample it counts, with a warning.
    let out2 = f.root.join("eval2");
    let run = robocap(&[
        "eval-pwp",
        "--model",
        s(&f.model),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&out2),
        "--allow-in-sample",
        "--no-plots",
        "--stride",
        "0.1",
    ]);
    assert_ok(&run);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("WARN") && stderr.contains("water-00"),
        "{stderr}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(json["aggregates"]["overall"]["trials"], 3);
    assert_eq!(json["trials"][0]["metrics"]["rows"], SAMPLES / 10);
    assert!(!out2.join("plots").exists());
}

#[test]
fn eval_pwp_prefers_the_fold_that_held_a_trial_out() {
    let f = fixture();
    let fold_b = f.root.join("fold-b.safetensors");
    write_model(&fold_b, &["water", "rice"], &["water-01", "rice-00"], 8);
    let out = f.root.join("cv");
    let run = robocap(&[
        "eval-pwp",
        "--model",
        s(&f.model),
        "--model",
        s(&fold_b),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&out),
        "--no-plots",
    ]);
    assert_ok(&run);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let judged: Vec<(String, u64, bool)> = json["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["id"].as_str().unwrap().to_string(),
                t["model"].as_u64().unwrap(),
                t["in_sample"].as_bool().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        judged,
        vec![
            ("rice-00".to_string(), 0, false),
            ("water-00".to_string(), 1, false),
            ("water-01".to_string(), 0, false),
        ]
    );
    assert_eq!(json["aggregates"]["overall"]["trials"], 3);
}

#[test]
fn a_substance_missing_from_the_card_fails_naming_it() {
    let f = fixture();
    let oil = f.root.join("oil.safetensors");
    write_model(&oil, &["oil", "vinegar"], &[], 3);
    for sub in ["predict", "eval-pwp"] {
        let run = robocap(&[
            sub,
            "--model",
            s(&oil),
            "--dataset",
            s(&f.dataset),
            "--out",
            s(&f.root.join(sub)),
        ]);
        assert!(!run.status.success(), "{sub} succeeded");
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(err.contains("`rice`"), "{sub}: {err}");
        assert!(err.contains("oil, vinegar"), "{sub}: {err}");
    }
}

#[test]
fn a_missing_model_fails_naming_the_card() {
    let f = fixture();
    let missing = f.root.join("nope.safetensors");
    let run = robocap(&[
        "predict",
        "--model",
        s(&missing),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(&f.root.join("p")),
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("nope"), "{err}");
}

fn predict_into(f: &Fixture, model: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "predict",
        "--model",
        s(model),
        "--dataset",
        s(&f.dataset),
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    robocap(&args)
}

#[test]
fn predict_replaces_existing_csvs_only_with_force() {
    // Issue 15.5: existing prediction files were overwritten silently.
    let f = fixture();
    let out = f.root.join("pred");
    assert_ok(&predict_into(&f, &f.model, &out, &[]));
    let csv = out.join("water-00.csv");
    std::fs::write(&csv, "mine\n").unwrap();
    let run = predict_into(&f, &f.model, &out, &[]);
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains(".csv") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), "mine\n");
    assert_ok(&predict_into(&f, &f.model, &out, &["--force"]));
    check_predictions(&out, SAMPLES / 10, 0.1, 1.0);
    // Only the CSVs: no temporary file is left beside them.
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 3);
}

#[test]
fn a_failed_predict_writes_nothing() {
    // Issue 15.5: rice-00 was written before water-00 failed.
    let f = fixture();
    let rice = f.root.join("rice.safetensors");
    write_model(&rice, &["rice", "oil"], &[], 3);
    let out = f.root.join("pred");
    let run = predict_into(&f, &rice, &out, &[]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("`water`"), "{err}");
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().count() == 0);
}

#[test]
fn predict_refuses_an_absurd_stride_and_a_grasp_dataset() {
    // Issue 15.6: `--stride 1e300` saturated; a grasp dataset was predicted as pours.
    let f = fixture();
    let run = predict_into(&f, &f.model, &f.root.join("p"), &["--stride", "1e300"]);
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("--stride") && err.contains("longer than"),
        "{err}"
    );
    let info = f.dataset.join("dataset.json");
    let text = std::fs::read_to_string(&info).unwrap();
    assert!(text.contains("\"pour\""), "{text}");
    std::fs::write(&info, text.replace("\"pour\"", "\"grasp\"")).unwrap();
    let run = predict_into(&f, &f.model, &f.root.join("p"), &[]);
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("grasp") && err.contains("pours"), "{err}");
    assert!(!f.root.join("p").exists());
}
