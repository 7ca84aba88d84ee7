//! Issue 15.5: `robocap-train pwp` refuses bad hyperparameters up front (no panic on
//! `--epochs 0`, no run on `--lr NaN`) and never replaces an existing model without `--force`.

use std::path::Path;
use std::process::{Command, Output};

fn train(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_robocap-train"))
        .arg("pwp")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bad_hyperparameters_are_refused_before_anything_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.safetensors");
    let out = out.to_str().unwrap();
    for (flag, value, key) in [
        ("--epochs", "0", "epochs is 0"),
        ("--lr", "NaN", "lr is NaN"),
        ("--lr", "-1", "lr is -1"),
        ("--val-fraction", "1.5", "val_fraction"),
        ("--threads", "0", "threads"),
    ] {
        // The dataset does not exist: the flags are refused before it is read.
        let o = train(&["--dataset", "no-such-dir", "--out", out, flag, value]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{flag} {value}: {stderr}");
        assert!(stderr.contains(key), "{flag} {value}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn an_existing_model_or_log_is_not_replaced_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.safetensors");
    for existing in ["m.safetensors", "m.json", "m.train.jsonl"] {
        let p = dir.path().join(existing);
        std::fs::write(&p, "old").unwrap();
        let o = train(&["--dataset", "no-such-dir", "--out", out.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(existing) && stderr.contains("--force"),
            "{stderr}"
        );
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        std::fs::remove_file(&p).unwrap();
    }
    // With --force the check passes and the (missing) dataset is what fails.
    std::fs::write(&out, "old").unwrap();
    let o = train(&[
        "--dataset",
        "no-such-dir",
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("no-such-dir"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "old");
    assert!(Path::new(&out).exists());
}

#[test]
fn an_existing_bc_model_is_not_replaced_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bc.safetensors");
    std::fs::write(&out, "shipped").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_robocap-train"))
        .args([
            "bc",
            "--dataset",
            "no-such-dir",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("bc.safetensors") && stderr.contains("--force"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "shipped");
}
