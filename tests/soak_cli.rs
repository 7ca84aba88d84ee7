//! `robocap soak` as a lab runs it: a short series of live pours on the virtual rig, with
//! faults from a rig TOML and a busy thread, its per-pour lines, its summary and the dataset.

use robocap::dataset::Dataset;
use std::process::Command;

fn robocap() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_robocap"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

#[test]
fn soak_runs_two_pours_keeps_both_and_summarizes() {
    let out = tempfile::tempdir().unwrap();
    let rig = out.path().join("rig.toml");
    // Faults a busy lab PC brings that a pour must get through: short delivery stalls and
    // rare garbage bursts on one jaw, batched scale lines.
    std::fs::write(
        &rig,
        "[faults.teensy0]\nstall = [{ at_s = 1.0, for_s = 0.03 }]\ngarbage_frame_p = 0.002\n\
         [faults.scale]\nbatch_lines = 2\n",
    )
    .unwrap();
    let data = out.path().join("soak");
    let o = robocap()
        .args(["soak", "--pours", "2", "--seed", "5", "--priority", "0"])
        .args(["--load", "1", "--rig-config"])
        .arg(&rig)
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    // One line per pour on stderr, cycling targets and substances.
    assert!(
        stderr.contains("soak 1/2 ") && stderr.contains("water 50 g"),
        "{stderr}"
    );
    assert!(
        stderr.contains("soak 2/2 ") && stderr.contains("vinegar 75 g"),
        "{stderr}"
    );
    assert!(stderr.contains("RSS "), "{stderr}");
    assert!(!stderr.contains("LOST"), "{stderr}");
    for needle in [
        "pours 2 |",
        "failed (lost) 0",
        "mean |true - target|",
        "RSS after warm-up",
        "summary ",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in:\n{stdout}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("soak.json")).unwrap()).unwrap();
    assert_eq!(summary["format"], "robocap-soak/1");
    assert_eq!(summary["pours"], 2);
    assert_eq!(summary["failed"], 0);
    let done = summary["done"].as_u64().unwrap();
    let aborted = summary["aborted"].as_u64().unwrap();
    assert_eq!(done + aborted, 2, "{summary}");
    assert!(summary["rss_after_warmup_kb"].as_u64().unwrap() > 0);
    assert!(summary["rss_end_kb"].as_u64().unwrap() > 0);
    let trials = summary["trials"].as_array().unwrap();
    assert_eq!(trials[0]["substance"], "water");
    assert_eq!(trials[1]["target_g"], 75.0);
    if done > 0 {
        let e = summary["mean_abs_error_g"].as_f64().unwrap();
        assert!(e < 15.0, "mean |error| {e} g");
    }
    // Every trial is kept in one pour dataset.
    let dataset = Dataset::load(&data).expect("the out dir is a pour dataset");
    let mut ids: Vec<&str> = dataset.trials.iter().map(|t| t.id.as_str()).collect();
    ids.sort();
    assert_eq!(ids, ["soak-0000-water-50g", "soak-0001-vinegar-75g"]);
    assert!(data.join("reports/soak-0000-water-50g.json").is_file());
}

#[test]
fn soak_help_teaches() {
    let o = robocap().args(["soak", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    for needle in [
        "LOST",
        "--rig-config",
        "--load",
        "--minutes",
        "VmRSS",
        "Examples:",
    ] {
        assert!(help.contains(needle), "missing {needle:?} in:\n{help}");
    }
}
