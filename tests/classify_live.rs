//! Live classification on the virtual rig, through the same serial and TCP code a lab's arm
//! uses: the gripper opens if needed and closes, both jaws' closing is recorded, classified by
//! the shipped classifier and kept as a grasp trial; `robocap pour --substance auto` refuses to
//! pour a substance its PWP does not know.

use robocap::classify::ClassifierPredictor;
use robocap::dataset::{Dataset, TrialKind};
use robocap::live::grasp::{run_grasp, GraspJob, GraspSetup};
use robocap::live::session::CLASSIFIER_MODEL;
use robocap::rig::virtual_rig_setup;
use robocap::rig::{Rig, RigConfig, WorldSettings};
use robocap::sim::gripper::MAX_OPENING_MM;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;

/// One virtual rig at a time: each runs a simulator thread and two pty Teensys, and two at once
/// on a 2-core CI machine starve each other's samples.
static ONE_RIG: Mutex<()> = Mutex::new(());

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn grasp_rig(container: &str, substance: &str, fill_g: f64) -> robocap::rig::RigHandle {
    Rig::start(RigConfig {
        seed: 3,
        world: WorldSettings {
            container: Some(container.into()),
            substance: Some(substance.into()),
            fill_g: Some(fill_g),
            seed: Some(3),
            initial_opening_mm: Some(MAX_OPENING_MM),
            ..WorldSettings::default()
        },
        ..RigConfig::default()
    })
    .expect("the virtual rig starts")
}

#[test]
fn a_live_grasp_records_the_closing_it_classified_and_reopens_for_the_next() {
    let _one = ONE_RIG.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    let rig = grasp_rig("glass", "rice", 135.0);
    let setup = virtual_rig_setup(&rig, manifest(), out.path().join("pours"));
    let grasps = out.path().join("grasps");
    let grasp = GraspSetup::new(
        setup.devices.clone(),
        manifest().join(CLASSIFIER_MODEL),
        grasps.clone(),
    );
    let no = AtomicBool::new(false);
    let first = run_grasp(
        &grasp,
        &GraspJob {
            id: Some("unlabelled".into()),
            ..GraspJob::default()
        },
        &no,
    );
    // The gripper is now closed on the cup: the second grasp must open it first.
    let second = first.as_ref().ok().map(|_| {
        run_grasp(
            &grasp,
            &GraspJob {
                id: Some("labelled".into()),
                container: Some("glass".into()),
                substance: Some("rice".into()),
            },
            &no,
        )
    });
    rig.stop().unwrap();
    let first = first.unwrap();
    let second = second.unwrap().unwrap();

    assert_eq!(first.start_opening_mm, MAX_OPENING_MM as f32);
    assert!(
        (84.0..=85.5).contains(&second.start_opening_mm),
        "the second closing starts from the reopened gripper: {}",
        second.start_opening_mm
    );
    for r in [&first, &second] {
        assert!(!r.top.is_empty());
        assert!(r
            .top
            .windows(2)
            .all(|w| w[0].probability >= w[1].probability));
        let total: f64 = r.top.iter().map(|c| c.probability).sum();
        assert!(total <= 1.0 + 1e-4 && total > 0.0, "{total}");
        assert!((0.0..=1.0).contains(&r.substance_probability));
    }
    // A glass of rice: the container is the easy half of the problem (docs/classify.md).
    assert_eq!(first.container, "glass", "{:?}", first.top);

    let data = Dataset::load(&grasps).unwrap();
    assert_eq!(data.info.kind, TrialKind::Grasp);
    let mut predictor = ClassifierPredictor::load(&manifest().join(CLASSIFIER_MODEL)).unwrap();
    for (id, report) in [("unlabelled", &first), ("labelled", &second)] {
        let trial = data.trials.iter().find(|t| t.id == id).expect("kept");
        assert_eq!(trial.capacitance.counts.len(), predictor.samples());
        // What was kept is what was classified.
        let again = predictor.classify(&trial.capacitance.counts).unwrap();
        assert!(
            (f64::from(again.best().probability) - report.top[0].probability).abs() < 1e-6,
            "{id}"
        );
        // The closing shows the jaws arriving at the cup: counts rise on both jaws.
        let first_row = trial.capacitance.counts.first().unwrap();
        let last_row = trial.capacitance.counts.last().unwrap();
        for jaw in 0..2 {
            let rise: f32 = (0..5)
                .map(|e| last_row[jaw * 5 + e] - first_row[jaw * 5 + e])
                .sum();
            assert!(rise > 5.0, "{id}: jaw {jaw} rose by {rise} counts");
        }
    }
    let unlabelled = data.trials.iter().find(|t| t.id == "unlabelled").unwrap();
    assert_eq!(unlabelled.meta.extra["label_source"], "predicted");
    assert_eq!(unlabelled.meta.container, first.top[0].container);
    let labelled = data.trials.iter().find(|t| t.id == "labelled").unwrap();
    assert_eq!(labelled.meta.extra["label_source"], "given");
    assert_eq!(
        (
            labelled.meta.container.as_str(),
            labelled.meta.substance.as_str()
        ),
        ("glass", "rice")
    );
}

#[test]
fn pour_auto_refuses_to_pour_what_the_classifier_is_not_sure_of_and_says_so() {
    let _one = ONE_RIG.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    // Honey, which the virtual rig's PWP was never trained on, and a sureness no closing
    // reaches: refused whichever way the classifier reads it.
    let o = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args([
            "pour",
            "--target",
            "50",
            "--substance",
            "auto",
            "--rig-substance",
            "honey",
        ])
        .args(["--min-probability", "1"])
        .arg("--out")
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "poured anyway:\n{stdout}\n{stderr}");
    assert!(
        stderr.contains("not pouring"),
        "the refusal says why:\n{stderr}"
    );
    assert!(stdout.contains("classifying first"), "{stdout}");
    // The grasp was kept; no pour was made.
    assert!(out.path().join("grasps/trials").is_dir());
    assert!(
        !out.path().join("trials").exists()
            || std::fs::read_dir(out.path().join("trials"))
                .unwrap()
                .count()
                == 0
    );
}
