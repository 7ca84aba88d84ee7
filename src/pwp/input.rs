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
use super::context::{InputContext, WindowContext};
use super::rest_level;
use crate::dataset::ELECTRODES;

/// Turns raw windows into network inputs. Allocates nothing after construction.
#[derive(Debug, Clone)]
pub struct InputEncoder {
    mean: [f32; ELECTRODES],
    inv_std: [f32; ELECTRODES],
    /// Whether counts are read relative to the pour's resting level.
    relative: bool,
    /// Mean and inverse std of the resting levels, when the model reads them as inputs.
    levels: Option<([f32; ELECTRODES], [f32; ELECTRODES])>,
    /// The resting level of the pour being read (zero for absolute counts).
    rest: [f32; ELECTRODES],
    context: InputContext,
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
            &card.kind.context,
            card.window_samples * card.electrodes,
        )
    }

    /// The encoder of a normalization, reference and context (the trainer's, before a card
    /// exists).
    pub fn from_parts(
        norm: &Normalization,
        reference: &InputReference,
        context: &InputContext,
        window_len: usize,
    ) -> Self {
        let (relative, levels) = match reference {
            InputReference::Absolute => (false, None),
            InputReference::Rest { levels } => (
                true,
                levels
                    .as_ref()
                    .map(|l| (array(&l.mean), array(&l.std).map(|s| 1.0 / s))),
            ),
        };
        InputEncoder {
            mean: array(&norm.mean),
            inv_std: array(&norm.std).map(|s| 1.0 / s),
            // Until a pour's level is known, read as if it were the training pours' mean (or,
            // without levels, as if the window were the level: the counts read 0 change).
            rest: levels.map_or([0.0; ELECTRODES], |(m, _)| m),
            relative,
            levels,
            context: *context,
            window_len,
        }
    }

    /// Whether the resting level must be given ([`set_rest_level`](Self::set_rest_level))
    /// before the first window of a pour.
    pub fn needs_rest_level(&self) -> bool {
        self.relative
    }

    /// What the network reads beyond the window.
    pub fn context(&self) -> &InputContext {
        &self.context
    }

    /// Raw values per window.
    pub fn window_len(&self) -> usize {
        self.window_len
    }

    /// Network inputs per window.
    pub fn width(&self) -> usize {
        self.window_len
            + if self.levels.is_some() { ELECTRODES } else { 0 }
            + self.context.extra_inputs()
    }

    /// Sets the resting level of the pour about to be read ([`rest_level`]); an absolute
    /// encoder ignores it.
    pub fn set_rest_level(&mut self, rest: &[f32]) {
        if self.relative {
            self.rest = array(rest);
        }
    }

    /// The resting level windows are read against (zero for absolute counts).
    pub fn rest(&self) -> &[f32; ELECTRODES] {
        &self.rest
    }

    /// Sets the resting level from a pour's first window of raw counts.
    pub fn set_rest_from_window(&mut self, window: &[f32]) {
        if self.needs_rest_level() {
            self.set_rest_level(&rest_level(window));
        }
    }

    /// Writes the inputs of one raw window (`window_len` values, sample-major) and its
    /// context into `dst` (`width` values), against the pour's resting level.
    #[inline]
    pub fn encode(&self, window: &[f32], ctx: &WindowContext, dst: &mut [f32]) {
        self.encode_at(window, &self.rest, ctx, dst);
    }

    /// [`encode`](Self::encode) against `rest` instead of the pour's level (the trainer's
    /// augmentation moves a pour's level).
    #[inline]
    pub fn encode_at(
        &self,
        window: &[f32],
        rest: &[f32; ELECTRODES],
        ctx: &WindowContext,
        dst: &mut [f32],
    ) {
        let rest = if self.relative {
            rest
        } else {
            &[0.0; ELECTRODES]
        };
        let mut offset = [0.0f32; ELECTRODES];
        for e in 0..ELECTRODES {
            offset[e] = self.mean[e] + rest[e];
        }
        let standardize = |d: &mut [f32], s: &[f32]| {
            for e in 0..ELECTRODES {
                d[e] = (s[e] - offset[e]) * self.inv_std[e];
            }
        };
        let (counts, mut tail) = dst.split_at_mut(self.window_len);
        for (d, s) in counts
            .chunks_exact_mut(ELECTRODES)
            .zip(window.chunks_exact(ELECTRODES))
        {
            standardize(d, s);
        }
        if let Some((level_mean, level_inv_std)) = &self.levels {
            let (levels, rest_of) = tail.split_at_mut(ELECTRODES);
            for e in 0..ELECTRODES {
                levels[e] = (rest[e] - level_mean[e]) * level_inv_std[e];
            }
            tail = rest_of;
        }
        if let Some(w) = self.context.wrist_deg {
            tail[0] = (ctx.wrist_deg - w.mean) / w.std;
            tail = &mut tail[1..];
        }
        if let Some(h) = self.context.history {
            for (d, s) in tail
                .chunks_exact_mut(ELECTRODES)
                .zip(ctx.history.iter().take(h.blocks))
            {
                standardize(d, s);
            }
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
        let enc = InputEncoder::from_parts(
            &norm(600.0, 10.0),
            &InputReference::Absolute,
            &InputContext::default(),
            20,
        );
        assert_eq!(enc.width(), 20);
        let window: Vec<f32> = (0..20).map(|i| 600.0 + i as f32).collect();
        let mut dst = [0.0; 20];
        enc.encode(
            &window,
            &WindowContext::at_rest(&[0.0; ELECTRODES]),
            &mut dst,
        );
        assert!((dst[13] - 1.3).abs() < 1e-6, "{}", dst[13]);
    }

    #[test]
    fn rest_inputs_are_relative_counts_followed_by_the_resting_level() {
        let reference = InputReference::Rest {
            levels: Some(norm(700.0, 20.0)),
        };
        let mut enc =
            InputEncoder::from_parts(&norm(5.0, 10.0), &reference, &InputContext::default(), 20);
        assert!(enc.needs_rest_level());
        assert_eq!(enc.width(), 30);
        enc.set_rest_level(&[740.0; ELECTRODES]);
        let window = vec![765.0f32; 20];
        let mut dst = [0.0; 30];
        enc.encode(
            &window,
            &WindowContext::at_rest(&[0.0; ELECTRODES]),
            &mut dst,
        );
        // (765 - 740 - 5) / 10 for every count, (740 - 700) / 20 for every level.
        assert!(dst[..20].iter().all(|v| *v == 2.0), "{dst:?}");
        assert!(dst[20..].iter().all(|v| *v == 2.0), "{dst:?}");
    }
}
