//! Target `teensy_text`: arbitrary bytes into the Teensy text-variant decoder
//! (`robocap::proto::teensy::text::TextDecoder::feed`) and line parser (`TextSample::parse`).
//!
//! Properties: no panic; the samples, errors and counters do not depend on how the bytes are
//! cut into reads; parse/emit round trips: every accepted line emits (into exactly
//! `buffer_len` bytes) a line that parses back to the same sample, and emitting that gives the
//! same bytes; the whole input, taken as one line, obeys the same round trip.

use super::{cuttings, seed_of};
use robocap::proto::teensy::text::{TextDecoder, TextError, TextSample, TextStats};

/// What a decoding delivered: every line's result, and the counters.
type Outcome = (Vec<Result<TextSample, TextError>>, TextStats, usize);

fn decode(reads: &[&[u8]]) -> Outcome {
    let mut dec = TextDecoder::default();
    let mut out = Vec::new();
    for read in reads {
        dec.feed(read, |line| out.push(line));
    }
    (out, dec.stats(), dec.pending())
}

/// `sample` emitted, parsed back and emitted again: the same sample and the same bytes.
fn round_trip(sample: &TextSample) {
    let mut buf = [0u8; 128];
    let n = sample
        .emit(&mut buf)
        .expect("a parsed sample fits 128 bytes");
    assert_eq!(n, sample.buffer_len());
    let line = &buf[..n];
    assert!(line.ends_with(b"\r\n"), "{line:?}");
    let back = TextSample::parse(&line[..n - 2]).unwrap_or_else(|e| {
        panic!(
            "emitted {:?} does not parse: {e}",
            String::from_utf8_lossy(line)
        )
    });
    assert_eq!(back, *sample);
    let mut again = [0u8; 128];
    let m = back.emit(&mut again).unwrap();
    assert_eq!(&again[..m], line);
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let [whole, chunked] = cuttings(data, seed_of(data));
    let expected = decode(&whole);
    assert_eq!(decode(&chunked), expected, "chunked");
    let (lines, stats, _) = &expected;
    assert_eq!(stats.lines, lines.len() as u64);
    for sample in lines.iter().flatten() {
        round_trip(sample);
    }
    if let Ok(sample) = TextSample::parse(data) {
        round_trip(&sample);
    }
}
