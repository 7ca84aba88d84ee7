//! Teensy frames: golden bytes both ways, marker-byte emit, and the streaming decoder fed clean,
//! 0xFF-heavy, wrapping, garbage-laden and damaged streams at random split points.
//!
//! The golden frame layout is the authors' (`pouring - control.py` in
//! `yexinhu123456/Cap_Classification_Pouring` reads three `0xFF`, counts from bytes 3..13 and
//! `micros()` from 13..17, all little-endian); the counts of `GOLDEN_FRAME` are the first row of
//! the authors' recording `lentils-00` (e0-e4: 599, 635, 755, 633, 739).

use robocap::proto::teensy::text::{TextDecoder, TextError, TextSample};
use robocap::proto::teensy::{
    Decoded, DecoderConfig, Frame, FrameError, TeensyDecoder, TeensyFrame, FRAME_LEN, PERIOD_US,
};
use robocap::rng::Rng;

/// counts [599, 635, 755, 633, 739], micros 123_456_789 (0x075BCD15), written out by hand.
const GOLDEN_FRAME: [u8; FRAME_LEN] = [
    0xFF, 0xFF, 0xFF, // header
    0x57, 0x02, // 599, pin 1
    0x7B, 0x02, // 635, pin 15
    0xF3, 0x02, // 755, pin 16
    0x79, 0x02, // 633, pin 18
    0xE3, 0x02, // 739, pin 23
    0x15, 0xCD, 0x5B, 0x07, // 123456789
];

/// counts [0xFFFF, 0xFF00, 0x00FF, 0xFFFF, 0x0000], micros 0xFFFF_FFF0: FF bytes everywhere.
const GOLDEN_FF_FRAME: [u8; FRAME_LEN] = [
    0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x00, 0xFF, 0xFF, 0x00, 0xFF, 0xFF, 0x00, 0x00, 0xF0, 0xFF, 0xFF,
    0xFF,
];

fn golden() -> TeensyFrame {
    TeensyFrame {
        counts: [599, 635, 755, 633, 739],
        micros: 123_456_789,
    }
}

#[test]
fn golden_frame_parses() {
    let f = TeensyFrame::from_bytes(&GOLDEN_FRAME).unwrap();
    assert_eq!(f, golden());
    let ff = TeensyFrame::from_bytes(&GOLDEN_FF_FRAME).unwrap();
    assert_eq!(ff.counts, [0xFFFF, 0xFF00, 0x00FF, 0xFFFF, 0]);
    assert_eq!(ff.micros, 0xFFFF_FFF0);
    let view = Frame::new_checked(&GOLDEN_FRAME[..]).unwrap();
    assert!(view.header_ok());
    assert_eq!(view.count(2), 755);
    assert_eq!(view.micros(), 123_456_789);
}

#[test]
fn golden_frame_emits_every_byte_over_a_marker() {
    for (value, bytes) in [
        (golden(), GOLDEN_FRAME),
        (
            TeensyFrame::from_bytes(&GOLDEN_FF_FRAME).unwrap(),
            GOLDEN_FF_FRAME,
        ),
    ] {
        for marker in [0xA5u8, 0x00, 0xFF] {
            let mut buf = [marker; FRAME_LEN];
            value.emit(&mut buf);
            assert_eq!(buf, bytes, "marker {marker:#04x}");
        }
        assert_eq!(value.buffer_len(), FRAME_LEN);
        assert_eq!(value.to_bytes(), bytes);
    }
    // The view's setters write only their fields.
    let mut buf = [0xA5u8; FRAME_LEN + 3];
    let mut view = Frame::new_unchecked(&mut buf[..]);
    view.set_micros(0x0102_0304);
    assert_eq!(&buf[..13], &[0xA5; 13]);
    assert_eq!(&buf[13..17], &[4, 3, 2, 1]);
    assert_eq!(&buf[17..], &[0xA5; 3]);
}

#[test]
fn frame_view_errors_name_the_problem() {
    assert_eq!(
        TeensyFrame::from_bytes(&GOLDEN_FRAME[..16]),
        Err(FrameError::Truncated { len: 16 })
    );
    let mut bad = GOLDEN_FRAME;
    bad[1] = 0xFE;
    assert_eq!(TeensyFrame::from_bytes(&bad), Err(FrameError::BadHeader));
    assert!(Frame::new_checked(&[0u8; 3][..]).is_err());
    // Longer buffers are fine: bytes past the frame are ignored.
    let mut long = GOLDEN_FRAME.to_vec();
    long.extend_from_slice(&[9, 9, 9]);
    assert_eq!(TeensyFrame::from_bytes(&long), Ok(golden()));
}

/// Frames with timestamps `t0 + i * period + jitter`, counts drawn by `count`.
fn make_frames(
    rng: &mut Rng,
    n: usize,
    t0: u32,
    mut count: impl FnMut(&mut Rng) -> u16,
) -> Vec<TeensyFrame> {
    (0..n)
        .map(|i| {
            let jitter = rng.range_inclusive(0, 1000) as i64 - 500;
            let t = (i64::from(t0) + i as i64 * i64::from(PERIOD_US) + jitter) as u32;
            TeensyFrame {
                counts: core::array::from_fn(|_| count(rng)),
                micros: t,
            }
        })
        .collect()
}

/// Counts as the electrodes give them (500..1000) or, half the time, FF-heavy values.
fn ff_heavy_count(rng: &mut Rng) -> u16 {
    match rng.below(6) {
        0 => 0xFFFF,
        1 => 0xFF00,
        2 => 0x00FF,
        _ => rng.range_inclusive(500, 1000) as u16,
    }
}

/// Feed `bytes` in random chunks (1..=max_chunk); return the decoded frames.
fn decode_chunked(
    dec: &mut TeensyDecoder,
    bytes: &[u8],
    rng: &mut Rng,
    max_chunk: usize,
) -> Vec<Decoded> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = rng.range_inclusive(1, max_chunk).min(rest.len());
        dec.feed(&rest[..n], |d| out.push(d));
        rest = &rest[n..];
    }
    out
}

fn concat(frames: &[TeensyFrame]) -> Vec<u8> {
    frames.iter().flat_map(|f| f.to_bytes()).collect()
}

fn assert_bytes_accounted(dec: &TeensyDecoder, fed: usize) {
    let s = dec.stats();
    assert_eq!(
        fed as u64,
        s.frames * FRAME_LEN as u64 + s.bytes_dropped + dec.pending() as u64,
        "every byte fed is in a frame, dropped, or pending: {s:?}"
    );
}

#[test]
fn clean_stream_decodes_exactly_at_any_split() {
    let mut rng = Rng::seed_from_u64(1);
    for iter in 0..200 {
        let t0 = rng.next_u64() as u32;
        let frames = make_frames(&mut rng, 60, t0, |r| r.range_inclusive(400, 1200) as u16);
        let bytes = concat(&frames);
        let mut dec = TeensyDecoder::default();
        let max_chunk = if iter % 4 == 0 { 1 } else { 64 };
        let out = decode_chunked(&mut dec, &bytes, &mut rng, max_chunk);
        let got: Vec<TeensyFrame> = out.iter().map(|d| d.frame).collect();
        assert_eq!(got, frames, "iteration {iter}");
        assert!(out.iter().all(|d| d.missed_before == 0));
        let s = dec.stats();
        assert_eq!(
            (s.bytes_dropped, s.candidates_rejected, s.resyncs),
            (0, 0, 0)
        );
        assert_eq!((s.timestamp_gaps, s.timestamp_jumps), (0, 0));
        assert_eq!(dec.pending(), 0);
    }
}

#[test]
fn ff_heavy_stream_decodes_exactly() {
    let mut rng = Rng::seed_from_u64(2);
    let mut all_ff = 0;
    for iter in 0..300 {
        // Only 0xFFFF / 0xFF00 / 0x00FF counts, and timestamps whose upper bytes are FF.
        let t0 = 0xFFF0_0000 + rng.below(0xF_0000) as u32;
        let frames = make_frames(&mut rng, 50, t0, |r| [0xFFFF, 0xFF00, 0x00FF][r.below(3)]);
        all_ff += frames.iter().filter(|f| f.counts == [0xFFFF; 5]).count();
        let bytes = concat(&frames);
        let mut dec = TeensyDecoder::default();
        let out = decode_chunked(&mut dec, &bytes, &mut rng, 40);
        let got: Vec<TeensyFrame> = out.iter().map(|d| d.frame).collect();
        assert_eq!(got, frames, "iteration {iter}");
        assert_eq!(dec.stats().bytes_dropped, 0);
        assert_eq!(dec.stats().candidates_rejected, 0);
    }
    assert!(all_ff > 0, "the stream should contain all-0xFFFF frames");
}

#[test]
fn ff_heavy_stream_joined_mid_frame_recovers_every_whole_frame() {
    let mut rng = Rng::seed_from_u64(3);
    for iter in 0..300 {
        let t0 = rng.next_u64() as u32;
        let frames = make_frames(&mut rng, 40, t0, ff_heavy_count);
        let bytes = concat(&frames);
        // Open the port in the middle of frame 0.
        let cut = rng.range_inclusive(1, FRAME_LEN - 1);
        let mut dec = TeensyDecoder::default();
        let out = decode_chunked(&mut dec, &bytes[cut..], &mut rng, 30);
        let got: Vec<TeensyFrame> = out.iter().map(|d| d.frame).collect();
        assert_eq!(got, frames[1..], "iteration {iter}, cut {cut}");
        assert_eq!(dec.stats().bytes_dropped, (FRAME_LEN - cut) as u64);
        assert_bytes_accounted(&dec, bytes.len() - cut);
    }
}

#[test]
fn micros_wrap_around_is_seamless() {
    let mut rng = Rng::seed_from_u64(4);
    let frames = make_frames(&mut rng, 100, u32::MAX - 500_000, ff_heavy_count);
    assert!(
        frames.first().unwrap().micros > frames.last().unwrap().micros,
        "must wrap"
    );
    let mut dec = TeensyDecoder::default();
    let out = decode_chunked(&mut dec, &concat(&frames), &mut rng, 17);
    assert_eq!(out.iter().map(|d| d.frame).collect::<Vec<_>>(), frames);
    let s = dec.stats();
    assert_eq!(
        (s.timestamp_gaps, s.timestamp_jumps, s.bytes_dropped),
        (0, 0, 0)
    );
}

#[test]
fn lost_frames_are_reported_as_timestamp_gaps() {
    let mut rng = Rng::seed_from_u64(5);
    let frames = make_frames(&mut rng, 30, 1_000_000, ff_heavy_count);
    // Frames 10 and 20..23 never arrive.
    let sent: Vec<TeensyFrame> = frames
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 10 && !(20..23).contains(i))
        .map(|(_, f)| *f)
        .collect();
    let mut dec = TeensyDecoder::default();
    let out = decode_chunked(&mut dec, &concat(&sent), &mut rng, 25);
    assert_eq!(out.iter().map(|d| d.frame).collect::<Vec<_>>(), sent);
    let missed: Vec<(u32, u32)> = out
        .iter()
        .filter(|d| d.missed_before > 0)
        .map(|d| (d.frame.micros, d.missed_before))
        .collect();
    assert_eq!(missed, vec![(frames[11].micros, 1), (frames[23].micros, 3)]);
    let s = dec.stats();
    assert_eq!(
        (s.timestamp_gaps, s.frames_missed, s.timestamp_jumps),
        (2, 4, 0)
    );
    assert_eq!(s.bytes_dropped, 0);
}

#[test]
fn lost_byte_corrupted_byte_and_garbage_are_survived() {
    let mut rng = Rng::seed_from_u64(6);
    let frames = make_frames(&mut rng, 20, 5_000_000, |r| {
        r.range_inclusive(500, 1000) as u16
    });
    let mut bytes = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let mut b = f.to_bytes().to_vec();
        match i {
            4 => {
                b.remove(7); // a lost count byte
            }
            8 => b[1] = 0x7F,    // a corrupted header byte
            12 => b[16] ^= 0x40, // a corrupted timestamp byte (high byte: implausible step)
            _ => {}
        }
        bytes.extend_from_slice(&b);
        if i == 15 {
            bytes.extend_from_slice(&[0xFF, 0xFF, 0x00, 0xFF, 0xFF, 0xFF, 0x12, 0xFF]);
        }
    }
    let mut dec = TeensyDecoder::default();
    let out = decode_chunked(&mut dec, &bytes, &mut rng, 50);
    let got: Vec<u32> = out.iter().map(|d| d.frame.micros).collect();
    let want: Vec<u32> = frames
        .iter()
        .enumerate()
        .filter(|(i, _)| ![4, 8, 12].contains(i))
        .map(|(_, f)| f.micros)
        .collect();
    assert_eq!(got, want);
    let s = dec.stats();
    assert_eq!(s.timestamp_gaps, 3, "{s:?}");
    assert_eq!(s.frames_missed, 3);
    assert!(s.resyncs >= 4 && s.candidates_rejected >= 1, "{s:?}");
    assert_bytes_accounted(&dec, bytes.len());
}

/// One piece of a synthetic stream.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Piece {
    /// Frame `i` as sent.
    Intact(usize),
    /// Frame `i`, damaged (a byte lost, a header byte changed, or cut short).
    Damaged(usize),
    /// Bytes that are no frame.
    Garbage,
}

#[test]
fn random_garbage_and_damage_recover_every_intact_frame() {
    let mut rng = Rng::seed_from_u64(7);
    let (mut total_intact, mut total_delivered_intact) = (0, 0);
    let (mut total_frames, mut total_unexplained) = (0, 0);
    for iter in 0..300 {
        let t0 = rng.next_u64() as u32;
        let frames = make_frames(&mut rng, 150, t0, ff_heavy_count);
        let mut pieces = Vec::new();
        let mut bytes = Vec::new();
        if rng.below(2) == 0 {
            // Join mid-stream: a tail of a frame first.
            let b = frames[0].to_bytes();
            bytes.extend_from_slice(&b[rng.range_inclusive(1, FRAME_LEN - 1)..]);
            pieces.push(Piece::Garbage);
        }
        for (i, f) in frames.iter().enumerate().skip(1) {
            let mut b = f.to_bytes().to_vec();
            // Bytes lost from the trailing run of 0xFF (timestamp high bytes near the wrap)
            // would be made up by the next frame's header, the next frame then being the one
            // short of a byte: the same bytes, another story. Damage before that run only.
            let ff_tail = b.iter().rev().take_while(|&&x| x == 0xFF).count();
            let damageable = FRAME_LEN - ff_tail;
            match rng.below(40) {
                0 => continue, // lost entirely
                1 => {
                    b.remove(rng.below(damageable));
                    pieces.push(Piece::Damaged(i));
                }
                2 => {
                    b[rng.below(3)] = rng.below(255) as u8; // never 0xFF
                    pieces.push(Piece::Damaged(i));
                }
                3 => {
                    b.truncate(rng.range_inclusive(1, damageable - 1));
                    pieces.push(Piece::Damaged(i));
                }
                _ => pieces.push(Piece::Intact(i)),
            }
            bytes.extend_from_slice(&b);
            if rng.below(8) == 0 {
                // A burst of FF-heavy garbage.
                for _ in 0..rng.range_inclusive(1, 40) {
                    bytes.push(if rng.below(2) == 0 {
                        0xFF
                    } else {
                        rng.next_u64() as u8
                    });
                }
                pieces.push(Piece::Garbage);
            }
        }
        let mut dec = TeensyDecoder::default();
        let max_chunk = 1 + rng.below(64);
        let out = decode_chunked(&mut dec, &bytes, &mut rng, max_chunk);
        total_unexplained += check_delivery(iter, &frames, &pieces, &out);
        assert_bytes_accounted(&dec, bytes.len());
        total_frames += frames.len();
        let intact = pieces
            .iter()
            .filter(|p| matches!(p, Piece::Intact(_)))
            .count();
        total_intact += intact;
        total_delivered_intact += out.iter().filter(|d| frames.contains(&d.frame)).count();
    }
    // Coincidences stay coincidences: 5 in 6.3 million frames over seeds 0..=150 of this test.
    assert!(
        total_unexplained <= 1 + total_frames / 50_000,
        "{total_unexplained} unexplained frames in {total_frames}"
    );
    // Most intact frames come through (the rest are ones needing confirmation next to damage).
    assert!(
        total_delivered_intact * 100 > total_intact * 90,
        "{total_delivered_intact} of {total_intact} intact frames"
    );
}

/// What the decoder owes a piece sequence, whatever else it delivers; returns the number of
/// delivered frames that are neither sent frames nor damaged ones (see 1).
///
/// 1. Nothing invented: every delivered frame is a sent frame, or a damaged frame delivered at
///    about its time. (A lost byte made up by a `0xFF` just before the frame gives 17 bytes that
///    form a valid frame: the original one if the lost byte was a header byte, else one with
///    counts shifted by a byte and a timestamp off by up to its low bytes. Like a corrupted
///    count byte, no framing can tell; the timestamp check bounds how far off it can be.)
///    The exception, counted and returned: a window of garbage (or of a lost-byte frame) whose
///    "timestamp" happens to be one period after the last frame is accepted at once, as the
///    real-time path must. With random bytes that is about 5000 in 2^32 per false candidate;
///    this generator makes it likelier (FF-heavy garbage, timestamps near the wrap whose high
///    byte is FF too).
/// 2. Stream order, no duplicates.
/// 3. Every intact frame right after a frame delivered intact (garbage between allowed) is
///    delivered: it is one period later, accepted at once.
/// 4. Every intact frame followed by two intact frames is delivered: that is the confirmation
///    a frame needs when it is not one period after the last delivered one.
///
/// 3 and 4 are not checked in an iteration with an unexplained frame (it may have taken the
/// bytes of the next one).
fn check_delivery(iter: usize, frames: &[TeensyFrame], pieces: &[Piece], out: &[Decoded]) -> usize {
    let slack = 2 * DecoderConfig::default().tolerance_us;
    let damaged = |i: usize| pieces.contains(&Piece::Damaged(i));
    let mut delivered_intact = vec![false; frames.len()];
    let mut order = Vec::new();
    let mut unexplained = 0;
    for d in out {
        let found = match frames.iter().position(|f| *f == d.frame) {
            Some(i) => {
                delivered_intact[i] = !damaged(i);
                Some(i)
            }
            None => (0..frames.len()).find(|&i| {
                let (a, b) = (frames[i].micros, d.frame.micros);
                damaged(i) && a.wrapping_sub(b).min(b.wrapping_sub(a)) <= slack
            }),
        };
        match found {
            Some(i) => order.push(i),
            None => unexplained += 1,
        }
    }
    assert!(
        order.windows(2).all(|w| w[0] < w[1]),
        "iteration {iter}: order {order:?}"
    );
    if unexplained > 0 {
        return unexplained;
    }
    let mut last_frame: Option<usize> = None;
    for (k, p) in pieces.iter().enumerate() {
        let i = match *p {
            Piece::Intact(i) => i,
            Piece::Damaged(i) => {
                last_frame = Some(i);
                continue;
            }
            Piece::Garbage => continue,
        };
        let after_delivered = last_frame == Some(i - 1) && delivered_intact[i - 1];
        let confirmed = (1..=2).all(|d| pieces.get(k + d) == Some(&Piece::Intact(i + d)));
        assert!(
            !(after_delivered || confirmed) || delivered_intact[i],
            "iteration {iter}: intact frame {i} not delivered (after delivered {after_delivered}, \
             confirmed {confirmed}); pieces {:?}",
            &pieces[k.saturating_sub(3)..(k + 4).min(pieces.len())]
        );
        last_frame = Some(i);
    }
    0
}

#[test]
fn arbitrary_bytes_never_panic_and_every_byte_is_accounted() {
    let mut rng = Rng::seed_from_u64(8);
    for iter in 0..2000 {
        let len = rng.below(600);
        let ff_bias = rng.below(4);
        let bytes: Vec<u8> = (0..len)
            .map(|_| {
                if rng.below(4) < ff_bias {
                    0xFF
                } else {
                    rng.next_u64() as u8
                }
            })
            .collect();
        let config = DecoderConfig {
            period_us: rng.below(20_000) as u32,
            tolerance_us: rng.below(30_000) as u32,
            max_gap_us: rng.next_u64() as u32,
        };
        let mut dec = TeensyDecoder::new(config);
        let out = decode_chunked(&mut dec, &bytes, &mut rng, 1 + iter % 70);
        assert_eq!(out.len() as u64, dec.stats().frames);
        assert_bytes_accounted(&dec, bytes.len());
        dec.reset();
        assert_eq!(dec.pending(), 0);
    }
}

#[test]
fn text_lines_golden_both_ways() {
    let five = TextSample {
        seq: None,
        micros: None,
        counts: [599, 635, 755, 633, 739],
    };
    let seven = TextSample {
        seq: Some(42),
        micros: Some(4_294_967_295),
        counts: [0, 65535, 1, 10, 100],
    };
    assert_eq!(TextSample::parse(b"599,635,755,633,739"), Ok(five));
    assert_eq!(TextSample::parse(b" 599, 635 ,755,633,739\r"), Ok(five));
    assert_eq!(
        TextSample::parse(b"42,4294967295,0,65535,1,10,100"),
        Ok(seven)
    );
    for (sample, golden) in [
        (five, &b"599,635,755,633,739\r\n"[..]),
        (seven, &b"42,4294967295,0,65535,1,10,100\r\n"[..]),
    ] {
        let mut buf = [0xA5u8; 64];
        let n = sample.emit(&mut buf).unwrap();
        assert_eq!(&buf[..n], golden);
        assert_eq!(n, sample.buffer_len());
        assert!(
            buf[n..].iter().all(|&b| b == 0xA5),
            "nothing written past the line"
        );
        assert!(sample.emit(&mut buf[..n - 1]).is_err());
    }
}

#[test]
fn text_lines_rejected_with_a_reason() {
    assert_eq!(
        TextSample::parse(b"c1,c2,c3,c4,c5"),
        Err(TextError::NotANumber { field: 0 })
    );
    assert_eq!(
        TextSample::parse(b"1,2,3,4"),
        Err(TextError::FieldCount { found: 4 })
    );
    assert_eq!(
        TextSample::parse(b"1,2,3,4,5,6"),
        Err(TextError::FieldCount { found: 6 })
    );
    assert_eq!(
        TextSample::parse(b"1,2,65536,4,5"),
        Err(TextError::OutOfRange { field: 2 })
    );
    assert_eq!(
        TextSample::parse(b"1,2,-3,4,5"),
        Err(TextError::NotANumber { field: 2 })
    );
    assert_eq!(
        TextSample::parse(b"1,2,3.5,4,5"),
        Err(TextError::NotANumber { field: 2 })
    );
    assert_eq!(
        TextSample::parse(b"1,,3,4,5"),
        Err(TextError::NotANumber { field: 1 })
    );
    assert_eq!(
        TextSample::parse(b"1,4294967296,3,4,5,6,7"),
        Err(TextError::OutOfRange { field: 1 })
    );
    assert_eq!(
        TextSample::parse(b"1,2,3,4,\xFF5"),
        Err(TextError::NotAscii)
    );
}

#[test]
fn text_decoder_streams_counts_gaps_and_survives_garbage() {
    let mut rng = Rng::seed_from_u64(9);
    let mut stream = Vec::new();
    stream.extend_from_slice(b"Teensy capacitance v1\r\n");
    let mut want = Vec::new();
    for i in 0..200u32 {
        if i == 50 || i == 120 {
            continue; // lost lines: a seq gap and a timestamp gap each
        }
        let s = TextSample {
            seq: Some(i),
            micros: Some(i.wrapping_mul(PERIOD_US).wrapping_add(u32::MAX - 1_000_000)),
            counts: core::array::from_fn(|_| rng.below(65536) as u16),
        };
        let mut buf = [0u8; 64];
        let n = s.emit(&mut buf).unwrap();
        stream.extend_from_slice(&buf[..n]);
        want.push(s);
        if i == 80 {
            stream.extend_from_slice(&[0xFF; 200]); // binary noise, over-long and not ASCII
            stream.extend_from_slice(b"\n");
        }
    }
    let mut dec = TextDecoder::default();
    let (mut got, mut errors) = (Vec::new(), Vec::new());
    let mut rest = &stream[..];
    while !rest.is_empty() {
        let n = rng.range_inclusive(1, 33).min(rest.len());
        dec.feed(&rest[..n], |r| match r {
            Ok(s) => got.push(s),
            Err(e) => errors.push(e),
        });
        rest = &rest[n..];
    }
    assert_eq!(got, want);
    assert_eq!(
        errors,
        vec![
            TextError::FieldCount { found: 1 },
            TextError::TooLong { len: 200 }
        ]
    );
    let s = dec.stats();
    assert_eq!(
        (s.samples, s.rejected, s.seq_gaps, s.timestamp_gaps),
        (198, 2, 2, 2)
    );
    assert_eq!(s.lines, 200);
}

#[test]
fn text_decoder_never_panics_on_arbitrary_bytes() {
    let mut rng = Rng::seed_from_u64(10);
    let alphabet = b"0123456789,, \r\n\xFF-x";
    for _ in 0..2000 {
        let bytes: Vec<u8> = (0..rng.below(400))
            .map(|_| {
                if rng.below(3) == 0 {
                    rng.next_u64() as u8
                } else {
                    alphabet[rng.below(alphabet.len())]
                }
            })
            .collect();
        let mut dec = TextDecoder::default();
        let mut n = 0u64;
        dec.feed(&bytes, |_| n += 1);
        let s = dec.stats();
        assert_eq!(n, s.lines);
        assert_eq!(s.lines, s.samples + s.rejected);
    }
}
