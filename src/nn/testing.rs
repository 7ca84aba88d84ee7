//! Test helpers shared by the layer tests: a tiny seeded RNG, tolerant comparison and central
//! finite differences. Compiled only for tests.

/// SplitMix64: enough randomness for test inputs, reproducible everywhere.
pub struct SmallRng(pub u64);

impl SmallRng {
    pub fn next_u64(&mut self) -> u64 {
        let out = crate::rng::splitmix64(self.0);
        self.0 = self.0.wrapping_add(crate::rng::GOLDEN_GAMMA);
        out
    }
    pub fn next_f32(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    pub fn vec(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.next_f32()).collect()
    }
}

/// Asserts `|a - b| <= tol * max(1, |b|)` elementwise, naming the first index that fails.
#[track_caller]
pub fn assert_close(actual: &[f32], expected: &[f32], tol: f32) {
    assert_eq!(actual.len(), expected.len(), "length differs");
    for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
        let scale = e.abs().max(1.0);
        assert!(
            (a - e).abs() <= tol * scale,
            "index {i}: got {a}, expected {e} (tolerance {tol})"
        );
    }
}

/// Central finite differences of a scalar function with respect to every entry of `params`.
pub fn finite_diff(params: &[f32], f: impl Fn(&[f32]) -> f64) -> Vec<f32> {
    let eps = 2e-3f32;
    let mut p = params.to_vec();
    (0..params.len())
        .map(|i| {
            let orig = p[i];
            p[i] = orig + eps;
            let up = f(&p);
            p[i] = orig - eps;
            let down = f(&p);
            p[i] = orig;
            ((up - down) / (2.0 * eps as f64)) as f32
        })
        .collect()
}
