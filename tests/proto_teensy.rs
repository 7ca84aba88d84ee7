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
        (s.frames + s.frames_untrusted) * FRAME_LEN as u64 + s.bytes_dropped + dec.pending() as u64,
        "every byte fed is in a delivered or an untrusted frame, dropped, or pending: {s:?}"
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
        assert_eq!(s.frames_untrusted, 0);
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

/// Joining mid-frame costs the partial frame and the first whole one: after dropped bytes and
/// with no time base, the first whole frame cannot be told from garbage ending in a real tail,
/// so it starts the time base untrusted; every frame after it is delivered.
#[test]
fn ff_heavy_stream_joined_mid_frame_recovers_every_frame_after_the_first_whole_one() {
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
        assert_eq!(got, frames[2..], "iteration {iter}, cut {cut}");
        assert!(out.iter().all(|d| d.missed_before == 0));
        let s = dec.stats();
        assert_eq!(s.bytes_dropped, (FRAME_LEN - cut) as u64);
        assert_eq!(s.frames_untrusted, 1);
        assert_eq!((s.timestamp_gaps, s.timestamp_jumps), (0, 0));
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
    let got: Vec<(u32, u32)> = out
        .iter()
        .map(|d| (d.frame.micros, d.missed_before))
        .collect();
    // The damaged frames are gone. A lost byte or a corrupted header byte costs only its frame
    // (the byte accounting shows nothing was inserted, and the bytes before the next frame are
    // the damaged frame's stamp). A corrupted stamp byte costs the next frame too (untrusted:
    // the bytes before it do not read as a stamp one period earlier), and so does the garbage
    // after frame 15 (garbage ending in a real tail would look the same).
    let want: Vec<(u32, u32)> = frames
        .iter()
        .enumerate()
        .filter(|(i, _)| ![4, 8, 12, 13, 16].contains(i))
        .map(|(i, f)| {
            (
                f.micros,
                [(5, 1), (9, 1), (14, 2), (17, 1)]
                    .iter()
                    .find(|p| p.0 == i)
                    .map_or(0, |p| p.1),
            )
        })
        .collect();
    assert_eq!(got, want);
    let s = dec.stats();
    assert_eq!(s.timestamp_gaps, 4, "{s:?}");
    assert_eq!(s.frames_missed, 5);
    assert_eq!(s.frames_untrusted, 2, "{s:?}");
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
fn random_garbage_and_damage_deliver_only_sent_frames() {
    let mut rng = Rng::seed_from_u64(7);
    let (mut total_intact, mut total_delivered, mut overwrites) = (0, 0, 0);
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
        overwrites += check_delivery(iter, &frames, &pieces, &out);
        assert_bytes_accounted(&dec, bytes.len());
        total_intact += pieces
            .iter()
            .filter(|p| matches!(p, Piece::Intact(_)))
            .count();
        total_delivered += out.len();
    }
    eprintln!("{total_delivered} of {total_intact} intact frames delivered, {overwrites} overwrites in effect");
    // Measured 2 in these 45,000 frames (garbage in one gap in eight, a lost byte in one frame
    // in 40, so both around one frame in 320).
    assert!(overwrites <= 3, "{overwrites} overwrites in effect");
    // Measured 78.3 % with this generator (a burst after one frame in eight, damage to one in
    // thirteen, FF-heavy counts, so each disturbance also costs the untrusted frame after it).
    assert!(
        total_delivered * 100 > total_intact * 75,
        "{total_delivered} of {total_intact} intact frames"
    );
}

/// What the decoder owes a piece sequence; returns how many delivered frames were overwrites
/// in effect (see 1).
///
/// 1. Nothing invented: every delivered frame is a sent frame, exactly. (A damaged frame can
///    only come through as its original bytes, e.g. a lost header byte made up by a `0xFF`
///    just before it.) The one exception, counted: garbage right before a frame that lost as
///    many bytes leaves every byte where it was, so the frame's span reads as the frame with
///    some bytes overwritten in place, its own stamp and the next header where they belong.
///    No framing can see that (see the module documentation); it comes out with the damaged
///    frame's stamp, or within the tolerance of it if a stamp byte was among those lost.
/// 2. Stream order, no duplicates, and `missed_before` is the number of sent frames skipped.
/// 3. Every intact frame right after a frame delivered intact, nothing between, is delivered:
///    it is one period later and contiguous, accepted at once.
fn check_delivery(iter: usize, frames: &[TeensyFrame], pieces: &[Piece], out: &[Decoded]) -> usize {
    let mut delivered = vec![false; frames.len()];
    let mut last: Option<usize> = None;
    let mut overwrites = 0;
    for d in out {
        let tolerance = DecoderConfig::default().tolerance_us;
        let overwrite = || {
            pieces.windows(2).find_map(|w| match *w {
                [Piece::Garbage, Piece::Damaged(i)] => {
                    let (a, b) = (frames[i].micros, d.frame.micros);
                    (a.wrapping_sub(b).min(b.wrapping_sub(a)) <= tolerance).then_some(i)
                }
                _ => None,
            })
        };
        let i = match frames.iter().position(|f| *f == d.frame) {
            Some(i) => i,
            None => {
                overwrites += 1;
                overwrite().unwrap_or_else(|| panic!("iteration {iter}: invented frame {d:?}"))
            }
        };
        if let Some(prev) = last {
            assert!(i > prev, "iteration {iter}: frame {i} after {prev}");
            assert_eq!(d.missed_before as usize, i - prev - 1, "iteration {iter}");
        }
        delivered[i] = true;
        last = Some(i);
    }
    for w in pieces.windows(2) {
        if let [Piece::Intact(a), Piece::Intact(b)] = *w {
            assert!(
                !(b == a + 1 && delivered[a]) || delivered[b],
                "iteration {iter}: intact frame {b} right after delivered {a} not delivered"
            );
        }
    }
    overwrites
}

/// Everything a decoder says about a stream: the frames, the counters, what it still holds.
type DecodedStream = (Vec<Decoded>, robocap::proto::teensy::DecoderStats, usize);

/// Decode `bytes` with a fresh default decoder, fed in chunks of the sizes `sizes` yields.
fn decode_in(bytes: &[u8], mut sizes: impl FnMut() -> usize) -> DecodedStream {
    let mut dec = TeensyDecoder::default();
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = sizes().clamp(1, rest.len());
        dec.feed(&rest[..n], |d| out.push(d));
        rest = &rest[n..];
    }
    assert_bytes_accounted(&dec, bytes.len());
    (out, dec.stats(), dec.pending())
}

/// Hex digits to bytes.
fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// Issue 12 / 15, found by an independent rig: 133 bytes around the micros wrap with FF-rich
/// garbage inside the frame stamped 0xFFFF_FFFF. Fed in chunks, the old decoder delivered an
/// extra frame `[10751, 65535, 65535, 65535, 65535]` at 4294967295: a false `FF FF FF` inside the
/// garbage, its "stamp" the FF bytes, one period after the last frame, accepted at once (and, fed
/// whole, rejected: the old rule looked at whatever the buffer held).
///
/// The real frames (a header every 17 bytes, stamps 10 ms apart) are at offsets 2, 19, 36, 97
/// and 114; the one due at 53 (stamp 0xFFFF_FFFF) is hit by the garbage. What the decoder owes:
/// offset 2 follows two dropped bytes and no time base, so it starts the time base untrusted;
/// 19 and 36 are delivered; the windows at 63 and 80 follow dropped bytes that the grid does not
/// explain (FF-rich, one period after 36) and are untrusted; 97 is one period after 80 and two
/// after 36, so it is delivered with one frame missed before it, and 114 follows it.
#[test]
fn issue_12_reproducer_yields_only_real_frames_at_any_chunking() {
    let bytes = unhex(
        "0003ffffffc0036903f9025f02e203cf8affffffffff9603e703fe013002fd01dfb1ffffffffff0089\
         06026403df034602efd8ffffffffff5c02020affff1cffffff033303ffffffffffffffffffffffffff\
         ffff29ffffffffffffffffffffffffffffffff0100008c035703fc020f270000ffffff660200034003\
         0302be351f4e0000ffff",
    );
    assert_eq!(bytes.len(), 133);
    let real = |at: usize| TeensyFrame::from_bytes(&bytes[at..]).unwrap();
    let want: Vec<Decoded> = [(19, 0), (36, 0), (97, 1), (114, 0)]
        .iter()
        .map(|&(at, missed_before)| Decoded {
            frame: real(at),
            missed_before,
        })
        .collect();
    assert_eq!(
        want.iter().map(|d| d.frame.micros).collect::<Vec<_>>(),
        [4_294_947_295, 4_294_957_295, 9_999, 19_999]
    );
    let whole = decode_in(&bytes, || bytes.len());
    assert_eq!(whole.0, want);
    let s = whole.1;
    assert_eq!((s.frames, s.frames_untrusted, s.frames_missed), (4, 3, 1));
    assert_eq!(whole.2, 2, "the last two bytes may start a header");
    for size in 1..=FRAME_LEN {
        assert_eq!(decode_in(&bytes, || size), whole, "chunks of {size}");
    }
    let mut rng = Rng::seed_from_u64(12);
    for _ in 0..500 {
        assert_eq!(decode_in(&bytes, || rng.range_inclusive(1, 40)), whole);
    }
    assert!(whole.0.iter().all(|d| d.frame.micros != u32::MAX));
}

/// A stream as the board sent it, with the damage the host saw.
struct NoisyStream {
    /// The frames the board sent.
    frames: Vec<TeensyFrame>,
    /// The bytes that arrived.
    bytes: Vec<u8>,
    /// Frames that arrived byte for byte (a burst before or after them does not touch them).
    untouched: Vec<bool>,
}

/// FF-rich garbage: half the bytes 0xFF, the rest uniform.
fn ff_rich_byte(rng: &mut Rng) -> u8 {
    if rng.below(2) == 0 {
        0xFF
    } else {
        rng.next_u64() as u8
    }
}

/// `n` frames from `t0`, 2 % hit by a burst of 1-16 FF-rich bytes at a random position (before
/// the frame, inside it, or after it), 0.5 % losing one byte, 0.2 % lost whole.
///
/// A lost byte never lands in a frame with a burst or right after one: a burst of `L` bytes and
/// `L` bytes lost in the same frame's span leave every other byte in place, an overwrite in
/// effect, which no framing can detect (`random_garbage_and_damage_deliver_only_sent_frames`
/// counts those).
fn noisy_stream(rng: &mut Rng, n: usize, t0: u32, ff_rich: bool) -> NoisyStream {
    let frames = if ff_rich {
        make_frames(rng, n, t0, ff_heavy_count)
    } else {
        make_frames(rng, n, t0, |r| r.range_inclusive(400, 900) as u16)
    };
    let mut bytes = Vec::with_capacity(n * (FRAME_LEN + 1));
    let mut untouched = vec![true; n];
    let mut after_burst = false;
    for (i, f) in frames.iter().enumerate() {
        let mut b = f.to_bytes().to_vec();
        if rng.below(500) == 0 {
            untouched[i] = false;
            continue;
        }
        let burst = rng.below(50) == 0;
        if !burst && !after_burst && rng.below(200) == 0 {
            b.remove(rng.below(FRAME_LEN));
            untouched[i] = false;
        }
        after_burst = burst;
        if burst {
            let at = rng.range_inclusive(0, b.len());
            let burst: Vec<u8> = (0..rng.range_inclusive(1, 16))
                .map(|_| ff_rich_byte(rng))
                .collect();
            b.splice(at..at, burst);
            if 0 < at && at < FRAME_LEN {
                untouched[i] = false;
            }
        }
        bytes.extend_from_slice(&b);
    }
    NoisyStream {
        frames,
        bytes,
        untouched,
    }
}

/// Seeds of the property test; `ROBOCAP_TEENSY_SEEDS` runs more (e.g. in release).
fn property_seeds() -> u64 {
    std::env::var("ROBOCAP_TEENSY_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(400)
}

/// The decoder lets no garbage through and does not care how the bytes are cut: over streams
/// of realistic and of FF-rich counts, a fifth of them crossing the micros wrap, with FF-rich
/// bursts in 2 % of the frames, single lost bytes and lost frames, every delivered frame is a
/// sent frame exactly (counts and stamp), in order, with `missed_before` the frames skipped;
/// whole, byte by byte and in random chunks give the same frames and counters; and most
/// untouched frames come through.
///
/// The one exception the module documentation names, checked to be exactly that and counted:
/// a damaged frame right after a delivered one whose garbage stamp lands within the tolerance
/// of one period is delivered at once (the real-time path cannot wait to see what follows).
/// None occurs in the default seeds; a long run (`ROBOCAP_TEENSY_SEEDS=20000`, 20 M frames)
/// finds 11 in 20 M frames, nearly all within seconds of the wrap (the high stamp
/// bytes are `FF` there, and so is half the garbage, and the next header's first byte).
#[test]
fn noisy_streams_deliver_only_real_frames_whatever_the_chunking() {
    const N: usize = 1_000;
    let seeds = property_seeds();
    let (mut sent, mut delivered, mut untouched, mut untouched_delivered) = (0, 0, 0, 0);
    let (mut untrusted, mut in_step_damaged) = (0, 0);
    let config = DecoderConfig::default();
    for seed in 0..seeds {
        let mut rng = Rng::seed_from_u64(1_000 + seed);
        let ff_rich = seed % 2 == 1;
        let t0 = if seed % 5 == 0 {
            // Cross the wrap somewhere in the stream.
            u32::MAX - rng.below(N * PERIOD_US as usize) as u32
        } else {
            rng.next_u64() as u32
        };
        let s = noisy_stream(&mut rng, N, t0, ff_rich);
        let whole = decode_in(&s.bytes, || s.bytes.len());
        assert_eq!(
            decode_in(&s.bytes, || 1),
            whole,
            "seed {seed}: byte by byte"
        );
        let max_chunk = rng.range_inclusive(2, 80);
        let chunked = decode_in(&s.bytes, || rng.range_inclusive(1, max_chunk));
        assert_eq!(chunked, whole, "seed {seed}: chunks up to {max_chunk}");

        let mut last: Option<usize> = None;
        let mut got = vec![false; N];
        // After a damaged frame delivered in step, the time base is off by up to the tolerance:
        // the next frame may land off the grid (a new time base, `missed_before` 0).
        let (mut shifted, mut residual_here) = (false, false);
        for d in &whole.0 {
            let i = match s.frames.iter().position(|f| *f == d.frame) {
                Some(i) => i,
                None => {
                    // Only the documented residual: in place of damaged frame `i`, right after
                    // delivered frame `i - 1`, one period after it.
                    let i = last.map_or(0, |l| l + 1);
                    let in_step = last.is_some_and(|l| {
                        config.is_one_period(d.frame.micros.wrapping_sub(s.frames[l].micros))
                    });
                    assert!(
                        in_step && !s.untouched[i] && d.missed_before == 0,
                        "seed {seed}: delivered a frame never sent: {d:?}"
                    );
                    eprintln!("seed {seed}: damaged frame {i} delivered in step: {d:?}");
                    in_step_damaged += 1;
                    residual_here = true;
                    i
                }
            };
            if let Some(prev) = last {
                assert!(i > prev, "seed {seed}: frame {i} after {prev}");
                if !shifted || d.missed_before != 0 {
                    assert_eq!(d.missed_before as usize, i - prev - 1, "seed {seed}: {d:?}");
                }
            } else {
                assert_eq!(d.missed_before, 0);
            }
            shifted = s.frames[i] != d.frame;
            got[i] = true;
            last = Some(i);
        }
        let stats = whole.1;
        assert_eq!(stats.frames, whole.0.len() as u64);
        assert!(
            stats.timestamp_jumps <= u64::from(residual_here),
            "seed {seed}: {stats:?}"
        );
        sent += N;
        delivered += whole.0.len();
        untrusted += stats.frames_untrusted;
        untouched += s.untouched.iter().filter(|&&u| u).count();
        untouched_delivered += (0..N).filter(|&i| s.untouched[i] && got[i]).count();
    }
    let rate = untouched_delivered as f64 / untouched as f64;
    eprintln!(
        "{seeds} streams, {sent} frames sent, {delivered} delivered ({in_step_damaged} of them \
         damaged frames in step, all others real); {untrusted} untrusted; {untouched_delivered} \
         of {untouched} untouched frames ({:.2} %)",
        100.0 * rate
    );
    assert!(
        in_step_damaged <= sent / 1_000_000,
        "{in_step_damaged} damaged frames delivered in step in {sent}"
    );
    // Measured 97.98 % over the default seeds, 97.96 % over 20 M frames (each burst also costs
    // the untrusted frame after it; a loss, when the frame after it is FF-rich or its own
    // confirmation is damaged).
    assert!(
        rate > 0.97,
        "{untouched_delivered} of {untouched} untouched frames"
    );
}

/// The three shapes of a burst, with what each costs. Frame 4 is hit:
///
/// * between frames 3 and 4, 17 bytes that look like a frame (`FF FF FF` and 14 bytes): frame 4
///   follows dropped bytes the grid does not explain, so it is untrusted;
/// * the rig's finding: 10 bytes inside frame 4 after its byte 8, with a false `FF FF FF` at
///   burst byte 2, so that the window from it (false header, 5 garbage bytes, frame 4's last 9
///   bytes with its real stamp) ends exactly where frame 4 ends and is one period after frame 3.
///   The old decoder delivered it; now it is untrusted and stands for frame 4;
/// * 6 bytes inside frame 4 with no `FF`: frame 4 is rejected, frame 5 untrusted.
///
/// In each case the frame after the untrusted one is delivered at once, its `missed_before`
/// covering what was not delivered, and the time base carries on.
#[test]
fn a_burst_between_or_inside_frames_costs_one_or_two_frames_and_lets_nothing_through() {
    let mut rng = Rng::seed_from_u64(15);
    let frames = make_frames(&mut rng, 12, 7_000_000, |r| {
        r.range_inclusive(400, 900) as u16
    });
    let mut garbage = |n: usize| -> Vec<u8> { (0..n).map(|_| rng.below(255) as u8).collect() };
    let between = [vec![0xFF; 3], garbage(14)].concat();
    let attack = [garbage(2), vec![0xFF; 3], garbage(5)].concat();
    let plain = garbage(6);
    for (name, burst, at, lost) in [
        ("between", between, 0, &[4][..]),
        ("false header", attack, 8, &[4][..]),
        ("inside", plain, 5, &[4, 5][..]),
    ] {
        let mut bytes = concat(&frames);
        let pos = 4 * FRAME_LEN + at;
        bytes.splice(pos..pos, burst);
        let (out, s, pending) = decode_in(&bytes, || 7);
        let next = lost[lost.len() - 1] + 1;
        let want: Vec<(TeensyFrame, u32)> = (0..12)
            .filter(|i| !lost.contains(i))
            .map(|i| (frames[i], if i == next { lost.len() as u32 } else { 0 }))
            .collect();
        let got: Vec<(TeensyFrame, u32)> = out.iter().map(|d| (d.frame, d.missed_before)).collect();
        assert_eq!(got, want, "{name}");
        assert_eq!(s.frames_untrusted, 1, "{name}: {s:?}");
        assert_eq!((s.timestamp_gaps, s.timestamp_jumps), (1, 0), "{name}");
        assert_eq!(pending, 0);
    }
}

/// `max_gap_us = u32::MAX` (or any configuration) must not overflow the gap arithmetic.
#[test]
fn extreme_configurations_do_not_overflow() {
    let mut rng = Rng::seed_from_u64(3);
    let frames = make_frames(&mut rng, 40, u32::MAX - 200_000, ff_heavy_count);
    let mut sent = frames.clone();
    sent.remove(20); // a gap
    let bytes = concat(&sent);
    for config in [
        DecoderConfig {
            max_gap_us: u32::MAX,
            ..DecoderConfig::default()
        },
        DecoderConfig {
            period_us: u32::MAX,
            tolerance_us: u32::MAX,
            max_gap_us: u32::MAX,
        },
        DecoderConfig {
            period_us: 1,
            tolerance_us: 0,
            max_gap_us: u32::MAX,
        },
        DecoderConfig {
            period_us: 0,
            tolerance_us: u32::MAX,
            max_gap_us: u32::MAX,
        },
    ] {
        let mut dec = TeensyDecoder::new(config);
        let out = decode_chunked(&mut dec, &bytes, &mut rng, 20);
        assert_bytes_accounted(&dec, bytes.len());
        assert_eq!(out.len() as u64, dec.stats().frames);
    }
    let mut dec = TeensyDecoder::new(DecoderConfig {
        max_gap_us: u32::MAX,
        ..DecoderConfig::default()
    });
    let out = decode_chunked(&mut dec, &bytes, &mut rng, 20);
    assert_eq!(out.iter().map(|d| d.frame).collect::<Vec<_>>(), sent);
    assert_eq!(dec.stats().frames_missed, 1);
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
