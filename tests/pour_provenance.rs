//! `robocap pour --config` checks the overpour calibration's provenance against its setup: a
//! calibration fitted for another PWP, speed, container, fill or controller is refused before
//! the arm moves, naming what differs; `--override-calibration` pours and records it.

mod rig_support;

use rig_support::robocap_toml;
use robocap::dataset::Trial;
use robocap::rig::{Rig, RigConfig, VIRTUAL_RIG_CALIBRATION, VIRTUAL_RIG_MODEL};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Exit code of a refused pour (src/bin/robocap/exit.rs).
const REFUSED: i32 = 4;
/// Exit code of a set-up error (devices, files).
const SETUP: i32 = 1;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A robocap.toml whose arm is an address nothing listens on: a pour that got past its checks
/// fails connecting to it (a set-up error); one refused never tries.
fn unreachable_rig_toml(dir: &Path, pwp: &Path, calibration: &Path, extra: &str) -> PathBuf {
    let config = dir.join("robocap.toml");
    std::fs::write(
        &config,
        format!(
            "[devices]\nteensy0 = \"/nonexistent/t0\"\nteensy1 = \"/nonexistent/t1\"\n\
             arm = \"127.0.0.1:1\"\narm_io_timeout_ms = 200\n[model]\npwp = {pwp:?}\n\
             calibration = {calibration:?}\n{extra}"
        ),
    )
    .unwrap();
    config
}

fn pour(config: &Path, args: &[&str], out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args(["pour", "--target", "80", "--substance", "water", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_calibration_fitted_for_another_setup_is_refused_naming_the_part_that_differs() {
    let dir = tempfile::tempdir().unwrap();
    let sim_model = root().join(VIRTUAL_RIG_MODEL);
    let sim_cal = root().join(VIRTUAL_RIG_CALIBRATION);
    // A calibration file without a [provenance] table: it says nothing of what it is for.
    let bare = dir.path().join("bare");
    std::fs::create_dir(&bare).unwrap();
    let text = std::fs::read_to_string(sim_cal.join("owe-water.toml")).unwrap();
    let start = text.find("[provenance]").unwrap();
    let end = start + text[start..].find("\n[fit]").unwrap();
    std::fs::write(
        bare.join("owe-water.toml"),
        format!("{}{}", &text[..start], &text[end..]),
    )
    .unwrap();

    let cases: [(&str, &Path, &Path, &str, &[&str]); 6] = [
        (
            "rotate-back speed",
            &sim_model,
            &sim_cal,
            "[control]\nback_deg_s = 20.0\n",
            &[],
        ),
        (
            "container",
            &sim_model,
            &sim_cal,
            "container = \"glass\"\n",
            &[],
        ),
        ("fill", &sim_model, &sim_cal, "", &["--fill", "100"]),
        (
            "PWP",
            &root().join("models/pwp.safetensors"),
            &sim_cal,
            "",
            &[],
        ),
        (
            "controller",
            &sim_model,
            &root().join("calibration"),
            "",
            &[],
        ),
        ("provenance", &sim_model, &bare, "", &[]),
    ];
    for (part, pwp, cal, extra, args) in cases {
        // Appended to [model] (the container) or a section of its own.
        let config = unreachable_rig_toml(dir.path(), pwp, cal, extra);
        let out = dir.path().join(format!("runs-{}", part.replace(' ', "-")));
        let o = pour(&config, args, &out);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(REFUSED), "{part}: {stderr}");
        assert!(
            stderr.contains(&format!("{part}: fitted for"))
                && stderr.contains("owe-water.toml")
                && stderr.contains("--override-calibration"),
            "{part}: {stderr}"
        );
        assert!(!out.exists(), "{part}: a refused pour writes nothing");
    }

    // The setup it was fitted for passes the check and goes on to the arm (which is not there).
    let config = unreachable_rig_toml(dir.path(), &sim_model, &sim_cal, "");
    let o = pour(
        &config,
        &["--fill", "150"],
        &dir.path().join("runs-matched"),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(SETUP), "{stderr}");
    assert!(!stderr.contains("fitted for"), "{stderr}");
}

#[test]
fn an_overridden_check_pours_and_the_trial_records_what_differed() {
    let rig = Rig::start(RigConfig::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let config = robocap_toml(
        &rig,
        dir.path(),
        &root().join(VIRTUAL_RIG_MODEL),
        &root().join(VIRTUAL_RIG_CALIBRATION),
        "[rig]\nname = \"bench 2\"\n[control]\nback_deg_s = 25.0\n",
    );
    let out = dir.path().join("runs");
    let o = pour(
        &config,
        &[
            "--priority",
            "0",
            "--id",
            "overridden",
            "--override-calibration",
        ],
        &out,
    );
    rig.stop().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("overridden: rotate-back speed"), "{stderr}");
    let trial = Trial::load(&out.join("trials/overridden")).unwrap();
    let check = &trial.meta.extra["calibration_check"];
    assert_eq!(check["status"], "overridden", "{check}");
    let differences = check["differences"].as_array().unwrap();
    // The rig's name differs too (the calibration was fitted on the virtual rig).
    assert!(
        differences.iter().any(|d| d
            .as_str()
            .unwrap()
            .starts_with("rotate-back speed: fitted for 30 deg/s, this setup has 25 deg/s")),
        "{check}"
    );
    assert!(
        differences
            .iter()
            .any(|d| d.as_str().unwrap().starts_with("rig:")),
        "{check}"
    );
    // What the pour was made with, for a calibration fitted on it later.
    let setup = &trial.meta.extra["setup"];
    assert_eq!(setup["back_deg_s"], 25.0);
    assert_eq!(setup["rig"], "bench 2");
    assert_eq!(setup["pwp_sha256"].as_str().unwrap().len(), 64);
}

#[test]
fn a_model_converted_to_half_size_weights_keeps_the_provenance_of_its_source() {
    // Its estimates stay within 0.01 g of the source's (tests/pwp_half_real_pours.rs), so a
    // calibration fitted with the source holds for it; another model's does not.
    let dir = tempfile::tempdir().unwrap();
    let half = dir.path().join("pwp-f16.safetensors");
    let source = root().join(VIRTUAL_RIG_MODEL);
    let o = Command::new(env!("CARGO_BIN_EXE_robocap-train"))
        .args(["convert", "--dtype", "f16", "--model"])
        .arg(&source)
        .arg("--out")
        .arg(&half)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let card = robocap::pwp::PwpModel::load(&half).unwrap().card;
    let identity = robocap::stop::provenance::pwp_identity(&half, &card).unwrap();
    let source_sha = robocap::stop::provenance::file_sha256(&source).unwrap();
    assert_eq!(identity, source_sha);
    assert_ne!(
        robocap::stop::provenance::file_sha256(&half).unwrap(),
        source_sha
    );
}
