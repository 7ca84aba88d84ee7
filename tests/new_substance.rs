//! The new-substance walkthrough of docs/new-substance.md, end to end on the virtual rig:
//! record training pours of honey (which the shipped virtual-rig PWP does not know), fine-tune
//! the PWP on them, collect uncorrected pours with it, fit the overpour, check the calibration
//! says what it was fitted for, and pour 20 times at 50-125 g.

use robocap::stop::owe::load_for;
use std::path::Path;
use std::process::{Command, Output};

fn run(bin: &str, args: &[&str], _dir: &Path) -> String {
    let o: Output = Command::new(bin)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{bin} {args:?}\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

#[test]
fn honey_from_nothing_to_a_calibrated_pour() {
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).to_string_lossy().into_owned();
    let (robocap, train) = (
        env!("CARGO_BIN_EXE_robocap"),
        env!("CARGO_BIN_EXE_robocap-train"),
    );
    // 1. Training pours by the paper's protocol.
    let pours = d("honey-pours");
    let out = run(
        robocap,
        &[
            "record",
            "--substance",
            "honey",
            "--trials",
            "8",
            "--fill",
            "140:160",
            "--out",
            &pours,
            "--quiet",
        ],
        dir.path(),
    );
    assert!(out.contains("8 pours of honey recorded"), "{out}");
    // 2. The virtual rig's PWP fine-tuned on them: it learns honey's embedding row.
    let pwp = d("pwp-honey.safetensors");
    run(
        train,
        &[
            "pwp",
            "--dataset",
            &pours,
            "--substance",
            "honey",
            "--init",
            "models/sim/pwp.safetensors",
            "--out",
            &pwp,
            "--quiet",
        ],
        dir.path(),
    );
    // 3. Uncorrected pours with it, at the stops that cover 50-125 g targets.
    let owe = d("owe-honey");
    run(
        robocap,
        &[
            "collect-owe",
            "--substance",
            "honey",
            "--model",
            &pwp,
            "--fill",
            "140:160",
            "--out",
            &owe,
            "--quiet",
        ],
        dir.path(),
    );
    // 4. The overpour fit, for this PWP, this controller and these fills.
    let cal = d("calibration");
    run(
        train,
        &["owe", "--dataset", &owe, "--out-dir", &cal, "--no-plots"],
        dir.path(),
    );
    let c = load_for(Path::new(&cal), "honey").unwrap();
    let p = c.provenance.as_ref().unwrap();
    let sha = robocap::stop::provenance::file_sha256(Path::new(&pwp)).unwrap();
    assert_eq!(p.pwp_sha256.as_deref(), Some(sha.as_str()));
    let [lo, hi] = p.fill_g.unwrap();
    assert!(lo >= 140.0 && hi <= 160.0 && lo < hi, "{lo}..{hi}");
    // 5. Twenty pours of 50-125 g, the paper's closed loop in virtual time.
    let eval = d("eval");
    let out = run(
        robocap,
        &[
            "eval-pour",
            "--substances",
            "honey",
            "--model",
            &pwp,
            "--calibration",
            &cal,
            "--repeats",
            "5",
            "--out",
            &eval,
        ],
        dir.path(),
    );
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&eval).join("summary.json")).unwrap(),
    )
    .unwrap();
    let overall = &summary["overall"];
    let pours = overall["counted"].as_u64().unwrap();
    let mean = overall["mean_abs_g"].as_f64().unwrap();
    assert_eq!(pours, 20, "{overall}");
    assert!(
        mean <= 3.0,
        "mean |error| {mean} g over 20 honey pours\n{out}"
    );
}
