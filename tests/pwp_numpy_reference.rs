//! The Rust PWP forward against an independent float64 numpy forward (`tests/pwp_reference.py`)
//! that reads the same safetensors file and model card.
//!
//! Python: `ROBOCAP_PYTHON` if set (it needs `numpy` and `safetensors`); otherwise the venv
//! `target/pyenv`, created on first use with `python3 -m venv` and
//! `pip install numpy safetensors`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod python_env;

use robocap::nn::ResidualMlp;
use robocap::pwp::{
    paper_architecture, Normalization, PwpCard, PwpModel, PwpOutput, PwpPredictor, TrainingInfo,
    WINDOW_SAMPLES,
};
use robocap::rng::Rng;

const SUBSTANCES: usize = 5;
const ELECTRODES: usize = 10;
const CASES: usize = 64;

fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

// ---------------------------------------------------------------------------------------------
// Model and cases

/// A randomly initialised paper-architecture PWP with a non-trivial normalization.
fn test_model() -> PwpModel {
    let spec = paper_architecture(SUBSTANCES, ELECTRODES);
    let mut rng = Rng::seed_from_u64(20_240_917);
    let mlp = ResidualMlp::init(spec, &mut rng);
    let mean = (0..ELECTRODES)
        .map(|_| 600.0 + 250.0 * rng.uniform_f32())
        .collect();
    let std = (0..ELECTRODES)
        .map(|_| 5.0 + 35.0 * rng.uniform_f32())
        .collect();
    let card = PwpCard::new(
        spec,
        ["water", "rice", "sugar", "lentils", "flour"]
            .map(String::from)
            .to_vec(),
        Normalization { mean, std },
        TrainingInfo {
            dataset: "synthetic (tests/pwp_numpy_reference.rs)".into(),
            dataset_sha256: "0".repeat(64),
            train_trials: vec![],
            validation_trials: vec![],
            trial_sha256: Default::default(),
            seed: 20_240_917,
            epochs: 0,
            best_epoch: 0,
            hyperparameters: serde_json::json!({ "init": "random, untrained" }),
            fine_tuned_from: None,
            containers: Vec::new(),
            fill_g: None,
        },
    );
    card.validate().expect("test card is consistent");
    PwpModel { mlp, card }
}

/// Fixed windows of raw counts in 550..=900, with their substance rows: the extremes, the
/// normalization mean (zero input), uniform noise, and smooth per-electrode ramps.
fn test_windows(card: &PwpCard) -> Vec<(Vec<f32>, usize)> {
    let n = WINDOW_SAMPLES * ELECTRODES;
    let mean = &card.kind.normalization.mean;
    let std = &card.kind.normalization.std;
    let mut rng = Rng::seed_from_u64(7);
    let mut cases = vec![
        (vec![550.0; n], 0),
        (vec![900.0; n], 1),
        ((0..n).map(|i| mean[i % ELECTRODES]).collect(), 2),
    ];
    while cases.len() < CASES {
        let k = cases.len();
        let substance = if k % 3 == 0 {
            rng.below(SUBSTANCES)
        } else {
            k % SUBSTANCES
        };
        let window: Vec<f32> = if k % 2 == 0 {
            (0..n)
                .map(|_| (550.0 + 350.0 * rng.uniform_f32()).round())
                .collect()
        } else {
            // Around the mean, drifting across the window like a pour changing the fill.
            let drift: Vec<f32> = (0..ELECTRODES).map(|_| 4.0 * rng.normal() as f32).collect();
            (0..n)
                .map(|i| {
                    let (t, e) = (i / ELECTRODES, i % ELECTRODES);
                    let v = mean[e] + std[e] * (rng.normal() as f32) + drift[e] * t as f32;
                    v.round().clamp(550.0, 900.0)
                })
                .collect()
        };
        cases.push((window, substance));
    }
    cases
}

fn cases_json(cases: &[(Vec<f32>, usize)], outputs: &[PwpOutput]) -> String {
    let list: Vec<serde_json::Value> = cases
        .iter()
        .zip(outputs)
        .map(|((w, s), o)| {
            serde_json::json!({
                "window": w,
                "substance": s,
                "rust": [o.dw_g, o.o_start_s, o.o_end_s],
            })
        })
        .collect();
    serde_json::to_string(&serde_json::json!({ "cases": list })).unwrap()
}

struct Fixture {
    _dir: tempfile::TempDir,
    model_path: PathBuf,
    cases: Vec<(Vec<f32>, usize)>,
    outputs: Vec<PwpOutput>,
}

/// Saves the model, loads it back from disk (the file Python reads) and predicts every case.
fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let model_path = dir.path().join("pwp_reference_test.safetensors");
    test_model().save(&model_path).unwrap();
    let model = PwpModel::load(&model_path).unwrap();
    let cases = test_windows(&model.card);
    let mut predictor = PwpPredictor::new(model, 1);
    let outputs: Vec<PwpOutput> = cases
        .iter()
        .map(|(w, s)| predictor.predict(w, *s))
        .collect();
    assert!(outputs.iter().all(PwpOutput::is_finite));
    // The test only means something if the network does not output zeros everywhere.
    let nonzero = outputs
        .iter()
        .flat_map(|o| [o.dw_g, o.o_start_s, o.o_end_s])
        .filter(|v| *v != 0.0)
        .count();
    assert!(nonzero >= outputs.len(), "only {nonzero} non-zero outputs");
    Fixture {
        _dir: dir,
        model_path,
        cases,
        outputs,
    }
}

fn run_reference(model: &Path, cases: &Path) -> Output {
    let python = python_env::python_with("numpy, safetensors.numpy");
    let script = manifest_dir().join("tests").join("pwp_reference.py");
    Command::new(&python)
        .arg(&script)
        .arg(model)
        .arg(cases)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()))
}

fn describe(out: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn rust_forward_matches_numpy_float64() {
    let f = fixture();
    let cases_path = f.model_path.with_file_name("cases.json");
    std::fs::write(&cases_path, cases_json(&f.cases, &f.outputs)).unwrap();
    let out = run_reference(&f.model_path, &cases_path);
    println!("{}", describe(&out));
    assert!(
        out.status.success(),
        "numpy reference disagrees:\n{}",
        describe(&out)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(&format!("{CASES} cases agree")), "{stdout}");
}

/// The check can fail: one output off by 1e-3 must be reported, naming the case.
#[test]
fn reference_rejects_a_perturbed_output() {
    let f = fixture();
    let mut outputs = f.outputs.clone();
    let bad = 17;
    outputs[bad].dw_g += 1e-3;
    let cases_path = f.model_path.with_file_name("cases_perturbed.json");
    std::fs::write(&cases_path, cases_json(&f.cases, &outputs)).unwrap();
    let out = run_reference(&f.model_path, &cases_path);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "expected a disagreement (exit 1):\n{}",
        describe(&out)
    );
    assert!(
        stdout.contains("DISAGREE: 1 value") && stdout.contains(&format!("case {bad} ")),
        "the report should name case {bad} only:\n{}",
        describe(&out)
    );
}
