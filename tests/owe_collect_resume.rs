//! `collect-owe` does not stop at a pour that fails, and finishes a collection that stopped
//! part-way (`CollectMode::Resume`): in virtual time, through the library and the command.
//!
//! The failing pour is a real one: with a fill range of 150-400 g, seed 3 draws 398 g for
//! the second repeat, more than 90 % of what the PP cup holds of water (337 g), so its world
//! cannot be built; the first and third draw 224 g and 247 g and pour.

use robocap::dataset::Dataset;
use robocap::eval::owe_collect::{
    collect_owe, world_seed, CollectMode, Collected, OweCollectConfig,
};
use robocap::pwp::PwpModel;
use robocap::rig::VIRTUAL_RIG_MODEL;
use robocap::sim::Substance;
use std::path::Path;
use std::process::Command;

fn model() -> PwpModel {
    PwpModel::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(VIRTUAL_RIG_MODEL)).unwrap()
}

fn config(repeats: u32) -> OweCollectConfig {
    let mut cfg = OweCollectConfig::new(vec![Substance::Water], vec![40.0], repeats, 3);
    cfg.fill_range_g = Some((150.0, 400.0));
    cfg
}

/// What the callback saw: (id, "poured" | "failed").
fn collect(
    cfg: &OweCollectConfig,
    dir: &Path,
    mode: CollectMode,
) -> (
    Vec<(String, &'static str)>,
    robocap::eval::owe_collect::OweCollectSummary,
) {
    let mut seen = Vec::new();
    let summary = collect_owe(&model(), cfg, dir, mode, |_, c| match c {
        Collected::Poured { pour, .. } => seen.push((pour.id.clone(), "poured")),
        Collected::Failed { id, .. } => seen.push((id.to_owned(), "failed")),
    })
    .unwrap();
    (seen, summary)
}

fn ids(v: &[(&str, &'static str)]) -> Vec<(String, &'static str)> {
    v.iter().map(|&(id, k)| (id.to_owned(), k)).collect()
}

#[test]
fn a_failed_pour_is_counted_and_the_collection_goes_on_then_resume_pours_only_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("owe");
    let (seen, s) = collect(&config(3), &out, CollectMode::New);
    assert_eq!(
        seen,
        ids(&[
            ("owe-water-s040-r1", "poured"),
            ("owe-water-s040-r2", "failed"),
            ("owe-water-s040-r3", "poured"),
        ])
    );
    assert_eq!((s.asked, s.already_there, s.written, s.done), (3, 0, 2, 2));
    assert_eq!(s.failed.len(), 1);
    assert!(
        s.failed[0].error.contains("more than 90 %"),
        "{:?}",
        s.failed
    );
    assert!(!s.all_done());
    let line = s.line();
    assert!(
        line.contains("2 done") && line.contains("1 failed"),
        "{line}"
    );
    let kept: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("reports/collect-owe.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(kept["failed"][0]["id"], "owe-water-s040-r2");
    assert_eq!(Dataset::load(&out).unwrap().trials.len(), 2);

    // Resuming pours nothing that is there; the failed pour is tried again (and fails again:
    // its draw is its own).
    let (seen, s) = collect(&config(3), &out, CollectMode::Resume);
    assert_eq!(seen, ids(&[("owe-water-s040-r2", "failed")]));
    assert_eq!((s.asked, s.already_there, s.written), (3, 2, 0));

    // Without --resume or --append an existing dataset is refused, and so is a resume with
    // another seed (its pours would not be the ones asked for).
    let e = collect_owe(&model(), &config(3), &out, CollectMode::New, |_, _| {}).unwrap_err();
    assert!(format!("{e:#}").contains("--resume"), "{e:#}");
    let mut reseeded = config(3);
    reseeded.seed = 4;
    let e = collect_owe(&model(), &reseeded, &out, CollectMode::Resume, |_, _| {}).unwrap_err();
    assert!(format!("{e:#}").contains("seed = 3"), "{e:#}");
}

#[test]
fn a_collection_stopped_part_way_is_finished_with_the_seeds_it_would_have_had() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("owe");
    let mut cfg = OweCollectConfig::new(vec![Substance::Water], vec![40.0, 60.0], 1, 5);
    // The first run stopped after repeat 1 of each stop value ...
    let (_, s) = collect(&cfg, &out, CollectMode::New);
    assert!(s.all_done(), "{}", s.line());
    // ... the resumed run asks for 2 and pours only the second ones.
    cfg.repeats = 2;
    let (seen, s) = collect(&cfg, &out, CollectMode::Resume);
    assert_eq!(
        seen,
        ids(&[
            ("owe-water-s040-r2", "poured"),
            ("owe-water-s060-r2", "poured")
        ])
    );
    assert_eq!((s.asked, s.already_there, s.written, s.done), (4, 2, 2, 2));
    assert!(s.all_done());
    let ds = Dataset::load(&out).unwrap();
    assert_eq!(ds.trials.len(), 4);
    for t in &ds.trials {
        let c = &t.meta.extra["owe_collect"];
        let (stop, repeat) = (c["stop_g"].as_f64().unwrap(), c["repeat"].as_u64().unwrap());
        assert_eq!(
            c["world_seed"].as_u64().unwrap(),
            world_seed(5, Substance::Water, stop, repeat as u32),
            "{}",
            t.id
        );
    }
    // Everything there: a resume pours nothing and is done.
    let (seen, s) = collect(&cfg, &out, CollectMode::Resume);
    assert!(seen.is_empty());
    assert!(s.all_done() && s.already_there == 4);
}

fn robocap() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_robocap"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

#[test]
fn the_command_goes_on_after_a_failed_pour_says_the_counts_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("owe");
    let args = [
        "collect-owe",
        "--substance",
        "water",
        "--stops",
        "40",
        "--repeats",
        "3",
        "--seed",
        "3",
        "--fill",
        "150:400",
        "--out",
    ];
    let o = robocap().args(args).arg(&out).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains("owe-water-s040-r2: failed: "), "{stdout}");
    assert!(
        stdout.contains("owe-water-s040-r3 "),
        "the next pour ran: {stdout}"
    );
    assert!(
        stdout.contains(
            "3 pours asked: 0 already in the dataset, 2 poured: 2 done, 0 aborted; 1 failed"
        ),
        "{stdout}"
    );
    assert!(
        stderr.contains("owe-water-s040-r2") && stderr.contains("--resume"),
        "{stderr}"
    );

    // Again without --resume: refused to touch the dataset, a set-up error.
    let o = robocap().args(args).arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
    // With --resume: only the missing pour, which fails again.
    let o = robocap()
        .args(args)
        .arg(&out)
        .arg("--resume")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("3 pours asked: 2 already in the dataset, 0 poured"),
        "{stdout}"
    );
    // A collection with nothing wrong exits 0.
    let fine = dir.path().join("fine");
    let o = robocap()
        .args([
            "collect-owe",
            "--substance",
            "water",
            "--stops",
            "40",
            "--repeats",
            "1",
            "--out",
        ])
        .arg(&fine)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
