//! Scale lines: the authors' HX711 sketch and the print formats of common lab balances.
//!
//! Every format here is one ASCII line per reading; [`ScaleLineDecoder`] assembles lines in a
//! fixed buffer (LF, CR LF or CR end a line) and classifies each as a [`ScaleReading`] or as a
//! [`NotReading`] that says what it was. It never panics and never guesses a number: a line is a
//! reading only when it matches a format exactly, with a mass unit it can convert to grams.
//!
//! # HX711 sketch (the authors' rig)
//!
//! `hx711_scale.ino` in the authors' repository (`yexinhu123456/Cap_Classification_Pouring`):
//! 57600 baud, `Serial.println("Initializing the scale")` once at start (the banner, not a
//! reading), then every 100 ms `Serial.print("grams:"); Serial.println(scale.get_units(), 1);`,
//! that is `grams:<float with one decimal>\r\n`, for example `grams:12.3\r\n` or `grams:-0.1\r\n`.
//! Arduino's `Print::printFloat` writes `nan`, `inf` or `ovf` for values it cannot print; those
//! are [`NotReading::NotANumber`]. The HX711 says nothing about stability (`stable: None`).
//! [`emit_hx711`] reproduces `printFloat`'s rounding in `f32` (an AVR `double` is 32-bit).
//!
//! # Lab balances
//!
//! * **A&D standard format** (A&D GX/GF/GH/GC manuals, "A&D Standard Format"):
//!   `ST,+00123.45  g\r\n`: a two-letter header (`ST` stable, `US` unstable, `QT` stable count,
//!   `OL` out of range), a comma, optionally a comparison header (`LO,`, `OK,`, `HI,`, `--,`),
//!   the value as sign plus 8 characters zero-padded (zero is `+`), then the unit in 3
//!   characters (`  g`, ` kg`, ` mg`). `OL` with `-` is an underload.
//! * **Sartorius SBI** (Sartorius balance manuals, "Output format with 16/22 characters"):
//!   16 characters: position 1 sign (`+`, `-` or space), 2 space, 3-10 the value with decimal
//!   point, leading zeros as spaces (non-verified digits may be in square brackets), 11 space,
//!   12-14 the unit, 15-16 CR LF. "If the weighing system has not stabilized, no unit symbol is
//!   output": an empty unit means unstable. The 22-character form prefixes a 6-character ID
//!   (`N     `, `G#    `...). Special codes: `H` overload, `L` underload, `C` calibration,
//!   `Err ###` error, and `Stat...` status lines. An unstable line has no unit, so its value is
//!   accepted only when the unit is known from an earlier stable line of the same balance
//!   ([`ScaleLineDecoder`] remembers it; [`parse_line`] alone reports
//!   [`NotReading::UnknownUnit`]).
//! * **OHAUS** (OHAUS RS232 interface, Explorer and Defender manuals): `[weight] [unit]
//!   [stability] [legend]`, the weight right-justified in 10-12 characters with its sign
//!   attached (or, Defender 3000, a separate polarity character), the unit, `?` when unstable
//!   (blank when stable), then an optional legend (`NET`, `G`, `T`, `TOTAL`, a time...), e.g.
//!   `    192.21 g` or `      0.01 g ?`.
//!
//! A Sartorius 16-character line and an OHAUS line can look alike (`    192.21 g  `); both
//! readings then give the same grams and stability, and the line is reported as Sartorius.
//! Accepted units: `g`, `kg`, `mg`; any other unit (`oz`, `ct`, `pcs`, `%`...) is
//! [`NotReading::UnsupportedUnit`].

use crate::proto::line::{LineBuffer, LineEvent};
use core::fmt::Write as _;

/// Baud rate of the authors' HX711 sketch.
pub const HX711_BAUD: u32 = 57_600;
/// The line the HX711 sketch prints once at start.
pub const HX711_BANNER: &str = "Initializing the scale";
/// The prefix of every HX711 reading line.
pub const HX711_PREFIX: &str = "grams:";
/// Longest accepted line, terminator excluded.
pub const MAX_LINE: usize = 96;

/// Which format a line was read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScaleFormat {
    /// `grams:<float>` from the authors' HX711 sketch.
    Hx711,
    /// OHAUS print format.
    Ohaus,
    /// A&D standard format.
    AndStandard,
    /// Sartorius SBI, 16 characters.
    SartoriusSbi,
    /// Sartorius SBI with ID code, 22 characters.
    SartoriusSbiId,
}

/// Mass units converted to grams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MassUnit {
    /// `g`
    Gram,
    /// `kg`
    Kilogram,
    /// `mg`
    Milligram,
}

impl MassUnit {
    /// The unit of a symbol (`g`, `kg`, `mg`), or `None`.
    pub fn from_symbol(symbol: &[u8]) -> Option<MassUnit> {
        match symbol {
            b"g" => Some(MassUnit::Gram),
            b"kg" => Some(MassUnit::Kilogram),
            b"mg" => Some(MassUnit::Milligram),
            _ => None,
        }
    }

    /// Power of ten from this unit to grams.
    fn exponent(self) -> &'static str {
        match self {
            MassUnit::Gram => "e0",
            MassUnit::Kilogram => "e3",
            MassUnit::Milligram => "e-3",
        }
    }

    /// `text` in this unit, as the `f64` nearest to its exact value in grams (so `1.2356` kg is
    /// `1235.6`, not `1.2356 * 1000.0`). `text` must be a strict decimal: optional sign, digits,
    /// at most one point; no spaces, exponent, `nan` or `inf`; at most [`MAX_LINE`] bytes.
    pub fn parse_grams(self, text: &[u8]) -> Option<f64> {
        parse_decimal(text)?;
        // A strict decimal with an exponent appended is a float literal.
        let mut lit = [0u8; MAX_LINE + 4];
        let e = self.exponent().as_bytes();
        let n = text.len();
        if n + e.len() > lit.len() {
            return None;
        }
        lit[..n].copy_from_slice(text);
        lit[n..n + e.len()].copy_from_slice(e);
        let v: f64 = core::str::from_utf8(&lit[..n + e.len()])
            .ok()?
            .parse()
            .ok()?;
        v.is_finite().then_some(v)
    }
}

/// A mass reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleReading {
    /// Mass in grams (finite).
    pub grams: f64,
    /// Whether the balance called the value stable; `None` when the format does not say.
    pub stable: Option<bool>,
    /// The format of the line.
    pub format: ScaleFormat,
}

/// A line that is not a reading, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotReading {
    /// Printable text in no reading format (the HX711 sketch's start banner, a menu...).
    Banner,
    /// The balance reports overload.
    Overload {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// The balance reports underload (negative overload).
    Underload {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// A status, calibration or error-code line, or a blank display.
    Status {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// A reading in a unit that is not a converted mass unit (pieces, %, oz...).
    UnsupportedUnit {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// A reading without a unit (Sartorius unstable line before any stable one).
    UnknownUnit {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// A bare number without any unit: not accepted, the unit is unknown.
    BareNumber,
    /// The value field says `nan`, `inf` or `ovf` (Arduino `printFloat`).
    NotANumber {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// The line starts like this format but a field is wrong.
    Malformed {
        /// Format of the line.
        format: ScaleFormat,
    },
    /// Bytes outside printable ASCII (line noise, wrong baud rate, binary data).
    Garbage,
    /// Longer than [`MAX_LINE`]; dropped whole.
    TooLong {
        /// Its length.
        len: usize,
    },
}

/// The classification of one line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScaleLine {
    /// A mass reading.
    Reading(ScaleReading),
    /// Anything else.
    Other(NotReading),
}

/// Classify one line (terminator removed; trailing CR/LF tolerated).
pub fn parse_line(line: &[u8]) -> ScaleLine {
    parse_line_with(line, None).0
}

/// Classify one line; `sbi_unit` is the unit of unit-less (unstable) Sartorius lines. Also
/// returns the unit of a stable Sartorius line, for the caller to remember.
pub fn parse_line_with(line: &[u8], sbi_unit: Option<MassUnit>) -> (ScaleLine, Option<MassUnit>) {
    let mut line = line;
    while let [rest @ .., b'\r' | b'\n'] = line {
        line = rest;
    }
    if line
        .iter()
        .any(|&b| !(0x20..0x7F).contains(&b) && b != b'\t')
    {
        return (ScaleLine::Other(NotReading::Garbage), None);
    }
    if let Some(rest) = line.strip_prefix(HX711_PREFIX.as_bytes()) {
        return (hx711(rest), None);
    }
    if let Some(l) = and_standard(line) {
        return (l, None);
    }
    if line.len() == 14 || line.len() == 20 {
        let (format, body) = if line.len() == 14 {
            (ScaleFormat::SartoriusSbi, line)
        } else {
            (ScaleFormat::SartoriusSbiId, &line[6..])
        };
        if line.starts_with(b"Stat") {
            return (ScaleLine::Other(NotReading::Status { format }), None);
        }
        if let Some(r) = sartorius(body, format, sbi_unit) {
            return r;
        }
    }
    let t = line.trim_ascii();
    if t.is_empty() {
        return (ScaleLine::Other(NotReading::Banner), None);
    }
    (
        ohaus(t).unwrap_or(ScaleLine::Other(NotReading::Banner)),
        None,
    )
}

fn reading(grams: f64, stable: Option<bool>, format: ScaleFormat) -> ScaleLine {
    ScaleLine::Reading(ScaleReading {
        grams,
        stable,
        format,
    })
}

fn other(n: NotReading) -> ScaleLine {
    ScaleLine::Other(n)
}

/// `grams:<float>`; `rest` follows the prefix.
fn hx711(rest: &[u8]) -> ScaleLine {
    let f = ScaleFormat::Hx711;
    let v = rest.trim_ascii();
    match v {
        b"nan" | b"inf" | b"-inf" | b"ovf" => other(NotReading::NotANumber { format: f }),
        _ => match parse_decimal(v) {
            Some(g) => reading(g, None, f),
            None => other(NotReading::Malformed { format: f }),
        },
    }
}

/// A&D standard format, or `None` if the line does not start with an A&D header.
fn and_standard(line: &[u8]) -> Option<ScaleLine> {
    let f = ScaleFormat::AndStandard;
    let (head, mut rest) = match line {
        [a, b, b',', rest @ ..] => ([*a, *b], rest),
        _ => return None,
    };
    if !matches!(&head, b"ST" | b"US" | b"QT" | b"OL") {
        return None;
    }
    if let [a, b, b',', r @ ..] = rest {
        if matches!(&[*a, *b], b"LO" | b"OK" | b"HI" | b"--") {
            rest = r;
        }
    }
    if &head == b"OL" {
        return Some(other(if rest.first() == Some(&b'-') {
            NotReading::Underload { format: f }
        } else {
            NotReading::Overload { format: f }
        }));
    }
    if &head == b"QT" {
        return Some(other(NotReading::UnsupportedUnit { format: f }));
    }
    let split = rest.iter().position(|&b| b == b' ').unwrap_or(rest.len());
    let (data, unit) = (&rest[..split], rest[split..].trim_ascii());
    // The value is a sign and 8 characters; anything else is not the standard format.
    if data.len() != 9 || !matches!(data[0], b'+' | b'-') || parse_decimal(data).is_none() {
        return Some(other(NotReading::Malformed { format: f }));
    }
    let Some(unit) = MassUnit::from_symbol(unit) else {
        return Some(other(NotReading::UnsupportedUnit { format: f }));
    };
    let grams = unit.parse_grams(data)?;
    Some(reading(grams, Some(&head == b"ST"), f))
}

/// The 14 characters of a Sartorius SBI line after any ID code, or `None` if they do not have
/// the SBI layout.
fn sartorius(
    body: &[u8],
    format: ScaleFormat,
    sbi_unit: Option<MassUnit>,
) -> Option<(ScaleLine, Option<MassUnit>)> {
    debug_assert_eq!(body.len(), 14);
    let special = |n: NotReading| Some((other(n), None));
    let trimmed = body.trim_ascii();
    match trimmed {
        b"" => return special(NotReading::Status { format }),
        b"H" | b"HH" => return special(NotReading::Overload { format }),
        b"L" | b"LL" => return special(NotReading::Underload { format }),
        b"C" => return special(NotReading::Status { format }),
        _ if trimmed.starts_with(b"Err") => return special(NotReading::Status { format }),
        _ => {}
    }
    if !matches!(body[0], b'+' | b'-' | b' ') {
        return None;
    }
    if !matches!(body[1], b' ' | b'[') || !matches!(body[10], b' ' | b']') {
        return None;
    }
    let field = &body[1..11];
    if !field
        .iter()
        .all(|&b| b.is_ascii_digit() || matches!(b, b'.' | b' ' | b'[' | b']' | b'-'))
    {
        return None;
    }
    if field.contains(&b'-') {
        let shown = field.trim_ascii();
        if shown.iter().all(|&b| b == b'-') {
            // Dashes instead of digits: the display shows no value.
            return special(NotReading::Status { format });
        }
        // A sign inside the value field (e.g. OHAUS's `   -226.75 g ?`): not this layout.
        return None;
    }
    // The value without brackets (non-verified digits), right-justified: spaces, then digits
    // and a point, nothing else.
    let mut unbracketed = [0u8; 10];
    let mut n = 0;
    for &b in field.iter().filter(|&&b| !matches!(b, b'[' | b']')) {
        unbracketed[n] = b;
        n += 1;
    }
    let value = unbracketed[..n].trim_ascii();
    if value.is_empty() || value.contains(&b' ') {
        return None;
    }
    // With its sign: at most 11 characters.
    let mut signed = [0u8; 11];
    signed[0] = if body[0] == b'-' { b'-' } else { b'+' };
    signed[1..=value.len()].copy_from_slice(value);
    let text = &signed[..=value.len()];
    parse_decimal(text)?;
    let symbol = body[11..14].trim_ascii();
    if !symbol
        .iter()
        .all(|b| b.is_ascii_alphabetic() || matches!(b, b'%' | b'/' | b'#'))
    {
        // Not an SBI unit symbol (e.g. OHAUS's `g ?`): not this layout.
        return None;
    }
    let (unit, stable, learned) = if symbol.is_empty() {
        match sbi_unit {
            Some(u) => (u, false, None),
            None => return special(NotReading::UnknownUnit { format }),
        }
    } else {
        match MassUnit::from_symbol(symbol) {
            Some(u) => (u, true, Some(u)),
            None => return special(NotReading::UnsupportedUnit { format }),
        }
    };
    Some((
        reading(unit.parse_grams(text)?, Some(stable), format),
        learned,
    ))
}

/// OHAUS `[sign] weight unit [?] [legend...]` on a trimmed line, or `None` if the line does not
/// start with a number.
fn ohaus(t: &[u8]) -> Option<ScaleLine> {
    let f = ScaleFormat::Ohaus;
    let mut tokens = t.split(u8::is_ascii_whitespace).filter(|s| !s.is_empty());
    let mut first = tokens.next()?;
    let mut negative = false;
    if first == b"-" {
        negative = true;
        first = tokens.next()?;
        if matches!(first.first(), Some(b'+' | b'-')) {
            return None;
        }
    }
    parse_decimal(first)?;
    let Some(symbol) = tokens.next() else {
        return Some(other(NotReading::BareNumber));
    };
    let Some(unit) = MassUnit::from_symbol(symbol) else {
        return Some(other(NotReading::UnsupportedUnit { format: f }));
    };
    let grams = unit.parse_grams(first)?;
    let grams = if negative { -grams } else { grams };
    // `?` on its own, or glued to the legend (Defender 3000: `?NET`).
    let unstable = tokens.any(|tok| tok.starts_with(b"?"));
    Some(reading(grams, Some(!unstable), f))
}

/// A strict decimal: optional sign, digits, at most one point, at least one digit. No spaces,
/// exponents, `nan` or `inf`.
fn parse_decimal(s: &[u8]) -> Option<f64> {
    let body = match s.first()? {
        b'+' | b'-' => &s[1..],
        _ => s,
    };
    let digits = body.iter().filter(|b| b.is_ascii_digit()).count();
    let points = body.iter().filter(|&&b| b == b'.').count();
    if digits == 0 || points > 1 || digits + points != body.len() {
        return None;
    }
    // Only ASCII digits, one point and a sign: valid UTF-8 and a valid f64 literal.
    let v: f64 = core::str::from_utf8(s).ok()?.parse().ok()?;
    v.is_finite().then_some(v)
}

/// Why an emitter could not write a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmitError {
    /// The output buffer is too small.
    BufferTooSmall,
    /// The value does not fit the format's fixed-width field (or is not finite).
    OutOfRange,
}

/// A `fmt::Write` over a byte slice that fails instead of growing.
struct Cursor<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl core::fmt::Write for Cursor<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.at + s.len();
        if end > self.buf.len() {
            return Err(core::fmt::Error);
        }
        self.buf[self.at..end].copy_from_slice(s.as_bytes());
        self.at = end;
        Ok(())
    }
}

/// Format into `buf`; the number of bytes written.
fn emit_with(
    buf: &mut [u8],
    f: impl FnOnce(&mut Cursor<'_>) -> core::fmt::Result,
) -> Result<usize, EmitError> {
    let mut c = Cursor { buf, at: 0 };
    f(&mut c).map_err(|_| EmitError::BufferTooSmall)?;
    Ok(c.at)
}

/// Arduino `Print::printFloat(number, digits)` with AVR 32-bit floats.
fn arduino_print_float(w: &mut Cursor<'_>, number: f32, digits: u8) -> core::fmt::Result {
    if number.is_nan() {
        return w.write_str("nan");
    }
    if number.is_infinite() {
        return w.write_str("inf");
    }
    if !(-4_294_967_040.0..=4_294_967_040.0).contains(&number) {
        return w.write_str("ovf");
    }
    let mut number = number;
    if number < 0.0 {
        w.write_char('-')?;
        number = -number;
    }
    let mut rounding = 0.5f32;
    for _ in 0..digits {
        rounding /= 10.0;
    }
    number += rounding;
    let int_part = number as u32;
    let mut remainder = number - int_part as f32;
    write!(w, "{int_part}")?;
    if digits > 0 {
        w.write_char('.')?;
    }
    for _ in 0..digits {
        remainder *= 10.0;
        let d = (remainder as u32).min(9);
        write!(w, "{d}")?;
        remainder -= d as f32;
    }
    Ok(())
}

/// Write one HX711 sketch line, `grams:<value, 1 decimal>\r\n`, exactly as the sketch's
/// `Serial.println(scale.get_units(), 1)` would for the `f32` nearest `grams`.
pub fn emit_hx711(grams: f64, buf: &mut [u8]) -> Result<usize, EmitError> {
    emit_with(buf, |w| {
        w.write_str(HX711_PREFIX)?;
        arduino_print_float(w, grams as f32, 1)?;
        w.write_str("\r\n")
    })
}

/// Write the HX711 sketch's start banner with CR LF.
pub fn emit_hx711_banner(buf: &mut [u8]) -> Result<usize, EmitError> {
    emit_with(buf, |w| {
        w.write_str(HX711_BANNER)?;
        w.write_str("\r\n")
    })
}

/// `grams` rounded to `decimals`, with negative zero made positive (balances print `+0`).
/// A finite mass whose scaling overflows (`-1e307` to 2 decimals) is out of range too: it
/// would round to an infinity, which the fixed-width fields print as `inf` (a line the parser
/// rightly refuses).
fn rounded(grams: f64, decimals: u8) -> Result<f64, EmitError> {
    if !grams.is_finite() || decimals > 6 {
        return Err(EmitError::OutOfRange);
    }
    let scale = 10f64.powi(i32::from(decimals));
    let v = (grams * scale).round() / scale;
    if !v.is_finite() {
        return Err(EmitError::OutOfRange);
    }
    Ok(if v == 0.0 { 0.0 } else { v })
}

/// Write an A&D standard-format line, e.g. `ST,+00123.45  g\r\n` (17 bytes).
pub fn emit_and(
    grams: f64,
    stable: bool,
    decimals: u8,
    buf: &mut [u8],
) -> Result<usize, EmitError> {
    let v = rounded(grams, decimals)?;
    let mut field = [0u8; 32];
    let n = emit_with(&mut field, |w| {
        write!(w, "{v:+09.*}", usize::from(decimals))
    })
    .map_err(|_| EmitError::OutOfRange)?;
    if n != 9 {
        return Err(EmitError::OutOfRange);
    }
    let head = if stable { "ST," } else { "US," };
    let value = core::str::from_utf8(&field[..n]).map_err(|_| EmitError::OutOfRange)?;
    emit_with(buf, |w| write!(w, "{head}{value}  g\r\n"))
}

/// Write a Sartorius SBI 16-character line, e.g. `+    123.45 g  \r\n`; unstable lines have
/// no unit, as the balance sends them.
pub fn emit_sbi(
    grams: f64,
    stable: bool,
    decimals: u8,
    buf: &mut [u8],
) -> Result<usize, EmitError> {
    let v = rounded(grams, decimals)?;
    let sign = if v < 0.0 { '-' } else { '+' };
    let mut field = [0u8; 32];
    let n = emit_with(&mut field, |w| {
        write!(w, "{:>8.*}", usize::from(decimals), v.abs())
    })
    .map_err(|_| EmitError::OutOfRange)?;
    if n != 8 {
        return Err(EmitError::OutOfRange);
    }
    let value = core::str::from_utf8(&field[..n]).map_err(|_| EmitError::OutOfRange)?;
    let unit = if stable { "g  " } else { "   " };
    emit_with(buf, |w| write!(w, "{sign} {value} {unit}\r\n"))
}

/// Write an OHAUS line, e.g. `    192.21 g  \r\n` or `    192.21 g ?\r\n` (unstable).
pub fn emit_ohaus(
    grams: f64,
    stable: bool,
    decimals: u8,
    buf: &mut [u8],
) -> Result<usize, EmitError> {
    let v = rounded(grams, decimals)?;
    let mark = if stable { ' ' } else { '?' };
    // The weight field is 10 characters wide: a longer value is not a line an OHAUS balance
    // sends (the parser reads it as a banner), so it is refused like the other formats'.
    let mut field = [0u8; 32];
    let n = emit_with(&mut field, |w| {
        write!(w, "{:>10.*}", usize::from(decimals), v)
    })
    .map_err(|_| EmitError::OutOfRange)?;
    if n != 10 {
        return Err(EmitError::OutOfRange);
    }
    let value = core::str::from_utf8(&field[..n]).map_err(|_| EmitError::OutOfRange)?;
    emit_with(buf, |w| write!(w, "{value} g {mark}\r\n"))
}

/// Counters of a [`ScaleLineDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScaleStats {
    /// Non-empty lines seen.
    pub lines: u64,
    /// Lines that were readings.
    pub readings: u64,
    /// Lines that were not readings (banners, status, malformed, garbage, too long).
    pub not_readings: u64,
    /// Of those, garbage and over-long lines.
    pub garbage: u64,
    /// Bytes of garbage and over-long lines, terminators excluded.
    pub bytes_dropped: u64,
}

/// Streaming scale-line decoder: bytes in, classified lines out; fixed buffer, no allocation.
#[derive(Debug, Clone)]
pub struct ScaleLineDecoder {
    line: LineBuffer<MAX_LINE>,
    sbi_unit: Option<MassUnit>,
    stats: ScaleStats,
}

impl Default for ScaleLineDecoder {
    fn default() -> Self {
        ScaleLineDecoder::new()
    }
}

impl ScaleLineDecoder {
    /// A decoder that has seen nothing.
    pub const fn new() -> ScaleLineDecoder {
        ScaleLineDecoder {
            line: LineBuffer::new(),
            sbi_unit: None,
            stats: ScaleStats {
                lines: 0,
                readings: 0,
                not_readings: 0,
                garbage: 0,
                bytes_dropped: 0,
            },
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> ScaleStats {
        self.stats
    }

    /// Bytes of the unfinished line.
    pub fn pending(&self) -> usize {
        self.line.pending()
    }

    /// Feed a chunk; `on_line` gets the classification of every completed non-empty line.
    pub fn feed(&mut self, input: &[u8], mut on_line: impl FnMut(ScaleLine)) {
        for &b in input {
            let (line, len) = match self.line.push(b) {
                None => continue,
                Some(LineEvent::Line(l)) => {
                    let (line, learned) = parse_line_with(l, self.sbi_unit);
                    if learned.is_some() {
                        self.sbi_unit = learned;
                    }
                    (line, l.len())
                }
                Some(LineEvent::Overlong { len }) => {
                    (ScaleLine::Other(NotReading::TooLong { len }), len)
                }
            };
            self.stats.lines += 1;
            match line {
                ScaleLine::Reading(_) => self.stats.readings += 1,
                ScaleLine::Other(n) => {
                    self.stats.not_readings += 1;
                    if matches!(n, NotReading::Garbage | NotReading::TooLong { .. }) {
                        self.stats.garbage += 1;
                        self.stats.bytes_dropped += len as u64;
                    }
                }
            }
            on_line(line);
        }
    }
}
