//! What a classifier reads from a closing, and its standardization: one definition for the
//! trainer, the evaluator and the live predictor.
//!
//! A closing is `samples` rows of the 10 electrodes, sample-major (row `k` holds e0..e9 of
//! sample `k`, as `capacitance.csv`), so feature `k * 10 + e` is electrode `e` at sample `k`.
//! SLURP appends the time gradient of each electrode in the same layout.

use crate::dataset::ELECTRODES;
use serde::{Deserialize, Serialize};

/// The features a network reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputFeatures {
    /// The counts `f` (RoboCAP: 200 x 10 = 2000 values).
    Values,
    /// `[f, f']`: the counts, then their time gradient per electrode (SLURP: 4000 values).
    ValuesAndGradient,
}

impl InputFeatures {
    /// Number of features for a closing of `samples` rows.
    pub fn len(self, samples: usize) -> usize {
        match self {
            InputFeatures::Values => samples * ELECTRODES,
            InputFeatures::ValuesAndGradient => 2 * samples * ELECTRODES,
        }
    }

    /// Writes the features of `rows` into `out` (exactly [`len`](Self::len) long).
    /// Allocates nothing.
    ///
    /// # Panics
    /// When `out` has another length.
    #[track_caller]
    pub fn write(self, rows: &[[f32; ELECTRODES]], out: &mut [f32]) {
        let n = rows.len() * ELECTRODES;
        assert_eq!(out.len(), self.len(rows.len()), "feature buffer length");
        for (dst, row) in out[..n].chunks_exact_mut(ELECTRODES).zip(rows) {
            dst.copy_from_slice(row);
        }
        if self == InputFeatures::ValuesAndGradient {
            time_gradient(rows, &mut out[n..]);
        }
    }
}

/// Gradient along time of each electrode, in counts per sample, as `numpy.gradient`: central
/// differences inside, one-sided at both ends (zero for a single sample). `out` is sample-major
/// like `rows`.
pub fn time_gradient(rows: &[[f32; ELECTRODES]], out: &mut [f32]) {
    let n = rows.len();
    for k in 0..n {
        let dst = &mut out[k * ELECTRODES..(k + 1) * ELECTRODES];
        let (lo, hi, span) = match (k, n) {
            (_, 1) => (0, 0, 1.0),
            (0, _) => (0, 1, 1.0),
            (k, n) if k == n - 1 => (k - 1, k, 1.0),
            (k, _) => (k - 1, k + 1, 2.0),
        };
        for e in 0..ELECTRODES {
            dst[e] = (rows[hi][e] - rows[lo][e]) / span;
        }
    }
}

/// How the means and standard deviations were pooled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StandardizationScope {
    /// One mean and std per feature (per electrode and sample): the shape of the closing curve
    /// is kept relative to the training closings at the same moment.
    PerFeature,
    /// One mean and std per electrode (and per half of `[f, f']`), pooled over samples: every
    /// sample of an electrode is scaled alike.
    PerElectrode,
}

/// `(x - mean) / std`, one pair per feature (pooled values repeated when the scope is
/// per electrode, so that applying it is the same loop either way).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardization {
    /// How the constants were fitted.
    pub scope: StandardizationScope,
    /// Mean of each feature over the training closings.
    pub mean: Vec<f32>,
    /// Standard deviation of each feature (never zero: a feature that never varied in training
    /// gets 1, so it is centred, not blown up).
    pub std: Vec<f32>,
}

impl Standardization {
    /// Fits on `features` (`n` closings of `width` features each, back to back), `width` being
    /// a multiple of [`ELECTRODES`].
    pub fn fit(features: &[f32], width: usize, scope: StandardizationScope) -> Self {
        let n = features.len().checked_div(width).unwrap_or(0);
        let group_of = |j: usize| match scope {
            StandardizationScope::PerFeature => j,
            // Electrode e of the values and of the gradient are separate groups.
            StandardizationScope::PerElectrode => {
                let half = if width % (2 * ELECTRODES) == 0 && j >= width / 2 {
                    1
                } else {
                    0
                };
                half * ELECTRODES + j % ELECTRODES
            }
        };
        let groups = (0..width).map(group_of).max().map_or(0, |g| g + 1);
        let (mut sum, mut sq, mut count) = (
            vec![0.0f64; groups],
            vec![0.0f64; groups],
            vec![0usize; groups],
        );
        for row in features.chunks_exact(width.max(1)).take(n) {
            for (j, v) in row.iter().enumerate() {
                let g = group_of(j);
                sum[g] += f64::from(*v);
                count[g] += 1;
            }
        }
        let mean: Vec<f64> = sum
            .iter()
            .zip(&count)
            .map(|(s, c)| if *c == 0 { 0.0 } else { s / *c as f64 })
            .collect();
        for row in features.chunks_exact(width.max(1)).take(n) {
            for (j, v) in row.iter().enumerate() {
                let g = group_of(j);
                sq[g] += (f64::from(*v) - mean[g]).powi(2);
            }
        }
        let std: Vec<f64> = sq
            .iter()
            .zip(&count)
            .map(|(s, c)| {
                let sd = if *c == 0 { 0.0 } else { (s / *c as f64).sqrt() };
                if sd < 1e-3 {
                    1.0
                } else {
                    sd
                }
            })
            .collect();
        Standardization {
            scope,
            mean: (0..width).map(|j| mean[group_of(j)] as f32).collect(),
            std: (0..width).map(|j| std[group_of(j)] as f32).collect(),
        }
    }

    /// Number of features.
    pub fn len(&self) -> usize {
        self.mean.len()
    }

    /// Whether it standardizes nothing.
    pub fn is_empty(&self) -> bool {
        self.mean.is_empty()
    }

    /// In place on one or more closings' features back to back. Allocates nothing.
    #[inline]
    pub fn apply(&self, x: &mut [f32]) {
        let width = self.mean.len();
        for row in x.chunks_exact_mut(width) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / s;
            }
        }
    }

    /// Checks lengths and values; the error names the field.
    pub fn validate(&self, features: usize) -> Result<(), StandardizationError> {
        if self.mean.len() != features || self.std.len() != features {
            return Err(StandardizationError::Length {
                means: self.mean.len(),
                stds: self.std.len(),
                features,
            });
        }
        if let Some(index) = self.mean.iter().position(|v| !v.is_finite()) {
            return Err(StandardizationError::Mean {
                index,
                value: self.mean[index],
            });
        }
        if let Some(index) = self.std.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(StandardizationError::Std {
                index,
                value: self.std[index],
            });
        }
        Ok(())
    }
}

/// What is wrong with a card's `normalization` ([`Standardization::validate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StandardizationError {
    /// Not one mean and one standard deviation per input feature.
    #[error(
        "normalization has {means} means and {stds} stds, expected {features} each (one per input feature)"
    )]
    Length {
        /// Means given.
        means: usize,
        /// Standard deviations given.
        stds: usize,
        /// Input features of the network.
        features: usize,
    },
    /// A mean is NaN or infinite.
    #[error("normalization.mean[{index}] is {value}, not finite")]
    Mean {
        /// Index of the feature.
        index: usize,
        /// The mean given.
        value: f32,
    },
    /// A standard deviation is not finite and positive.
    #[error("normalization.std[{index}] is {value}, must be finite and positive")]
    Std {
        /// Index of the feature.
        index: usize,
        /// The standard deviation given.
        value: f32,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(n: usize) -> Vec<[f32; ELECTRODES]> {
        (0..n)
            .map(|k| std::array::from_fn(|e| (k * k) as f32 + 100.0 * e as f32))
            .collect()
    }

    #[test]
    fn gradient_is_numpy_gradient() {
        let r = rows(4); // electrode e: k^2 + 100 e -> numpy.gradient [1, 2, 4, 5]
        let mut g = vec![0.0; 4 * ELECTRODES];
        time_gradient(&r, &mut g);
        for e in 0..ELECTRODES {
            let col: Vec<f32> = (0..4).map(|k| g[k * ELECTRODES + e]).collect();
            assert_eq!(col, [1.0, 2.0, 4.0, 5.0]);
        }
        let mut f = vec![0.0; InputFeatures::ValuesAndGradient.len(4)];
        InputFeatures::ValuesAndGradient.write(&r, &mut f);
        assert_eq!(f[ELECTRODES + 3], r[1][3]);
        assert_eq!(&f[4 * ELECTRODES..], &g[..]);
    }

    #[test]
    fn standardization_centres_and_scales_in_both_scopes() {
        let n = 3;
        let a = rows(n);
        let b: Vec<_> = a.iter().map(|r| r.map(|v| v * 2.0 + 1.0)).collect();
        let width = InputFeatures::ValuesAndGradient.len(n);
        let mut x = vec![0.0; 2 * width];
        InputFeatures::ValuesAndGradient.write(&a, &mut x[..width]);
        InputFeatures::ValuesAndGradient.write(&b, &mut x[width..]);
        for scope in [
            StandardizationScope::PerFeature,
            StandardizationScope::PerElectrode,
        ] {
            let s = Standardization::fit(&x, width, scope);
            assert!(s.validate(width).is_ok());
            let mut z = x.clone();
            s.apply(&mut z);
            let mean: f32 = z.iter().sum::<f32>() / z.len() as f32;
            assert!(mean.abs() < 1e-4, "{scope:?}: mean {mean}");
            if scope == StandardizationScope::PerElectrode {
                // Electrode 3 pools its samples: one constant for all of them.
                assert_eq!(s.mean[3], s.mean[ELECTRODES + 3]);
                // ... but the gradient half has its own.
                assert_ne!(s.mean[3], s.mean[width / 2 + 3]);
            } else {
                // Per feature every feature of two closings becomes -1 and +1.
                assert!(z
                    .iter()
                    .all(|v| (v.abs() - 1.0).abs() < 1e-4 || v.abs() < 1e-4));
            }
        }
        let constant = Standardization::fit(&[5.0; 20], 10, StandardizationScope::PerFeature);
        assert_eq!(constant.std, vec![1.0; 10]);
        assert!(constant
            .validate(11)
            .unwrap_err()
            .to_string()
            .contains("expected 11"));
    }
}
