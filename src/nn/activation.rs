//! Elementwise layers: ReLU and (inverted) dropout, each forward beside its backward.

/// In place: `x = max(x, 0)`.
#[inline]
pub fn relu_forward(x: &mut [f32]) {
    for v in x {
        // Not `v.max(0.0)`: that turns NaN into 0 and would hide a broken input or weight
        // from the controller's finiteness check. NaN stays NaN, as in PyTorch.
        if *v < 0.0 {
            *v = 0.0;
        }
    }
}

/// `d *= [y > 0]`, where `y` is the ReLU's output (kept by the forward pass).
#[inline]
pub fn relu_backward(d: &mut [f32], y: &[f32]) {
    for (g, y) in d.iter_mut().zip(y) {
        if *y <= 0.0 {
            *g = 0.0;
        }
    }
}

/// Inverted dropout: `x *= mask`, where `mask` holds `0` for dropped units and `1 / (1 - p)`
/// for kept ones (drawn by the caller, so training stays reproducible from one seed). At
/// inference dropout is the identity and this is not called.
#[inline]
pub fn dropout_forward(x: &mut [f32], mask: &[f32]) {
    for (v, m) in x.iter_mut().zip(mask) {
        *v *= *m;
    }
}

/// Backward of [`dropout_forward`]: `d *= mask`.
#[inline]
pub fn dropout_backward(d: &mut [f32], mask: &[f32]) {
    dropout_forward(d, mask)
}

/// Fills a dropout mask for probability `p` from a source of random 64-bit words, using each
/// word's four 16-bit lanes as four uniform draws (the resolution of `p` is 1/65536): the mask
/// of a training step has a million entries, and one generator call per entry was a tenth of the
/// epoch.
pub fn fill_dropout_mask(mask: &mut [f32], p: f32, mut next_u64: impl FnMut() -> u64) {
    let keep = 1.0 / (1.0 - p);
    let threshold = (p.clamp(0.0, 1.0) * 65536.0) as u32;
    for chunk in mask.chunks_mut(4) {
        let mut bits = next_u64();
        for m in chunk {
            *m = if ((bits & 0xFFFF) as u32) < threshold {
                0.0
            } else {
                keep
            };
            bits >>= 16;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::testing::{assert_close, finite_diff, SmallRng};

    #[test]
    fn relu_keeps_nan_so_a_broken_input_is_seen() {
        let mut x = [-1.0, 0.5, f32::NAN, -0.0];
        relu_forward(&mut x);
        assert_eq!(x[0], 0.0);
        assert_eq!(x[1], 0.5);
        assert!(x[2].is_nan());
    }

    #[test]
    fn relu_backward_matches_finite_differences() {
        let mut rng = SmallRng(3);
        // Keep inputs away from the kink, where finite differences are meaningless.
        let x: Vec<f32> = rng
            .vec(32)
            .into_iter()
            .map(|v| if v.abs() < 0.05 { 0.3 } else { v })
            .collect();
        let c = rng.vec(32);
        let loss = |x: &[f32]| -> f64 {
            let mut y = x.to_vec();
            relu_forward(&mut y);
            y.iter().zip(&c).map(|(a, b)| (*a * *b) as f64).sum()
        };
        let mut y = x.clone();
        relu_forward(&mut y);
        let mut d = c.clone();
        relu_backward(&mut d, &y);
        assert_close(&d, &finite_diff(&x, loss), 1e-3);
    }

    #[test]
    fn dropout_mask_keeps_expectation_and_backward_matches() {
        let mut rng = SmallRng(5);
        let mut mask = vec![0.0; 100_000];
        fill_dropout_mask(&mut mask, 0.05, || rng.next_u64());
        let dropped = mask.iter().filter(|m| **m == 0.0).count() as f64 / 1e5;
        assert!((dropped - 0.05).abs() < 0.005, "dropped fraction {dropped}");
        let mean: f64 = mask.iter().map(|m| *m as f64).sum::<f64>() / 1e5;
        assert!((mean - 1.0).abs() < 0.01, "mean scale {mean}");

        let m = &mask[..16];
        let x = rng.vec(16);
        let c = rng.vec(16);
        let loss = |x: &[f32]| -> f64 {
            let mut y = x.to_vec();
            dropout_forward(&mut y, m);
            y.iter().zip(&c).map(|(a, b)| (*a * *b) as f64).sum()
        };
        let mut d = c.clone();
        dropout_backward(&mut d, m);
        assert_close(&d, &finite_diff(&x, loss), 1e-3);
    }
}
