//! Proof that the wire-format decoders and codecs allocate nothing after construction: a
//! counting global allocator sees every `alloc`, `alloc_zeroed` and `realloc` of every thread,
//! and decoding megabytes of mixed good and bad input through every decoder, plus parsing and
//! emitting every typed value, must add none.
//!
//! One `#[test]` only, for the reason given in `pwp_forward_alloc.rs`: the counter is global, and
//! a second test's thread (or the harness) could allocate inside the measured window.

use std::hint::black_box;

use robocap::proto::scale::{emit_hx711, parse_line, ScaleLine, ScaleLineDecoder};
use robocap::proto::teensy::text::{TextDecoder, TextSample};
use robocap::proto::teensy::{TeensyDecoder, TeensyFrame};
use robocap::proto::xarm::modbus::RtuRequest;
use robocap::proto::xarm::{
    Frame, Header, RealReport, RealReportView, Reply, ReplyBody, Request, StreamSplitter,
};
use robocap::rng::Rng;

mod counting_alloc;

use counting_alloc::allocations;

#[global_allocator]
static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;

#[test]
fn decoders_and_codecs_allocate_nothing_after_construction() {
    // The counter counts.
    let before = allocations();
    black_box(vec![1u8; 10]);
    assert!(allocations() > before);

    // Inputs, built before the window: binary frames with garbage, text lines, scale lines,
    // xArm frames and reports.
    let mut rng = Rng::seed_from_u64(41);
    let mut teensy = Vec::new();
    let mut text = Vec::new();
    let mut scale = Vec::new();
    let mut tcp = Vec::new();
    let mut reports = Vec::new();
    let mut buf = [0u8; 256];
    for i in 0..20_000u32 {
        let f = TeensyFrame {
            counts: [600, 0xFFFF, 0xFF00, 0x00FF, (i % 1000) as u16],
            micros: i.wrapping_mul(10_000),
        };
        teensy.extend_from_slice(&f.to_bytes());
        if i % 50 == 0 {
            teensy.extend((0..rng.below(30)).map(|_| rng.next_u64() as u8));
        }
        let n = TextSample {
            seq: Some(i),
            micros: Some(f.micros),
            counts: f.counts,
        }
        .emit(&mut buf)
        .unwrap();
        text.extend_from_slice(&buf[..n]);
        let n = emit_hx711(f64::from(i) * 0.1, &mut buf).unwrap();
        scale.extend_from_slice(&buf[..n]);
        if i % 100 == 0 {
            scale.extend_from_slice(b"ST,+00123.45  g\r\n\xFF\xFE garbage\r\n");
        }
        if i % 10 == 0 {
            let n = Request::VcSetJointVelocity {
                speeds: [0.1; 7],
                sync: true,
                duration: Some(0.1),
            }
            .emit(Header::private(i as u16), &mut buf)
            .unwrap();
            tcp.extend_from_slice(&buf[..n]);
            let r = RealReport {
                cmd_num: i as u16,
                ..RealReport::default()
            };
            let n = r.emit(&mut buf).unwrap();
            reports.extend_from_slice(&buf[..n]);
        }
    }
    let chunks: Vec<usize> = (0..10_000).map(|_| rng.range_inclusive(1, 200)).collect();

    let mut teensy_dec = TeensyDecoder::default();
    let mut text_dec = TextDecoder::default();
    let mut scale_dec = ScaleLineDecoder::new();
    let mut cmd_split = StreamSplitter::<1024>::command();
    let mut rep_split = StreamSplitter::<1024>::report();
    let pdu = [
        8u8, 0x10, 0x07, 0x00, 0x00, 0x02, 0x04, 0x00, 0x00, 0x01, 0xF4,
    ];

    let mut frames = 0u64;
    let mut lines = 0u64;
    let mut readings = 0u64;
    let mut tcp_frames = 0u64;
    let mut report_frames = 0u64;

    let before = allocations();
    in_chunks(&teensy, &chunks, |c| teensy_dec.feed(c, |_| frames += 1));
    in_chunks(&text, &chunks, |c| text_dec.feed(c, |_| lines += 1));
    in_chunks(&scale, &chunks, |c| {
        scale_dec.feed(c, |l| {
            readings += u64::from(matches!(l, ScaleLine::Reading(_)))
        })
    });
    in_chunks(&tcp, &chunks, |c| {
        cmd_split.feed(c, |f| {
            if let Ok(f) = f {
                let frame = Frame::new_checked(f).unwrap();
                let req = Request::parse(&frame).unwrap();
                let mut out = [0u8; 64];
                black_box(req.emit(frame.header(), &mut out).unwrap());
                let reply = Reply::ok(ReplyBody::Ack {
                    register: req.register(),
                });
                black_box(reply.emit(frame.header(), &mut out).unwrap());
                black_box(RtuRequest::parse(&pdu).unwrap());
                tcp_frames += 1;
            }
        })
    });
    in_chunks(&reports, &chunks, |c| {
        rep_split.feed(c, |f| {
            if let Ok(f) = f {
                black_box(RealReport::parse(&RealReportView::new_checked(f).unwrap()).unwrap());
                report_frames += 1;
            }
        })
    });
    black_box(parse_line(b"US,-00012.30  g"));
    black_box(TeensyFrame::from_bytes(&teensy[..17]).unwrap());
    let after = allocations();
    assert_eq!(after - before, 0, "allocations while decoding");

    assert!(frames > 19_000, "{frames}");
    assert_eq!(lines, 20_000);
    assert!(readings >= 20_000, "{readings}");
    assert_eq!((tcp_frames, report_frames), (2_000, 2_000));
}

/// Feed `input` to `feed` in chunks of the given sizes, cycling.
fn in_chunks(input: &[u8], sizes: &[usize], mut feed: impl FnMut(&[u8])) {
    let mut rest = input;
    let mut k = 0;
    while !rest.is_empty() {
        let n = sizes[k % sizes.len()].min(rest.len());
        feed(&rest[..n]);
        rest = &rest[n..];
        k += 1;
    }
}
