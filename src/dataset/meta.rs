//! `dataset.json` and `meta.json`: the JSON files of a dataset.
//!
//! Known keys are type-checked with the line of the offending value; every other key is kept in
//! an `extra` map and written back after the known keys, so recorders and annotators can store
//! what they like (`electrode_order`, `source`, operator notes, ...) without this crate dropping
//! it. `null` for an optional key means "not known", the same as leaving the key out.
//!
//! Order of `extra`: the reader inserts keys in file order; whether a [`serde_json::Map`] keeps
//! that order depends on serde_json's `preserve_order` feature (without it the map is sorted by
//! key). Either way no key is lost and the known keys are always written first.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::ser::{SerializeMap, Serializer};
use serde_json::{Map, Number, Value};

use super::error::{InvalidData, TrialError};
use super::json::{self, Entry};
use super::FORMAT;

/// What a dataset records: pours (substance flowing out of a tilted container onto a scale) or
/// grasps (a container held still for material classification).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialKind {
    /// Substance poured from a tilted container onto the scale.
    Pour,
    /// A container held still in the gripper, for material classification.
    Grasp,
}

impl TrialKind {
    /// The text used in `dataset.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            TrialKind::Pour => "pour",
            TrialKind::Grasp => "grasp",
        }
    }
}

impl fmt::Display for TrialKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TrialKind {
    type Err = InvalidData;

    fn from_str(s: &str) -> Result<TrialKind, InvalidData> {
        match s {
            "pour" => Ok(TrialKind::Pour),
            "grasp" => Ok(TrialKind::Grasp),
            _ => Err(InvalidData::UnknownName {
                field: "kind",
                expected: "\"pour\" or \"grasp\"",
                found: s.to_owned(),
            }),
        }
    }
}

/// `dataset.json`. `format` is not stored: it is checked to be [`FORMAT`] on read and written
/// on write.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetInfo {
    /// What every trial of the dataset records.
    pub kind: TrialKind,
    /// Every key except `format` and `kind`.
    pub extra: Map<String, Value>,
}

impl DatasetInfo {
    /// The info of a dataset of `kind` with no further keys.
    pub fn new(kind: TrialKind) -> DatasetInfo {
        DatasetInfo {
            kind,
            extra: Map::new(),
        }
    }
}

/// `trials/<id>/meta.json`: what was poured or grasped, and what is known about the trial.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialMeta {
    /// Required, non-empty: the class label (`water`, `rice`, ...).
    pub substance: String,
    /// Required, non-empty: the container (`pp` = polypropylene cup, ...).
    pub container: String,
    /// Grams in the container before the trial.
    pub fill_g: Option<f64>,
    /// Recording day (the boards' offsets and gain drift from day to day).
    pub day: Option<u32>,
    /// The trial's iteration within its day (the boards also drift slowly over a day).
    pub iteration: Option<u32>,
    /// Grams the pour aimed for.
    pub target_g: Option<f64>,
    /// Seconds since the start of the recording at which pouring was stopped.
    pub stop_s: Option<f64>,
    /// Grams in the receiving container at the end.
    pub final_g: Option<f64>,
    /// `train`, `val`, `test`, ... as assigned when the dataset was split.
    pub split: Option<String>,
    /// Every other key.
    pub extra: Map<String, Value>,
}

impl TrialMeta {
    /// The meta of a trial of `substance` in `container`, everything else unknown.
    pub fn new(substance: impl Into<String>, container: impl Into<String>) -> TrialMeta {
        TrialMeta {
            substance: substance.into(),
            container: container.into(),
            ..TrialMeta::default()
        }
    }
}

/// The keys `meta.json` defines, in the order they are written.
pub const META_KEYS: [&str; 9] = [
    "substance",
    "container",
    "fill_g",
    "day",
    "iteration",
    "target_g",
    "stop_s",
    "final_g",
    "split",
];

// ---------------------------------------------------------------------------------------------
// Reading

/// Parses a JSON object, mapping a syntax error to its line.
fn parse_entries(path: &Path, text: &str) -> Result<Vec<Entry>, TrialError> {
    json::parse_object(text).map_err(|e| {
        let (line, col) = json::line_col(text, e.offset);
        TrialError::at(
            path,
            line,
            None,
            format!("invalid JSON: {} (at character {col})", e.message),
        )
    })
}

/// Typed access to the members of a parsed object, with errors at the value's line.
struct Members<'a> {
    path: &'a Path,
    text: &'a str,
    entries: Vec<Entry>,
}

impl Members<'_> {
    fn error(&self, entry: &Entry, message: String) -> TrialError {
        let (line, _) = json::line_col(self.text, entry.value_offset);
        TrialError::at(self.path, line, Some(&entry.key), message)
    }

    fn get(&self, key: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.key == key)
    }

    fn missing(&self, key: &str) -> TrialError {
        TrialError::file(self.path, format!("missing required key `{key}`")).with_column(key)
    }

    fn required_text(&self, key: &str) -> Result<String, TrialError> {
        let entry = self.get(key).ok_or_else(|| self.missing(key))?;
        match &entry.value {
            Value::String(s) if s.is_empty() => {
                Err(self.error(entry, format!("`{key}` must not be empty")))
            }
            Value::String(s) => Ok(s.clone()),
            other => Err(self.error(
                entry,
                format!("`{key}` must be a string, found {}", describe(other)),
            )),
        }
    }

    fn opt_text(&self, key: &str) -> Result<Option<String>, TrialError> {
        match self.get(key) {
            None => Ok(None),
            Some(entry) => match &entry.value {
                Value::Null => Ok(None),
                Value::String(s) => Ok(Some(s.clone())),
                other => Err(self.error(
                    entry,
                    format!(
                        "`{key}` must be a string (or null), found {}",
                        describe(other)
                    ),
                )),
            },
        }
    }

    fn opt_number(&self, key: &str) -> Result<Option<f64>, TrialError> {
        match self.get(key) {
            None => Ok(None),
            Some(entry) => match &entry.value {
                Value::Null => Ok(None),
                Value::Number(n) => Ok(n.as_f64()),
                other => Err(self.error(
                    entry,
                    format!(
                        "`{key}` must be a number (or null), found {}",
                        describe(other)
                    ),
                )),
            },
        }
    }

    fn opt_u32(&self, key: &str) -> Result<Option<u32>, TrialError> {
        match self.get(key) {
            None => Ok(None),
            Some(entry) => match &entry.value {
                Value::Null => Ok(None),
                Value::Number(n) => match n.as_u64().and_then(|u| u32::try_from(u).ok()) {
                    Some(u) => Ok(Some(u)),
                    None => Err(self.error(
                        entry,
                        format!(
                            "`{key}` must be a whole number from 0 to {}, found {n}",
                            u32::MAX
                        ),
                    )),
                },
                other => Err(self.error(
                    entry,
                    format!(
                        "`{key}` must be a whole number (or null), found {}",
                        describe(other)
                    ),
                )),
            },
        }
    }

    /// Every member whose key is not in `known`.
    fn extra(self, known: &[&str]) -> Map<String, Value> {
        self.entries
            .into_iter()
            .filter(|e| !known.contains(&e.key.as_str()))
            .map(|e| (e.key, e.value))
            .collect()
    }
}

/// "a string \"x\"", "the number 3", ... for type errors.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".to_owned(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string {s:?}"),
        Value::Array(_) => "an array".to_owned(),
        Value::Object(_) => "an object".to_owned(),
    }
}

pub(crate) fn read_meta(path: &Path, text: &str) -> Result<TrialMeta, TrialError> {
    let m = Members {
        path,
        text,
        entries: parse_entries(path, text)?,
    };
    Ok(TrialMeta {
        substance: m.required_text("substance")?,
        container: m.required_text("container")?,
        fill_g: m.opt_number("fill_g")?,
        day: m.opt_u32("day")?,
        iteration: m.opt_u32("iteration")?,
        target_g: m.opt_number("target_g")?,
        stop_s: m.opt_number("stop_s")?,
        final_g: m.opt_number("final_g")?,
        split: m.opt_text("split")?,
        extra: m.extra(&META_KEYS),
    })
}

pub(crate) fn read_info(path: &Path, text: &str) -> Result<DatasetInfo, TrialError> {
    let m = Members {
        path,
        text,
        entries: parse_entries(path, text)?,
    };
    let format = m.get("format").ok_or_else(|| m.missing("format"))?;
    if format.value != Value::String(FORMAT.to_owned()) {
        return Err(m.error(
            format,
            format!(
                "unsupported format {}; this reader reads only {FORMAT:?}",
                describe(&format.value)
            ),
        ));
    }
    let kind = m.get("kind").ok_or_else(|| m.missing("kind"))?;
    let kind = match &kind.value {
        Value::String(s) => s
            .parse::<TrialKind>()
            .map_err(|e| m.error(kind, e.to_string())),
        other => Err(m.error(
            kind,
            format!(
                "kind must be \"pour\" or \"grasp\", found {}",
                describe(other)
            ),
        )),
    }?;
    Ok(DatasetInfo {
        kind,
        extra: m.extra(&["format", "kind"]),
    })
}

// ---------------------------------------------------------------------------------------------
// Writing

/// A JSON object written with its members in exactly this order.
struct Ordered<'a>(Vec<(&'a str, Value)>);

impl serde::Serialize for Ordered<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

fn pretty(object: &Ordered) -> String {
    let mut text = serde_json::to_string_pretty(object).expect("JSON values always serialize");
    text.push('\n');
    text
}

/// A finite float as a JSON number (checked by the `validate_*` functions).
fn float(x: f64) -> Value {
    Number::from_f64(x).map_or(Value::Null, Value::Number)
}

fn check_extra_keys(extra: &Map<String, Value>, known: &[&str]) -> Result<(), InvalidData> {
    match extra.keys().find(|k| known.contains(&k.as_str())) {
        Some(k) => Err(InvalidData::ReservedKey(k.clone())),
        None => Ok(()),
    }
}

/// What [`meta_json`] needs so that reading its output gives `meta` back.
pub(crate) fn validate_meta(meta: &TrialMeta) -> Result<(), InvalidData> {
    for (key, value) in [
        ("substance", &meta.substance),
        ("container", &meta.container),
    ] {
        if value.is_empty() {
            return Err(InvalidData::EmptyField(key));
        }
    }
    let floats = [
        ("fill_g", meta.fill_g),
        ("target_g", meta.target_g),
        ("stop_s", meta.stop_s),
        ("final_g", meta.final_g),
    ];
    for (key, x) in floats {
        if let Some(value) = x.filter(|x| !x.is_finite()) {
            return Err(InvalidData::MetaNotFinite { key, value });
        }
    }
    check_extra_keys(&meta.extra, &META_KEYS)
}

/// `meta.json` text: known keys first (those that are set), then `extra`, pretty-printed.
pub(crate) fn meta_json(meta: &TrialMeta) -> String {
    let mut members: Vec<(&str, Value)> = vec![
        ("substance", Value::String(meta.substance.clone())),
        ("container", Value::String(meta.container.clone())),
    ];
    members.extend(meta.fill_g.map(|x| ("fill_g", float(x))));
    members.extend(meta.day.map(|d| ("day", Value::from(d))));
    members.extend(meta.iteration.map(|i| ("iteration", Value::from(i))));
    members.extend(meta.target_g.map(|x| ("target_g", float(x))));
    members.extend(meta.stop_s.map(|x| ("stop_s", float(x))));
    members.extend(meta.final_g.map(|x| ("final_g", float(x))));
    members.extend(
        meta.split
            .as_ref()
            .map(|s| ("split", Value::String(s.clone()))),
    );
    members.extend(meta.extra.iter().map(|(k, v)| (k.as_str(), v.clone())));
    pretty(&Ordered(members))
}

pub(crate) fn validate_info(info: &DatasetInfo) -> Result<(), InvalidData> {
    check_extra_keys(&info.extra, &["format", "kind"])
}

/// `dataset.json` text: `format`, `kind`, then `extra`.
pub(crate) fn info_json(info: &DatasetInfo) -> String {
    let mut members: Vec<(&str, Value)> = vec![
        ("format", Value::String(FORMAT.to_owned())),
        ("kind", Value::String(info.kind.as_str().to_owned())),
    ];
    members.extend(info.extra.iter().map(|(k, v)| (k.as_str(), v.clone())));
    pretty(&Ordered(members))
}
