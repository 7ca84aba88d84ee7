//! The text variant of the Teensy stream, for hand-written sketches and debugging.
//!
//! One sample per line, ASCII decimal fields separated by commas, either
//!
//! * `c1,c2,c3,c4,c5` — the five counts in pin order (1, 15, 16, 18, 23), or
//! * `seq,t_us,c1,c2,c3,c4,c5` — a sample number, the `micros()` timestamp, then the counts,
//!
//! ended by LF, CR LF or CR (what `Serial.println` sends is CR LF). Spaces around a field are
//! allowed; nothing else is: no signs, no decimals, no exponent. Counts must fit `u16`, `seq`
//! and `t_us` must fit `u32`. Source: the text-variant contract in `DESIGN.md`.
//!
//! [`TextDecoder`] assembles lines in a fixed 96-byte buffer (never allocates) and hands every
//! line to the caller as a [`TextSample`] or as a [`TextError`] naming what is wrong, so a bad
//! line is rejected with a reason, never guessed at. Header lines such as `c1,c2,...` are
//! rejected as [`TextError::NotANumber`].

use super::{DecoderConfig, JAW_ELECTRODES};
use crate::proto::line::{LineBuffer, LineEvent};

/// Longest accepted line, terminator excluded.
pub const MAX_LINE: usize = 96;

/// One parsed text line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct TextSample {
    /// Sample number (seven-field form only).
    pub seq: Option<u32>,
    /// `micros()` timestamp (seven-field form only).
    pub micros: Option<u32>,
    /// Counts of pins 1, 15, 16, 18, 23.
    pub counts: [u16; JAW_ELECTRODES],
}

/// What is wrong with a text line. `field` is 0-based in the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TextError {
    /// Neither 5 nor 7 comma-separated fields.
    FieldCount {
        /// Fields found (saturating at 255).
        found: u8,
    },
    /// A field is empty or has a character other than a decimal digit (after trimming spaces).
    NotANumber {
        /// Which field.
        field: u8,
    },
    /// A field's value does not fit its type.
    OutOfRange {
        /// Which field.
        field: u8,
    },
    /// A byte outside printable ASCII (garbage, a binary frame on the wrong decoder).
    NotAscii,
    /// Longer than [`MAX_LINE`]; the whole line was dropped.
    TooLong {
        /// Its length in bytes.
        len: usize,
    },
}

impl core::fmt::Display for TextError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TextError::FieldCount { found } => {
                write!(f, "expected 5 or 7 comma-separated fields, found {found}")
            }
            TextError::NotANumber { field } => write!(f, "field {field} is not a decimal number"),
            TextError::OutOfRange { field } => write!(f, "field {field} is out of range"),
            TextError::NotAscii => write!(f, "line has bytes outside printable ASCII"),
            TextError::TooLong { len } => write!(f, "line of {len} bytes exceeds {MAX_LINE}"),
        }
    }
}

impl std::error::Error for TextError {}

/// Emitting into a buffer that is too small.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferTooSmall {
    /// Bytes needed.
    pub need: usize,
    /// Bytes available.
    pub have: usize,
}

impl TextSample {
    /// Parse one line (terminator already removed; a trailing CR is tolerated).
    pub fn parse(line: &[u8]) -> Result<TextSample, TextError> {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.iter().any(|&b| !(0x20..0x7F).contains(&b)) {
            return Err(TextError::NotAscii);
        }
        let n = line.split(|&b| b == b',').count();
        let mut fields = line.split(|&b| b == b',');
        let (seq, micros) = match n {
            JAW_ELECTRODES => (None, None),
            7 => {
                let seq = parse_field(fields.next(), 0, u32::MAX.into())? as u32;
                let t = parse_field(fields.next(), 1, u32::MAX.into())? as u32;
                (Some(seq), Some(t))
            }
            _ => {
                return Err(TextError::FieldCount {
                    found: n.min(255) as u8,
                })
            }
        };
        let first = n - JAW_ELECTRODES;
        let mut counts = [0u16; JAW_ELECTRODES];
        for (i, c) in counts.iter_mut().enumerate() {
            *c = parse_field(fields.next(), first + i, u16::MAX.into())? as u16;
        }
        Ok(TextSample {
            seq,
            micros,
            counts,
        })
    }

    /// Bytes [`TextSample::emit`] writes, CR LF included.
    pub fn buffer_len(&self) -> usize {
        let digits = |v: u64| (v.max(1).ilog10() + 1) as usize;
        let mut len = 2; // CR LF
        if let (Some(s), Some(t)) = (self.seq, self.micros) {
            len += digits(s.into()) + digits(t.into()) + 2;
        }
        len + self.counts.iter().map(|&c| digits(c.into())).sum::<usize>() + JAW_ELECTRODES - 1
    }

    /// Write the line with CR LF, as a sketch's `Serial.println` would. The seven-field form is
    /// used when both `seq` and `micros` are set, the five-field form otherwise.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let need = self.buffer_len();
        if buf.len() < need {
            return Err(BufferTooSmall {
                need,
                have: buf.len(),
            });
        }
        let mut at = 0;
        let mut put = |v: u64, sep: &[u8]| {
            at += write_decimal(&mut buf[at..], v);
            buf[at..at + sep.len()].copy_from_slice(sep);
            at += sep.len();
        };
        if let (Some(s), Some(t)) = (self.seq, self.micros) {
            put(s.into(), b",");
            put(t.into(), b",");
        }
        for (i, &c) in self.counts.iter().enumerate() {
            put(
                c.into(),
                if i + 1 < JAW_ELECTRODES {
                    b","
                } else {
                    b"\r\n"
                },
            );
        }
        debug_assert_eq!(at, need);
        Ok(at)
    }
}

/// Parse an unsigned decimal field with optional surrounding spaces, at most `max`.
fn parse_field(field: Option<&[u8]>, index: usize, max: u64) -> Result<u64, TextError> {
    let index_u8 = index.min(255) as u8;
    let field = field.ok_or(TextError::FieldCount { found: index_u8 })?;
    let field = field.trim_ascii();
    if field.is_empty() || !field.iter().all(u8::is_ascii_digit) {
        return Err(TextError::NotANumber { field: index_u8 });
    }
    let mut v: u64 = 0;
    for &d in field {
        v = v
            .checked_mul(10)
            .and_then(|v| v.checked_add(u64::from(d - b'0')))
            .filter(|&v| v <= max)
            .ok_or(TextError::OutOfRange { field: index_u8 })?;
    }
    Ok(v)
}

/// Write `v` in decimal at the start of `buf` (caller checked the room); returns the digits.
fn write_decimal(buf: &mut [u8], v: u64) -> usize {
    let mut tmp = [0u8; 20];
    let mut n = 0;
    let mut x = v;
    loop {
        tmp[n] = b'0' + (x % 10) as u8;
        n += 1;
        x /= 10;
        if x == 0 {
            break;
        }
    }
    for i in 0..n {
        buf[i] = tmp[n - 1 - i];
    }
    n
}

/// Counters of a [`TextDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TextStats {
    /// Non-empty lines seen (including rejected and over-long ones).
    pub lines: u64,
    /// Lines parsed into samples.
    pub samples: u64,
    /// Lines rejected ([`TextError`] delivered).
    pub rejected: u64,
    /// Bytes of rejected lines, terminators excluded.
    pub bytes_dropped: u64,
    /// Samples whose `seq` is not the previous sample's plus one (seven-field form).
    pub seq_gaps: u64,
    /// Samples whose timestamp step from the previous one is not one period (seven-field form).
    pub timestamp_gaps: u64,
}

/// Streaming decoder of the text variant; fixed buffer, no allocation.
#[derive(Debug, Clone)]
pub struct TextDecoder {
    line: LineBuffer<MAX_LINE>,
    config: DecoderConfig,
    last_seq: Option<u32>,
    last_micros: Option<u32>,
    stats: TextStats,
}

impl Default for TextDecoder {
    fn default() -> Self {
        TextDecoder::new(DecoderConfig::default())
    }
}

impl TextDecoder {
    /// A decoder; `config` is used to judge timestamp steps of the seven-field form.
    pub fn new(config: DecoderConfig) -> TextDecoder {
        TextDecoder {
            line: LineBuffer::new(),
            config,
            last_seq: None,
            last_micros: None,
            stats: TextStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> TextStats {
        self.stats
    }

    /// Bytes of the unfinished line.
    pub fn pending(&self) -> usize {
        self.line.pending()
    }

    /// Feed a chunk; `on_line` gets every completed non-empty line, parsed or rejected.
    pub fn feed(&mut self, input: &[u8], mut on_line: impl FnMut(Result<TextSample, TextError>)) {
        for &b in input {
            let result = match self.line.push(b) {
                None => continue,
                Some(LineEvent::Line(l)) => TextSample::parse(l).map_err(|e| (e, l.len())),
                Some(LineEvent::Overlong { len }) => Err((TextError::TooLong { len }, len)),
            };
            self.stats.lines += 1;
            match result {
                Ok(sample) => {
                    self.stats.samples += 1;
                    self.track(&sample);
                    on_line(Ok(sample));
                }
                Err((e, len)) => {
                    self.stats.rejected += 1;
                    self.stats.bytes_dropped += len as u64;
                    on_line(Err(e));
                }
            }
        }
    }

    fn track(&mut self, s: &TextSample) {
        if let Some(seq) = s.seq {
            if self.last_seq.is_some_and(|l| l.wrapping_add(1) != seq) {
                self.stats.seq_gaps += 1;
            }
            self.last_seq = Some(seq);
        }
        if let Some(t) = s.micros {
            if self
                .last_micros
                .is_some_and(|l| !self.config.is_one_period(t.wrapping_sub(l)))
            {
                self.stats.timestamp_gaps += 1;
            }
            self.last_micros = Some(t);
        }
    }
}
