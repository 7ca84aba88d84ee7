//! A small, strict JSON reader for `meta.json` and `dataset.json`.
//!
//! Why not `serde_json::from_slice`? Three reasons, each a promise of the dataset format:
//!
//! * **Exact numbers.** Without its `float_roundtrip` feature (which this crate does not enable)
//!   serde_json parses decimals with a fast method that is off by one unit in the last place for
//!   roughly one value in ten, so `target_g` or `final_g` would not survive a write-then-read.
//!   Here every number goes through Rust's correctly rounded `str::parse::<f64>`.
//! * **Positions for every value.** Type errors ("`fill_g` must be a number") name the line of
//!   the offending value, not just the key.
//! * **No guessing.** A duplicated key is an error instead of "the last one wins".
//!
//! The result is ordinary [`serde_json::Value`]s; writing uses serde_json (whose float output is
//! the shortest round-trip text, so reading it back here is exact).

use serde_json::{Map, Number, Value};

/// A syntax error at a byte offset of the text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct JsonError {
    pub offset: usize,
    pub message: String,
}

/// One top-level member of an object, with where its value starts (for error messages).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Entry {
    pub key: String,
    pub value: Value,
    /// Byte offset of the first character of the value.
    pub value_offset: usize,
}

/// Nesting deeper than this is refused (it would only come from a broken or hostile file, and
/// the recursive parser must not overflow the stack).
const MAX_DEPTH: usize = 128;

/// Parses a document whose top level must be an object, returning its members in file order.
/// A leading UTF-8 byte-order mark is skipped.
pub(crate) fn parse_object(text: &str) -> Result<Vec<Entry>, JsonError> {
    let start = if text.starts_with('\u{feff}') { 3 } else { 0 };
    let mut p = Parser {
        s: text.as_bytes(),
        text,
        i: start,
        depth: 0,
    };
    p.ws();
    if p.peek() != Some(b'{') {
        return Err(p.err_here(if p.peek().is_none() {
            "the file is empty; expected a JSON object `{ ... }`".to_owned()
        } else {
            "expected a JSON object `{ ... }` at the top level".to_owned()
        }));
    }
    let mut entries = Vec::new();
    p.object_members(|key, value, value_offset| {
        entries.push(Entry {
            key,
            value,
            value_offset,
        })
    })?;
    p.ws();
    if p.i < p.s.len() {
        return Err(p.err_here("unexpected text after the end of the JSON object".to_owned()));
    }
    Ok(entries)
}

/// 1-based line and character column of a byte offset, as an editor shows them.
pub(crate) fn line_col(text: &str, offset: usize) -> (u64, u64) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() as u64 + 1;
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    // Count characters, not bytes; `offset` always lies on a character boundary here.
    let col = text
        .get(line_start..offset)
        .map_or(offset - line_start, |s| s.chars().count()) as u64
        + 1;
    (line, col)
}

struct Parser<'a> {
    s: &'a [u8],
    text: &'a str,
    i: usize,
    depth: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }

    fn ws(&mut self) {
        while let Some(b' ' | b'\t' | b'\n' | b'\r') = self.peek() {
            self.i += 1;
        }
    }

    fn err_at(&self, offset: usize, message: String) -> JsonError {
        JsonError { offset, message }
    }

    fn err_here(&self, message: String) -> JsonError {
        self.err_at(self.i, message)
    }

    /// Describes the character at the cursor for "expected X, found Y" messages.
    fn found(&self) -> String {
        match self.text.get(self.i..).and_then(|s| s.chars().next()) {
            None => "the end of the file".to_owned(),
            Some(c) => format!("{c:?}"),
        }
    }

    fn expect(&mut self, byte: u8, what: &str) -> Result<(), JsonError> {
        self.ws();
        if self.peek() == Some(byte) {
            self.i += 1;
            Ok(())
        } else {
            Err(self.err_here(format!("expected {what}, found {}", self.found())))
        }
    }

    fn enter(&mut self) -> Result<(), JsonError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(self.err_here(format!("nesting deeper than {MAX_DEPTH} levels")));
        }
        Ok(())
    }

    /// Parses `{ "k": v, ... }` (cursor on `{`), calling `member` for each member in order.
    fn object_members(
        &mut self,
        mut member: impl FnMut(String, Value, usize),
    ) -> Result<(), JsonError> {
        self.enter()?;
        self.i += 1; // `{`
        let mut seen: Vec<String> = Vec::new();
        self.ws();
        if self.peek() == Some(b'}') {
            self.i += 1;
            self.depth -= 1;
            return Ok(());
        }
        loop {
            self.ws();
            let key_offset = self.i;
            if self.peek() != Some(b'"') {
                return Err(self.err_here(format!(
                    "expected a key in double quotes, found {}",
                    self.found()
                )));
            }
            let key = self.string()?;
            if seen.contains(&key) {
                return Err(self.err_at(key_offset, format!("duplicate key {key:?}")));
            }
            self.expect(b':', "`:` after the key")?;
            self.ws();
            let value_offset = self.i;
            let value = self.value()?;
            seen.push(key.clone());
            member(key, value, value_offset);
            self.ws();
            match self.peek() {
                Some(b',') => self.i += 1,
                Some(b'}') => {
                    self.i += 1;
                    self.depth -= 1;
                    return Ok(());
                }
                _ => {
                    return Err(self.err_here(format!(
                        "expected `,` or `}}` after the value, found {}",
                        self.found()
                    )))
                }
            }
        }
    }

    fn value(&mut self) -> Result<Value, JsonError> {
        self.ws();
        match self.peek() {
            Some(b'{') => {
                let mut map = Map::new();
                self.object_members(|k, v, _| {
                    map.insert(k, v);
                })?;
                Ok(Value::Object(map))
            }
            Some(b'[') => {
                self.enter()?;
                self.i += 1;
                let mut items = Vec::new();
                self.ws();
                if self.peek() == Some(b']') {
                    self.i += 1;
                } else {
                    loop {
                        items.push(self.value()?);
                        self.ws();
                        match self.peek() {
                            Some(b',') => self.i += 1,
                            Some(b']') => {
                                self.i += 1;
                                break;
                            }
                            _ => {
                                return Err(self.err_here(format!(
                                    "expected `,` or `]` in the array, found {}",
                                    self.found()
                                )))
                            }
                        }
                    }
                }
                self.depth -= 1;
                Ok(Value::Array(items))
            }
            Some(b'"') => Ok(Value::String(self.string()?)),
            Some(b't') => self.literal("true", Value::Bool(true)),
            Some(b'f') => self.literal("false", Value::Bool(false)),
            Some(b'n') => self.literal("null", Value::Null),
            Some(b'-' | b'0'..=b'9') => self.number(),
            _ => Err(self.err_here(format!("expected a value, found {}", self.found()))),
        }
    }

    fn literal(&mut self, word: &str, value: Value) -> Result<Value, JsonError> {
        if self.s[self.i..].starts_with(word.as_bytes()) {
            self.i += word.len();
            Ok(value)
        } else {
            Err(self.err_here(format!("expected a value, found {}", self.found())))
        }
    }

    /// Cursor on the opening quote.
    fn string(&mut self) -> Result<String, JsonError> {
        let open = self.i;
        self.i += 1;
        let mut out = String::new();
        loop {
            let run_start = self.i;
            while let Some(b) = self.peek() {
                if b == b'"' || b == b'\\' || b < 0x20 {
                    break;
                }
                self.i += 1;
            }
            // The run lies between ASCII bytes of a valid &str, so it is valid UTF-8.
            out.push_str(&self.text[run_start..self.i]);
            match self.peek() {
                None => {
                    return Err(self.err_at(open, "unterminated string".to_owned()));
                }
                Some(b'"') => {
                    self.i += 1;
                    return Ok(out);
                }
                Some(b'\\') => {
                    let esc_at = self.i;
                    self.i += 1;
                    let c = match self.peek() {
                        Some(b'"') => '"',
                        Some(b'\\') => '\\',
                        Some(b'/') => '/',
                        Some(b'b') => '\u{8}',
                        Some(b'f') => '\u{c}',
                        Some(b'n') => '\n',
                        Some(b'r') => '\r',
                        Some(b't') => '\t',
                        Some(b'u') => {
                            self.i += 1;
                            let hi = self.hex4(esc_at)?;
                            let code = if (0xD800..0xDC00).contains(&hi) {
                                if !self.s[self.i..].starts_with(b"\\u") {
                                    return Err(self.err_at(
                                        esc_at,
                                        "unpaired surrogate in \\u escape".to_owned(),
                                    ));
                                }
                                self.i += 2;
                                let lo = self.hex4(esc_at)?;
                                if !(0xDC00..0xE000).contains(&lo) {
                                    return Err(self.err_at(
                                        esc_at,
                                        "unpaired surrogate in \\u escape".to_owned(),
                                    ));
                                }
                                0x10000 + ((hi - 0xD800) << 10) + (lo - 0xDC00)
                            } else {
                                hi
                            };
                            let c = char::from_u32(code).ok_or_else(|| {
                                self.err_at(esc_at, "unpaired surrogate in \\u escape".to_owned())
                            })?;
                            out.push(c);
                            continue;
                        }
                        _ => return Err(self.err_at(esc_at, "invalid escape in string".to_owned())),
                    };
                    self.i += 1;
                    out.push(c);
                }
                Some(_) => {
                    return Err(self.err_here(
                        "control character in string (write it as an escape such as \\n)"
                            .to_owned(),
                    ))
                }
            }
        }
    }

    fn hex4(&mut self, esc_at: usize) -> Result<u32, JsonError> {
        let digits = self
            .s
            .get(self.i..self.i + 4)
            .and_then(|d| std::str::from_utf8(d).ok())
            .filter(|d| d.bytes().all(|b| b.is_ascii_hexdigit()))
            .ok_or_else(|| self.err_at(esc_at, "invalid \\u escape".to_owned()))?;
        let v = u32::from_str_radix(digits, 16).expect("checked hex digits");
        self.i += 4;
        Ok(v)
    }

    /// JSON number grammar, checked strictly; the value is parsed by the standard library
    /// (correctly rounded). Integers that fit stay integers, like serde_json does.
    fn number(&mut self) -> Result<Value, JsonError> {
        let start = self.i;
        let bad = |p: &Self| p.err_at(start, "invalid number".to_owned());
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        match self.peek() {
            Some(b'0') => self.i += 1,
            Some(b'1'..=b'9') => self.digits(),
            _ => return Err(bad(self)),
        }
        let mut integral = true;
        if self.peek() == Some(b'.') {
            integral = false;
            self.i += 1;
            if !matches!(self.peek(), Some(b'0'..=b'9')) {
                return Err(bad(self));
            }
            self.digits();
        }
        if let Some(b'e' | b'E') = self.peek() {
            integral = false;
            self.i += 1;
            if let Some(b'+' | b'-') = self.peek() {
                self.i += 1;
            }
            if !matches!(self.peek(), Some(b'0'..=b'9')) {
                return Err(bad(self));
            }
            self.digits();
        }
        if let Some(b'0'..=b'9' | b'.' | b'e' | b'E' | b'+' | b'-') = self.peek() {
            return Err(bad(self));
        }
        let lit = &self.text[start..self.i];
        if integral {
            if let Ok(u) = lit.parse::<u64>() {
                return Ok(Value::Number(u.into()));
            }
            if let Ok(i) = lit.parse::<i64>() {
                return Ok(Value::Number(i.into()));
            }
        }
        let f: f64 = lit.parse().map_err(|_| bad(self))?;
        Number::from_f64(f)
            .map(Value::Number)
            .ok_or_else(|| self.err_at(start, format!("number {lit} is out of range")))
    }

    fn digits(&mut self) {
        while let Some(b'0'..=b'9') = self.peek() {
            self.i += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(text: &str) -> Value {
        let entries = parse_object(text).unwrap();
        assert_eq!(entries.len(), 1);
        entries.into_iter().next().unwrap().value
    }

    #[test]
    fn floats_parse_exactly_where_default_serde_json_does_not() {
        // xorshift over [0, 1000): serde_json's default parser gets ~10% of these wrong.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let f = (x >> 11) as f64 / (1u64 << 53) as f64 * 1000.0;
            let text = format!("{{\"v\": {}}}", serde_json::to_string(&f).unwrap());
            assert_eq!(one(&text).as_f64(), Some(f), "{text}");
        }
        assert_eq!(
            one(r#"{"v": 0.30000000000000004}"#).as_f64(),
            Some(0.1 + 0.2)
        );
    }

    #[test]
    fn values_keep_their_json_types() {
        assert_eq!(one(r#"{"v": 150}"#), serde_json::json!(150));
        assert_eq!(one(r#"{"v": 150.0}"#), serde_json::json!(150.0));
        assert_eq!(one(r#"{"v": -7}"#), serde_json::json!(-7));
        assert_eq!(one(r#"{"v": 1e2}"#), serde_json::json!(100.0));
        assert_eq!(
            one(r#"{"v": [true, false, null, {"b": 1, "a": [ ]}, "x"]}"#),
            serde_json::json!([true, false, null, {"a": [], "b": 1}, "x"])
        );
        assert_eq!(
            one(r#"{"v": "a\"b\\c\/\n\t\u00e9\ud83d\ude00 ü"}"#),
            Value::String("a\"b\\c/\n\té😀 ü".to_owned())
        );
    }

    #[test]
    fn members_come_in_file_order_with_value_offsets() {
        let text = "{\n  \"z\": 1,\n  \"a\": \"x\"\n}\n";
        let entries = parse_object(text).unwrap();
        let keys: Vec<_> = entries.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, ["z", "a"]);
        assert_eq!(line_col(text, entries[1].value_offset), (3, 8));
    }

    #[test]
    fn syntax_errors_have_positions() {
        let cases = [
            ("{\n  \"a\": 1,\n  \"b\" 2\n}", (3, 7), "expected `:`"),
            ("{\n  \"a\": 1,\n}", (3, 1), "expected a key"),
            ("{\"a\": 01}", (1, 7), "invalid number"),
            ("{\"a\": 1.}", (1, 7), "invalid number"),
            ("{\"a\": NaN}", (1, 7), "expected a value"),
            ("{\"a\": 1e999}", (1, 7), "out of range"),
            ("{\"a\": 1}\n{", (2, 1), "after the end"),
            ("{\"a\": 1, \"a\": 2}", (1, 10), "duplicate key \"a\""),
            ("{\"a\": \"x", (1, 7), "unterminated string"),
            ("{\"a\": \"\\ud800\"}", (1, 8), "surrogate"),
            ("[1]", (1, 1), "JSON object"),
            ("", (1, 1), "empty"),
            ("{\"a\": tru}", (1, 7), "expected a value"),
        ];
        for (text, pos, needle) in cases {
            let e = parse_object(text).unwrap_err();
            assert_eq!(line_col(text, e.offset), pos, "{text:?}: {e:?}");
            assert!(e.message.contains(needle), "{text:?}: {e:?}");
        }
    }

    #[test]
    fn deep_nesting_is_refused_not_a_stack_overflow() {
        let text = format!("{{\"a\": {}{}}}", "[".repeat(10_000), "]".repeat(10_000));
        assert!(parse_object(&text).unwrap_err().message.contains("nesting"));
    }
}
