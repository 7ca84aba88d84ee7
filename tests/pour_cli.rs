//! `robocap pour` and `robocap bench-loop` as a lab runs them: processes on the virtual rig,
//! their printed summary, the files they leave, and Ctrl-C mid-pour.

mod rig_support;

use rig_support::robocap_toml;
use robocap::dataset::{Dataset, Trial};
use robocap::rig::{VIRTUAL_RIG_CALIBRATION, VIRTUAL_RIG_MODEL};
use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// One robocap process at a time: each runs a real-time rig, and two at once on a 2-core CI
/// machine measure the machine, not robocap.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn robocap() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_robocap"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// The process's stdout, after asserting it exited 0 (both streams shown when it did not).
fn succeeded(o: &std::process::Output) -> String {
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

#[test]
fn pour_prints_the_result_and_keeps_the_trial_plot_and_report() {
    let _one = serial();
    let out = tempfile::tempdir().unwrap();
    let o = robocap()
        .args([
            "pour",
            "--target",
            "60",
            "--substance",
            "water",
            "--seed",
            "2",
        ])
        .args(["--priority", "0", "--id", "cli-water", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = succeeded(&o);
    for needle in [
        "on the virtual rig",
        "stop weight",
        "ready -> forward",
        "forward -> back: estimate",
        "settling -> done",
        "target 60.0 g",
        "error ",
        "outcome: done",
        "wake-up lateness",
        "sample-to-command",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in:\n{stdout}");
    }
    let dataset = Dataset::load(out.path()).expect("the out dir is a pour dataset");
    assert_eq!(dataset.trials.len(), 1);
    assert_eq!(dataset.trials[0].id, "cli-water");
    assert!(out.path().join("reports/cli-water.png").exists());
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.path().join("reports/cli-water.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(report["outcome"], "done");
    let measured = report["measured_g"].as_f64().unwrap();
    assert!((measured - 60.0).abs() < 10.0, "{measured}");

    // The same id again is refused, and nothing is overwritten.
    let again = robocap()
        .args([
            "pour",
            "--target",
            "60",
            "--substance",
            "water",
            "--priority",
            "0",
        ])
        .args(["--id", "cli-water", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds a trial `cli-water`"));
}

#[test]
fn a_bad_substance_or_target_is_refused_with_what_is_known() {
    let _one = serial();
    let out = tempfile::tempdir().unwrap();
    let o = robocap()
        .args([
            "pour",
            "--target",
            "50",
            "--substance",
            "honey",
            "--priority",
            "0",
            "--out",
        ])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("honey") && err.contains("water"), "{err}");
    let o = robocap()
        .args(["pour", "--target", "-5", "--substance", "water"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--target"));
}

#[test]
fn ctrl_c_mid_pour_rotates_back_and_keeps_the_trial() {
    let _one = serial();
    let out = tempfile::tempdir().unwrap();
    let mut child = robocap()
        .args([
            "pour",
            "--target",
            "100",
            "--substance",
            "rice",
            "--priority",
            "0",
        ])
        .args(["--id", "cli-interrupted", "--out"])
        .arg(out.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    // SAFETY: `kill` takes plain integers and touches no memory of ours; the pid is the child
    // this test spawned and has not reaped yet, so it cannot name another process.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    // Aborted safely: the pour ran, so the outcome is printed, and the exit code says aborted.
    assert_eq!(status.code(), Some(3), "{stdout}");
    assert!(
        stdout.contains("forward -> aborting: fault: interrupted by the operator"),
        "{stdout}"
    );
    assert!(stdout.contains("outcome: aborted"), "{stdout}");
    let trial = Trial::load(&out.path().join("trials/cli-interrupted")).unwrap();
    assert_eq!(trial.meta.extra["fault"]["kind"], "interrupted");
    assert!(
        trial.capacitance.len() > 300,
        "{} rows",
        trial.capacitance.len()
    );
}

#[test]
fn bench_loop_compares_the_loop_with_its_baseline() {
    let _one = serial();
    let out = tempfile::tempdir().unwrap();
    let o = robocap()
        .args(["bench-loop", "--seconds", "3", "--priority", "0", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = succeeded(&o);
    for needle in [
        "baseline lateness",
        "loop lateness",
        "lateness ratio loop/baseline: p99",
        "sample-to-command p99.9",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in:\n{stdout}");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("bench-loop.json")).unwrap())
            .unwrap();
    let ticks = doc["loop"]["ticks"].as_u64().unwrap();
    assert!((290..=300).contains(&ticks), "{ticks} ticks in 3 s");
    assert!(doc["baseline_lateness"]["count"].as_u64().unwrap() > 250);
    assert!(doc["ratio_p999"].as_f64().unwrap().is_finite());
    assert!(out.path().join("bench-loop.png").exists());
}

#[test]
fn collect_owe_pours_live_through_a_robocap_toml() {
    let _one = serial();
    use robocap::rig::{Rig, RigConfig};
    let rig = Rig::start(RigConfig::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = robocap_toml(
        &rig,
        dir.path(),
        &root.join(VIRTUAL_RIG_MODEL),
        &root.join(VIRTUAL_RIG_CALIBRATION),
        "[control]\njaw_timeout_s = 0.25\n",
    );
    let out = dir.path().join("owe");
    let o = robocap()
        .args([
            "collect-owe",
            "--substance",
            "water",
            "--stops",
            "40",
            "--repeats",
            "1",
        ])
        .args(["--no-prompt", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    rig.stop().unwrap();
    let stdout = succeeded(&o);
    assert!(stdout.contains("owe-water-s040-r1: done"), "{stdout}");
    let trial = Trial::load(&out.join("trials/owe-water-s040-r1")).unwrap();
    let x = trial.meta.extra["estimate_at_stop_g"].as_f64().unwrap();
    assert!(
        (40.0..42.0).contains(&x),
        "rotated back at the uncorrected stop: {x}"
    );
    assert!(
        trial.meta.final_g.is_some(),
        "the scale's settled weight is the fit's y"
    );
}

#[test]
fn the_shipped_real_data_pwp_and_its_modelled_calibration_pour_live_through_a_robocap_toml() {
    // The real-data PWP reads the wrist angle and 3.2 s of history; vinegar's modelled
    // calibration has a flow term. Both through the live loop, the virtual rig standing in for
    // a lab's devices (its physics are not the authors' rig, so the error is not the point).
    let _one = serial();
    use robocap::rig::{Rig, RigConfig};
    let rig = Rig::start(RigConfig::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = robocap_toml(
        &rig,
        dir.path(),
        &root.join("models/pwp.safetensors"),
        &root.join("calibration/pp-cup-modelled"),
        "",
    );
    let card = robocap::pwp::PwpModel::load(&root.join("models/pwp.safetensors"))
        .unwrap()
        .card;
    assert!(card.kind.context.wrist_deg.is_some() && card.kind.context.history.is_some());
    let vinegar =
        robocap::stop::owe::load_for(&root.join("calibration/pp-cup-modelled"), "vinegar").unwrap();
    assert!(
        vinegar.c3 != 0.0,
        "vinegar's modelled calibration has a flow term"
    );
    let out = dir.path().join("runs");
    let o = robocap()
        .args(["pour", "--target", "75", "--substance", "vinegar"])
        .args(["--priority", "0", "--id", "real-pwp", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    rig.stop().unwrap();
    let stdout = succeeded(&o);
    assert!(stdout.contains("outcome: done"), "{stdout}");
    let trial = Trial::load(&out.join("trials/real-pwp")).unwrap();
    let x = trial.meta.extra["estimate_at_stop_g"].as_f64().unwrap();
    let r = trial.meta.extra["flow_at_stop_g_s"].as_f64().unwrap();
    assert!(x > 0.0 && r.is_finite(), "estimate {x} g at {r} g/s");
}
