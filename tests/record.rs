//! `robocap record`: training pours by the paper's protocol (tilt to the largest angle, hold,
//! rotate back), on the virtual rig in virtual time and live through a robocap.toml, kept as
//! trials like the authors' recordings.

mod rig_support;

use rig_support::robocap_toml;
use robocap::dataset::{ArmPhase, Dataset, Trial};
use robocap::rig::{Rig, RigConfig, VIRTUAL_RIG_CALIBRATION, VIRTUAL_RIG_MODEL};
use std::path::Path;
use std::process::Command;

fn robocap(args: &[&str], out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{args:?}\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

/// The largest tilt the trial reached, and how long the wrist stayed within 0.5 deg of it while
/// the phase was still forward (the hold), s.
fn tilt_and_hold(t: &Trial) -> (f64, f64) {
    let arm = t.arm.as_ref().expect("arm.csv");
    let max = arm.angle_deg.iter().copied().fold(0.0, f64::max);
    let held: Vec<f64> = arm
        .t_s
        .iter()
        .zip(&arm.angle_deg)
        .zip(&arm.phase)
        .filter(|((_, a), p)| **a > max - 0.5 && **p == Some(ArmPhase::Forward))
        .map(|((t, _), _)| *t)
        .collect();
    let hold = held.last().unwrap_or(&0.0) - held.first().unwrap_or(&0.0);
    (max, hold)
}

#[test]
fn virtual_pours_tilt_hold_and_come_back_and_a_second_run_continues_the_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("honey");
    let stdout = robocap(
        &[
            "record",
            "--substance",
            "honey",
            "--trials",
            "2",
            "--hold",
            "4",
        ],
        &out,
    );
    assert!(
        stdout.contains("honey-01: done") && stdout.contains("honey-02: done"),
        "{stdout}"
    );
    robocap(
        &[
            "record",
            "--substance",
            "honey",
            "--trials",
            "1",
            "--hold",
            "4",
        ],
        &out,
    );
    let ds = Dataset::load(&out).unwrap();
    let ids: Vec<&str> = ds.trials.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(ids, ["honey-01", "honey-02", "honey-03"]);
    for t in &ds.trials {
        let (max, hold) = tilt_and_hold(t);
        assert!(
            (123.0..125.0).contains(&max),
            "{}: largest tilt {max}",
            t.id
        );
        assert!((3.9..4.6).contains(&hold), "{}: held {hold} s", t.id);
        let arm = t.arm.as_ref().unwrap();
        assert!(
            arm.angle_deg.last().unwrap().abs() < 1.5,
            "{}: back upright",
            t.id
        );
        let poured = t.meta.final_g.unwrap();
        assert!(poured > 100.0 && poured < 150.0, "{}: {poured} g", t.id);
        assert_eq!(t.meta.extra["policy"], "protocol");
        assert_eq!(t.meta.extra["protocol"]["hold_s"], 4.0);
        assert!(t.weight.is_some());
    }
    // Each pour its own simulator seed: the recordings differ.
    assert_ne!(
        ds.trials[0].capacitance.counts[500],
        ds.trials[1].capacitance.counts[500]
    );
}

#[test]
fn a_live_recording_through_a_robocap_toml_holds_at_the_angle_asked_for() {
    let rig = Rig::start(RigConfig::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = robocap_toml(
        &rig,
        dir.path(),
        &root.join(VIRTUAL_RIG_MODEL),
        &root.join(VIRTUAL_RIG_CALIBRATION),
        "",
    );
    let out = dir.path().join("water");
    let config = config.to_string_lossy().into_owned();
    let stdout = robocap(
        &[
            "record",
            "--substance",
            "water",
            "--trials",
            "1",
            "--forward-speed",
            "30",
            "--max-angle",
            "60",
            "--hold",
            "1",
            "--no-prompt",
            "--config",
            &config,
        ],
        &out,
    );
    rig.stop().unwrap();
    assert!(stdout.contains("water-01: done"), "{stdout}");
    let t = Trial::load(&out.join("trials/water-01")).unwrap();
    let (max, hold) = tilt_and_hold(&t);
    assert!((59.0..63.0).contains(&max), "largest tilt {max}");
    assert!((0.8..1.5).contains(&hold), "held {hold} s");
    assert_eq!(t.meta.extra["policy"], "protocol");
}
