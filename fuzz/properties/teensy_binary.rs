//! Target `teensy_binary`: arbitrary bytes into the Teensy binary frame decoder
//! (`robocap::proto::teensy::TeensyDecoder::feed`), the decoder every Teensy reader runs.
//!
//! Properties: no panic, with the default timing and with a timing taken from the input (any
//! `DecoderConfig` is promised not to overflow); the frames, their order and every counter do
//! not depend on how the bytes are cut into reads (whole, or in input-derived chunks);
//! every byte fed is accounted for exactly once (a delivered or untrusted frame, dropped, or
//! pending).

use super::{cuttings, seed_of, Input};
use robocap::proto::teensy::{
    Decoded, DecoderConfig, DecoderStats, TeensyDecoder, FRAME_LEN, PERIOD_US,
};

/// The frames, counters and pending bytes of one decoding.
type Outcome = (Vec<Decoded>, DecoderStats, usize);

fn decode(config: DecoderConfig, reads: &[&[u8]]) -> Outcome {
    let mut dec = TeensyDecoder::new(config);
    let mut out = Vec::new();
    for read in reads {
        dec.feed(read, |d| out.push(d));
    }
    (out, dec.stats(), dec.pending())
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let mut input = Input::new(data);
    // A timing from the first 12 bytes: mostly near the board's, sometimes anything.
    let (period, tolerance, max_gap) = (input.u32(), input.u32(), input.u32());
    let derived = if period & 1 == 0 {
        DecoderConfig {
            period_us: PERIOD_US,
            tolerance_us: tolerance % PERIOD_US,
            max_gap_us: max_gap,
        }
    } else {
        DecoderConfig {
            period_us: period,
            tolerance_us: tolerance,
            max_gap_us: max_gap,
        }
    };
    for config in [DecoderConfig::default(), derived] {
        let [whole, chunked] = cuttings(data, seed_of(data));
        let expected = decode(config, &whole);
        assert_eq!(decode(config, &chunked), expected, "chunked, {config:?}");
        let (frames, stats, pending) = expected;
        assert_eq!(stats.frames, frames.len() as u64);
        let accounted = FRAME_LEN as u64 * (stats.frames + stats.frames_untrusted)
            + stats.bytes_dropped
            + pending as u64;
        assert_eq!(accounted, data.len() as u64, "bytes accounted, {stats:?}");
    }
}
