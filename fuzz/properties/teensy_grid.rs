//! Target `teensy_grid`: the input is the seed of a generator that emits a board's real frames
//! on its 10 ms grid (stamps jittered by at most [`JITTER_US`], optionally starting within a
//! few seconds of the 32-bit `micros()` wrap, counts realistic or `0xFF`-rich) with lost
//! frames, damaged frames and bursts of garbage between them. The structure (what comes
//! where, how long up to 40 bytes between two frames, how `0xFF`-rich up to half) comes from
//! the input bytes; the garbage bytes themselves come from a generator seeded by the input, as
//! line noise would, so that the fuzzer explores shapes of damage rather than hand-crafting
//! perfect counterfeit frames (which no decoder can tell from real ones).
//!
//! Properties, for `TeensyDecoder` with the default timing:
//! * the frames and counters do not depend on how the stream is cut into reads;
//! * nothing is invented off the grid: every delivered frame's stamp lies within the decoder's
//!   tolerance (plus the jitter of the two stamps compared) of a slot of the board's grid that
//!   the generator used, and the slots of delivered frames strictly increase;
//! * long clean runs are recovered: in a run of consecutive frames sent intact with nothing
//!   between them, every frame from the run's fifth on is delivered exactly (the first frames
//!   after damage may be untrusted or wait for confirmation, see the decoder's documentation).

use super::{cuttings, Gen, Input};
use robocap::proto::teensy::{
    Decoded, DecoderConfig, DecoderStats, TeensyDecoder, TeensyFrame, FRAME_LEN, HEADER, PERIOD_US,
};

/// Largest deviation of a generated stamp from its grid slot, µs.
pub const JITTER_US: u32 = 200;
/// Most frames one input generates (keeps an execution short).
const MAX_FRAMES: usize = 1_500;
/// Most bytes of garbage between two frames. Longer `0xFF`-rich garbage can hold three
/// counterfeit frames in step (headers 17 bytes apart, stamps one period apart), which the
/// decoder accepts as a new time base by its rules, as any framing without a checksum must:
/// the property would measure only that. 40 bytes is the longest burst of the decoder's own
/// tests (`tests/proto_teensy.rs`), and fewer than the 51 of three frames.
const MAX_GAP: usize = 40;
/// Frames of a clean run after which every frame must be delivered.
const RECOVERY_FRAMES: usize = 4;

/// What one piece of the generated stream is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Piece {
    /// Slot `i`'s frame, byte for byte.
    Intact(usize),
    /// Slot `i`'s frame, damaged (bytes lost, cut short, or a header byte changed).
    Damaged,
    /// Bytes that are no frame.
    Garbage,
}

/// A generated stream: the frames of every slot of the grid it used (sent or not), the
/// pieces in stream order, and the bytes.
struct Stream {
    frames: Vec<TeensyFrame>,
    pieces: Vec<Piece>,
    bytes: Vec<u8>,
}

/// A count rich in `0xFF` bytes (`0xFFFF`, `0xFFxx`, `0xxxFF`) or realistic.
fn count(g: &mut Gen, ff_rich: bool) -> u16 {
    if !ff_rich {
        return 400 + g.below(500) as u16;
    }
    match g.below(4) {
        0 => 0xFFFF,
        1 => 0xFF00 | g.below(256) as u16,
        2 => ((g.below(256) as u16) << 8) | 0xFF,
        _ => g.below(65_536) as u16,
    }
}

fn generate(data: &[u8]) -> (Stream, u64) {
    let mut input = Input::new(data);
    let flags = input.u8();
    let t0 = input.u32();
    // Near the wrap: start within 5 s before it, so that the stream crosses it.
    let t0 = if flags & 1 != 0 {
        u32::MAX - t0 % 5_000_000
    } else {
        t0
    };
    let ff_rich = flags & 2 != 0;
    let mut g = Gen::new(input.u64());
    let chunk_seed = input.u64();
    let mut s = Stream {
        frames: Vec::new(),
        pieces: Vec::new(),
        bytes: Vec::new(),
    };
    let next_frame = |g: &mut Gen, frames: &mut Vec<TeensyFrame>| {
        let slot = frames.len() as u32;
        let jitter = g.below(u64::from(2 * JITTER_US) + 1) as u32;
        let micros = t0
            .wrapping_add(slot.wrapping_mul(PERIOD_US))
            .wrapping_add(jitter)
            .wrapping_sub(JITTER_US);
        let frame = TeensyFrame {
            counts: std::array::from_fn(|_| count(g, ff_rich)),
            micros,
        };
        frames.push(frame);
        frame
    };
    if flags & 4 != 0 {
        // Joined mid-frame: the tail of a frame first.
        let b = next_frame(&mut g, &mut s.frames).to_bytes();
        s.bytes
            .extend_from_slice(&b[1 + g.below(FRAME_LEN as u64 - 1) as usize..]);
        s.pieces.push(Piece::Garbage);
    }
    // Garbage bytes since the last frame sent (whole or damaged).
    let mut gap = s.bytes.len();
    while !input.is_empty() && s.frames.len() < MAX_FRAMES {
        let op = input.u8();
        match op % 8 {
            0..=3 => {
                gap = 0;
                let f = next_frame(&mut g, &mut s.frames);
                s.bytes.extend_from_slice(&f.to_bytes());
                s.pieces.push(Piece::Intact(s.frames.len() - 1));
            }
            4 => {
                // Lost whole.
                next_frame(&mut g, &mut s.frames);
            }
            5 => {
                // A burst: at most MAX_GAP bytes between two frames, at most half of them 0xFF.
                let len = (1 + usize::from(input.u8() % 48)).min(MAX_GAP - gap);
                let ff_share = u64::from(input.u8() / 2);
                gap += len;
                for _ in 0..len {
                    let b = if g.below(256) < ff_share {
                        0xFF
                    } else {
                        g.next_u64() as u8
                    };
                    s.bytes.push(b);
                }
                s.pieces.push(Piece::Garbage);
            }
            6 => {
                gap = 0;
                let mut b = next_frame(&mut g, &mut s.frames).to_bytes().to_vec();
                let at = usize::from(input.u8()) % FRAME_LEN;
                match input.u8() % 3 {
                    0 => {
                        b.remove(at);
                    }
                    1 => b.truncate(at.max(1)),
                    // Never 0xFF: a changed header byte must make the header wrong.
                    _ => b[at % HEADER.len()] = (g.below(255)) as u8,
                }
                s.bytes.extend_from_slice(&b);
                s.pieces.push(Piece::Damaged);
            }
            _ => {
                let n = input.u8() % 64;
                if n > 0 {
                    gap = 0;
                }
                for _ in 0..n {
                    let f = next_frame(&mut g, &mut s.frames);
                    s.bytes.extend_from_slice(&f.to_bytes());
                    s.pieces.push(Piece::Intact(s.frames.len() - 1));
                }
            }
        }
    }
    (s, chunk_seed)
}

fn decode(reads: &[&[u8]]) -> (Vec<Decoded>, DecoderStats) {
    let mut dec = TeensyDecoder::default();
    let mut out = Vec::new();
    for read in reads {
        dec.feed(read, |d| out.push(d));
    }
    (out, dec.stats())
}

/// Wrapping distance between two stamps.
fn distance(a: u32, b: u32) -> u32 {
    a.wrapping_sub(b).min(b.wrapping_sub(a))
}

/// Checks the properties on the stream `data` generates (see the module documentation).
pub fn check(data: &[u8]) {
    let (s, chunk_seed) = generate(data);
    let [whole, chunked] = cuttings(&s.bytes, chunk_seed);
    let expected = decode(&whole);
    assert_eq!(decode(&chunked), expected, "chunked");
    let (out, _) = expected;

    let slack = DecoderConfig::default().tolerance_us + 2 * JITTER_US;
    let mut last_slot: Option<usize> = None;
    let mut delivered_exactly = vec![false; s.frames.len()];
    for d in &out {
        let slot = (0..s.frames.len())
            .find(|&i| distance(d.frame.micros, s.frames[i].micros) <= slack)
            .unwrap_or_else(|| panic!("invented a frame off the grid: {d:?}"));
        assert!(
            last_slot.is_none_or(|l| slot > l),
            "slot {slot} delivered after slot {last_slot:?}: {d:?}"
        );
        last_slot = Some(slot);
        delivered_exactly[slot] |= d.frame == s.frames[slot];
    }

    let mut run = 0;
    let mut prev: Option<usize> = None;
    for p in &s.pieces {
        match *p {
            Piece::Intact(i) => {
                run = if prev.is_some_and(|q| q + 1 == i) {
                    run + 1
                } else {
                    1
                };
                prev = Some(i);
                assert!(
                    run <= RECOVERY_FRAMES || delivered_exactly[i],
                    "frame {i}, the {run}th of a clean run, was not delivered"
                );
            }
            Piece::Damaged | Piece::Garbage => {
                run = 0;
                prev = None;
            }
        }
    }
}
