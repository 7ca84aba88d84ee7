//! Errors of the dataset reader and writer.
//!
//! The reader's promise is that a malformed trial is never silently repaired: it is rejected with
//! a [`TrialError`] that says *where* the problem is (file, 1-based line as a text editor shows
//! it, and the column) so that whoever recorded the data can open the file and fix it. Loading a
//! whole dataset collects one such error per bad trial ([`DatasetError::BadTrials`]) instead of
//! stopping at the first, because a recording session usually breaks several trials the same way
//! and fixing them one load at a time is tedious.

use std::fmt;
use std::path::{Path, PathBuf};

/// A precise complaint about one file of a dataset.
///
/// * `line` is 1-based and counts physical lines, so the CSV header is line 1 and the first data
///   row is line 2; for a CSV record holding a quoted multi-line cell it is the line the record
///   starts on. `None` when the problem is not on a particular line (a missing file, a missing
///   key).
/// * `column` names the CSV column by its header name (for example `e3` or `t_s`). In JSON files
///   (`meta.json`, `dataset.json`) it holds the top-level *key* the problem concerns, which is the
///   JSON analogue of a column; the character position of a JSON syntax error is in `message`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrialError {
    /// The file the problem is in (or that is missing).
    pub file: PathBuf,
    /// The 1-based physical line, if the problem is on one.
    pub line: Option<u64>,
    /// The CSV column's header name, or the JSON file's top-level key.
    pub column: Option<String>,
    /// What is wrong, in words.
    pub message: String,
}

impl TrialError {
    /// An error about the file as a whole.
    pub fn file(file: impl Into<PathBuf>, message: impl Into<String>) -> TrialError {
        TrialError {
            file: file.into(),
            line: None,
            column: None,
            message: message.into(),
        }
    }

    /// An error at one line, optionally in one column.
    pub fn at(
        file: impl Into<PathBuf>,
        line: u64,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> TrialError {
        TrialError {
            file: file.into(),
            line: Some(line),
            column: column.map(str::to_owned),
            message: message.into(),
        }
    }

    /// Sets the column (or JSON key) the error concerns.
    pub fn with_column(mut self, column: impl Into<String>) -> TrialError {
        self.column = Some(column.into());
        self
    }
}

/// `<file>:<line>: column `<col>`: <message>`, leaving out the parts that are unknown, so that
/// editors and terminals that understand `file:line:` can jump to the spot.
impl fmt::Display for TrialError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(column) = &self.column {
            write!(f, ": column `{column}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for TrialError {}

/// Data the writer refuses because the reader would reject it or read it back differently, or
/// a name the reader does not know; every message names the column, key or index at fault
/// (the file is named by the [`DatasetError`] or [`TrialError`] carrying it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidData {
    /// A column or key holds a name the format does not define.
    #[error("{field} must be {expected}, found {found:?}")]
    UnknownName {
        /// The column or key, e.g. `phase` or `kind`.
        field: &'static str,
        /// The names it may hold, as the message lists them.
        expected: &'static str,
        /// What it holds.
        found: String,
    },
    /// A value of a series is NaN or infinite.
    #[error("{column}[{row}] = {value} is not finite")]
    NotFinite {
        /// The column, e.g. `t_s` or `grams`.
        column: &'static str,
        /// The sample's index.
        row: usize,
        /// The value.
        value: f64,
    },
    /// Two samples whose times do not increase.
    #[error(
        "t_s must strictly increase, but t_s[{row}] = {t_s} follows t_s[{}] = {previous_s}",
        .row - 1
    )]
    TimeNotIncreasing {
        /// The later sample's index.
        row: usize,
        /// Its time, s.
        t_s: f64,
        /// The time of the sample before it, s.
        previous_s: f64,
    },
    /// A column with another number of values than the time column.
    #[error("{column} has {len} values but t_s has {rows}")]
    Length {
        /// The column.
        column: &'static str,
        /// Its values.
        len: usize,
        /// Samples of `t_s`.
        rows: usize,
    },
    /// A capacitance series without samples.
    #[error("capacitance has no samples")]
    NoSamples,
    /// A count that is NaN or infinite.
    #[error("counts[{row}][{electrode}] = {value} is not finite")]
    CountNotFinite {
        /// The sample's index.
        row: usize,
        /// The electrode.
        electrode: usize,
        /// The value.
        value: f32,
    },
    /// A count the boards cannot report.
    #[error(
        "counts[{row}][{electrode}] = {value} is not a touchRead count (a whole number 0..=65535)"
    )]
    NotACount {
        /// The sample's index.
        row: usize,
        /// The electrode.
        electrode: usize,
        /// The value.
        value: f32,
    },
    /// Extra column names and value columns of different numbers.
    #[error("extra columns: {names} names but {columns} value columns")]
    ExtraColumnCount {
        /// Names given.
        names: usize,
        /// Value columns given.
        columns: usize,
    },
    /// An extra column with an empty name.
    #[error("extra column with an empty name")]
    ExtraColumnUnnamed,
    /// An extra column named like one of the file's own columns.
    #[error("extra column `{0}` would be read back as a column of the format itself")]
    ExtraColumnReserved(String),
    /// Two extra columns of one name.
    #[error("extra column `{0}` appears twice")]
    ExtraColumnTwice(String),
    /// An extra column with another number of values than the samples.
    #[error("extra column `{name}` has {len} values for {rows} samples")]
    ExtraColumnLength {
        /// The column.
        name: String,
        /// Its values.
        len: usize,
        /// Samples of the series.
        rows: usize,
    },
    /// An extra key named like a key of the format itself.
    #[error("extra key `{0}` is a key of the format itself; set the field instead")]
    ReservedKey(String),
    /// A required text field of `meta.json` that is empty.
    #[error("`{0}` must not be empty")]
    EmptyField(&'static str),
    /// A number of `meta.json` that is NaN or infinite.
    #[error("`{key}` = {value} is not finite")]
    MetaNotFinite {
        /// The key.
        key: &'static str,
        /// The value.
        value: f64,
    },
    /// An empty trial id.
    #[error("empty trial id")]
    EmptyId,
    /// A trial id that would be a hidden directory, which the reader skips.
    #[error("trial id {0:?} starts with `.` (hidden entries are not trials)")]
    HiddenId(String),
    /// A trial id that would escape `trials/`.
    #[error("trial id {0:?} contains a path separator")]
    IdWithSeparator(String),
    /// Two trials of a dataset with one id.
    #[error("two trials have this id")]
    DuplicateId,
}

/// Everything that can go wrong loading or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file system refused an operation (other than a missing input file, which the reader
    /// reports as a [`TrialError`] naming the file).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory operated on.
        path: PathBuf,
        /// What the file system said.
        #[source]
        source: std::io::Error,
    },
    /// `dataset.json` is missing or malformed; nothing else is loaded.
    #[error("{0}")]
    BadInfo(TrialError),
    /// One error for every trial that failed to load (sorted by file), so that all of them can be
    /// fixed in one go.
    #[error("{}", format_bad_trials(.0))]
    BadTrials(Vec<TrialError>),
    /// The writer refused data that the reader would reject (or read back differently), for
    /// example a time column that does not increase. Nothing of the offending trial is written.
    #[error("{}: refusing to write: {problem}", path.display())]
    Invalid {
        /// The file (or trial directory) that would have been written.
        path: PathBuf,
        /// What is wrong with the data.
        problem: InvalidData,
    },
    /// The writer does not overwrite an existing dataset or trial (recordings are precious).
    #[error("{}: already exists", .0.display())]
    AlreadyExists(PathBuf),
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> DatasetError {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn invalid(path: impl Into<PathBuf>, problem: InvalidData) -> DatasetError {
        DatasetError::Invalid {
            path: path.into(),
            problem,
        }
    }

    /// The per-file errors carried by this error, if it is a reader complaint.
    pub fn trial_errors(&self) -> &[TrialError] {
        match self {
            DatasetError::BadInfo(e) => std::slice::from_ref(e),
            DatasetError::BadTrials(errors) => errors,
            _ => &[],
        }
    }
}

/// "3 bad trials in /x/trials:\n  - ...\n  - ...". The directory in the header is the `trials`
/// directory holding the files mentioned (the layout fixes that name), or failing that the
/// deepest directory common to all of them.
fn format_bad_trials(errors: &[TrialError]) -> String {
    let noun = if errors.len() == 1 { "trial" } else { "trials" };
    let mut out = format!("{} bad {noun}", errors.len());
    let dirs = errors.iter().map(|e| {
        e.file
            .ancestors()
            .skip(1)
            .find(|a| a.file_name().is_some_and(|n| n == "trials"))
            .or_else(|| e.file.parent())
            .unwrap_or(Path::new(""))
    });
    if let Some(common) = common_ancestor(dirs) {
        if !common.as_os_str().is_empty() {
            out.push_str(&format!(" in {}", common.display()));
        }
    }
    out.push(':');
    for e in errors {
        out.push_str(&format!("\n  - {e}"));
    }
    out
}

fn common_ancestor<'a>(mut dirs: impl Iterator<Item = &'a Path>) -> Option<PathBuf> {
    let mut common: PathBuf = dirs.next()?.to_path_buf();
    for dir in dirs {
        while !dir.starts_with(&common) {
            if !common.pop() {
                return None;
            }
        }
    }
    Some(common)
}
