//! Target `xarm_command`: arbitrary bytes as a port-502 TCP stream into the xArm stream
//! splitter (`robocap::proto::xarm::StreamSplitter::command`), and every frame it delivers
//! (and the input itself, as one frame) into the request and reply parsers (`Request::parse`,
//! `Reply::parse`), as the client and the simulated arm read them.
//!
//! Properties: no panic; the frames, errors and counters do not depend on how the stream is
//! cut into reads; each frame is exactly as long as its length field says, and no byte is
//! delivered twice; parse/emit round trips: every accepted request emits back to exactly the
//! frame's bytes, and so does every accepted reply except the version text (which the emitter
//! NUL-pads to 40 bytes and refuses beyond, so it is checked to re-parse to the same text).

use super::{cuttings, seed_of};
use robocap::proto::xarm::frame::HEADER_LEN;
use robocap::proto::xarm::{
    Frame, Reply, ReplyBody, Request, SplitError, SplitStats, StreamSplitter,
};

/// The frames (or errors), counters and pending bytes of one splitting.
pub(super) type Split = (Vec<Result<Vec<u8>, SplitError>>, SplitStats, usize);

/// `reads` through a fresh splitter made by `new`.
pub(super) fn split(new: fn() -> StreamSplitter, reads: &[&[u8]]) -> Split {
    let mut s = new();
    let mut out = Vec::new();
    for read in reads {
        s.feed(read, |f| out.push(f.map(<[u8]>::to_vec)));
    }
    (out, s.stats(), s.pending())
}

/// The splitter's properties on `data` for one framing; returns the frames.
pub(super) fn check_split(new: fn() -> StreamSplitter, data: &[u8]) -> Vec<Vec<u8>> {
    let [whole, chunked] = cuttings(data, seed_of(data));
    let expected = split(new, &whole);
    assert_eq!(split(new, &chunked), expected, "chunked");
    let (out, stats, pending) = expected;
    let frames: Vec<Vec<u8>> = out.into_iter().flatten().collect();
    assert_eq!(stats.frames, frames.len() as u64);
    let delivered: usize = frames.iter().map(Vec::len).sum();
    assert!(
        delivered as u64 + stats.bytes_skipped + pending as u64 <= data.len() as u64,
        "more bytes out than in: {stats:?}, {pending} pending"
    );
    frames
}

fn requests_and_replies(frame: &[u8]) {
    let f = Frame::new_unchecked(frame);
    // Room for the frame itself, or a version reply (NUL-padded to 40 bytes) if longer.
    let mut buf = vec![0u8; frame.len().max(64)];
    if let Ok(req) = Request::parse(&f) {
        let total = f.total_len();
        let n = req
            .emit(f.header(), &mut buf)
            .unwrap_or_else(|e| panic!("{req:?} parsed but does not emit: {e}"));
        assert_eq!(n, req.buffer_len());
        assert_eq!(&buf[..n], &frame[..total], "{req:?}");
    }
    if let Ok(reply) = Reply::parse(&f) {
        match reply.emit(f.header(), &mut buf) {
            Ok(n) => {
                assert_eq!(n, reply.buffer_len());
                if let ReplyBody::Version(text) = reply.body {
                    let back = Reply::parse(&Frame::new_unchecked(&buf[..n])).unwrap();
                    assert_eq!(back.body, ReplyBody::Version(text));
                    assert_eq!(back.status, reply.status);
                } else {
                    assert_eq!(&buf[..n], &frame[..f.total_len()], "{reply:?}");
                }
            }
            Err(e) => assert!(
                matches!(reply.body, ReplyBody::Version(v) if v.len() >= 40),
                "{reply:?} parsed but does not emit: {e}"
            ),
        }
    }
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    for frame in check_split(StreamSplitter::command, data) {
        let length = usize::from(u16::from_be_bytes([frame[4], frame[5]]));
        assert_eq!(frame.len(), HEADER_LEN + length);
        requests_and_replies(&frame);
    }
    requests_and_replies(data);
}
