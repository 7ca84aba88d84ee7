//! `robocap pour`'s exit codes as a script sees them, on the virtual rig: 0 done, 3 aborted,
//! 4 refused, 5 done but not all kept, 1 set-up errors, 2 usage (clap). Once a pour has run,
//! its outcome is printed whatever could be saved.

use robocap::dataset::Trial;
use std::process::{Command, Output};

/// One robocap process at a time (each runs a real-time rig).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn pour(args: &[&str], out: &std::path::Path) -> (Option<i32>, String, String) {
    let o: Output = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("pour")
        .args(args)
        .args(["--priority", "0", "--out"])
        .arg(out)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn refusals_set_up_errors_and_usage_have_their_codes() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("runs");
    for (args, needle) in [
        (
            &["--target", "50", "--substance", "honey"][..],
            "knows no substance `honey`",
        ),
        (
            &["--target", "1000", "--substance", "water"][..],
            "outside what its overpour polynomial was fitted on",
        ),
        (&["--target=-5", "--substance", "water"][..], "--target"),
    ] {
        let (code, stdout, stderr) = pour(args, &out);
        assert_eq!(code, Some(4), "{args:?}: refused\n{stdout}\n{stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    // The controller's own refusal: a wrist that starts tilted never moves; the outcome is
    // printed and the report kept.
    let rig = dir.path().join("tilted.toml");
    std::fs::write(&rig, "[world]\ninitial_wrist_deg = 20.0\n").unwrap();
    let rig = rig.to_str().unwrap();
    let tilted = ["--target", "50", "--substance", "water", "--id", "tilted"];
    let (code, stdout, stderr) = pour(&[&tilted[..], &["--rig-config", rig]].concat(), &out);
    assert_eq!(code, Some(4), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("outcome: aborted (the wrist is 20.0 deg from upright"),
        "{stdout}"
    );
    assert!(stderr.contains("robocap: pour tilted refused"), "{stderr}");
    assert!(out.join("reports/tilted.json").exists());
    let (code, _, stderr) = pour(
        &[
            "--target",
            "50",
            "--substance",
            "water",
            "--config",
            "/nonexistent/robocap.toml",
        ],
        &out,
    );
    assert_eq!(
        code,
        Some(1),
        "a missing config is a set-up error: {stderr}"
    );
    let (code, _, stderr) = pour(
        &[
            "--target",
            "50",
            "--substance",
            "water",
            "--rig-config",
            "/nonexistent/rig.toml",
        ],
        &out,
    );
    assert_eq!(code, Some(1), "{stderr}");
    let (code, _, _) = pour(&["--substance", "water"], &out);
    assert_eq!(code, Some(2), "clap's usage error");
}

#[test]
fn a_teensy_unplugged_mid_pour_prints_the_outcome_and_exits_aborted() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig.toml");
    std::fs::write(
        &rig,
        "[faults.teensy1]\nvanish = [{ at_s = 4.0, for_s = 60.0 }]\n",
    )
    .unwrap();
    let rig = rig.to_str().unwrap();
    let out = dir.path().join("runs");
    let args = ["--target", "100", "--substance", "water", "--seed", "1"];
    let (code, stdout, stderr) = pour(
        &[&args[..], &["--id", "unplugged", "--rig-config", rig]].concat(),
        &out,
    );
    assert_eq!(code, Some(3), "{stdout}\n{stderr}");
    assert!(stdout.contains("outcome: aborted"), "{stdout}");
    assert!(stdout.contains("jaw 1"), "{stdout}");
    assert!(
        stderr.contains("robocap: pour unplugged aborted"),
        "{stderr}"
    );
    let trial = Trial::load(&out.join("trials/unplugged")).unwrap();
    assert_eq!(trial.meta.extra["outcome"], "aborted");
}

/// A done pour whose scale sends its lines four at a time (one read completes several): every
/// reading is kept in weight.csv, and the exit code is 0. The same pour whose plot cannot be
/// drawn (its file name taken by a folder) is still printed, its trial and report kept, the
/// plot said in `save_problems`, and the exit code is 5.
#[test]
fn batched_scale_lines_are_all_kept_and_a_plot_failure_still_reports() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig.toml");
    std::fs::write(&rig, "[faults.scale]\nbatch_lines = 4\n").unwrap();
    let rig = rig.to_str().unwrap();
    let out = dir.path().join("runs");
    let args = [
        "--target",
        "50",
        "--substance",
        "water",
        "--seed",
        "2",
        "--rig-config",
        rig,
    ];

    let (code, stdout, stderr) = pour(&[&args[..], &["--id", "batched"]].concat(), &out);
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("outcome: done"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("reports/batched.json")).unwrap())
            .unwrap();
    assert_eq!(report["save_problems"], serde_json::json!([]));
    let readings = report["scale"]["readings"].as_u64().unwrap();
    assert!(readings > 50, "{readings}");
    assert_eq!(report["scale"]["ring_full"], 0);
    let trial = Trial::load(&out.join("trials/batched")).unwrap();
    let weight = trial.weight.unwrap();
    assert_eq!(
        weight.len() as u64,
        readings,
        "every reading is in weight.csv"
    );
    assert!(weight.t_s.windows(2).all(|w| w[1] > w[0]));

    std::fs::create_dir_all(out.join("reports/no-plot.png")).unwrap();
    let (code, stdout, stderr) = pour(&[&args[..], &["--id", "no-plot"]].concat(), &out);
    assert_eq!(code, Some(5), "{stdout}\n{stderr}");
    assert!(stdout.contains("outcome: done"), "{stdout}");
    assert!(stdout.contains("target 50.0 g"), "{stdout}");
    assert!(stdout.contains("not kept: the plot"), "{stdout}");
    assert!(stdout.contains("trial  "), "{stdout}");
    assert!(
        stderr.contains("part of its record was not kept"),
        "{stderr}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("reports/no-plot.json")).unwrap())
            .unwrap();
    assert_eq!(report["outcome"], "done");
    assert!(report["plot"].is_null());
    let problem = report["save_problems"][0].as_str().unwrap();
    assert!(problem.contains("no-plot.png"), "{problem}");
    let trial = Trial::load(&out.join("trials/no-plot")).unwrap();
    assert!(trial.weight.is_some());
}

/// `--targets` of eval-pour and eval-replay are checked like pour's `--target`: a negative,
/// zero or absurd target is a set-up error naming the flag and the value, before any work.
#[test]
fn evaluations_refuse_targets_that_are_not_grams() {
    for (command, bad) in [
        ("eval-pour", "-5"),
        ("eval-pour", "50,0"),
        ("eval-replay", "50,-25"),
        ("eval-replay", "1e9"),
    ] {
        let mut c = Command::new(env!("CARGO_BIN_EXE_robocap"));
        c.args([command, "--targets", bad, "--out"])
            .arg(std::env::temp_dir().join("robocap-bad-targets"));
        if command == "eval-replay" {
            // Checked before the dataset is read: any path will do.
            c.args(["--dataset", "/nonexistent"]);
        }
        let o = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(1),
            "{command} --targets {bad}: {stderr}"
        );
        assert!(
            stderr.contains("--targets must be a number of grams in (0, 10000]"),
            "{command} --targets {bad}: {stderr}"
        );
        assert!(!stderr.contains("unexpected argument"), "{stderr}");
    }
}

/// A pour through a robocap.toml whose arm is not there fails as a set-up error and leaves
/// nothing behind: no `dataset.json`, no folder (issue 15.5: it used to leave an empty
/// dataset).
#[test]
fn a_pour_that_cannot_start_leaves_no_empty_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("robocap.toml");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // Port 1 on loopback: nothing listens, the connection is refused at once.
    std::fs::write(
        &config,
        format!(
            "[devices]\nteensy0 = \"/nonexistent/ttyACM0\"\nteensy1 = \"/nonexistent/ttyACM1\"\n\
             arm = \"127.0.0.1:1\"\n[model]\npwp = {:?}\ncalibration = {:?}\n",
            root.join(robocap::rig::VIRTUAL_RIG_MODEL),
            root.join(robocap::rig::VIRTUAL_RIG_CALIBRATION),
        ),
    )
    .unwrap();
    let out = dir.path().join("runs");
    let config = config.to_string_lossy().into_owned();
    let (code, _, stderr) = pour(
        &[
            "--target",
            "50",
            "--substance",
            "water",
            "--config",
            &config,
        ],
        &out,
    );
    assert_eq!(code, Some(1), "a missing arm is a set-up error: {stderr}");
    assert!(
        !out.join("dataset.json").exists(),
        "an empty dataset was left at {}",
        out.display()
    );
}
