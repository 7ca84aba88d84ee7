//! Fully connected layer `y = x W^T + b` on faer, PyTorch layout.
//!
//! Buffers are sample-major: a batch of `batch` vectors of `n` features is `batch * n` floats,
//! sample after sample (PyTorch's `[batch, n]` row-major). Seen by faer that is a column-major
//! `n x batch` matrix whose columns are the samples, so `Y = W X` with `W` viewed row-major
//! `[out, in]` exactly as PyTorch stores it. Every routine writes into caller-owned buffers and
//! runs `Par::Seq`: nothing here allocates or spawns.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Shape of one linear layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinearShape {
    /// Input features.
    pub inputs: usize,
    /// Output features.
    pub outputs: usize,
}

impl LinearShape {
    /// Number of weights (`outputs * inputs`).
    pub fn weight_len(self) -> usize {
        self.inputs * self.outputs
    }
}

/// Column-major `rows x cols` view of a sample-major buffer (`cols` samples of `rows` features).
#[inline]
pub(crate) fn features_by_batch(buf: &[f32], rows: usize, cols: usize) -> MatRef<'_, f32> {
    MatRef::from_column_major_slice(&buf[..rows * cols], rows, cols)
}

#[inline]
pub(crate) fn features_by_batch_mut(buf: &mut [f32], rows: usize, cols: usize) -> MatMut<'_, f32> {
    MatMut::from_column_major_slice_mut(&mut buf[..rows * cols], rows, cols)
}

/// Forward: `out[b, o] = sum_i w[o, i] x[b, i] + bias[o]`.
///
/// Shapes: `out: [batch, outputs]`, `x: [batch, inputs]`, `w: [outputs, inputs]`,
/// `bias: [outputs]`.
///
/// # Panics
/// When a buffer is shorter than its shape says.
#[track_caller]
pub fn linear_forward(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    shape: LinearShape,
    batch: usize,
) {
    let LinearShape { inputs, outputs } = shape;
    assert!(w.len() >= shape.weight_len() && bias.len() >= outputs);
    let wm = MatRef::from_row_major_slice(&w[..shape.weight_len()], outputs, inputs);
    matmul(
        features_by_batch_mut(out, outputs, batch),
        Accum::Replace,
        wm,
        features_by_batch(x, inputs, batch),
        1.0f32,
        Par::Seq,
    );
    for row in out[..outputs * batch].chunks_exact_mut(outputs) {
        for (y, b) in row.iter_mut().zip(&bias[..outputs]) {
            *y += *b;
        }
    }
}

/// Backward of [`linear_forward`], same argument order (outputs first).
///
/// Accumulates `dw += dout^T x` and `dbias += sum_b dout`; when `dx` is given, replaces it with
/// `dout W`. `dout: [batch, outputs]`, `x: [batch, inputs]`, `dx: [batch, inputs]`.
#[track_caller]
#[allow(clippy::too_many_arguments)]
pub fn linear_backward(
    dx: Option<&mut [f32]>,
    dw: &mut [f32],
    dbias: &mut [f32],
    dout: &[f32],
    x: &[f32],
    w: &[f32],
    shape: LinearShape,
    batch: usize,
) {
    let LinearShape { inputs, outputs } = shape;
    let dy = features_by_batch(dout, outputs, batch);
    // dW^T (in x out, the column-major view of row-major dW) += X (in x batch) * dY^T.
    matmul(
        MatMut::from_column_major_slice_mut(&mut dw[..shape.weight_len()], inputs, outputs),
        Accum::Add,
        features_by_batch(x, inputs, batch),
        dy.transpose(),
        1.0f32,
        Par::Seq,
    );
    for row in dout[..outputs * batch].chunks_exact(outputs) {
        for (g, d) in dbias[..outputs].iter_mut().zip(row) {
            *g += *d;
        }
    }
    if let Some(dx) = dx {
        let wm = MatRef::from_row_major_slice(&w[..shape.weight_len()], outputs, inputs);
        // dX (in x batch) = W^T (in x out) * dY (out x batch).
        matmul(
            features_by_batch_mut(dx, inputs, batch),
            Accum::Replace,
            wm.transpose(),
            dy,
            1.0f32,
            Par::Seq,
        );
    }
}

/// Gradient with respect to a contiguous block of input columns only (`cols` = start..end of
/// the input features), accumulated: `dx_part[b, j] += sum_o dout[b, o] w[o, start + j]`.
///
/// The PWP uses it for the substance embedding, whose rows are the last inputs of the first
/// layer: the capacitance part of the input needs no gradient.
#[track_caller]
pub fn linear_backward_input_cols(
    dx_part: &mut [f32],
    dout: &[f32],
    w: &[f32],
    shape: LinearShape,
    cols: std::ops::Range<usize>,
    batch: usize,
) {
    let LinearShape { inputs, outputs } = shape;
    let width = cols.len();
    let wm = MatRef::from_row_major_slice(&w[..shape.weight_len()], outputs, inputs);
    matmul(
        features_by_batch_mut(dx_part, width, batch),
        Accum::Replace,
        wm.subcols(cols.start, width).transpose(),
        features_by_batch(dout, outputs, batch),
        1.0f32,
        Par::Seq,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::testing::{assert_close, finite_diff, SmallRng};

    fn naive_forward(x: &[f32], w: &[f32], b: &[f32], s: LinearShape, batch: usize) -> Vec<f32> {
        let mut y = vec![0.0; batch * s.outputs];
        for n in 0..batch {
            for o in 0..s.outputs {
                let mut acc = b[o] as f64;
                for i in 0..s.inputs {
                    acc += w[o * s.inputs + i] as f64 * x[n * s.inputs + i] as f64;
                }
                y[n * s.outputs + o] = acc as f32;
            }
        }
        y
    }

    #[test]
    fn forward_matches_naive_across_block_edges() {
        let mut rng = SmallRng(7);
        for &(inputs, outputs, batch) in &[
            (1, 1, 1),
            (15, 16, 17),
            (150, 256, 1),
            (129, 127, 128),
            (256, 3, 5),
        ] {
            let s = LinearShape { inputs, outputs };
            let x = rng.vec(batch * inputs);
            let w = rng.vec(s.weight_len());
            let b = rng.vec(outputs);
            let mut y = vec![f32::NAN; batch * outputs];
            linear_forward(&mut y, &x, &w, &b, s, batch);
            assert_close(&y, &naive_forward(&x, &w, &b, s, batch), 1e-4);
        }
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = SmallRng(11);
        let s = LinearShape {
            inputs: 7,
            outputs: 5,
        };
        let batch = 4;
        let x = rng.vec(batch * s.inputs);
        let w = rng.vec(s.weight_len());
        let b = rng.vec(s.outputs);
        // Scalar objective L = sum(y * c) for a fixed random c, so dL/dy = c.
        let c = rng.vec(batch * s.outputs);
        let loss = |x: &[f32], w: &[f32], b: &[f32]| -> f64 {
            naive_forward(x, w, b, s, batch)
                .iter()
                .zip(&c)
                .map(|(y, c)| (*y as f64) * (*c as f64))
                .sum()
        };
        let mut dw = vec![0.0; s.weight_len()];
        let mut db = vec![0.0; s.outputs];
        let mut dx = vec![0.0; batch * s.inputs];
        linear_backward(Some(&mut dx), &mut dw, &mut db, &c, &x, &w, s, batch);
        assert_close(&dw, &finite_diff(&w, |w| loss(&x, w, &b)), 2e-2);
        assert_close(&db, &finite_diff(&b, |b| loss(&x, &w, b)), 2e-2);
        assert_close(&dx, &finite_diff(&x, |x| loss(x, &w, &b)), 2e-2);

        let mut dpart = vec![0.0; batch * 3];
        linear_backward_input_cols(&mut dpart, &c, &w, s, 4..7, batch);
        for n in 0..batch {
            assert_close(&dpart[n * 3..n * 3 + 3], &dx[n * 7 + 4..n * 7 + 7], 1e-5);
        }
    }
}
