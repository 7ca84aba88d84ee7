//! A plain MLP: Linear layers with ReLU between them and none after the last (logits), on a
//! slice of a caller's flat parameter buffer, forward beside backward.
//!
//! ```text
//! x [widths[0]] -> Linear(widths[0], widths[1]) + ReLU -> ... -> Linear(widths[n-1], widths[n])
//! ```
//! The SLURP baseline ([`crate::classify::slurp`]) is two of these sharing one buffer, so the
//! spec only describes a layout: every pass takes the parameter (and gradient) slice of its own
//! network, and Adam and the safetensors writer keep working on the one flat buffer.

use super::activation::{relu_backward, relu_forward};
use super::linear::{linear_backward, linear_backward_input_cols, linear_forward, LinearShape};
use super::mlp::TensorSlot;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Widths of a plain MLP, input first, output last (at least two).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlainMlpSpec {
    /// `[inputs, hidden..., outputs]`.
    pub widths: Vec<usize>,
}

impl PlainMlpSpec {
    /// Number of linear layers.
    pub fn layers(&self) -> usize {
        self.widths.len().saturating_sub(1)
    }

    /// Input features.
    pub fn inputs(&self) -> usize {
        self.widths[0]
    }

    /// Output features.
    pub fn outputs(&self) -> usize {
        *self.widths.last().expect("at least one width")
    }

    fn shape(&self, layer: usize) -> LinearShape {
        LinearShape {
            inputs: self.widths[layer],
            outputs: self.widths[layer + 1],
        }
    }

    /// Offsets of layer `i`'s weight and bias inside this network's parameter slice.
    fn offsets(&self, layer: usize) -> (usize, usize) {
        let mut off = 0;
        for i in 0..layer {
            let s = self.shape(i);
            off += s.weight_len() + s.outputs;
        }
        (off, off + self.shape(layer).weight_len())
    }

    /// Total number of parameters.
    pub fn param_count(&self) -> usize {
        (0..self.layers())
            .map(|i| self.shape(i).weight_len() + self.shape(i).outputs)
            .sum()
    }

    /// Every tensor, named `<prefix>.layers.<i>.weight|bias`, offsets from `base` (where this
    /// network's slice starts in the shared buffer).
    pub fn tensors(&self, prefix: &str, base: usize) -> Vec<TensorSlot> {
        let mut out = Vec::with_capacity(2 * self.layers());
        for i in 0..self.layers() {
            let s = self.shape(i);
            let (w, b) = self.offsets(i);
            out.push(TensorSlot {
                name: format!("{prefix}.layers.{i}.weight"),
                shape: vec![s.outputs, s.inputs],
                offset: base + w,
            });
            out.push(TensorSlot {
                name: format!("{prefix}.layers.{i}.bias"),
                shape: vec![s.outputs],
                offset: base + b,
            });
        }
        out
    }

    /// PyTorch's default `nn.Linear` init: weights and biases uniform in +-1/sqrt(fan_in).
    ///
    /// # Panics
    /// When `params` is not [`param_count`](Self::param_count) long.
    pub fn init(&self, params: &mut [f32], rng: &mut Rng) {
        assert_eq!(params.len(), self.param_count(), "parameter slice length");
        for i in 0..self.layers() {
            let s = self.shape(i);
            let (w, b) = self.offsets(i);
            let bound = 1.0 / (s.inputs as f32).sqrt();
            for v in &mut params[w..b + s.outputs] {
                *v = (rng.uniform_f32() * 2.0 - 1.0) * bound;
            }
        }
    }

    /// Forward over `batch` samples (`x: [batch, inputs]`), keeping every layer's output in
    /// `acts` for [`backward`](Self::backward); returns the `[batch, outputs]` logits.
    /// Allocates nothing once `acts` has held a batch this large.
    ///
    /// # Panics
    /// When `params` or `x` is shorter than the spec says.
    #[track_caller]
    pub fn forward<'a>(
        &self,
        params: &[f32],
        acts: &'a mut PlainActivations,
        x: &[f32],
        batch: usize,
    ) -> &'a [f32] {
        assert!(
            params.len() >= self.param_count(),
            "parameter slice too short"
        );
        assert!(x.len() >= batch * self.inputs(), "input too short");
        acts.reserve(self, batch);
        acts.batch = batch;
        let last = self.layers() - 1;
        for i in 0..self.layers() {
            let s = self.shape(i);
            let (w, b) = self.offsets(i);
            let (before, after) = acts.out.split_at_mut(i);
            let input: &[f32] = if i == 0 { x } else { &before[i - 1] };
            let out = &mut after[0][..batch * s.outputs];
            linear_forward(
                out,
                input,
                &params[w..w + s.weight_len()],
                &params[b..b + s.outputs],
                s,
                batch,
            );
            if i < last {
                relu_forward(out);
            }
        }
        &acts.out[last][..batch * self.outputs()]
    }

    /// Backward of the last [`forward`](Self::forward) on `x` (the same input): given `dout`
    /// (`[batch, outputs]`), accumulates parameter gradients into `grads` (this network's
    /// slice). With `dx = Some((buffer, cols))` it also writes the gradient with respect to the
    /// input columns `cols` (`[batch, cols.len()]`) into `buffer`, replacing its contents: the
    /// SLURP substance network's gradient into the container logits it reads.
    #[track_caller]
    pub fn backward(
        &self,
        params: &[f32],
        grads: &mut [f32],
        acts: &mut PlainActivations,
        x: &[f32],
        dout: &[f32],
        dx: Option<(&mut [f32], Range<usize>)>,
    ) {
        let batch = acts.batch;
        assert!(
            grads.len() >= self.param_count(),
            "gradient slice too short"
        );
        let last = self.layers() - 1;
        let PlainActivations {
            out, delta, spare, ..
        } = acts;
        delta[..batch * self.outputs()].copy_from_slice(&dout[..batch * self.outputs()]);
        for i in (0..self.layers()).rev() {
            let s = self.shape(i);
            let (w, b) = self.offsets(i);
            let d = &mut delta[..batch * s.outputs];
            if i < last {
                relu_backward(d, &out[i][..batch * s.outputs]);
            }
            let (gw, gb) = grads.split_at_mut(b);
            let input: &[f32] = if i == 0 { x } else { &out[i - 1] };
            let weights = &params[w..w + s.weight_len()];
            let next = (i > 0).then(|| &mut spare[..batch * s.inputs]);
            linear_backward(
                next,
                &mut gw[w..w + s.weight_len()],
                &mut gb[..s.outputs],
                d,
                input,
                weights,
                s,
                batch,
            );
            if i == 0 {
                if let Some((buf, cols)) = dx {
                    linear_backward_input_cols(buf, d, weights, s, cols, batch);
                }
                break;
            }
            std::mem::swap(delta, spare);
        }
    }
}

/// Every layer's output of the last forward, and two gradient buffers for backward. Grows to
/// the largest batch seen, then is reused.
#[derive(Debug, Clone, Default)]
pub struct PlainActivations {
    batch: usize,
    capacity: usize,
    out: Vec<Vec<f32>>,
    delta: Vec<f32>,
    spare: Vec<f32>,
}

impl PlainActivations {
    /// Buffers for batches up to `capacity` (the only allocation inference makes).
    pub fn new(spec: &PlainMlpSpec, capacity: usize) -> Self {
        let mut a = PlainActivations::default();
        a.reserve(spec, capacity);
        a
    }

    /// The first `len` values of the last layer's output (`batch * outputs` of the last
    /// forward).
    pub fn outputs(&self, len: usize) -> &[f32] {
        self.out.last().map_or(&[], |o| &o[..len])
    }

    fn reserve(&mut self, spec: &PlainMlpSpec, batch: usize) {
        if batch <= self.capacity && self.out.len() == spec.layers() {
            return;
        }
        let cap = batch.max(1);
        let widest = spec.widths.iter().copied().max().unwrap_or(0);
        self.capacity = cap;
        self.out = spec.widths[1..]
            .iter()
            .map(|w| vec![0.0; cap * w])
            .collect();
        self.delta = vec![0.0; cap * widest];
        self.spare = vec![0.0; cap * widest];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::testing::{assert_close, finite_diff, SmallRng};

    fn spec() -> PlainMlpSpec {
        PlainMlpSpec {
            widths: vec![6, 5, 4, 3],
        }
    }

    #[test]
    fn layout_names_and_offsets_tile_the_slice() {
        let s = PlainMlpSpec {
            widths: vec![4000, 200, 100, 25, 9],
        };
        let t = s.tensors("container", 10);
        assert_eq!(t[0].name, "container.layers.0.weight");
        assert_eq!(t[0].shape, vec![200, 4000]);
        assert_eq!(t[0].offset, 10);
        let mut next = 10;
        for slot in &t {
            assert_eq!(slot.offset, next, "{}", slot.name);
            next += slot.len();
        }
        assert_eq!(next - 10, s.param_count());
        assert_eq!(
            s.param_count(),
            4000 * 200 + 200 + 200 * 100 + 100 + 100 * 25 + 25 + 25 * 9 + 9
        );
    }

    /// Parameter and input-column gradients against finite differences of `sum(y * c)`.
    #[test]
    fn backward_matches_finite_differences() {
        let s = spec();
        let mut params = vec![0.0; s.param_count()];
        s.init(&mut params, &mut Rng::seed_from_u64(4));
        let batch = 3;
        let x = SmallRng(5).vec(batch * s.inputs());
        let c = SmallRng(6).vec(batch * s.outputs());
        let objective = |p: &[f32], x: &[f32]| -> f64 {
            let mut acts = PlainActivations::default();
            let y = s.forward(p, &mut acts, x, batch);
            y.iter().zip(&c).map(|(y, c)| f64::from(*y * *c)).sum()
        };
        let mut acts = PlainActivations::default();
        s.forward(&params, &mut acts, &x, batch);
        let mut grads = vec![0.0; s.param_count()];
        let cols = 4..6;
        let mut dx = vec![f32::NAN; batch * cols.len()];
        s.backward(
            &params,
            &mut grads,
            &mut acts,
            &x,
            &c,
            Some((&mut dx, cols.clone())),
        );
        let numeric = finite_diff(&params, |p| objective(p, &x));
        let bad = (0..grads.len())
            .filter(|&i| (grads[i] - numeric[i]).abs() > 2e-2 * numeric[i].abs().max(1.0))
            .count();
        // ReLU kinks can make a finite difference meaningless; demand nearly all agree.
        assert!(bad * 50 <= grads.len(), "{bad} of {} disagree", grads.len());
        let numeric_x = finite_diff(&x, |x| objective(&params, x));
        for b in 0..batch {
            let want: Vec<f32> = cols.clone().map(|j| numeric_x[b * 6 + j]).collect();
            assert_close(&dx[b * 2..b * 2 + 2], &want, 2e-2);
        }
        // Gradients accumulate: a second backward doubles them.
        let first = grads.clone();
        s.backward(&params, &mut grads, &mut acts, &x, &c, None);
        assert_close(
            &grads,
            &first.iter().map(|g| 2.0 * g).collect::<Vec<_>>(),
            1e-5,
        );
    }

    #[test]
    fn a_batch_of_one_equals_the_first_row_of_a_batch() {
        let s = spec();
        let mut params = vec![0.0; s.param_count()];
        s.init(&mut params, &mut Rng::seed_from_u64(9));
        let x = SmallRng(10).vec(4 * s.inputs());
        let mut acts = PlainActivations::new(&s, 4);
        let all = s.forward(&params, &mut acts, &x, 4).to_vec();
        let one = s.forward(&params, &mut acts, &x[..6], 1).to_vec();
        assert_close(&one, &all[..3], 1e-6);
    }
}
