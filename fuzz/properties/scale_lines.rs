//! Target `scale_lines`: arbitrary bytes into the scale line decoder
//! (`robocap::proto::scale::ScaleLineDecoder::feed`, the splitter and classifier the scale
//! reader runs on every read) and the line parser (`parse_line_with`); values from the input
//! into the emitters the simulated scale and the tests use (`emit_hx711`, `emit_and`,
//! `emit_sbi`, `emit_ohaus`).
//!
//! Properties: no panic; the lines and counters do not depend on how the bytes are cut into
//! reads; every reading is finite; every line an emitter writes parses back as a reading of
//! the value it was given, rounded as the emitter rounds it, with the stability it was given
//! (and, for the HX711 sketch's `printFloat` in `f32`, within its precision).

use super::{cuttings, seed_of, Input};
use robocap::proto::scale::{
    emit_and, emit_hx711, emit_ohaus, emit_sbi, parse_line, parse_line_with, MassUnit, ScaleLine,
    ScaleLineDecoder, ScaleStats,
};

fn decode(reads: &[&[u8]]) -> (Vec<ScaleLine>, ScaleStats, usize) {
    let mut dec = ScaleLineDecoder::new();
    let mut out = Vec::new();
    for read in reads {
        dec.feed(read, |line| out.push(line));
    }
    (out, dec.stats(), dec.pending())
}

/// The reading a line must parse as; panics naming the line otherwise.
fn reading(line: &[u8], known_unit: Option<MassUnit>) -> (f64, Option<bool>) {
    match parse_line_with(line, known_unit).0 {
        ScaleLine::Reading(r) => (r.grams, r.stable),
        other => panic!(
            "emitted {:?} parses as {other:?}",
            String::from_utf8_lossy(line)
        ),
    }
}

/// `grams` rounded to `decimals` places, as the balance emitters promise to print it.
fn rounded(grams: f64, decimals: u8) -> f64 {
    let scale = 10f64.powi(i32::from(decimals));
    let v = (grams * scale).round() / scale;
    if v == 0.0 {
        0.0
    } else {
        v
    }
}

/// Checks the emitters on one value.
fn emitters(grams: f64, stable: bool, decimals: u8) {
    let mut buf = [0u8; 128];
    if let Ok(n) = emit_hx711(grams, &mut buf) {
        let line = &buf[..n];
        match parse_line(line) {
            ScaleLine::Reading(r) => {
                let printed = f64::from(grams as f32);
                let slack = 0.05 + printed.abs() * 1e-6;
                assert!(
                    (r.grams - printed).abs() <= slack,
                    "{:?} for {grams}",
                    String::from_utf8_lossy(line)
                );
            }
            // `printFloat` writes `nan`, `inf` or `ovf` for what it cannot print.
            ScaleLine::Other(_) => assert!(
                !(grams as f32).is_finite() || (grams as f32).abs() > 4_294_967_040.0,
                "{:?} for {grams} is no reading",
                String::from_utf8_lossy(line)
            ),
        }
    }
    let expected = rounded(grams, decimals);
    if let Ok(n) = emit_and(grams, stable, decimals, &mut buf) {
        assert_eq!(reading(&buf[..n], None), (expected, Some(stable)), "A&D");
    }
    if let Ok(n) = emit_sbi(grams, stable, decimals, &mut buf) {
        // An unstable SBI line has no unit: the decoder takes the last stable line's.
        let got = reading(&buf[..n], Some(MassUnit::Gram));
        assert_eq!(got, (expected, Some(stable)), "Sartorius");
    }
    if let Ok(n) = emit_ohaus(grams, stable, decimals, &mut buf) {
        assert_eq!(reading(&buf[..n], None), (expected, Some(stable)), "OHAUS");
    }
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let [whole, chunked] = cuttings(data, seed_of(data));
    let expected = decode(&whole);
    assert_eq!(decode(&chunked), expected, "chunked");
    for line in &expected.0 {
        if let ScaleLine::Reading(r) = line {
            assert!(r.grams.is_finite(), "{r:?}");
        }
    }
    let _ = parse_line_with(data, Some(MassUnit::Kilogram));

    let mut input = Input::new(data);
    let (flags, bits) = (input.u8(), input.u64());
    let grams = if flags & 1 != 0 {
        // A balance's range, in hundredths.
        f64::from(bits as u32 as i32) / 100.0
    } else {
        f64::from_bits(bits)
    };
    emitters(grams, flags & 2 != 0, (flags >> 2) % 8);
}
