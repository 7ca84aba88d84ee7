//! A strict CSV tokenizer that knows exactly which line it is on, plus the matching writer.
//!
//! Why not the `csv` crate for reading? Its record positions count from where the reader
//! *started looking*, so after a blank line or a `\r\n` ending the reported line is off by one or
//! more, and it silently skips blank lines anywhere in the file. The dataset contract is that an
//! error names the line a text editor shows, and that nothing is guessed, so this reader:
//!
//! * numbers physical lines from 1 (the header), counting newlines inside quoted cells;
//! * accepts `\n` and `\r\n` endings and any number of blank lines at the very end of the file,
//!   but rejects a blank line between records (a sign of a truncated or spliced file);
//! * implements RFC 4180 quoting (`"a,b"`, `"say ""hi"""`, newlines inside quotes) so extra text
//!   columns survive verbatim, and rejects a stray quote instead of guessing what it meant;
//! * requires every record to have as many fields as the header;
//! * requires every line, the last one included, to end in a newline: the writer always ends
//!   one so, and a file cut while being written or copied (`...,555,6` where `...,555,682\n` was
//!   meant) ends without one, so its last record is refused, never read with a wrong value;
//! * skips a UTF-8 byte-order mark at the start (some spreadsheet exports add one).
//!
//! The whole file is read into memory first (trials are ~100 kB), which keeps tokenizing a
//! tight loop over a byte slice.

use std::fmt::Write as _;
use std::path::Path;

use super::error::TrialError;

/// A CSV file being read: its header and a cursor over its records.
pub(crate) struct CsvReader<'a> {
    path: &'a Path,
    text: &'a str,
    /// Byte offset of the next unread character.
    pos: usize,
    /// Line number of the next unread character.
    line: u64,
    header: Vec<String>,
}

/// One record. Fields are stored back to back in `buf` (quotes removed), `ends[i]` being the end
/// of field `i`; reusing one `Row` for every record avoids an allocation per cell.
#[derive(Default)]
pub(crate) struct Row {
    /// The line the record starts on.
    pub line: u64,
    buf: String,
    ends: Vec<usize>,
}

impl Row {
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    pub fn get(&self, i: usize) -> &str {
        let start = if i == 0 { 0 } else { self.ends[i - 1] };
        &self.buf[start..self.ends[i]]
    }

    fn clear(&mut self) {
        self.buf.clear();
        self.ends.clear();
    }

    fn end_field(&mut self) {
        self.ends.push(self.buf.len());
    }
}

impl<'a> CsvReader<'a> {
    /// Reads and checks the header: it must be on line 1, and its names must be non-empty and
    /// distinct (a duplicate or unnamed column could not be told apart from its twin).
    pub fn new(path: &'a Path, text: &'a str) -> Result<CsvReader<'a>, TrialError> {
        let start = if text.starts_with('\u{feff}') { 3 } else { 0 };
        let mut reader = CsvReader {
            path,
            text,
            pos: start,
            line: 1,
            header: Vec::new(),
        };
        if reader.at_blank_line() {
            let message = if reader.only_blank_lines_left() {
                "the file is empty; expected a header line"
            } else {
                "line 1 is empty; expected the header"
            };
            return Err(TrialError::at(path, 1, None, message));
        }
        let mut row = Row::default();
        reader.record(&mut row)?;
        let header: Vec<String> = (0..row.len()).map(|i| row.get(i).to_owned()).collect();
        for (i, name) in header.iter().enumerate() {
            if name.is_empty() {
                return Err(TrialError::at(
                    path,
                    1,
                    None,
                    format!("header field {} is empty (a trailing comma?)", i + 1),
                ));
            }
            if header[..i].contains(name) {
                return Err(TrialError::at(
                    path,
                    1,
                    Some(name),
                    format!("column `{name}` appears twice in the header"),
                ));
            }
        }
        reader.header = header;
        Ok(reader)
    }

    pub fn path(&self) -> &'a Path {
        self.path
    }

    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// The name of column `i`, for error messages (`#12` for a field past the header).
    pub fn column_name(&self, i: usize) -> String {
        self.header
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("#{}", i + 1))
    }

    /// An error at `line` in column `col`.
    pub fn error(&self, line: u64, col: Option<usize>, message: impl Into<String>) -> TrialError {
        TrialError {
            file: self.path.to_path_buf(),
            line: Some(line),
            column: col.map(|c| self.column_name(c)),
            message: message.into(),
        }
    }

    /// Reads the next record into `row`; `false` at the end of the file. Checks the field count.
    pub fn next_row(&mut self, row: &mut Row) -> Result<bool, TrialError> {
        if self.pos >= self.text.len() {
            return Ok(false);
        }
        if self.at_blank_line() {
            if self.only_blank_lines_left() {
                self.pos = self.text.len();
                return Ok(false);
            }
            return Err(self.error(
                self.line,
                None,
                "empty line in the middle of the data (was the file truncated or spliced?)",
            ));
        }
        self.record(row)?;
        if row.len() != self.header.len() {
            return Err(self.error(
                row.line,
                None,
                format!(
                    "expected {} fields like the header, found {}",
                    self.header.len(),
                    row.len()
                ),
            ));
        }
        Ok(true)
    }

    fn at_blank_line(&self) -> bool {
        let rest = &self.text.as_bytes()[self.pos..];
        rest.is_empty() || rest[0] == b'\n' || rest.starts_with(b"\r\n")
    }

    fn only_blank_lines_left(&self) -> bool {
        self.text.as_bytes()[self.pos..]
            .iter()
            .all(|&b| b == b'\n' || b == b'\r')
    }

    /// Tokenizes one record starting at `pos` (not at a blank line) and consumes its line end.
    fn record(&mut self, row: &mut Row) -> Result<(), TrialError> {
        row.clear();
        row.line = self.line;
        let bytes = self.text.as_bytes();
        loop {
            let field_index = row.len();
            if bytes.get(self.pos) == Some(&b'"') {
                // Quoted field: runs to the closing quote; `""` is one quote.
                let open_line = self.line;
                self.pos += 1;
                loop {
                    let run_start = self.pos;
                    while self.pos < bytes.len() && bytes[self.pos] != b'"' {
                        if bytes[self.pos] == b'\n' {
                            self.line += 1;
                        }
                        self.pos += 1;
                    }
                    row.buf.push_str(&self.text[run_start..self.pos]);
                    if self.pos >= bytes.len() {
                        return Err(self.error(
                            open_line,
                            Some(field_index),
                            "quoted field is never closed",
                        ));
                    }
                    self.pos += 1; // the quote
                    if bytes.get(self.pos) == Some(&b'"') {
                        row.buf.push('"');
                        self.pos += 1;
                    } else {
                        break;
                    }
                }
                match bytes.get(self.pos) {
                    None | Some(b',' | b'\n') => {}
                    Some(b'\r') if bytes.get(self.pos + 1) == Some(&b'\n') => {}
                    Some(_) => {
                        return Err(self.error(
                            self.line,
                            Some(field_index),
                            "unexpected text after the closing quote of a quoted field",
                        ))
                    }
                }
            } else {
                let start = self.pos;
                while self.pos < bytes.len() {
                    match bytes[self.pos] {
                        b',' | b'\n' => break,
                        b'\r' if bytes.get(self.pos + 1) == Some(&b'\n') => break,
                        b'"' => {
                            return Err(self.error(
                                self.line,
                                Some(field_index),
                                "stray `\"` in an unquoted field (quote the whole field and \
                                 double the inner quotes)",
                            ))
                        }
                        _ => self.pos += 1,
                    }
                }
                row.buf.push_str(&self.text[start..self.pos]);
            }
            row.end_field();
            match bytes.get(self.pos) {
                Some(b',') => self.pos += 1,
                Some(b'\n') => {
                    self.pos += 1;
                    self.line += 1;
                    return Ok(());
                }
                Some(b'\r') => {
                    self.pos += 2;
                    self.line += 1;
                    return Ok(());
                }
                None => {
                    return Err(self.error(
                        row.line,
                        None,
                        "the last line does not end in a newline: the file was cut short (the \
                         dataset writer ends every line, the last one included, with one)",
                    ))
                }
                Some(_) => unreachable!("fields end at a comma, a line end or the end of file"),
            }
        }
    }
}

/// Checks that file contents are UTF-8, naming the line of the first bad byte otherwise.
pub(crate) fn as_utf8<'b>(path: &Path, bytes: &'b [u8]) -> Result<&'b str, TrialError> {
    std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count() as u64
            + 1;
        TrialError::at(path, line, None, "the file is not valid UTF-8 text")
    })
}

/// Builds CSV text: fields separated by commas, records ended by `\n`, quoting only where the
/// reader needs it.
#[derive(Default)]
pub(crate) struct CsvWriter {
    pub out: String,
    first_in_record: bool,
}

impl CsvWriter {
    pub fn with_capacity(bytes: usize) -> CsvWriter {
        CsvWriter {
            out: String::with_capacity(bytes),
            first_in_record: true,
        }
    }

    fn sep(&mut self) {
        if !self.first_in_record {
            self.out.push(',');
        }
        self.first_in_record = false;
    }

    /// A text field, quoted if it holds a comma, a quote or a line break.
    pub fn text(&mut self, s: &str) {
        self.sep();
        if s.contains([',', '"', '\n', '\r']) {
            self.out.push('"');
            for c in s.chars() {
                if c == '"' {
                    self.out.push('"');
                }
                self.out.push(c);
            }
            self.out.push('"');
        } else {
            self.out.push_str(s);
        }
    }

    /// A number in Rust's shortest round-trip form (`602`, `0.30000000000000004`).
    pub fn num(&mut self, x: impl std::fmt::Display) {
        self.sep();
        write!(self.out, "{x}").expect("writing to a String cannot fail");
    }

    pub fn end_record(&mut self) {
        self.out.push('\n');
        self.first_in_record = true;
    }
}
