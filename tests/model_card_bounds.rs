//! Issue 15.1: every size a model card gives is bounded, with checked arithmetic, before any
//! allocation, and checked against the weight file's actual size; the error names the card
//! and the field. Each shipped kind of model (PWP, BC, RoboCAP and SLURP classifiers) goes
//! through the same shared card reader, and `robocap predict` refuses such a card instead of
//! aborting on a 3 TB allocation or hanging.

use robocap::bc::BcModel;
use robocap::classify::ClassifierModel;
use robocap::pwp::PwpModel;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Copies `models/<stem>.safetensors` and its card into `dir`, changes the card with `edit`.
fn copy_model(dir: &Path, stem: &str, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let src = Path::new(ROOT).join("models").join(stem);
    let name = src.file_name().unwrap().to_owned();
    let weights = dir.join(&name).with_extension("safetensors");
    std::fs::copy(src.with_extension("safetensors"), &weights).unwrap();
    let mut card: Value =
        serde_json::from_str(&std::fs::read_to_string(src.with_extension("json")).unwrap())
            .unwrap();
    edit(&mut card);
    std::fs::write(weights.with_extension("json"), card.to_string()).unwrap();
    weights
}

fn set(card: &mut Value, pointer: &str, v: Value) {
    *card.pointer_mut(pointer).unwrap() = v;
}

/// `load` fails quickly with an error naming the card file and `field`.
fn refused<E: std::fmt::Display, T>(
    weights: &Path,
    field: &str,
    load: impl FnOnce() -> Result<T, E>,
) {
    let t = Instant::now();
    let Err(e) = load() else {
        panic!("{} with a bad {field} loaded", weights.display())
    };
    let e = e.to_string();
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "took {:?}",
        t.elapsed()
    );
    assert!(e.contains(field), "{e}");
    assert!(
        e.contains(".json") || e.contains(".safetensors"),
        "names no file: {e}"
    );
}

#[test]
fn pwp_cards_with_absurd_sizes_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, Value, &str); 6] = [
        (
            "/architecture/hidden",
            4294967297u64.into(),
            "architecture.hidden",
        ),
        (
            "/architecture/blocks",
            1_000_000_000_000u64.into(),
            "architecture.blocks",
        ),
        (
            "/architecture/embedding/dim",
            (1u64 << 40).into(),
            "architecture.embedding.dim",
        ),
        ("/architecture/dropout", 7.5.into(), "architecture.dropout"),
        ("/window_samples", u64::MAX.into(), "window_samples"),
        // Within the bounds, but far more values than the file holds: refused by the file's
        // own tensor shapes before the buffer is allocated, naming the weight file.
        (
            "/architecture/hidden",
            2048.into(),
            "pwp.safetensors: tensor `",
        ),
    ];
    for (pointer, value, field) in cases {
        let w = copy_model(dir.path(), "pwp", |c| set(c, pointer, value));
        refused(&w, field, || PwpModel::load(&w));
    }
}

#[test]
fn bc_and_classifier_cards_go_through_the_same_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let w = copy_model(dir.path(), "bc", |c| {
        set(c, "/architecture/hidden", 4294967297u64.into())
    });
    refused(&w, "architecture.hidden", || BcModel::load(&w));
    let w = copy_model(dir.path(), "bc", |c| {
        set(c, "/architecture/blocks", 1_000_000_000_000u64.into())
    });
    refused(&w, "architecture.blocks", || BcModel::load(&w));

    let w = copy_model(dir.path(), "classifier", |c| {
        set(c, "/network/architecture/hidden", 4294967297u64.into())
    });
    refused(&w, "network.architecture.hidden", || {
        ClassifierModel::load(&w)
    });
    let w = copy_model(dir.path(), "classify/slurp-day", |c| {
        set(c, "/network/hidden/1", (1u64 << 33).into())
    });
    refused(&w, "network.hidden[1]", || ClassifierModel::load(&w));
    let w = copy_model(dir.path(), "classify/slurp-day", |c| {
        set(c, "/network/hidden", Value::Array(vec![60000.into(); 8]))
    });
    refused(&w, "parameters", || ClassifierModel::load(&w));
    let w = copy_model(dir.path(), "classifier", |c| {
        set(c, "/samples", u64::MAX.into())
    });
    refused(&w, "samples", || ClassifierModel::load(&w));
}

#[test]
fn shipped_models_still_load() {
    PwpModel::load(&Path::new(ROOT).join("models/pwp.safetensors")).unwrap();
    BcModel::load(&Path::new(ROOT).join("models/bc.safetensors")).unwrap();
    ClassifierModel::load(&Path::new(ROOT).join("models/classifier.safetensors")).unwrap();
    ClassifierModel::load(&Path::new(ROOT).join("models/classify/slurp-day.safetensors")).unwrap();
}

#[test]
fn predict_refuses_a_card_with_an_absurd_hidden_width() {
    let dir = tempfile::tempdir().unwrap();
    let w = copy_model(dir.path(), "pwp", |c| {
        set(c, "/architecture/hidden", 4294967297u64.into())
    });
    let dataset = Path::new(ROOT).join("../shared/data/robocap-pours-2023");
    let out = dir.path().join("pred");
    let o = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .arg("predict")
        .arg("--model")
        .arg(&w)
        .arg("--dataset")
        .arg(&dataset)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("architecture.hidden is 4294967297"),
        "{stderr}"
    );
    assert!(stderr.contains("pwp.json"), "{stderr}");
}
