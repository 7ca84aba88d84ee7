//! Dataset layout `robocap-dataset/1`: reader and writer.
//!
//! ```text
//! <dataset>/dataset.json                   {"format": "robocap-dataset/1", "kind": "pour" | "grasp", ...}
//! <dataset>/trials/<id>/meta.json          substance, container, fill_g, and as known: day,
//!                                          iteration, target_g, stop_s, final_g, split
//! <dataset>/trials/<id>/capacitance.csv    t_s,e0,...,e9     (counts, 100 Hz)
//! <dataset>/trials/<id>/weight.csv         t_s,grams         (scale; optional)
//! <dataset>/trials/<id>/arm.csv            t_s,angle_deg[,phase]  (phase forward|back; optional)
//! ```
//!
//! Design rules, and why:
//!
//! * **Readers never guess.** A malformed trial is rejected with a [`TrialError`] naming the
//!   file, the line (1-based, the header being line 1) and the column, so a bad recording is
//!   fixed where it was made instead of being half-used by a model. Loading a dataset reports
//!   *every* bad trial at once ([`DatasetError::BadTrials`]).
//! * **Nothing is dropped.** Keys and CSV columns the format does not define are kept
//!   (`extra`) and written back, so other tools can annotate datasets through this crate.
//! * **Exact round trips.** Numbers are written in Rust's shortest round-trip form and read by
//!   correctly rounded parsers, so `read(write(x)) == x` bit for bit; the writer refuses data the
//!   reader would reject ([`DatasetError::Invalid`]).
//! * **Safe recording.** [`DatasetWriter`] never overwrites, and assembles each trial in a hidden
//!   directory (`trials/.<id>.partial`) that is renamed into place when complete, so a crash in
//!   the middle of a recording leaves no half-written trial for the reader (which skips hidden
//!   entries of `trials/`). Files that are rewritten in place are replaced atomically, too.
//!
//! * **Cut files are refused.** The writer ends every CSV line with a newline, the last one
//!   included, so a file whose last line has none was cut short (`...,555,6` for
//!   `...,555,682`) and is refused naming file and line. Counts are whole touchRead counts
//!   `0..=65535`, in both directions.
//!
//! Lenient only where no information is at stake: `\r\n` line endings, blank lines at the end of
//! a CSV file, a UTF-8 byte-order mark. Other files in a trial directory are ignored (and not
//! copied by [`Dataset::write`]).

mod csv_table;
mod error;
mod json;
mod meta;
mod series;
pub mod wrist;

#[cfg(test)]
mod tests;

use std::collections::BTreeSet;
use std::fs;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

pub use error::{DatasetError, InvalidData, TrialError};
pub use meta::{DatasetInfo, TrialKind, TrialMeta, META_KEYS};
pub use series::{ArmPhase, ArmSeries, Capacitance, ExtraColumns, WeightSeries};

/// The value of `format` in `dataset.json` that this module reads and writes.
pub const FORMAT: &str = "robocap-dataset/1";
/// Electrode columns `e0..e9` of `capacitance.csv`: the controller's frame
/// ([`robocap_controller::ELECTRODES`], the one definition).
pub use robocap_controller::ELECTRODES;

/// The dataset's description at its root ([`DatasetInfo`]).
pub const INFO_FILE: &str = "dataset.json";
/// The folder under the root holding one folder per trial, named by its id.
pub const TRIALS_DIR: &str = "trials";
/// A trial's labels and facts ([`TrialMeta`]), in its folder.
pub const META_FILE: &str = "meta.json";
/// A trial's capacitance series ([`Capacitance`]), required.
pub const CAPACITANCE_FILE: &str = "capacitance.csv";
/// A trial's scale series ([`WeightSeries`]), optional.
pub const WEIGHT_FILE: &str = "weight.csv";
/// A trial's wrist-angle series ([`ArmSeries`]), optional.
pub const ARM_FILE: &str = "arm.csv";

/// The texts of a trial's files: what [`Trial::load`] reads from a trial directory and
/// [`Trial::write`] writes into one (`None`: the optional file is absent).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrialFiles {
    /// `meta.json`.
    pub meta: String,
    /// `capacitance.csv`.
    pub capacitance: String,
    /// `weight.csv`, if present.
    pub weight: Option<String>,
    /// `arm.csv`, if present.
    pub arm: Option<String>,
}

/// One recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// The directory name under `trials/`.
    pub id: String,
    /// `meta.json`: labels and what is known about the trial.
    pub meta: TrialMeta,
    /// `capacitance.csv`: the electrodes' counts at 100 Hz.
    pub capacitance: Capacitance,
    /// `weight.csv`, if the trial has one.
    pub weight: Option<WeightSeries>,
    /// `arm.csv`, if the trial has one.
    pub arm: Option<ArmSeries>,
}

/// A whole dataset in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Where it was loaded from.
    pub root: PathBuf,
    /// `dataset.json`: its kind and further keys.
    pub info: DatasetInfo,
    /// Sorted by id.
    pub trials: Vec<Trial>,
}

/// Reads a file; a missing required file is an error naming it, a missing optional one `None`.
fn read_file(path: &Path, required: bool) -> Result<Option<String>, TrialError> {
    match fs::read(path) {
        Ok(bytes) => match String::from_utf8(bytes) {
            Ok(text) => Ok(Some(text)),
            Err(e) => Err(csv_table::as_utf8(path, e.as_bytes()).unwrap_err()),
        },
        Err(e) if e.kind() == io::ErrorKind::NotFound && !required => Ok(None),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            Err(TrialError::file(path, "missing file (it is required)"))
        }
        Err(e) => Err(TrialError::file(path, format!("cannot read: {e}"))),
    }
}

/// Trial ids become directory names; refuse those that would escape `trials/`, be hidden
/// (skipped by the reader) or be unreadable on other systems.
fn check_id(id: &str) -> Result<(), InvalidData> {
    if id.is_empty() {
        return Err(InvalidData::EmptyId);
    }
    if id.starts_with('.') {
        return Err(InvalidData::HiddenId(id.to_owned()));
    }
    if id.contains(['/', '\\', '\0']) {
        return Err(InvalidData::IdWithSeparator(id.to_owned()));
    }
    Ok(())
}

impl Trial {
    /// Loads `<dir>/meta.json`, `capacitance.csv` and, if present, `weight.csv` and `arm.csv`.
    /// The id is the directory's name. Returns the first problem found: a file that cannot be
    /// read, then the files' contents in that order ([`Trial::parse`]).
    pub fn load(dir: &Path) -> Result<Trial, TrialError> {
        let id = dir
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| TrialError::file(dir, "the trial directory name is not UTF-8"))?
            .to_owned();
        match fs::metadata(dir) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => {
                return Err(TrialError::file(
                    dir,
                    "not a trial directory (only directories belong in trials/)",
                ))
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                return Err(TrialError::file(dir, "the trial directory does not exist"))
            }
            Err(e) => return Err(TrialError::file(dir, format!("cannot read: {e}"))),
        }

        let read = |name: &str, required: bool| read_file(&dir.join(name), required);
        let files = TrialFiles {
            meta: read(META_FILE, true)?.expect("required"),
            capacitance: read(CAPACITANCE_FILE, true)?.expect("required"),
            weight: read(WEIGHT_FILE, false)?,
            arm: read(ARM_FILE, false)?,
        };
        Trial::parse(id, dir, &files)
    }

    /// Parses a trial from its files' texts; `dir` is the trial's directory, to name files in
    /// errors. The parsing half of [`Trial::load`], for callers that hold the texts already
    /// (the fuzz targets, tests). Returns the first problem found (files are checked in the
    /// order of [`TrialFiles`]' fields).
    pub fn parse(id: String, dir: &Path, files: &TrialFiles) -> Result<Trial, TrialError> {
        let meta = meta::read_meta(&dir.join(META_FILE), &files.meta)?;
        let capacitance =
            series::read_capacitance(&dir.join(CAPACITANCE_FILE), &files.capacitance)?;
        let weight = match &files.weight {
            Some(text) => Some(series::read_weight(&dir.join(WEIGHT_FILE), text)?),
            None => None,
        };
        let arm = match &files.arm {
            Some(text) => Some(series::read_arm(&dir.join(ARM_FILE), text)?),
            None => None,
        };
        Ok(Trial {
            id,
            meta,
            capacitance,
            weight,
            arm,
        })
    }

    /// The texts [`Trial::write`] writes into `dir` (named in errors), after the same checks:
    /// the rendering half of the writer, for callers that need no directory.
    pub fn to_files(&self, dir: &Path) -> Result<TrialFiles, DatasetError> {
        self.validate(dir)?;
        Ok(self.files())
    }

    /// Writes `<trials_dir>/<id>/...`, creating directories as needed and replacing each file
    /// atomically. `weight.csv` / `arm.csv` are removed if the trial has no such series, so that
    /// reading the directory back gives exactly this trial. Nothing is written if the trial is
    /// invalid.
    pub fn write(&self, trials_dir: &Path) -> Result<(), DatasetError> {
        let dir = trials_dir.join(&self.id);
        self.validate(&dir)?;
        self.install(&dir)
    }

    /// Checks everything the writer promises: the reader accepts the files and reads back
    /// exactly this trial. `dir` is the trial's directory, to name files in errors.
    fn validate(&self, dir: &Path) -> Result<(), DatasetError> {
        check_id(&self.id).map_err(|m| DatasetError::invalid(dir, m))?;
        let invalid = |name: &str| {
            let path = dir.join(name);
            move |problem| DatasetError::invalid(path, problem)
        };
        meta::validate_meta(&self.meta).map_err(invalid(META_FILE))?;
        series::validate_capacitance(&self.capacitance).map_err(invalid(CAPACITANCE_FILE))?;
        if let Some(weight) = &self.weight {
            series::validate_weight(weight).map_err(invalid(WEIGHT_FILE))?;
        }
        if let Some(arm) = &self.arm {
            series::validate_arm(arm).map_err(invalid(ARM_FILE))?;
        }
        Ok(())
    }

    /// The (validated) trial's files as text.
    fn files(&self) -> TrialFiles {
        TrialFiles {
            meta: meta::meta_json(&self.meta),
            capacitance: series::capacitance_csv(&self.capacitance),
            weight: self.weight.as_ref().map(series::weight_csv),
            arm: self.arm.as_ref().map(series::arm_csv),
        }
    }

    /// Writes the (validated) trial's files into `dir` and removes optional files it lacks.
    fn install(&self, dir: &Path) -> Result<(), DatasetError> {
        create_dir_all(dir)?;
        let files = self.files();
        write_atomic(dir, CAPACITANCE_FILE, &files.capacitance)?;
        let optional = [(WEIGHT_FILE, files.weight), (ARM_FILE, files.arm)];
        for (name, contents) in optional {
            match contents {
                Some(contents) => write_atomic(dir, name, &contents)?,
                None => {
                    let path = dir.join(name);
                    match fs::remove_file(&path) {
                        Err(e) if e.kind() != io::ErrorKind::NotFound => {
                            return Err(DatasetError::io(path, e))
                        }
                        _ => {}
                    }
                }
            }
        }
        // meta.json last: it is what makes a directory a trial.
        write_atomic(dir, META_FILE, &files.meta)
    }

    /// SHA-256 of what the trial recorded: its capacitance (times and counts) and its scale
    /// (times and grams), not its id or folder. A model card lists the fingerprints of the
    /// trials it was fitted on, so that an evaluator knows a pour it saw under another name,
    /// and does not mistake another pour that happens to share an id for one it saw.
    pub fn fingerprint(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let cap = &self.capacitance;
        for (t, c) in cap.t_s.iter().zip(&cap.counts) {
            h.update(t.to_le_bytes());
            for v in c {
                h.update(v.to_le_bytes());
            }
        }
        if let Some(w) = &self.weight {
            h.update(b"weight");
            for (t, g) in w.t_s.iter().zip(&w.grams) {
                h.update(t.to_le_bytes());
                h.update(g.to_le_bytes());
            }
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Grams on the scale at `t_s`, linearly interpolated between the samples of `weight.csv`
    /// and clamped to the first/last sample outside them. `None` if the trial has no (or an
    /// empty) weight series, or `t_s` is NaN.
    pub fn weight_at(&self, t_s: f64) -> Option<f64> {
        self.weight.as_ref()?.at(t_s)
    }

    /// Span of the capacitance recording, last minus first timestamp (so 2000 samples at 100 Hz
    /// starting at 0 give 19.99 s). 0 for a single sample.
    pub fn duration_s(&self) -> f64 {
        match (self.capacitance.t_s.first(), self.capacitance.t_s.last()) {
            (Some(first), Some(last)) => last - first,
            _ => 0.0,
        }
    }

    /// Number of capacitance samples.
    pub fn len(&self) -> usize {
        self.capacitance.len()
    }

    /// Whether the trial has no capacitance sample.
    pub fn is_empty(&self) -> bool {
        self.capacitance.is_empty()
    }
}

/// A dataset's name: its folder's own name (`../data/robocap-pours-2023/` ->
/// `robocap-pours-2023`), what model cards and calibrations record instead of a machine path.
pub fn dataset_name(root: &Path) -> String {
    let root = fs::canonicalize(root).unwrap_or_else(|_| root.to_owned());
    root.file_name().map_or_else(
        || root.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

fn create_dir_all(dir: &Path) -> Result<(), DatasetError> {
    fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))
}

/// Writes `<dir>/<name>` via a temporary file and a rename, so a reader (or a crash) never sees
/// half a file.
fn write_atomic(dir: &Path, name: &str, contents: &str) -> Result<(), DatasetError> {
    let path = dir.join(name);
    let tmp = dir.join(format!(".{name}.tmp"));
    let result = fs::write(&tmp, contents)
        .map_err(|e| DatasetError::io(&tmp, e))
        .and_then(|()| fs::rename(&tmp, &path).map_err(|e| DatasetError::io(&path, e)));
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// The non-hidden entry names of `trials/`, sorted; names that are not UTF-8 are errors.
fn list_trials(trials_dir: &Path) -> Result<(Vec<String>, Vec<TrialError>), DatasetError> {
    let entries = fs::read_dir(trials_dir).map_err(|e| DatasetError::io(trials_dir, e))?;
    let mut names = Vec::new();
    let mut errors = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(trials_dir, e))?;
        match entry.file_name().into_string() {
            Ok(name) if name.starts_with('.') => {} // staging directories, editor files, ...
            Ok(name) => names.push(name),
            Err(_) => errors.push(TrialError::file(
                entry.path(),
                "the trial directory name is not UTF-8",
            )),
        }
    }
    names.sort();
    Ok((names, errors))
}

impl Dataset {
    /// Loads `dataset.json` and every trial. If any trial is bad, returns
    /// [`DatasetError::BadTrials`] listing all of them (one error per trial); a bad
    /// `dataset.json` is [`DatasetError::BadInfo`].
    pub fn load(root: &Path) -> Result<Dataset, DatasetError> {
        let info = load_info(root)?;
        let trials_dir = root.join(TRIALS_DIR);
        let (names, mut errors) = list_trials(&trials_dir)?;
        let mut trials = Vec::with_capacity(names.len());
        for name in names {
            match Trial::load(&trials_dir.join(name)) {
                Ok(trial) => trials.push(trial),
                Err(e) => errors.push(e),
            }
        }
        if !errors.is_empty() {
            errors.sort_by(|a, b| a.file.cmp(&b.file));
            return Err(DatasetError::BadTrials(errors));
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            info,
            trials,
        })
    }

    /// Writes `dataset.json` and every trial under `root` (which may be `self.root` or a new
    /// place). Everything is validated before the first file is written. Trials already under
    /// `root` that are not in `self` are left alone.
    pub fn write(&self, root: &Path) -> Result<(), DatasetError> {
        let info_path = root.join(INFO_FILE);
        meta::validate_info(&self.info).map_err(|m| DatasetError::invalid(&info_path, m))?;
        let trials_dir = root.join(TRIALS_DIR);
        let mut ids = BTreeSet::new();
        for trial in &self.trials {
            let dir = trials_dir.join(&trial.id);
            if !ids.insert(trial.id.as_str()) {
                return Err(DatasetError::invalid(dir, InvalidData::DuplicateId));
            }
            trial.validate(&dir)?;
        }
        create_dir_all(&trials_dir)?;
        write_atomic(root, INFO_FILE, &meta::info_json(&self.info))?;
        for trial in &self.trials {
            trial.install(&trials_dir.join(&trial.id))?;
        }
        Ok(())
    }

    /// The substances of all trials, sorted and without repeats.
    pub fn substances(&self) -> Vec<String> {
        let set: BTreeSet<&str> = self
            .trials
            .iter()
            .map(|t| t.meta.substance.as_str())
            .collect();
        set.into_iter().map(str::to_owned).collect()
    }

    /// The trial with this id.
    pub fn trial(&self, id: &str) -> Option<&Trial> {
        self.trials
            .binary_search_by(|t| t.id.as_str().cmp(id))
            .ok()
            .map(|i| &self.trials[i])
    }
}

fn load_info(root: &Path) -> Result<DatasetInfo, DatasetError> {
    let path = root.join(INFO_FILE);
    let text = match read_file(&path, true) {
        Ok(text) => text.expect("required"),
        Err(mut e) => {
            if !path.exists() {
                e.message = format!("missing {INFO_FILE}: {} is not a dataset", root.display());
            }
            return Err(DatasetError::BadInfo(e));
        }
    };
    meta::read_info(&path, &text).map_err(DatasetError::BadInfo)
}

/// Streaming writer for recorders: creates `dataset.json` once, then adds trials one by one.
///
/// It never overwrites: creating over an existing `dataset.json`, or writing a trial id that
/// already exists, is [`DatasetError::AlreadyExists`]. Each trial is assembled in
/// `trials/.<id>.partial` and renamed into place, so readers see complete trials only.
#[derive(Debug)]
pub struct DatasetWriter {
    root: PathBuf,
    info: DatasetInfo,
    ids: BTreeSet<String>,
}

impl DatasetWriter {
    /// Starts a new dataset at `root` (created if needed; it must not hold a dataset yet).
    pub fn create(root: &Path, info: &DatasetInfo) -> Result<DatasetWriter, DatasetError> {
        let path = root.join(INFO_FILE);
        meta::validate_info(info).map_err(|m| DatasetError::invalid(&path, m))?;
        let text = meta::info_json(info);
        create_dir_all(&root.join(TRIALS_DIR))?;
        let mut file = match fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(file) => file,
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                return Err(DatasetError::AlreadyExists(path))
            }
            Err(e) => return Err(DatasetError::io(path, e)),
        };
        file.write_all(text.as_bytes())
            .and_then(|()| file.sync_all())
            .map_err(|e| DatasetError::io(&path, e))?;
        Ok(DatasetWriter {
            root: root.to_path_buf(),
            info: info.clone(),
            ids: BTreeSet::new(),
        })
    }

    /// Continues an existing dataset (for example a recording session resumed the next day).
    /// Only `dataset.json` is checked and the trial ids listed; trials are not loaded.
    pub fn open_existing(root: &Path) -> Result<DatasetWriter, DatasetError> {
        let info = load_info(root)?;
        let trials_dir = root.join(TRIALS_DIR);
        create_dir_all(&trials_dir)?;
        let (names, errors) = list_trials(&trials_dir)?;
        if !errors.is_empty() {
            return Err(DatasetError::BadTrials(errors));
        }
        Ok(DatasetWriter {
            root: root.to_path_buf(),
            info,
            ids: names.into_iter().collect(),
        })
    }

    /// Writes one trial under `trials/<id>`; refuses an id that exists already.
    pub fn write_trial(&mut self, trial: &Trial) -> Result<(), DatasetError> {
        let trials_dir = self.root.join(TRIALS_DIR);
        let dir = trials_dir.join(&trial.id);
        trial.validate(&dir)?;
        if self.ids.contains(&trial.id) || dir.symlink_metadata().is_ok() {
            return Err(DatasetError::AlreadyExists(dir));
        }
        let staging = trials_dir.join(format!(".{}.partial", trial.id));
        if staging.symlink_metadata().is_ok() {
            // Left over from an interrupted write of this id.
            fs::remove_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
        }
        let result = trial
            .install(&staging)
            .and_then(|()| fs::rename(&staging, &dir).map_err(|e| DatasetError::io(&dir, e)));
        if result.is_err() {
            let _ = fs::remove_dir_all(&staging);
        }
        result?;
        self.ids.insert(trial.id.clone());
        Ok(())
    }

    /// The dataset's root folder (the one holding `dataset.json`).
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The dataset's `dataset.json`, as found on opening or as created.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// Whether a trial with this id exists (written by this writer or found on opening).
    pub fn contains(&self, id: &str) -> bool {
        self.ids.contains(id)
    }

    /// Ids of the trials in the dataset, sorted.
    pub fn trial_ids(&self) -> impl Iterator<Item = &str> {
        self.ids.iter().map(String::as_str)
    }
}
