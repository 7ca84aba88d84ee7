//! The virtual scale: the authors' HX711 sketch on an Arduino Uno (`hx711_scale.ino`), which
//! prints `Initializing the scale` at start and then `grams:<one decimal>\r\n` about every
//! 100 ms at 57600 baud. The lines are written by [`crate::proto::scale`] (one definition of
//! the format); this module adds what the sketch's hardware does wrong, seeded:
//!
//! * **Overload**: while the load cell is overloaded the HX711's ADC saturates at 2^23 - 1, and
//!   the sketch prints that divided by its calibration factor 395.74: [`OVERLOAD_G`].
//! * **Garbage lines**: with a probability per line, a line of noise instead of the reading —
//!   bytes of a wrong baud rate (outside printable ASCII) or a half-printed, malformed
//!   `grams:` line.
//!
//! The banner is the pty's greeting ([`super::pty`]): an Uno resets when its port is opened
//! and prints it again, so every reader sees it first.

use crate::proto::scale::{emit_hx711, emit_hx711_banner};
use crate::rng::Rng;

use super::link::Window;

/// The sketch's calibration factor (`scale.set_scale(395.74)`), counts per gram.
pub const COUNTS_PER_GRAM: f64 = 395.74;
/// What the sketch prints while the load cell is overloaded: the HX711's positive full scale
/// (2^23 - 1 counts) over the calibration factor (tare offset taken as 0), 21197.5 g.
pub const OVERLOAD_G: f64 = 8_388_607.0 / COUNTS_PER_GRAM;
/// Seconds between readings.
pub const PERIOD_S: f64 = 0.1;

/// The banner line, with its CR LF.
pub fn banner() -> Vec<u8> {
    let mut buf = [0u8; 64];
    let n = emit_hx711_banner(&mut buf).expect("the banner fits 64 bytes");
    buf[..n].to_vec()
}

/// The sketch's line printer with its faults.
pub struct ScaleDevice {
    rng: Rng,
    garbage_p: f64,
    overload: Vec<Window>,
}

impl ScaleDevice {
    /// A printer that replaces a line by garbage with probability `garbage_p` (drawing from
    /// `rng`) and prints the saturated reading inside each of `overload`.
    pub fn new(rng: Rng, garbage_p: f64, overload: Vec<Window>) -> Self {
        ScaleDevice {
            rng,
            garbage_p,
            overload,
        }
    }

    /// Whether the load cell is overloaded at `t_s`.
    pub fn overloaded(&self, t_s: f64) -> bool {
        self.overload.iter().any(|w| w.contains(t_s))
    }

    /// The line printed at `t_s` for a true reading of `grams`, into `out` (cleared first).
    pub fn line(&mut self, t_s: f64, grams: f64, out: &mut Vec<u8>) {
        out.clear();
        if self.garbage_p > 0.0 && self.rng.uniform_f64() < self.garbage_p {
            self.garbage(out);
            return;
        }
        let g = if self.overloaded(t_s) {
            OVERLOAD_G
        } else {
            grams
        };
        let mut buf = [0u8; 48];
        let n = emit_hx711(g, &mut buf).expect("an HX711 line fits 48 bytes");
        out.extend_from_slice(&buf[..n]);
    }

    fn garbage(&mut self, out: &mut Vec<u8>) {
        let len = self.rng.range_inclusive(6, 24);
        if self.rng.below(2) == 0 {
            // A wrong baud rate: high and control bytes, never a line end.
            for _ in 0..len {
                let b = loop {
                    let b = self.rng.below(256) as u8;
                    if !(0x20..0x80).contains(&b) && b != b'\r' && b != b'\n' {
                        break b;
                    }
                };
                out.push(b);
            }
        } else {
            // A reading cut and overwritten: `grams:` then digits mixed with punctuation,
            // always one character that no number has.
            out.extend_from_slice(b"grams:");
            const JUNK: &[u8] = b"0123456789.-#?@!*~";
            for i in 0..len {
                let c = if i == len / 2 {
                    b'#'
                } else {
                    JUNK[self.rng.below(JUNK.len())]
                };
                out.push(c);
            }
        }
        out.extend_from_slice(b"\r\n");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::scale::{parse_line, NotReading, ScaleLine};

    #[test]
    fn lines_parse_back_with_overload_and_garbage() {
        let mut dev = ScaleDevice::new(
            Rng::seed_from_u64(1),
            0.0,
            vec![Window {
                at_s: 1.0,
                for_s: 0.5,
            }],
        );
        let mut out = Vec::new();
        dev.line(0.5, 12.34, &mut out);
        assert_eq!(out, b"grams:12.3\r\n");
        dev.line(1.2, 12.34, &mut out);
        match parse_line(&out) {
            ScaleLine::Reading(r) => assert!((r.grams - OVERLOAD_G).abs() < 0.1, "{r:?}"),
            other => panic!("{other:?}"),
        }
        let mut dev = ScaleDevice::new(Rng::seed_from_u64(2), 1.0, Vec::new());
        for _ in 0..200 {
            dev.line(0.0, 5.0, &mut out);
            assert!(out.ends_with(b"\r\n"));
            let body = &out[..out.len() - 2];
            assert!(!body.contains(&b'\r') && !body.contains(&b'\n'));
            match parse_line(body) {
                ScaleLine::Other(NotReading::Garbage | NotReading::Malformed { .. }) => {}
                other => panic!(
                    "garbage parsed as {other:?}: {:?}",
                    String::from_utf8_lossy(&out)
                ),
            }
        }
        assert_eq!(banner(), b"Initializing the scale\r\n");
    }
}
