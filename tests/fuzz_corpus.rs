//! The fuzz targets' properties (`fuzz/properties/`, the same files the libFuzzer targets
//! run) replayed on stable over every committed input: the seed corpus of each target
//! (`fuzz/corpus/<target>/`) and every finding kept as a reproducer
//! (`fuzz/reproducers/<target>/`). CI runs this on every change, without nightly; a long
//! campaign is `fuzz/run.sh` (docs/fuzzing.md).

#[path = "../fuzz/properties/mod.rs"]
mod properties;

use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The files of `fuzz/<kind>/<target>/`, sorted (none if the folder does not exist).
fn inputs(kind: &str, target: &str) -> Vec<PathBuf> {
    let dir = Path::new(ROOT).join("fuzz").join(kind).join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

/// Runs `check` on every file, naming the file that fails.
fn replay(target: &str, check: properties::Check, files: &[PathBuf]) {
    for file in files {
        let data = std::fs::read(file).unwrap();
        let result = std::panic::catch_unwind(|| check(&data));
        assert!(
            result.is_ok(),
            "{target}: {} fails its property (replay it with `cargo +nightly fuzz run \
             {target} {}`)",
            file.display(),
            file.display()
        );
    }
}

/// Every folder under `fuzz/<kind>/` is a target's.
fn folders_are_targets(kind: &str) {
    let Ok(entries) = std::fs::read_dir(Path::new(ROOT).join("fuzz").join(kind)) else {
        return;
    };
    for entry in entries {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(
            properties::TARGETS.iter().any(|(t, _)| *t == name),
            "fuzz/{kind}/{name} belongs to no target"
        );
    }
}

#[test]
fn every_target_has_a_seed_corpus_and_every_folder_a_target() {
    for (target, _) in properties::TARGETS {
        assert!(
            !inputs("corpus", target).is_empty(),
            "fuzz/corpus/{target}/ is empty"
        );
        assert!(
            Path::new(ROOT)
                .join(format!("fuzz/fuzz_targets/{target}.rs"))
                .is_file(),
            "no fuzz target {target}"
        );
    }
    folders_are_targets("corpus");
    folders_are_targets("reproducers");
}

#[test]
fn the_seed_corpus_keeps_its_properties() {
    for (target, check) in properties::TARGETS {
        replay(target, *check, &inputs("corpus", target));
    }
}

#[test]
fn every_reproducer_keeps_its_properties() {
    for (target, check) in properties::TARGETS {
        replay(target, *check, &inputs("reproducers", target));
    }
}
