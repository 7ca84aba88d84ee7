//! A virtual Teensy LC: one jaw's five electrodes, sampled by the world 100 times a second and
//! sent as the authors' 17-byte frames ([`crate::proto::teensy::TeensyFrame`], the one
//! definition of the format) with the board's own `micros()`.
//!
//! The board's clock is its own: `micros()` counts from the board's power-up (a seeded offset
//! of 2-30 s before the rig started), runs a few ppm fast or slow (a seeded crystal error within
//! +-30 ppm) and carries a little jitter (seeded, sd 15 us, within +-60 us), so a reader cannot
//! align the two jaws by timestamp equality. It wraps at 2^32 us as the firmware's does.
//!
//! Electrode faults act on the counts before they are framed: a stuck electrode repeats the
//! count it read when the fault began; a saturated one reads 65535, `touchRead`'s overflow value.

use crate::proto::teensy::{TeensyFrame, FRAME_LEN};
use crate::rng::Rng;
use robocap_controller::JAW_ELECTRODES;

/// Value a saturated electrode reads (`touchRead` timing out).
pub const SATURATED: u16 = u16::MAX;

/// The board's `micros()` as a function of rig time.
#[derive(Debug, Clone)]
pub struct TeensyClock {
    boot_us: f64,
    rate: f64,
    rng: Rng,
}

impl TeensyClock {
    /// A clock drawn from `rng`: power-up 2-30 s before rig time 0, +-30 ppm.
    pub fn new(mut rng: Rng) -> Self {
        let boot_us = 2.0e6 + rng.uniform_f64() * 28.0e6;
        let ppm = (rng.uniform_f64() * 2.0 - 1.0) * 30.0;
        TeensyClock {
            boot_us,
            rate: 1.0 + ppm * 1e-6,
            rng,
        }
    }

    /// `micros()` at rig time `t_s`.
    pub fn micros(&mut self, t_s: f64) -> u32 {
        let jitter = (self.rng.normal() * 15.0).clamp(-60.0, 60.0);
        let us = self.boot_us + t_s * 1e6 * self.rate + jitter;
        (us.max(0.0).round() as u64 & 0xFFFF_FFFF) as u32
    }
}

/// One board: its clock and its electrodes' faults.
#[derive(Debug, Clone)]
pub struct TeensyDevice {
    clock: TeensyClock,
    stuck: [bool; JAW_ELECTRODES],
    saturated: [bool; JAW_ELECTRODES],
    frozen: [Option<u16>; JAW_ELECTRODES],
    faults_from_s: f64,
}

impl TeensyDevice {
    /// Board `jaw` (0: e0-e4, 1: e5-e9) with the electrode faults of `stuck` and `saturated`
    /// (global indices e0-e9; others are ignored), active from `from_s`.
    pub fn new(
        jaw: usize,
        clock: TeensyClock,
        stuck: &[usize],
        saturated: &[usize],
        from_s: f64,
    ) -> Self {
        let local = |list: &[usize]| -> [bool; JAW_ELECTRODES] {
            core::array::from_fn(|i| list.contains(&(jaw * JAW_ELECTRODES + i)))
        };
        TeensyDevice {
            clock,
            stuck: local(stuck),
            saturated: local(saturated),
            frozen: [None; JAW_ELECTRODES],
            faults_from_s: from_s,
        }
    }

    /// The frame of the sample taken at rig time `t_s` with the true `counts`.
    pub fn frame(&mut self, t_s: f64, counts: [u16; JAW_ELECTRODES]) -> [u8; FRAME_LEN] {
        let mut c = counts;
        if t_s >= self.faults_from_s {
            for (i, count) in c.iter_mut().enumerate() {
                if self.saturated[i] {
                    *count = SATURATED;
                } else if self.stuck[i] {
                    *count = *self.frozen[i].get_or_insert(*count);
                }
            }
        }
        TeensyFrame {
            counts: c,
            micros: self.clock.micros(t_s),
        }
        .to_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::teensy::TeensyDecoder;

    #[test]
    fn frames_decode_with_10_ms_steps_and_faults() {
        let clock = TeensyClock::new(Rng::seed_from_u64(5));
        let mut dev = TeensyDevice::new(1, clock, &[6], &[9, 2], 0.05);
        let mut dec = TeensyDecoder::default();
        let mut got = Vec::new();
        for k in 1..=20u32 {
            let t = k as f64 * 0.01;
            let bytes = dev.frame(t, [1000 + k as u16; 5]);
            dec.feed(&bytes, |d| got.push(d.frame));
        }
        // The decoder confirms the first frame by the second, so all 20 arrive but the last
        // may wait for a successor; at least 19.
        assert!(got.len() >= 19, "{}", got.len());
        for w in got.windows(2) {
            let step = w[1].micros.wrapping_sub(w[0].micros);
            assert!((9_800..=10_200).contains(&step), "step {step}");
        }
        for (k, f) in got.iter().enumerate() {
            let k = k as u16 + 1;
            assert_eq!(f.counts[0], 1000 + k);
            assert_eq!(f.counts[4], if k >= 5 { SATURATED } else { 1000 + k }, "e9");
            assert_eq!(
                f.counts[1],
                if k >= 5 { 1005 } else { 1000 + k },
                "e6 stuck at 0.05 s"
            );
            assert_eq!(f.counts[2], 1000 + k, "e2 is the other jaw's");
        }
    }
}
