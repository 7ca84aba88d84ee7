//! Softmax over classes and the cross-entropy loss on logits, forward beside backward.
//!
//! Buffers are sample-major like the layers' (`[batch, classes]`). Both subtract each row's
//! largest logit first, so that no logit a network can produce overflows `exp`.

/// In place: each row of `classes` logits becomes its softmax probabilities. A row holding a
/// NaN becomes all NaN (the caller's finiteness check sees it), never a confident class.
#[inline]
pub fn softmax_rows(x: &mut [f32], classes: usize) {
    for row in x.chunks_exact_mut(classes) {
        let max = row.iter().fold(f32::NEG_INFINITY, |m, v| m.max(*v));
        let mut sum = 0.0f32;
        for v in row.iter_mut() {
            *v = (*v - max).exp();
            sum += *v;
        }
        let inv = 1.0 / sum;
        for v in row.iter_mut() {
            *v *= inv;
        }
        if row.iter().any(|v| v.is_nan()) || max.is_nan() {
            row.fill(f32::NAN);
        }
    }
}

/// Mean cross entropy of `logits` (`[batch, classes]`) against class indices `labels`; when
/// `dlogits` is given, writes the gradient of that mean with respect to the logits into it
/// (`(softmax - onehot) / batch`, PyTorch's `F.cross_entropy` with `reduction='mean'`).
///
/// # Panics
/// When a label is not below `classes` or a buffer is shorter than `batch * classes`.
#[track_caller]
pub fn cross_entropy(
    logits: &[f32],
    labels: &[usize],
    classes: usize,
    dlogits: Option<&mut [f32]>,
) -> f64 {
    let batch = labels.len();
    assert!(
        logits.len() >= batch * classes,
        "logits shorter than batch x classes"
    );
    assert!(labels.iter().all(|l| *l < classes), "label out of range");
    let mut total = 0.0f64;
    let mut grad = dlogits;
    for (b, (row, &label)) in logits.chunks_exact(classes).zip(labels).enumerate() {
        let max = row.iter().fold(f32::NEG_INFINITY, |m, v| m.max(*v));
        let sum: f64 = row.iter().map(|v| f64::from(*v - max).exp()).sum();
        let log_sum = sum.ln() + f64::from(max);
        total += log_sum - f64::from(row[label]);
        if let Some(g) = grad.as_deref_mut() {
            let scale = 1.0 / batch as f64;
            let g = &mut g[b * classes..(b + 1) * classes];
            for (k, (g, v)) in g.iter_mut().zip(row).enumerate() {
                let p = (f64::from(*v) - log_sum).exp();
                let onehot = if k == label { 1.0 } else { 0.0 };
                *g = ((p - onehot) * scale) as f32;
            }
        }
    }
    if batch == 0 {
        0.0
    } else {
        total / batch as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::testing::{assert_close, finite_diff, SmallRng};

    #[test]
    fn softmax_rows_sum_to_one_and_survive_huge_logits() {
        let mut x = vec![1.0, 2.0, 3.0, 1000.0, 1000.0, -1000.0];
        softmax_rows(&mut x, 3);
        assert!((x[..3].iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(x[2] > x[1] && x[1] > x[0]);
        assert_close(&x[3..], &[0.5, 0.5, 0.0], 1e-6);
        let mut bad = vec![0.0, f32::NAN, 1.0];
        softmax_rows(&mut bad, 3);
        assert!(bad.iter().all(|v| v.is_nan()), "{bad:?}");
    }

    #[test]
    fn cross_entropy_matches_its_definition_and_finite_differences() {
        let mut rng = SmallRng(21);
        let (batch, classes) = (4, 5);
        let logits: Vec<f32> = rng.vec(batch * classes).iter().map(|v| 3.0 * v).collect();
        let labels = [0, 4, 2, 2];
        let mut probs = logits.clone();
        softmax_rows(&mut probs, classes);
        let by_hand: f64 = labels
            .iter()
            .enumerate()
            .map(|(b, &l)| -f64::from(probs[b * classes + l]).ln())
            .sum::<f64>()
            / batch as f64;
        let mut grad = vec![0.0; batch * classes];
        let loss = cross_entropy(&logits, &labels, classes, Some(&mut grad));
        assert!((loss - by_hand).abs() < 1e-5, "{loss} vs {by_hand}");
        let numeric = finite_diff(&logits, |z| cross_entropy(z, &labels, classes, None));
        assert_close(&grad, &numeric, 1e-3);
    }
}
