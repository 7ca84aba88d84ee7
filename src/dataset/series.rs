//! The time series of a trial (`capacitance.csv`, `weight.csv`, `arm.csv`): types, strict
//! parsing and writing.
//!
//! Every series starts with a `t_s` column that must be finite and strictly increasing: the
//! models resample by time, and a repeated or backwards timestamp means a recorder bug or two
//! recordings pasted together, which must be fixed at the source rather than papered over here.
//! Columns the format does not know are kept verbatim as text in [`ExtraColumns`] and written
//! back, so tools can add annotations without this crate losing them.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use super::csv_table::{CsvReader, CsvWriter, Row};
use super::error::{InvalidData, TrialError};
use super::ELECTRODES;

/// Columns a file has beyond the ones the format defines, in file order, as verbatim text.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ExtraColumns {
    /// Header names.
    pub names: Vec<String>,
    /// `values[col][row]`: one vector per column, each as long as the series.
    pub values: Vec<Vec<String>>,
}

impl ExtraColumns {
    /// Whether the file had no columns beyond the format's.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The cells of the column called `name`, if there is one.
    pub fn column(&self, name: &str) -> Option<&[String]> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(&self.values[i])
    }

    /// Adds a column; `values` must be as long as the series it belongs to (checked on write).
    pub fn push(&mut self, name: impl Into<String>, values: Vec<String>) {
        self.names.push(name.into());
        self.values.push(values);
    }

    fn with_names(names: Vec<String>) -> ExtraColumns {
        let values = vec![Vec::new(); names.len()];
        ExtraColumns { names, values }
    }

    fn push_row(&mut self, row: &Row, cols: &[usize]) {
        for (values, &c) in self.values.iter_mut().zip(cols) {
            values.push(row.get(c).to_owned());
        }
    }

    fn write_cells(&self, w: &mut CsvWriter, row: usize) {
        for values in &self.values {
            w.text(&values[row]);
        }
    }

    /// Checks the shape before writing; `reserved` are names the file's own columns use.
    fn validate(
        &self,
        rows: usize,
        reserved: &[&str],
        also_reserved: impl Fn(&str) -> bool,
    ) -> Result<(), InvalidData> {
        if self.names.len() != self.values.len() {
            return Err(InvalidData::ExtraColumnCount {
                names: self.names.len(),
                columns: self.values.len(),
            });
        }
        for (i, (name, values)) in self.names.iter().zip(&self.values).enumerate() {
            if name.is_empty() {
                return Err(InvalidData::ExtraColumnUnnamed);
            }
            if reserved.contains(&name.as_str()) || also_reserved(name) {
                return Err(InvalidData::ExtraColumnReserved(name.clone()));
            }
            if self.names[..i].contains(name) {
                return Err(InvalidData::ExtraColumnTwice(name.clone()));
            }
            if values.len() != rows {
                return Err(InvalidData::ExtraColumnLength {
                    name: name.clone(),
                    len: values.len(),
                    rows,
                });
            }
        }
        Ok(())
    }
}

/// `capacitance.csv`: `t_s,e0,...,e9` at 100 Hz, counts as reported by the sensing boards.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Capacitance {
    /// Sample times, seconds since the recording started (finite, strictly increasing).
    pub t_s: Vec<f64>,
    /// Counts of electrodes `e0..e9` at each sample (jaw 0's five, then jaw 1's).
    pub counts: Vec<[f32; ELECTRODES]>,
    /// Columns beyond `t_s,e0..e9`, kept verbatim.
    pub extra: ExtraColumns,
}

impl Capacitance {
    /// A series of `counts` at `t_s` (of equal length), with no extra columns.
    pub fn new(t_s: Vec<f64>, counts: Vec<[f32; ELECTRODES]>) -> Capacitance {
        Capacitance {
            t_s,
            counts,
            extra: ExtraColumns::default(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// `weight.csv`: `t_s,grams`, the scale under the receiving container.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WeightSeries {
    /// Reading times, seconds since the recording started (finite, strictly increasing).
    pub t_s: Vec<f64>,
    /// The scale's reading at each time, g.
    pub grams: Vec<f64>,
    /// Columns beyond `t_s,grams`, kept verbatim.
    pub extra: ExtraColumns,
}

impl WeightSeries {
    /// A series of `grams` at `t_s` (of equal length), with no extra columns.
    pub fn new(t_s: Vec<f64>, grams: Vec<f64>) -> WeightSeries {
        WeightSeries {
            t_s,
            grams,
            extra: ExtraColumns::default(),
        }
    }

    /// Number of readings.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there is no reading.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Linear interpolation at `t_s`, clamped to the first/last sample outside the recorded
    /// span; `None` for an empty series or a NaN time.
    pub fn at(&self, t_s: f64) -> Option<f64> {
        let (first, last) = (*self.t_s.first()?, *self.t_s.last()?);
        if t_s.is_nan() {
            return None;
        }
        if t_s <= first {
            return Some(self.grams[0]);
        }
        if t_s >= last {
            return Some(self.grams[self.grams.len() - 1]);
        }
        // First index with time > t_s; 1 <= hi <= len-1 because first < t_s < last.
        let hi = self.t_s.partition_point(|&t| t <= t_s);
        let (t0, t1) = (self.t_s[hi - 1], self.t_s[hi]);
        let (g0, g1) = (self.grams[hi - 1], self.grams[hi]);
        Some(g0 + (g1 - g0) * ((t_s - t0) / (t1 - t0)))
    }
}

/// Direction of the arm's tilt in `arm.csv`: `forward` pours, `back` returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmPhase {
    /// Tilting towards the lip (pouring).
    Forward,
    /// Rotating back towards upright (stopping the pour).
    Back,
}

impl ArmPhase {
    /// The text used in `arm.csv`.
    pub fn as_str(self) -> &'static str {
        match self {
            ArmPhase::Forward => "forward",
            ArmPhase::Back => "back",
        }
    }
}

impl fmt::Display for ArmPhase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ArmPhase {
    type Err = InvalidData;

    /// Exactly `forward` or `back` (case matters: the files are machine-written).
    fn from_str(s: &str) -> Result<ArmPhase, InvalidData> {
        match s {
            "forward" => Ok(ArmPhase::Forward),
            "back" => Ok(ArmPhase::Back),
            _ => Err(InvalidData::UnknownName {
                field: "phase",
                expected: "`forward`, `back` or empty",
                found: s.to_owned(),
            }),
        }
    }
}

/// `arm.csv`: `t_s,angle_deg[,phase]`, the wrist angle during a pour.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ArmSeries {
    /// Sample times, seconds since the recording started (finite, strictly increasing).
    pub t_s: Vec<f64>,
    /// The wrist's tilt at each time, deg.
    pub angle_deg: Vec<f64>,
    /// One entry per sample; `None` where the cell is empty or the file has no `phase` column.
    pub phase: Vec<Option<ArmPhase>>,
    /// Columns beyond `t_s,angle_deg,phase`, kept verbatim.
    pub extra: ExtraColumns,
}

impl ArmSeries {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

// ---------------------------------------------------------------------------------------------
// Reading

/// The sample types of the format; both must be finite.
trait Sample: FromStr + Copy {
    fn finite(self) -> bool;
}

impl Sample for f64 {
    fn finite(self) -> bool {
        self.is_finite()
    }
}

impl Sample for f32 {
    fn finite(self) -> bool {
        self.is_finite()
    }
}

/// Largest touchRead count (the Teensy LC returns a `uint16_t`).
pub const MAX_COUNT: f32 = u16::MAX as f32;

/// Parses cell `col` of `row` as a touchRead count: a whole number in `0..=65535` (`600`,
/// also written `600.0`); `-5`, `70000` or `600.5` cannot come from the board and are refused
/// naming file, line and column.
fn count(r: &CsvReader, row: &Row, col: usize) -> Result<f32, TrialError> {
    let x: f32 = number(r, row, col)?;
    if x.fract() != 0.0 || !(0.0..=MAX_COUNT).contains(&x) {
        return Err(r.error(
            row.line,
            Some(col),
            format!(
                "{:?} is not a touchRead count (a whole number 0..=65535)",
                row.get(col)
            ),
        ));
    }
    Ok(x)
}

/// Parses cell `col` of `row` as a finite number. `f32` cells are parsed as `f32` directly (not
/// via `f64`), so that the shortest `f32` text written back reads as the same value.
fn number<T: Sample>(r: &CsvReader, row: &Row, col: usize) -> Result<T, TrialError> {
    let text = row.get(col);
    match text.parse::<T>() {
        Ok(x) if x.finite() => Ok(x),
        Ok(_) => Err(r.error(
            row.line,
            Some(col),
            format!("{text:?} is not a finite number"),
        )),
        Err(_) if text.is_empty() => {
            Err(r.error(row.line, Some(col), "empty cell; expected a number"))
        }
        Err(_) => Err(r.error(row.line, Some(col), format!("not a number: {text:?}"))),
    }
}

/// Enforces strictly increasing `t_s` (column 0).
#[derive(Default)]
struct TimeCheck {
    prev: Option<(f64, u64)>,
}

impl TimeCheck {
    fn next(&mut self, r: &CsvReader, row: &Row) -> Result<f64, TrialError> {
        let t: f64 = number(r, row, 0)?;
        if let Some((prev, prev_line)) = self.prev {
            if t <= prev {
                let how = if t == prev {
                    "repeats"
                } else {
                    "goes back from"
                };
                return Err(r.error(
                    row.line,
                    Some(0),
                    format!(
                        "time must strictly increase, but {t} {how} {prev} on line {prev_line}"
                    ),
                ));
            }
        }
        self.prev = Some((t, row.line));
        Ok(t)
    }
}

fn header_error(r: &CsvReader, column: &str, message: String) -> TrialError {
    TrialError::at(r.path(), 1, Some(column), message)
}

fn require_time_first(r: &CsvReader) -> Result<(), TrialError> {
    let first = &r.header()[0];
    if first != "t_s" {
        return Err(header_error(
            r,
            "t_s",
            format!("bad header: the first column must be `t_s`, found {first:?}"),
        ));
    }
    Ok(())
}

/// The header columns not in `known`, as (names, indices).
fn extra_columns(r: &CsvReader, known: &[usize]) -> (ExtraColumns, Vec<usize>) {
    let cols: Vec<usize> = (0..r.header().len())
        .filter(|c| !known.contains(c))
        .collect();
    let names = cols.iter().map(|&c| r.header()[c].clone()).collect();
    (ExtraColumns::with_names(names), cols)
}

/// `e` followed by digits: a column that can only be meant as an electrode.
fn is_electrode_name(name: &str) -> bool {
    name.len() > 1 && name.starts_with('e') && name[1..].bytes().all(|b| b.is_ascii_digit())
}

fn electrode_name(i: usize) -> String {
    format!("e{i}")
}

pub(crate) fn read_capacitance(path: &Path, text: &str) -> Result<Capacitance, TrialError> {
    let mut r = CsvReader::new(path, text)?;
    require_time_first(&r)?;
    let header = r.header();
    let electrodes: Vec<&str> = header
        .iter()
        .filter(|n| is_electrode_name(n))
        .map(String::as_str)
        .collect();
    let misplaced = (0..ELECTRODES).find(|&i| header.get(1 + i) != Some(&electrode_name(i)));
    if electrodes.len() != ELECTRODES {
        let column = match misplaced {
            Some(i) => electrode_name(i),
            // e0..e9 are in place, so the surplus is a further electrode-like column.
            None => header[1 + ELECTRODES..]
                .iter()
                .find(|n| is_electrode_name(n))
                .cloned()
                .unwrap_or_default(),
        };
        return Err(header_error(
            &r,
            &column,
            format!(
                "wrong electrode count: the header has {} electrode columns ({}), expected \
                 {ELECTRODES} (e0..e9 right after t_s)",
                electrodes.len(),
                electrodes.join(",")
            ),
        ));
    }
    if let Some(i) = misplaced {
        let found = header
            .get(1 + i)
            .map_or("the end of the header".to_owned(), |n| format!("{n:?}"));
        return Err(header_error(
            &r,
            &electrode_name(i),
            format!(
                "bad header: expected `t_s,e0,...,e9` first, but column {} is {found} instead \
                 of `e{i}`",
                i + 2
            ),
        ));
    }
    let known: Vec<usize> = (0..=ELECTRODES).collect();
    let (mut extra, extra_cols) = extra_columns(&r, &known);

    let rows_guess = text.len() / (6 * (ELECTRODES + 1)).max(1);
    let mut t_s = Vec::with_capacity(rows_guess);
    let mut counts = Vec::with_capacity(rows_guess);
    let mut time = TimeCheck::default();
    let mut row = Row::default();
    while r.next_row(&mut row)? {
        t_s.push(time.next(&r, &row)?);
        let mut c = [0f32; ELECTRODES];
        for (e, slot) in c.iter_mut().enumerate() {
            *slot = count(&r, &row, 1 + e)?;
        }
        counts.push(c);
        extra.push_row(&row, &extra_cols);
    }
    if t_s.is_empty() {
        return Err(TrialError::file(
            path,
            "no samples: the file has a header but no data rows",
        ));
    }
    Ok(Capacitance { t_s, counts, extra })
}

fn require_column(r: &CsvReader, name: &str) -> Result<usize, TrialError> {
    r.header()
        .iter()
        .position(|n| n == name)
        .ok_or_else(|| header_error(r, name, format!("bad header: there is no `{name}` column")))
}

pub(crate) fn read_weight(path: &Path, text: &str) -> Result<WeightSeries, TrialError> {
    let mut r = CsvReader::new(path, text)?;
    require_time_first(&r)?;
    let grams_col = require_column(&r, "grams")?;
    let (mut extra, extra_cols) = extra_columns(&r, &[0, grams_col]);
    let mut series = WeightSeries::default();
    let mut time = TimeCheck::default();
    let mut row = Row::default();
    while r.next_row(&mut row)? {
        series.t_s.push(time.next(&r, &row)?);
        series.grams.push(number(&r, &row, grams_col)?);
        extra.push_row(&row, &extra_cols);
    }
    series.extra = extra;
    Ok(series)
}

pub(crate) fn read_arm(path: &Path, text: &str) -> Result<ArmSeries, TrialError> {
    let mut r = CsvReader::new(path, text)?;
    require_time_first(&r)?;
    let angle_col = require_column(&r, "angle_deg")?;
    let phase_col = r.header().iter().position(|n| n == "phase");
    let mut known = vec![0, angle_col];
    known.extend(phase_col);
    let (mut extra, extra_cols) = extra_columns(&r, &known);
    let mut series = ArmSeries::default();
    let mut time = TimeCheck::default();
    let mut row = Row::default();
    while r.next_row(&mut row)? {
        series.t_s.push(time.next(&r, &row)?);
        series.angle_deg.push(number(&r, &row, angle_col)?);
        let phase = match phase_col.map(|c| (c, row.get(c))) {
            None | Some((_, "")) => None,
            Some((c, text)) => Some(
                text.parse::<ArmPhase>()
                    .map_err(|e| r.error(row.line, Some(c), e.to_string()))?,
            ),
        };
        series.phase.push(phase);
        extra.push_row(&row, &extra_cols);
    }
    series.extra = extra;
    Ok(series)
}

// ---------------------------------------------------------------------------------------------
// Validation before writing: the writer refuses what the reader would reject or read back
// differently, so that `read(write(x)) == x` holds for everything it accepts.

fn validate_time(t_s: &[f64]) -> Result<(), InvalidData> {
    for (row, &t) in t_s.iter().enumerate() {
        if !t.is_finite() {
            return Err(InvalidData::NotFinite {
                column: "t_s",
                row,
                value: t,
            });
        }
        if row > 0 && t <= t_s[row - 1] {
            return Err(InvalidData::TimeNotIncreasing {
                row,
                t_s: t,
                previous_s: t_s[row - 1],
            });
        }
    }
    Ok(())
}

fn validate_finite(
    column: &'static str,
    values: impl Iterator<Item = f64>,
) -> Result<(), InvalidData> {
    for (row, value) in values.enumerate() {
        if !value.is_finite() {
            return Err(InvalidData::NotFinite { column, row, value });
        }
    }
    Ok(())
}

fn validate_len(column: &'static str, len: usize, rows: usize) -> Result<(), InvalidData> {
    if len != rows {
        return Err(InvalidData::Length { column, len, rows });
    }
    Ok(())
}

pub(crate) fn validate_capacitance(c: &Capacitance) -> Result<(), InvalidData> {
    let rows = c.t_s.len();
    if rows == 0 {
        return Err(InvalidData::NoSamples);
    }
    validate_len("counts", c.counts.len(), rows)?;
    validate_time(&c.t_s)?;
    for (row, sample) in c.counts.iter().enumerate() {
        if let Some(electrode) = sample.iter().position(|x| !x.is_finite()) {
            return Err(InvalidData::CountNotFinite {
                row,
                electrode,
                value: sample[electrode],
            });
        }
        // What the reader accepts (`count`): whole touchRead counts.
        if let Some(electrode) = sample
            .iter()
            .position(|x| x.fract() != 0.0 || !(0.0..=MAX_COUNT).contains(x))
        {
            return Err(InvalidData::NotACount {
                row,
                electrode,
                value: sample[electrode],
            });
        }
    }
    c.extra.validate(rows, &["t_s"], is_electrode_name)
}

pub(crate) fn validate_weight(w: &WeightSeries) -> Result<(), InvalidData> {
    let rows = w.t_s.len();
    validate_len("grams", w.grams.len(), rows)?;
    validate_time(&w.t_s)?;
    validate_finite("grams", w.grams.iter().copied())?;
    w.extra.validate(rows, &["t_s", "grams"], |_| false)
}

pub(crate) fn validate_arm(a: &ArmSeries) -> Result<(), InvalidData> {
    let rows = a.t_s.len();
    validate_len("angle_deg", a.angle_deg.len(), rows)?;
    validate_len("phase", a.phase.len(), rows)?;
    validate_time(&a.t_s)?;
    validate_finite("angle_deg", a.angle_deg.iter().copied())?;
    a.extra
        .validate(rows, &["t_s", "angle_deg", "phase"], |_| false)
}

// ---------------------------------------------------------------------------------------------
// Writing (call the matching `validate_*` first). Known columns come first in their canonical
// order, then the extra columns in their order.

pub(crate) fn capacitance_csv(c: &Capacitance) -> String {
    let mut w = CsvWriter::with_capacity(c.len() * 64 + 128);
    w.text("t_s");
    for e in 0..ELECTRODES {
        w.text(&electrode_name(e));
    }
    for name in &c.extra.names {
        w.text(name);
    }
    w.end_record();
    for (row, (t, counts)) in c.t_s.iter().zip(&c.counts).enumerate() {
        w.num(t);
        for x in counts {
            w.num(x);
        }
        c.extra.write_cells(&mut w, row);
        w.end_record();
    }
    w.out
}

pub(crate) fn weight_csv(s: &WeightSeries) -> String {
    let mut w = CsvWriter::with_capacity(s.len() * 24 + 64);
    w.text("t_s");
    w.text("grams");
    for name in &s.extra.names {
        w.text(name);
    }
    w.end_record();
    for (row, (t, g)) in s.t_s.iter().zip(&s.grams).enumerate() {
        w.num(t);
        w.num(g);
        s.extra.write_cells(&mut w, row);
        w.end_record();
    }
    w.out
}

/// The `phase` column is written only if some sample has a phase (reading a file without it
/// gives all `None`, the same thing).
pub(crate) fn arm_csv(a: &ArmSeries) -> String {
    let with_phase = a.phase.iter().any(Option::is_some);
    let mut w = CsvWriter::with_capacity(a.len() * 32 + 64);
    w.text("t_s");
    w.text("angle_deg");
    if with_phase {
        w.text("phase");
    }
    for name in &a.extra.names {
        w.text(name);
    }
    w.end_record();
    for row in 0..a.len() {
        w.num(a.t_s[row]);
        w.num(a.angle_deg[row]);
        if with_phase {
            w.text(a.phase[row].map_or("", ArmPhase::as_str));
        }
        a.extra.write_cells(&mut w, row);
        w.end_record();
    }
    w.out
}
