//! `robocap-train classify` and `robocap eval-classify` as processes on a tiny simulated grasp
//! set: the files they promise, Table I on stdout, and clear refusals.

use std::path::Path;
use std::process::{Command, Output};

fn run(bin: &str, args: &[&str]) -> Output {
    let out = Command::new(bin).args(args).output().unwrap();
    println!(
        "$ {bin} {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn robocap(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_robocap"), args)
}

fn train(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_robocap-train"), args)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A tiny grasp set (glass and PP, rice and water) of `days` x `iterations` closings.
fn sim_grasps(data: &Path, days: u32, iterations: u32) {
    let (days, iterations) = (days.to_string(), iterations.to_string());
    let sim = robocap(&[
        "sim",
        "grasps",
        "--days",
        &days,
        "--iterations",
        &iterations,
        "--containers",
        "glass,pp",
        "--substances",
        "rice,water",
        "--out",
        s(data),
    ]);
    assert!(sim.status.success());
}

#[test]
fn train_then_eval_classify_writes_table_one_and_confusion_matrices() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("grasps");
    let models = dir.path().join("models");
    let out = dir.path().join("eval");
    sim_grasps(&data, 2, 4);

    let t = train(&[
        "classify",
        "--dataset",
        s(&data),
        "--split",
        "random,day",
        "--model",
        "both",
        "--epochs",
        "20",
        "--out",
        s(&models),
        "--quiet",
    ]);
    assert!(t.status.success());
    for stem in ["robocap-random", "robocap-day", "slurp-random", "slurp-day"] {
        for ext in [".safetensors", ".json", ".train.jsonl", ".loss.png"] {
            let p = models.join(format!("{stem}{ext}"));
            assert!(p.is_file(), "missing {}", p.display());
        }
    }
    let log = std::fs::read_to_string(models.join("robocap-day.train.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 2, "epochs 10 and 20 are validated");

    let e = robocap(&[
        "eval-classify",
        "--dataset",
        s(&data),
        "--model",
        s(&models),
        "--out",
        s(&out),
        "--combined",
    ]);
    assert!(e.status.success());
    let stdout = String::from_utf8_lossy(&e.stdout);
    let table: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("RoboCAP") || l.starts_with("SLURP"))
        .collect();
    assert_eq!(table.len(), 4, "{stdout}");
    assert!(table
        .iter()
        .any(|l| l.contains("day") && l.contains("RoboCAP")));
    // The day split's test set is day 1 (2 x 2 combinations x 4 closings), the random
    // split's a quarter of each combination's 8 closings.
    for l in &table {
        let closings = l.split_whitespace().nth(2);
        let want = if l.contains(" day ") { "16" } else { "8" };
        assert_eq!(closings, Some(want), "{l}");
    }
    for stem in ["robocap-random", "slurp-day"] {
        for what in ["containers", "substances", "combined"] {
            let p = out.join(format!("{stem}-{what}.png"));
            assert!(p.is_file(), "missing {}", p.display());
        }
    }
    assert!(out.join("table1.txt").is_file() && out.join("eval.json").is_file());

    // A model trained on everything has no test closings: refused, saying what to do.
    let all = models.join("all.safetensors");
    let t = train(&[
        "classify",
        "--dataset",
        s(&data),
        "--split",
        "all",
        "--epochs",
        "3",
        "--out",
        s(&all),
        "--quiet",
    ]);
    assert!(t.status.success());
    let e = robocap(&[
        "eval-classify",
        "--dataset",
        s(&data),
        "--model",
        s(&all),
        "--out",
        s(&out),
    ]);
    assert!(!e.status.success());
    let err = String::from_utf8_lossy(&e.stderr);
    assert!(
        err.contains("no test closings") && err.contains("--all-trials"),
        "{err}"
    );
    let e = robocap(&[
        "eval-classify",
        "--dataset",
        s(&data),
        "--model",
        s(&all),
        "--out",
        s(&out),
        "--all-trials",
        "--no-plots",
    ]);
    assert!(e.status.success());

    // One weight file cannot hold two models.
    let t = train(&[
        "classify",
        "--dataset",
        s(&data),
        "--model",
        "both",
        "--epochs",
        "1",
        "--out",
        s(&all),
        "--quiet",
    ]);
    assert!(!t.status.success());
    assert!(String::from_utf8_lossy(&t.stderr).contains("give a folder"));
}

#[test]
fn offset_augmentation_sized_from_the_training_days_lands_in_the_card() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("grasps");
    sim_grasps(&data, 3, 2);
    let model = dir.path().join("m.safetensors");
    let t = train(&[
        "classify",
        "--dataset",
        s(&data),
        "--split",
        "day",
        "--epochs",
        "2",
        "--offset-augmentation-from-days",
        "--out",
        s(&model),
    ]);
    assert!(t.status.success());
    assert!(
        String::from_utf8_lossy(&t.stderr).contains("offset augmentation from 2 training days"),
        "the sizes found are said"
    );
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("m.json")).unwrap()).unwrap();
    let config = &card["training"]["hyperparameters"]["config"];
    assert_eq!(config["offset_augmentation_from_days"], true);
    // The simulated boards move by a few counts a day, shared and per electrode.
    for key in [
        "offset_augmentation_counts",
        "common_offset_augmentation_counts",
    ] {
        let v = config[key].as_f64().unwrap();
        assert!(v > 0.0 && v < 15.0, "{key} = {v}");
    }

    // Giving the size as well is refused, naming both flags.
    let t = train(&[
        "classify",
        "--dataset",
        s(&data),
        "--offset-augmentation-from-days",
        "--offset-augmentation",
        "3",
        "--out",
        s(&model),
    ]);
    assert!(!t.status.success());
    let err = String::from_utf8_lossy(&t.stderr);
    assert!(
        err.contains("--offset-augmentation-from-days") && err.contains("--offset-augmentation"),
        "{err}"
    );
}

#[test]
fn shipped_models_cannot_be_replaced_by_a_default_or_unforced_run() {
    // Issue 15.5: the defaults wrote into models/classify and out/, so a documented command
    // run from the repository replaced the shipped Table I models.
    let help = String::from_utf8_lossy(&train(&["classify", "--help"]).stdout).into_owned();
    assert!(help.contains("runs/classify"), "{help}");
    let help = String::from_utf8_lossy(&robocap(&["eval-classify", "--help"]).stdout).into_owned();
    assert!(help.contains("runs/eval-classify"), "{help}");
    let dir = tempfile::tempdir().unwrap();
    let existing = dir.path().join("robocap-random.safetensors");
    std::fs::write(&existing, "shipped").unwrap();
    // Refused before the (missing) dataset is read.
    let o = train(&[
        "classify",
        "--dataset",
        "no-such-dir",
        "--out",
        s(dir.path()),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("robocap-random.safetensors") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "shipped");
    let o = train(&[
        "classify",
        "--dataset",
        "no-such-dir",
        "--out",
        s(dir.path()),
        "--force",
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-dir"));
}
