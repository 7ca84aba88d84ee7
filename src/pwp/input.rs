//! The network input of one window, written once for the trainer and the predictor: raw counts
//! in, standardized values out, in the layout the card's [`InputReference`] says.
//!
//! * `Absolute` (the paper): `(count - mean[e]) / std[e]` for each of the window's samples.
//! * `Rest`: `(count - rest[e] - mean[e]) / std[e]` for each sample, then the resting level
//!   itself, `(rest[e] - levels.mean[e]) / levels.std[e]`, as ten more inputs. The relative
//!   counts say how the content moved since the cup stood still, free of the electrodes' own
//!   offsets; the resting level says how full the cup was (a fuller cup wets higher
//!   electrodes at rest), which the relative counts alone cannot: the same surface movement
//!   means more or fewer grams depending on it.

use super::card::{InputReference, Normalization, PwpCard};
use super::rest_level;
use crate::dataset::ELECTRODES;

/// Turns raw windows into network inputs. Allocates nothing after construction.
#[derive(Debug, Clone)]
pub struct InputEncoder {
    /// Subtracted from each electrode's count: the mean, plus the resting level when relative.
    offset: [f32; ELECTRODES],
    inv_std: [f32; ELECTRODES],
    /// The standardized resting level, when the model reads it.
    rest_inputs: Option<[f32; ELECTRODES]>,
    mean: [f32; ELECTRODES],
    levels: Option<([f32; ELECTRODES], [f32; ELECTRODES])>,
    window_len: usize,
}

/// The first [`ELECTRODES`] values of `v` (the card's validation guarantees there are that many).
fn array(v: &[f32]) -> [f32; ELECTRODES] {
    let mut a = [0.0; ELECTRODES];
    for (d, s) in a.iter_mut().zip(v) {
        *d = *s;
    }
    a
}

impl InputEncoder {
    /// The encoder of a card (its electrode count must be [`ELECTRODES`]; the card's
    /// validation guarantees the lengths).
    pub fn new(card: &PwpCard) -> Self {
        Self::from_parts(
            &card.kind.normalization,
            &card.kind.input_reference,
            card.window_samples * card.electrodes,
        )
    }

    /// The encoder of a normalization and reference (the trainer's, before a card exists).
    pub fn from_parts(norm: &Normalization, reference: &InputReference, window_len: usize) -> Self {
        let mean = array(&norm.mean);
        let levels = match reference {
            InputReference::Absolute => None,
            InputReference::Rest { levels } => {
                Some((array(&levels.mean), array(&levels.std).map(|s| 1.0 / s)))
            }
        };
        let mut enc = InputEncoder {
            offset: mean,
            inv_std: array(&norm.std).map(|s| 1.0 / s),
            rest_inputs: None,
            mean,
            levels,
            window_len,
        };
        if let Some((level_mean, _)) = enc.levels {
            // Until a pour's level is known, read as if it were the training pours' mean.
            enc.set_rest_level(&level_mean);
        }
        enc
    }

    /// Whether the resting level must be given ([`set_rest_level`](Self::set_rest_level))
    /// before the first window of a pour.
    pub fn needs_rest_level(&self) -> bool {
        self.levels.is_some()
    }

    /// Raw values per window.
    pub fn window_len(&self) -> usize {
        self.window_len
    }

    /// Network inputs per window.
    pub fn width(&self) -> usize {
        self.window_len
            + if self.needs_rest_level() {
                ELECTRODES
            } else {
                0
            }
    }

    /// Sets the resting level of the pour about to be read ([`rest_level`]); an absolute
    /// encoder ignores it.
    pub fn set_rest_level(&mut self, rest: &[f32]) {
        let Some((level_mean, level_inv_std)) = self.levels else {
            return;
        };
        let mut inputs = [0.0; ELECTRODES];
        for e in 0..ELECTRODES {
            self.offset[e] = self.mean[e] + rest[e];
            inputs[e] = (rest[e] - level_mean[e]) * level_inv_std[e];
        }
        self.rest_inputs = Some(inputs);
    }

    /// Sets the resting level from a pour's first window of raw counts.
    pub fn set_rest_from_window(&mut self, window: &[f32]) {
        if self.needs_rest_level() {
            self.set_rest_level(&rest_level(window));
        }
    }

    /// Writes the inputs of one raw window (`window_len` values, sample-major) into `dst`
    /// (`width` values).
    #[inline]
    pub fn encode(&self, window: &[f32], dst: &mut [f32]) {
        let (counts, rest) = dst.split_at_mut(self.window_len);
        for (d, s) in counts
            .chunks_exact_mut(ELECTRODES)
            .zip(window.chunks_exact(ELECTRODES))
        {
            for e in 0..ELECTRODES {
                d[e] = (s[e] - self.offset[e]) * self.inv_std[e];
            }
        }
        if let Some(r) = &self.rest_inputs {
            rest.copy_from_slice(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn norm(mean: f32, std: f32) -> Normalization {
        Normalization {
            mean: vec![mean; ELECTRODES],
            std: vec![std; ELECTRODES],
        }
    }

    #[test]
    fn absolute_inputs_are_the_standardized_counts() {
        let enc = InputEncoder::from_parts(&norm(600.0, 10.0), &InputReference::Absolute, 20);
        assert_eq!(enc.width(), 20);
        let window: Vec<f32> = (0..20).map(|i| 600.0 + i as f32).collect();
        let mut dst = [0.0; 20];
        enc.encode(&window, &mut dst);
        assert!((dst[13] - 1.3).abs() < 1e-6, "{}", dst[13]);
    }

    #[test]
    fn rest_inputs_are_relative_counts_followed_by_the_resting_level() {
        let reference = InputReference::Rest {
            levels: norm(700.0, 20.0),
        };
        let mut enc = InputEncoder::from_parts(&norm(5.0, 10.0), &reference, 20);
        assert!(enc.needs_rest_level());
        assert_eq!(enc.width(), 30);
        enc.set_rest_level(&[740.0; ELECTRODES]);
        let window = vec![765.0f32; 20];
        let mut dst = [0.0; 30];
        enc.encode(&window, &mut dst);
        // (765 - 740 - 5) / 10 for every count, (740 - 700) / 20 for every level.
        assert!(dst[..20].iter().all(|v| *v == 2.0), "{dst:?}");
        assert!(dst[20..].iter().all(|v| *v == 2.0), "{dst:?}");
    }
}
