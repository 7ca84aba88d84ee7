//! Binary cross entropy on logits, weighted per sample, with its gradient.
//!
//! For a logit `z`, label `y` in {0, 1} and weight `w`:
//!
//! ```text
//! l(z, y) = max(z, 0) - z y + ln(1 + e^-|z|)        = -y ln σ(z) - (1 - y) ln(1 - σ(z))
//! dl/dz   = σ(z) - y
//! L       = Σ w_i l_i / Σ w_i,   dL/dz_i = w_i (σ(z_i) - y_i) / Σ w_i
//! ```
//! The first form never takes the exponential of a positive number, so it neither overflows
//! nor loses the loss to `ln(0)` for logits of any size (PyTorch's
//! `binary_cross_entropy_with_logits`).

use crate::bc::sigmoid;

/// Loss of one logit, stable for any `z`.
#[inline]
pub fn bce_with_logits(z: f32, y: f32) -> f64 {
    let z = f64::from(z);
    let y = f64::from(y);
    z.max(0.0) - z * y + (-z.abs()).exp().ln_1p()
}

/// Weighted mean BCE of `logits` against `labels`; when `dlogits` is given, writes the
/// gradient of that mean with respect to each logit into it.
///
/// # Panics
/// When the slices differ in length.
pub fn weighted_bce(
    logits: &[f32],
    labels: &[f32],
    weights: &[f32],
    dlogits: Option<&mut [f32]>,
) -> f64 {
    assert_eq!(logits.len(), labels.len(), "one label per logit");
    assert_eq!(logits.len(), weights.len(), "one weight per logit");
    let total: f64 = weights.iter().map(|w| f64::from(*w)).sum();
    if total <= 0.0 {
        if let Some(d) = dlogits {
            d.fill(0.0);
        }
        return 0.0;
    }
    let mut sum = 0.0;
    for ((z, y), w) in logits.iter().zip(labels).zip(weights) {
        sum += f64::from(*w) * bce_with_logits(*z, *y);
    }
    if let Some(d) = dlogits {
        assert_eq!(d.len(), logits.len(), "one gradient per logit");
        let inv = (1.0 / total) as f32;
        for (((g, z), y), w) in d.iter_mut().zip(logits).zip(labels).zip(weights) {
            *g = w * (sigmoid(*z) - y) * inv;
        }
    }
    sum / total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_textbook_form_and_stays_finite() {
        for &z in &[-3.0f32, -0.5, 0.0, 0.7, 4.0] {
            for &y in &[0.0f32, 1.0] {
                let p = 1.0 / (1.0 + (-(z as f64)).exp());
                let textbook = -(y as f64) * p.ln() - (1.0 - y as f64) * (1.0 - p).ln();
                assert!((bce_with_logits(z, y) - textbook).abs() < 1e-9);
            }
        }
        assert!((bce_with_logits(200.0, 0.0) - 200.0).abs() < 1e-9);
        assert!(bce_with_logits(-200.0, 0.0) < 1e-80);
        assert!((bce_with_logits(-200.0, 1.0) - 200.0).abs() < 1e-9);
    }
}
