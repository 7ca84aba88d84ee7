//! The project's one random number generator: xoshiro256++ seeded through SplitMix64.
//!
//! Written here rather than taken from a crate so that a seed means the same stream forever:
//! "same seed, same data, identical weight file" must survive dependency upgrades.
//!
//! [`splitmix64`] is the one SplitMix64 step of the crate (it seeds [`Rng`] and mixes seeds);
//! [`mix_seed`] derives a per-item seed (one pour of an evaluation, one pour of a collection)
//! from an experiment's seed, so an item's numbers do not depend on which other items run.

/// The SplitMix64 increment (2^64 / golden ratio).
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// One SplitMix64 step (Steele, Lea and Flood): the output for state `z`, whose next state is
/// `z + GOLDEN_GAMMA`. A bijection of `u64` that scatters nearby inputs.
#[inline]
pub fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(GOLDEN_GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed for one item of an experiment: `seed` salted with `domain` (one constant per kind
/// of experiment, so two experiments with the same seed draw different worlds), then each of
/// `parts` (the item's coordinates) folded in by xor and a [`splitmix64`] step.
pub fn mix_seed(seed: u64, domain: u64, parts: &[u64]) -> u64 {
    parts
        .iter()
        .fold(splitmix64(seed ^ domain), |h, &v| splitmix64(h ^ v))
}

/// xoshiro256++ (Blackman and Vigna), 256 bits of state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator whose whole stream is a function of `seed`.
    pub fn seed_from_u64(seed: u64) -> Self {
        // Four consecutive SplitMix64 outputs from state `seed`.
        Rng {
            s: std::array::from_fn(|i| {
                splitmix64(seed.wrapping_add(GOLDEN_GAMMA.wrapping_mul(i as u64)))
            }),
        }
    }

    /// A new generator for a named sub-stream, so that adding draws in one part of a program
    /// does not shift the numbers another part sees.
    pub fn fork(&mut self, stream: u64) -> Rng {
        Rng::seed_from_u64(self.next_u64() ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03))
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = (s[0].wrapping_add(s[3])).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)` with 24 bits of precision.
    #[inline]
    pub fn uniform_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Uniform in `[0, 1)` with 53 bits of precision.
    #[inline]
    pub fn uniform_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in `0..n` (Lemire's multiply-shift; the bias is below 2^-32 for the
    /// sizes used here). `n` must be positive.
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// Uniform integer in `lo..=hi`.
    #[inline]
    pub fn range_inclusive(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.below(hi - lo + 1)
    }

    /// Standard normal draw (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform_f64();
        let u2 = self.uniform_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Fisher-Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_uniform_in_range() {
        let mut a = Rng::seed_from_u64(42);
        let mut b = Rng::seed_from_u64(42);
        for _ in 0..1000 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut c = Rng::seed_from_u64(43);
        assert_ne!(a.next_u64(), c.next_u64());
        let mut hist = [0usize; 10];
        for _ in 0..100_000 {
            let u = a.uniform_f32();
            assert!((0.0..1.0).contains(&u));
            hist[a.below(10)] += 1;
        }
        for h in hist {
            assert!((9_000..11_000).contains(&h), "bucket count {h}");
        }
    }
}
