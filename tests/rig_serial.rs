//! The rig's serial devices end to end: ptys opened by path with serialport, bytes decoded by
//! `robocap::proto`'s decoders.

mod rig_support;

use std::time::Duration;

use rig_support::*;
use robocap::proto::scale::{NotReading, ScaleFormat, ScaleLine, HX711_BAUD};
use robocap::rig::{Device, RigConfig};

#[test]
fn both_teensys_stream_100_hz_frames_with_their_own_clocks() {
    let rig = start(RigConfig::default());
    let reads: Vec<(Vec<u8>, u64)> = std::thread::scope(|scope| {
        let readers: Vec<_> = (0..2)
            .map(|jaw| {
                let rig = &rig;
                scope.spawn(move || {
                    let mut port = open_serial(rig.teensy_path(jaw), 115_200);
                    let (bytes, err, steps) =
                        read_counting_steps(rig, &mut *port, Duration::from_secs(1));
                    assert!(err.is_none(), "teensy{jaw}: {err:?}");
                    (bytes, steps)
                })
            })
            .collect();
        readers.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let bytes: Vec<&Vec<u8>> = reads.iter().map(|(b, _)| b).collect();
    let mut first_micros = Vec::new();
    for (jaw, (b, steps)) in reads.iter().enumerate() {
        let (frames, dec) = decode_teensy(b);
        let n = frames.len();
        // One frame per 10 world steps; the world keeps real time (1000 steps a second) on
        // any machine that is not starved.
        assert!(*steps >= 500, "the world ran {steps} ms in 1 s");
        assert!(
            n.abs_diff(*steps as usize / 10) <= 3,
            "teensy{jaw}: {n} frames while the world ran {steps} ms"
        );
        let s = dec.stats();
        assert_eq!(s.candidates_rejected, 0, "teensy{jaw}: {s:?}");
        assert!(
            s.bytes_dropped <= 17,
            "teensy{jaw}: at most a partial first frame: {s:?}"
        );
        for w in frames.windows(2) {
            let step = w[1].micros.wrapping_sub(w[0].micros);
            assert!(
                (9_850..=10_150).contains(&step),
                "teensy{jaw}: micros step {step} us"
            );
        }
        for f in &frames {
            for &c in &f.counts {
                assert!((100..60_000).contains(&c), "teensy{jaw}: count {c}");
            }
        }
        // Electrode noise: the counts are not frozen.
        let distinct: std::collections::BTreeSet<u16> =
            frames.iter().map(|f| f.counts[0]).collect();
        assert!(distinct.len() > 1, "teensy{jaw}: e0 never changes");
        first_micros.push(frames[0].micros);
    }
    // Two boards, two clocks: their micros() are far apart (seeded boot offsets).
    assert!(
        first_micros[0].abs_diff(first_micros[1]) > 20_000,
        "{first_micros:?}"
    );
    let c = rig.link_stats(Device::Teensy0);
    assert_eq!(c.units, c.bytes / 17);
    assert!(c.written_bytes >= bytes[0].len() as u64);
    rig.stop().unwrap();
}

#[test]
fn scale_greets_then_prints_grams_at_10_hz() {
    let rig = start(RigConfig::default());
    let truth = rig.truth();
    let mut port = open_serial(rig.scale_path(), HX711_BAUD);
    // The board resets when the port opens: 0.2 s of silence, then banner and readings.
    let (bytes, err, steps) = read_counting_steps(&rig, &mut *port, Duration::from_millis(1700));
    assert!(steps >= 850, "the world ran {steps} ms in 1.7 s");
    assert!(err.is_none(), "{err:?}");
    let (lines, dec) = decode_scale(&bytes);
    assert_eq!(
        lines.first(),
        Some(&ScaleLine::Other(NotReading::Banner)),
        "the banner comes first: {:?}",
        String::from_utf8_lossy(&bytes)
    );
    let readings: Vec<f64> = lines
        .iter()
        .filter_map(|l| match l {
            ScaleLine::Reading(r) => {
                assert_eq!(r.format, ScaleFormat::Hx711);
                Some(r.grams)
            }
            _ => None,
        })
        .collect();
    // One reading per 100 world steps, after 0.2 s of boot.
    let expected = (steps as usize).saturating_sub(200) / 100;
    assert!(
        readings.len().abs_diff(expected) <= 2,
        "{} readings while the world ran {steps} ms (boot 200 ms)",
        readings.len()
    );
    assert_eq!(
        dec.stats().not_readings,
        1,
        "only the banner is not a reading"
    );
    // Nothing poured yet: the tared scale reads about zero.
    assert!(truth.poured_g.abs() < 1e-9);
    for g in &readings {
        assert!(g.abs() < 5.0, "reading {g} g with nothing poured");
    }
    drop(port);
    // Reopening the port resets the board: silence while it boots, then the banner again.
    std::thread::sleep(Duration::from_millis(20));
    let mut port = open_serial(rig.scale_path(), HX711_BAUD);
    let (bytes, _) = read_for(&mut *port, Duration::from_millis(500));
    assert!(
        bytes.starts_with(b"Initializing the scale\r\ngrams:"),
        "{:?}",
        String::from_utf8_lossy(&bytes)
    );
    assert_eq!(rig.link_stats(Device::Scale).opens, 2);
    rig.stop().unwrap();
}

#[test]
fn stop_removes_the_symlinks_and_rigs_run_side_by_side() {
    let a = start(RigConfig::default());
    let b = start(RigConfig::default());
    assert_ne!(a.teensy_path(0), b.teensy_path(0));
    assert_ne!(a.command_addr(), b.command_addr());
    let pty = a.teensy_pty(0).expect("a live pty");
    assert_eq!(std::fs::read_link(a.teensy_path(0)).unwrap(), pty);
    let dir = a.link_dir().to_owned();
    let paths = [a.teensy_path(0).to_owned(), a.scale_path().to_owned()];
    a.stop().unwrap();
    for p in &paths {
        assert!(
            std::fs::symlink_metadata(p).is_err(),
            "{} left behind",
            p.display()
        );
    }
    assert!(!dir.exists(), "private folder left behind");
    assert!(b.teensy_path(1).exists());
    b.stop().unwrap();
}
