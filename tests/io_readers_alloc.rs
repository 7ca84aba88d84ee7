//! Proof that a running reader thread allocates nothing per read: a counting global allocator
//! sees every allocation of every thread while a binary and a text Teensy reader, each on a
//! pty of this test, decode frames, lines and garbage and push samples into their rings.
//!
//! One `#[test]` only (see `pwp_forward_alloc.rs`): the counter is global, so another test's
//! thread or the harness could allocate inside the measured window.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use robocap::io::teensy_reader::{spawn_teensy_reader, TeensyFormat, TeensyReaderConfig};
use robocap::proto::teensy::TeensyFrame;
use serialport::{SerialPort as _, TTYPort};

mod counting_alloc;

use counting_alloc::allocations;

#[global_allocator]
static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;

fn pty() -> (TTYPort, PathBuf) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = PathBuf::from(slave.name().expect("slave name"));
    drop(slave);
    (master, path)
}

/// `n` binary frames from `micros`, a burst of garbage after every tenth.
fn binary_stream(n: u32, micros: u32) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..n {
        let f = TeensyFrame {
            counts: [0xFFFF, 0x00FF, 3000 + i as u16, 0xFF00, 4000],
            micros: micros + i * 10_000,
        };
        out.extend_from_slice(&f.to_bytes());
        if i % 10 == 9 {
            out.extend_from_slice(&[0xFF, 0xFF, 0x12, 0xFF, 0xFF, 0xFF, 0x00]);
        }
    }
    out
}

/// `n` text lines from `seq`, a rejected line after every tenth.
fn text_stream(n: u32, seq: u32) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..n {
        let s = seq + i;
        if s % 2 == 0 {
            out.extend_from_slice(format!("{s},{},1,2,3,4,{i}\r\n", s * 10_000).as_bytes());
        } else {
            out.extend_from_slice(format!("{},22,33,44,{i}\n", 11 + i).as_bytes());
        }
        if i % 10 == 9 {
            out.extend_from_slice(b"garbage,\xFF\n");
        }
    }
    out
}

/// Writes `bytes` in chunks of a frame or so, as a device would, pausing between them.
fn send(port: &mut TTYPort, bytes: &[u8]) {
    for chunk in bytes.chunks(24) {
        port.write_all(chunk).unwrap();
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// Polls `pred` until it holds or 3 s pass (allocates nothing).
fn wait(pred: impl Fn() -> bool) -> bool {
    let end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < end {
        if pred() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

#[test]
fn running_readers_allocate_nothing_per_read() {
    // The counter counts, on this thread and on another.
    let before = allocations();
    std::hint::black_box(vec![1u8; 10]);
    assert!(allocations() > before);
    let before = allocations();
    std::thread::spawn(|| std::hint::black_box(vec![1u8; 10]))
        .join()
        .unwrap();
    assert!(allocations() > before);

    let stop = Arc::new(AtomicBool::new(false));
    let (mut bin_dev, bin_path) = pty();
    let (mut txt_dev, txt_path) = pty();
    // Rings larger than the test's samples: pops are not needed, and a full ring is tested
    // in io_readers.rs.
    let (bp, mut bc) = rtrb::RingBuffer::new(4096);
    let (tp, mut tc) = rtrb::RingBuffer::new(4096);
    let bin = spawn_teensy_reader(TeensyReaderConfig::new(0, bin_path), bp, stop.clone()).unwrap();
    let mut cfg = TeensyReaderConfig::new(1, txt_path);
    cfg.format = TeensyFormat::Text;
    let txt = spawn_teensy_reader(cfg, tp, stop).unwrap();

    // Warm-up: first reads, first frames, first rejects (lazy statics, thread-locals).
    let (warm_bin, warm_txt) = (binary_stream(30, 1_000), text_stream(30, 0));
    let (bin_bytes, txt_bytes) = (binary_stream(300, 1_000_000), text_stream(300, 100));
    send(&mut bin_dev, &warm_bin);
    send(&mut txt_dev, &warm_txt);
    let (bs, ts) = (bin.stats().clone(), txt.stats().clone());
    // The frame after each burst is untrusted (proto::teensy: garbage between frames costs the
    // next one), so 28 of the 30 binary frames come through.
    assert!(wait(|| bs.frames.get() >= 28 && ts.frames.get() >= 30));
    for _ in 0..10 {
        let _ = bc.pop();
        let _ = tc.pop();
    }

    let (bin_frames, txt_frames) = (bs.frames.get(), ts.frames.get());
    let before = allocations();
    let pieces = |v: &Vec<u8>| v.len().div_ceil(20);
    let (bin_chunks, txt_chunks) = (
        bin_bytes.chunks(pieces(&bin_bytes)),
        txt_bytes.chunks(pieces(&txt_bytes)),
    );
    assert_eq!(bin_chunks.len(), txt_chunks.len());
    for (b, t) in bin_chunks.zip(txt_chunks) {
        send(&mut bin_dev, b);
        send(&mut txt_dev, t);
        let _ = bc.pop();
        let _ = tc.pop();
    }
    let arrived =
        wait(|| bs.frames.get() >= bin_frames + 270 && ts.frames.get() >= txt_frames + 300);
    // Idle reads (timeouts) are part of the path too.
    std::thread::sleep(Duration::from_millis(60));
    let allocated = allocations() - before;

    assert!(arrived, "binary {:?}, text {:?}", bs.counts(), ts.counts());
    assert_eq!(allocated, 0, "allocations while the readers ran");
    let (b, t) = (bin.stop_and_join(), txt.stop_and_join());
    assert!(b.counts.resyncs >= 30, "{b:?}");
    assert!(t.counts.lines_rejected >= 33, "{t:?}");
    assert_eq!(b.counts.ring_full + t.counts.ring_full, 0);
}
