//! Scale lines: golden lines of each format both ways, marker-byte emit, the streaming decoder at
//! random split points, and arbitrary bytes.
//!
//! Where the golden lines come from:
//! * HX711: the authors' `hx711_scale.ino` (`yexinhu123456/Cap_Classification_Pouring`): banner
//!   `Initializing the scale`, then `Serial.print("grams:"); Serial.println(get_units(), 1)`.
//! * A&D: the "A&D Standard Format" examples of the GC-series manual (`ST,+0001.234 kg`,
//!   `QT,+00001234 PC`, `ST,OK,+0001.234 kg`) and the GX/GH "Data format examples" (stable,
//!   unstable `US,-00183.69  g`, overload `OL,+9999999E+19`).
//! * Sartorius SBI: the "Output format with 16/22 characters" examples of the Sartorius manuals
//!   (`+ 123.56 g` laid out in 16 columns; Combics `G#    +   1255.7 g  `; special codes `H`,
//!   `L`, `C`; `Stat` and `Err ###` lines).
//! * OHAUS: the RS232 interface manual's output examples (`********0.00*g*****`,
//!   `*******12.73*g****?`, `******0.4500*oz****`, `***********3*PCS**?`, format 2
//!   `*******0.211*kg*?`, with `*` a space), the Explorer examples (`     192.21 g`,
//!   `     176.30 g ? 00:00:15`, `     207.80 g   TOTAL`) and the Defender 3000 layout
//!   (polarity, space, weight, space, unit, stability, legend).

use robocap::proto::scale::{
    emit_and, emit_hx711, emit_hx711_banner, emit_ohaus, emit_sbi, parse_line, EmitError,
    NotReading, ScaleFormat, ScaleLine, ScaleLineDecoder, ScaleReading, HX711_BANNER, MAX_LINE,
};
use robocap::rng::Rng;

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

#[test]
fn hx711_golden_lines() {
    use ScaleFormat::Hx711;
    assert_eq!(
        parse_line(HX711_BANNER.as_bytes()),
        other(NotReading::Banner)
    );
    assert_eq!(
        parse_line(b"Initializing the scale\r\n"),
        other(NotReading::Banner)
    );
    assert_eq!(parse_line(b"grams:12.3\r\n"), reading(12.3, None, Hx711));
    assert_eq!(parse_line(b"grams:-0.1"), reading(-0.1, None, Hx711));
    assert_eq!(parse_line(b"grams:150.0"), reading(150.0, None, Hx711));
    assert_eq!(parse_line(b"grams:0"), reading(0.0, None, Hx711));
    for special in [&b"grams:nan"[..], b"grams:inf", b"grams:ovf", b"grams:-inf"] {
        assert_eq!(
            parse_line(special),
            other(NotReading::NotANumber { format: Hx711 })
        );
    }
    for bad in [
        &b"grams:"[..],
        b"grams:12.3.4",
        b"grams:1e5",
        b"grams:--1",
        b"grams:12,3",
        b"grams:x",
    ] {
        assert_eq!(
            parse_line(bad),
            other(NotReading::Malformed { format: Hx711 }),
            "{bad:?}"
        );
    }
}

#[test]
fn and_golden_lines() {
    use ScaleFormat::AndStandard as F;
    assert_eq!(
        parse_line(b"ST,+00123.45  g"),
        reading(123.45, Some(true), F)
    );
    assert_eq!(
        parse_line(b"US,-00183.69  g\r\n"),
        reading(-183.69, Some(false), F)
    );
    assert_eq!(
        parse_line(b"ST,+0001.234 kg"),
        reading(1234.0, Some(true), F)
    );
    assert_eq!(
        parse_line(b"ST,OK,+0001.234 kg"),
        reading(1234.0, Some(true), F)
    );
    assert_eq!(
        parse_line(b"ST,+00123.45 mg"),
        reading(0.12345, Some(true), F)
    );
    assert_eq!(
        parse_line(b"OL,+9999999E+19"),
        other(NotReading::Overload { format: F })
    );
    assert_eq!(
        parse_line(b"OL,-9999999E+19"),
        other(NotReading::Underload { format: F })
    );
    assert_eq!(
        parse_line(b"QT,+00001234 PC"),
        other(NotReading::UnsupportedUnit { format: F })
    );
    assert_eq!(
        parse_line(b"ST,+00123.45 ct"),
        other(NotReading::UnsupportedUnit { format: F })
    );
    assert_eq!(
        parse_line(b"ST,+123.45  g"),
        other(NotReading::Malformed { format: F })
    );
    assert_eq!(
        parse_line(b"ST,00123.456  g"),
        other(NotReading::Malformed { format: F })
    );
}

#[test]
fn sartorius_golden_lines() {
    use ScaleFormat::{SartoriusSbi as S16, SartoriusSbiId as S22};
    // "+ 123.56 g" in the 16-character layout: sign, space, 8 value columns, space, unit.
    assert_eq!(
        parse_line(b"+   123.56 g  \r\n"),
        reading(123.56, Some(true), S16)
    );
    assert_eq!(
        parse_line(b"-     0.02 g  "),
        reading(-0.02, Some(true), S16)
    );
    assert_eq!(
        parse_line(b"+   1.2356 kg "),
        reading(1235.6, Some(true), S16)
    );
    // Combics, 22 characters with an ID code.
    assert_eq!(
        parse_line(b"G#    +   1255.7 g  "),
        reading(1255.7, Some(true), S22)
    );
    assert_eq!(
        parse_line(b"N     -     12.5 g  "),
        reading(-12.5, Some(true), S22)
    );
    // Brackets around non-verified digits are dropped.
    assert_eq!(
        parse_line(b"+[  123.56]g  "),
        reading(123.56, Some(true), S16)
    );
    // Unstable: no unit; the unit alone cannot be known from the line.
    assert_eq!(
        parse_line(b"+   123.56    "),
        other(NotReading::UnknownUnit { format: S16 })
    );
    assert_eq!(
        parse_line(b"+   123.56 ct "),
        other(NotReading::UnsupportedUnit { format: S16 })
    );
    // Special codes and status.
    assert_eq!(
        parse_line(b"          H   "),
        other(NotReading::Overload { format: S16 })
    );
    assert_eq!(
        parse_line(b"          L   "),
        other(NotReading::Underload { format: S16 })
    );
    assert_eq!(
        parse_line(b"          C   "),
        other(NotReading::Status { format: S16 })
    );
    assert_eq!(
        parse_line(b"Err 101       "),
        other(NotReading::Status { format: S16 })
    );
    assert_eq!(
        parse_line(b"Stat     Err 54     "),
        other(NotReading::Status { format: S22 })
    );
    assert_eq!(
        parse_line(b"+   ------    "),
        other(NotReading::Status { format: S16 })
    );
    assert_eq!(
        parse_line(b"              "),
        other(NotReading::Status { format: S16 })
    );
}

#[test]
fn ohaus_golden_lines() {
    use ScaleFormat::{Ohaus as O, SartoriusSbi as S16};
    assert_eq!(
        parse_line(b"        0.00 g     "),
        reading(0.0, Some(true), O)
    );
    assert_eq!(
        parse_line(b"       12.73 g    ?"),
        reading(12.73, Some(false), O)
    );
    assert_eq!(
        parse_line(b"      0.4500 oz    "),
        other(NotReading::UnsupportedUnit { format: O })
    );
    assert_eq!(
        parse_line(b"           3 PCS  ?"),
        other(NotReading::UnsupportedUnit { format: O })
    );
    assert_eq!(
        parse_line(b"        200 g  "),
        reading(200.0, Some(true), O)
    );
    assert_eq!(
        parse_line(b"        311 g ?"),
        reading(311.0, Some(false), O)
    );
    assert_eq!(
        parse_line(b"       0.211 kg ?"),
        reading(211.0, Some(false), O)
    );
    assert_eq!(parse_line(b"     192.21 g"), reading(192.21, Some(true), O));
    assert_eq!(
        parse_line(b"     176.30 g ? 00:00:15"),
        reading(176.3, Some(false), O)
    );
    assert_eq!(
        parse_line(b"     207.80 g   TOTAL"),
        reading(207.8, Some(true), O)
    );
    assert_eq!(parse_line(b"    -12.34 g"), reading(-12.34, Some(true), O));
    // Defender 3000: separate polarity, stability mark glued to the legend.
    assert_eq!(
        parse_line(b"-   123.4 kg   ?NET"),
        reading(-123_400.0, Some(false), O)
    );
    assert_eq!(
        parse_line(b"    123.4 kg    NET"),
        reading(123_400.0, Some(true), O)
    );
    // A 14-character OHAUS line has the Sartorius layout and reads the same either way.
    assert_eq!(
        parse_line(b"    192.21 g  "),
        reading(192.21, Some(true), S16)
    );
    assert_eq!(
        parse_line(b"    192.21 g ?"),
        reading(192.21, Some(false), O)
    );
    assert_eq!(parse_line(b"12.5"), other(NotReading::BareNumber));
}

#[test]
fn garbage_and_text_are_classified_never_read() {
    assert_eq!(
        parse_line(b"\xFF\x00grams:12.3"),
        other(NotReading::Garbage)
    );
    assert_eq!(parse_line(b"grams:1\x002.3"), other(NotReading::Garbage));
    assert_eq!(parse_line(b"HX711 not found"), other(NotReading::Banner));
    assert_eq!(
        parse_line(b"Loaded 5 g of calibration"),
        other(NotReading::Banner)
    );
    assert_eq!(parse_line(b"   "), other(NotReading::Banner));
    assert_eq!(parse_line(b"\xc3\xa9"), other(NotReading::Garbage));
}

fn emitted(f: impl FnOnce(&mut [u8]) -> Result<usize, EmitError>) -> Vec<u8> {
    let mut buf = [0xA5u8; 64];
    let n = f(&mut buf).unwrap();
    assert!(
        buf[n..].iter().all(|&b| b == 0xA5),
        "nothing written past the line"
    );
    buf[..n].to_vec()
}

#[test]
fn emit_golden_lines_over_a_marker() {
    // HX711: Arduino printFloat(x, 1) rounds by adding 0.05 in f32, so 0.25 prints 0.3 (Rust's
    // round-half-even would print 0.2) and -0.04 prints -0.0.
    for (g, line) in [
        (12.34, &b"grams:12.3\r\n"[..]),
        (150.0, b"grams:150.0\r\n"),
        (0.25, b"grams:0.3\r\n"),
        (-0.04, b"grams:-0.0\r\n"),
        (-12.36, b"grams:-12.4\r\n"),
        (f64::NAN, b"grams:nan\r\n"),
        (f64::INFINITY, b"grams:inf\r\n"),
        (5e9, b"grams:ovf\r\n"),
    ] {
        assert_eq!(emitted(|b| emit_hx711(g, b)), line, "{g}");
    }
    assert_eq!(emitted(emit_hx711_banner), b"Initializing the scale\r\n");
    assert_eq!(
        emitted(|b| emit_and(123.45, true, 2, b)),
        b"ST,+00123.45  g\r\n"
    );
    assert_eq!(
        emitted(|b| emit_and(-12.3, false, 2, b)),
        b"US,-00012.30  g\r\n"
    );
    assert_eq!(
        emitted(|b| emit_and(-0.001, true, 2, b)),
        b"ST,+00000.00  g\r\n"
    );
    assert_eq!(
        emitted(|b| emit_sbi(123.56, true, 2, b)),
        b"+   123.56 g  \r\n"
    );
    assert_eq!(
        emitted(|b| emit_sbi(-1255.7, false, 1, b)),
        b"-   1255.7    \r\n"
    );
    assert_eq!(
        emitted(|b| emit_ohaus(192.21, true, 2, b)),
        b"    192.21 g  \r\n"
    );
    assert_eq!(
        emitted(|b| emit_ohaus(0.01, false, 2, b)),
        b"      0.01 g ?\r\n"
    );
    // Values that do not fit the fixed fields, and buffers that are too small.
    assert_eq!(
        emit_and(1e7, true, 2, &mut [0; 64]),
        Err(EmitError::OutOfRange)
    );
    assert_eq!(
        emit_sbi(1e8, true, 2, &mut [0; 64]),
        Err(EmitError::OutOfRange)
    );
    assert_eq!(
        emit_and(f64::NAN, true, 2, &mut [0; 64]),
        Err(EmitError::OutOfRange)
    );
    assert_eq!(emit_hx711(1.0, &mut [0; 8]), Err(EmitError::BufferTooSmall));
    assert_eq!(
        emit_sbi(1.0, true, 2, &mut [0; 15]),
        Err(EmitError::BufferTooSmall)
    );
}

#[test]
fn emitted_lines_parse_back() {
    let mut rng = Rng::seed_from_u64(21);
    let mut buf = [0u8; 64];
    for _ in 0..5000 {
        let g = (rng.uniform_f64() - 0.3) * 2000.0;
        let stable = rng.below(2) == 0;
        let close = |got: f64, decimals: i32| (got - g).abs() <= 0.5 * 10f64.powi(-decimals) + 1e-9;
        // The sketch rounds in f32 (printFloat adds 0.05, then truncates), so a value close to
        // a half may go either way by a float ulp.
        let n = emit_hx711(g, &mut buf).unwrap();
        match parse_line(&buf[..n]) {
            ScaleLine::Reading(r) => {
                let slack = 0.05 + 4.0 * f64::from(f32::EPSILON) * g.abs().max(1.0);
                assert!(
                    (r.grams - g).abs() <= slack && r.stable.is_none(),
                    "{g} {r:?}"
                )
            }
            o => panic!("{g}: {o:?}"),
        }
        let n = emit_and(g, stable, 2, &mut buf).unwrap();
        match parse_line(&buf[..n]) {
            ScaleLine::Reading(r) => {
                assert!(close(r.grams, 2) && r.stable == Some(stable), "{g} {r:?}")
            }
            o => panic!("{g}: {o:?}"),
        }
        let n = emit_sbi(g, true, 2, &mut buf).unwrap();
        match parse_line(&buf[..n]) {
            ScaleLine::Reading(r) => {
                assert!(close(r.grams, 2) && r.stable == Some(true), "{g} {r:?}")
            }
            o => panic!("{g}: {o:?}"),
        }
        let n = emit_ohaus(g, stable, 2, &mut buf).unwrap();
        match parse_line(&buf[..n]) {
            ScaleLine::Reading(r) => {
                assert!(close(r.grams, 2) && r.stable == Some(stable), "{g} {r:?}")
            }
            o => panic!("{g}: {o:?}"),
        }
    }
}

#[test]
fn emit_ohaus_refuses_a_mass_wider_than_its_field() {
    // Issue 15.6: an absurd mass gave a line the parser reads as a banner.
    let mut buf = [0u8; 64];
    for g in [1e30, -1e12, 123_456_789.0] {
        assert_eq!(
            emit_ohaus(g, true, 2, &mut buf),
            Err(EmitError::OutOfRange),
            "{g}"
        );
    }
    // The widest that fits still reads back.
    let n = emit_ohaus(-999_999.99, true, 2, &mut buf).unwrap();
    assert!(matches!(parse_line(&buf[..n]), ScaleLine::Reading(r) if r.grams == -999_999.99));
}

#[test]
fn decoder_streams_a_session_at_random_splits() {
    let mut rng = Rng::seed_from_u64(22);
    for iter in 0..200 {
        let mut stream = Vec::new();
        let mut want = Vec::new();
        let mut buf = [0u8; 64];
        let n = emit_hx711_banner(&mut buf).unwrap();
        stream.extend_from_slice(&buf[..n]);
        want.push(other(NotReading::Banner));
        for k in 0..50 {
            let g = k as f64 * 3.1 - 1.0;
            let n = emit_hx711(g, &mut buf).unwrap();
            stream.extend_from_slice(&buf[..n]);
            want.push(parse_line(&buf[..n]));
            if rng.below(10) == 0 {
                // Line noise on the wire (no terminator bytes in it).
                for _ in 0..rng.range_inclusive(1, 30) {
                    stream.push(0x80 | rng.next_u64() as u8);
                }
                stream.extend_from_slice(b"\r\n");
                want.push(other(NotReading::Garbage));
            }
        }
        stream.extend_from_slice(&[b'9'; 300]);
        stream.push(b'\n');
        want.push(other(NotReading::TooLong { len: 300 }));
        stream.extend_from_slice(b"grams:7.5\n");
        want.push(reading(7.5, None, ScaleFormat::Hx711));

        let mut dec = ScaleLineDecoder::new();
        let mut got = Vec::new();
        let mut rest = &stream[..];
        while !rest.is_empty() {
            let n = rng.range_inclusive(1, 40).min(rest.len());
            dec.feed(&rest[..n], |l| got.push(l));
            rest = &rest[n..];
        }
        assert_eq!(got, want, "iteration {iter}");
        let s = dec.stats();
        assert_eq!(s.lines as usize, want.len());
        assert_eq!(s.readings, 51);
        assert_eq!(s.lines, s.readings + s.not_readings);
        assert!(s.bytes_dropped >= 300);
        assert_eq!(dec.pending(), 0);
    }
}

#[test]
fn decoder_learns_the_sartorius_unit_for_unstable_lines() {
    let mut dec = ScaleLineDecoder::new();
    let mut got = Vec::new();
    dec.feed(
        b"+   123.56    \r\n+   1.2356 kg \r\n+   1.3000    \r\n",
        |l| got.push(l),
    );
    use ScaleFormat::SartoriusSbi as S16;
    assert_eq!(
        got,
        vec![
            other(NotReading::UnknownUnit { format: S16 }),
            reading(1235.6, Some(true), S16),
            reading(1300.0, Some(false), S16),
        ]
    );
}

#[test]
fn arbitrary_bytes_never_panic_nor_read_a_non_finite_number() {
    let mut rng = Rng::seed_from_u64(23);
    let alphabet = b"grams:0123456789.+-, STUSOLQTkgm?\r\n\xFF\x00[]HLCErt";
    for _ in 0..3000 {
        let len = rng.below(2 * MAX_LINE);
        let bytes: Vec<u8> = (0..len)
            .map(|_| {
                if rng.below(4) == 0 {
                    rng.next_u64() as u8
                } else {
                    alphabet[rng.below(alphabet.len())]
                }
            })
            .collect();
        let _ = parse_line(&bytes);
        let mut dec = ScaleLineDecoder::new();
        let mut n = 0u64;
        dec.feed(&bytes, |l| {
            n += 1;
            if let ScaleLine::Reading(r) = l {
                assert!(r.grams.is_finite(), "{r:?}");
            }
        });
        assert_eq!(n, dec.stats().lines);
    }
}
