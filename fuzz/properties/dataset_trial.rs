//! Target `dataset_trial`: a trial directory's files into the dataset reader's parser
//! (`robocap::dataset::Trial::parse`, what `Trial::load` runs on the texts it reads). The
//! input is `meta.json`, `capacitance.csv`, `weight.csv` and `arm.csv` joined by NUL bytes (a
//! missing part is an absent optional file); parts that are not UTF-8 are refused by the
//! reader before any parsing, so they end the input here.
//!
//! Properties: no panic; what the reader accepts, the writer writes back identically: the
//! writer accepts every trial the reader accepted (`Trial::to_files`, the checks and texts of
//! `Trial::write`), reading its texts gives the same trial again, and writing that gives the
//! same texts.

use super::parts;
use robocap::dataset::{Trial, TrialFiles};
use std::path::Path;

/// A part as text, if it is UTF-8.
fn text(part: Option<&[u8]>) -> Option<Option<String>> {
    match part {
        None => Some(None),
        Some(bytes) => std::str::from_utf8(bytes).ok().map(|s| Some(s.to_owned())),
    }
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let [meta, capacitance, weight, arm] = parts::<4>(data);
    let (Some(Some(meta)), Some(Some(capacitance)), Some(weight), Some(arm)) =
        (text(meta), text(capacitance), text(weight), text(arm))
    else {
        return;
    };
    let files = TrialFiles {
        meta,
        capacitance,
        weight,
        arm,
    };
    let dir = Path::new("trials/fuzz");
    let Ok(trial) = Trial::parse("fuzz".into(), dir, &files) else {
        return;
    };
    let written = trial
        .to_files(dir)
        .unwrap_or_else(|e| panic!("the reader accepted a trial the writer refuses: {e}"));
    let back = Trial::parse("fuzz".into(), dir, &written)
        .unwrap_or_else(|e| panic!("the reader refuses what the writer wrote: {e}\n{written:?}"));
    assert_eq!(back, trial, "read -> write -> read changed the trial");
    assert_eq!(
        back.to_files(dir).unwrap(),
        written,
        "written twice, different texts"
    );
}
