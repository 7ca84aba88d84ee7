//! The residual MLP shared by the PWP, the classifier and the behaviour-cloning baseline.
//!
//! ```text
//! x [inputs] ++ embedding[row] [dim]      (embedding optional)
//!   -> projection: Linear(inputs + dim, hidden) + ReLU                     = h0
//!   -> blocks i = 0..n: h(i+1) = h(i) + Dropout(ReLU(Linear_i(h(i))))      (residual)
//!   -> out: Linear(hidden, outputs) (+ ReLU when `output_relu`)
//! ```
//! This is the authors' `MLP_2_10_resnet_class`: the skip is added after ReLU and dropout.
//! Parameters live in one flat buffer laid out by [`MlpSpec::tensors`] with PyTorch names, and
//! gradients in a second buffer of the same layout (as llm.c does), so Adam and the safetensors
//! writer each work on one slice.

use super::activation::{dropout_backward, fill_dropout_mask, relu_backward, relu_forward};
use super::linear::{linear_backward, linear_backward_input_cols, linear_forward, LinearShape};
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// A learned lookup table whose row is appended to the input (the substance embedding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EmbeddingSpec {
    /// Number of rows (substances).
    pub rows: usize,
    /// Width of a row.
    pub dim: usize,
}

/// Architecture of a residual MLP; stored in every model card.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MlpSpec {
    /// Input features besides the embedding.
    pub inputs: usize,
    /// Optional embedding appended to the input.
    pub embedding: Option<EmbeddingSpec>,
    /// Width of the hidden layers.
    pub hidden: usize,
    /// Number of residual blocks.
    pub blocks: usize,
    /// Output features.
    pub outputs: usize,
    /// ReLU on the outputs (the PWP's outputs are non-negative grams and offsets).
    pub output_relu: bool,
    /// Dropout probability inside each block, training only.
    pub dropout: f32,
}

/// Name, shape and place in the flat parameter buffer of one tensor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSlot {
    /// PyTorch-style name, e.g. `linears.3.weight`.
    pub name: String,
    /// Shape, `[out, in]` for weights.
    pub shape: Vec<usize>,
    /// Offset in the flat buffer.
    pub offset: usize,
}

impl TensorSlot {
    /// Number of values.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// Whether the tensor is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Range in the flat buffer.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.len()
    }
}

impl MlpSpec {
    /// Width of the first layer's input: features plus embedding.
    pub fn first_inputs(&self) -> usize {
        self.inputs + self.embedding.map_or(0, |e| e.dim)
    }

    fn projection(&self) -> LinearShape {
        LinearShape {
            inputs: self.first_inputs(),
            outputs: self.hidden,
        }
    }

    fn block(&self) -> LinearShape {
        LinearShape {
            inputs: self.hidden,
            outputs: self.hidden,
        }
    }

    fn head(&self) -> LinearShape {
        LinearShape {
            inputs: self.hidden,
            outputs: self.outputs,
        }
    }

    /// Every tensor in layout order.
    pub fn tensors(&self) -> Vec<TensorSlot> {
        let mut slots = Vec::new();
        let mut offset = 0;
        let mut push = |name: String, shape: Vec<usize>| {
            let len: usize = shape.iter().product();
            slots.push(TensorSlot {
                name,
                shape,
                offset,
            });
            offset += len;
        };
        if let Some(e) = self.embedding {
            push("embedding.weight".into(), vec![e.rows, e.dim]);
        }
        let p = self.projection();
        push("projection.weight".into(), vec![p.outputs, p.inputs]);
        push("projection.bias".into(), vec![p.outputs]);
        for i in 0..self.blocks {
            push(
                format!("linears.{i}.weight"),
                vec![self.hidden, self.hidden],
            );
            push(format!("linears.{i}.bias"), vec![self.hidden]);
        }
        let h = self.head();
        push("out.weight".into(), vec![h.outputs, h.inputs]);
        push("out.bias".into(), vec![h.outputs]);
        slots
    }

    /// Total number of parameters.
    pub fn param_count(&self) -> usize {
        self.tensors().last().map_or(0, |t| t.offset + t.len())
    }
}

/// Offsets of each tensor, resolved once so the passes index without searching.
#[derive(Debug, Clone)]
struct Offsets {
    embedding: Option<usize>,
    proj_w: usize,
    proj_b: usize,
    block_w: Vec<usize>,
    block_b: Vec<usize>,
    out_w: usize,
    out_b: usize,
}

impl Offsets {
    fn new(spec: &MlpSpec) -> Self {
        let slots = spec.tensors();
        let at = |name: &str| {
            slots
                .iter()
                .find(|s| s.name == name)
                .map(|s| s.offset)
                .expect("tensor in layout")
        };
        Offsets {
            embedding: spec.embedding.map(|_| at("embedding.weight")),
            proj_w: at("projection.weight"),
            proj_b: at("projection.bias"),
            block_w: (0..spec.blocks)
                .map(|i| at(&format!("linears.{i}.weight")))
                .collect(),
            block_b: (0..spec.blocks)
                .map(|i| at(&format!("linears.{i}.bias")))
                .collect(),
            out_w: at("out.weight"),
            out_b: at("out.bias"),
        }
    }
}

/// A residual MLP: its architecture and its parameters in one flat buffer.
#[derive(Debug, Clone)]
pub struct ResidualMlp {
    spec: MlpSpec,
    offsets: Offsets,
    params: Vec<f32>,
}

impl ResidualMlp {
    /// Fresh parameters: PyTorch's default `nn.Linear` init (uniform in +-1/sqrt(fan_in) for
    /// weights and biases) and `nn.Embedding`'s standard normal rows.
    pub fn init(spec: MlpSpec, rng: &mut Rng) -> Self {
        let mut params = vec![0.0f32; spec.param_count()];
        for slot in spec.tensors() {
            let values = &mut params[slot.range()];
            if slot.name == "embedding.weight" {
                values.iter_mut().for_each(|v| *v = rng.normal() as f32);
                continue;
            }
            let fan_in = if slot.name.ends_with(".weight") {
                slot.shape[1]
            } else {
                // A bias's bound uses its layer's fan-in, the weight's second dimension.
                match slot.name.as_str() {
                    "projection.bias" => spec.first_inputs(),
                    _ => spec.hidden,
                }
            };
            let bound = 1.0 / (fan_in as f32).sqrt();
            values
                .iter_mut()
                .for_each(|v| *v = (rng.uniform_f32() * 2.0 - 1.0) * bound);
        }
        Self::from_params(spec, params)
    }

    /// Wraps a flat parameter buffer laid out as [`MlpSpec::tensors`].
    ///
    /// # Panics
    /// When the buffer length differs from [`MlpSpec::param_count`].
    pub fn from_params(spec: MlpSpec, params: Vec<f32>) -> Self {
        assert_eq!(params.len(), spec.param_count(), "parameter buffer length");
        ResidualMlp {
            offsets: Offsets::new(&spec),
            spec,
            params,
        }
    }

    /// The architecture.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// The flat parameter buffer.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter buffer, for the optimizer.
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    fn slice(&self, offset: usize, len: usize) -> &[f32] {
        &self.params[offset..offset + len]
    }

    /// Writes `x ++ embedding[row]` for each sample into `input`.
    fn assemble_input(&self, input: &mut [f32], x: &[f32], rows: &[usize], batch: usize) {
        let n_in = self.spec.inputs;
        let width = self.spec.first_inputs();
        for b in 0..batch {
            let dst = &mut input[b * width..(b + 1) * width];
            dst[..n_in].copy_from_slice(&x[b * n_in..(b + 1) * n_in]);
            if let (Some(e), Some(off)) = (self.spec.embedding, self.offsets.embedding) {
                let row = rows[b];
                dst[n_in..].copy_from_slice(self.slice(off + row * e.dim, e.dim));
            }
        }
    }

    /// Inference: runs `batch` samples (`x: [batch, inputs]`, `rows`: each sample's embedding
    /// row, ignored without an embedding) and returns the `[batch, outputs]` outputs, which live
    /// in the workspace. Allocates nothing; dropout is off.
    ///
    /// # Panics
    /// When `batch` exceeds the workspace's capacity, a row is out of range, or `x` is short.
    #[track_caller]
    pub fn forward<'w>(
        &self,
        ws: &'w mut MlpWorkspace,
        x: &[f32],
        rows: &[usize],
        batch: usize,
    ) -> &'w [f32] {
        let s = &self.spec;
        assert!(batch <= ws.capacity, "batch {batch} > workspace capacity");
        assert!(x.len() >= batch * s.inputs, "input too short");
        if let Some(e) = s.embedding {
            assert!(rows[..batch].iter().all(|r| *r < e.rows), "embedding row");
        }
        self.assemble_input(&mut ws.input, x, rows, batch);
        let o = &self.offsets;
        let (p, blk, head) = (s.projection(), s.block(), s.head());
        linear_forward(
            &mut ws.h,
            &ws.input,
            self.slice(o.proj_w, p.weight_len()),
            self.slice(o.proj_b, p.outputs),
            p,
            batch,
        );
        let n = batch * s.hidden;
        relu_forward(&mut ws.h[..n]);
        for i in 0..s.blocks {
            linear_forward(
                &mut ws.r,
                &ws.h,
                self.slice(o.block_w[i], blk.weight_len()),
                self.slice(o.block_b[i], blk.outputs),
                blk,
                batch,
            );
            // The training forward's own ReLU: a NaN stays NaN, so a broken weight or input
            // reaches the controller's finiteness check instead of being read as 0.
            relu_forward(&mut ws.r[..n]);
            for (h, r) in ws.h[..n].iter_mut().zip(&ws.r[..n]) {
                *h += r;
            }
        }
        linear_forward(
            &mut ws.out,
            &ws.h,
            self.slice(o.out_w, head.weight_len()),
            self.slice(o.out_b, head.outputs),
            head,
            batch,
        );
        let out = &mut ws.out[..batch * s.outputs];
        if s.output_relu {
            relu_forward(out);
        }
        out
    }

    /// Training forward: like [`forward`](Self::forward) but with dropout (masks drawn from
    /// `rng` when `train` is set) and every activation kept in `cache` for
    /// [`backward`](Self::backward). Returns the `[batch, outputs]` outputs.
    pub fn forward_train<'c>(
        &self,
        cache: &'c mut TrainCache,
        x: &[f32],
        rows: &[usize],
        batch: usize,
        train: bool,
        rng: &mut Rng,
    ) -> &'c [f32] {
        let s = &self.spec;
        cache.reserve(s, batch);
        cache.batch = batch;
        self.assemble_input(&mut cache.input, x, rows, batch);
        let o = &self.offsets;
        let (p, blk, head) = (s.projection(), s.block(), s.head());
        let n = batch * s.hidden;
        {
            let h0 = &mut cache.h[..n];
            linear_forward(
                h0,
                &cache.input,
                self.slice(o.proj_w, p.weight_len()),
                self.slice(o.proj_b, p.outputs),
                p,
                batch,
            );
            relu_forward(h0);
        }
        for i in 0..s.blocks {
            let (before, after) = cache.h.split_at_mut((i + 1) * n);
            let h_in = &before[i * n..];
            let h_out = &mut after[..n];
            let r = &mut cache.r[i * n..(i + 1) * n];
            linear_forward(
                r,
                h_in,
                self.slice(o.block_w[i], blk.weight_len()),
                self.slice(o.block_b[i], blk.outputs),
                blk,
                batch,
            );
            relu_forward(r);
            let mask = &mut cache.masks[i * n..(i + 1) * n];
            if train && s.dropout > 0.0 {
                fill_dropout_mask(mask, s.dropout, || rng.next_u64());
            } else {
                mask.fill(1.0);
            }
            // h_out = h_in + r * mask; r keeps the undropped ReLU output for the backward mask.
            for k in 0..n {
                h_out[k] = h_in[k] + r[k] * mask[k];
            }
        }
        let last = &cache.h[s.blocks * n..(s.blocks + 1) * n];
        let out = &mut cache.out[..batch * s.outputs];
        linear_forward(
            out,
            last,
            self.slice(o.out_w, head.weight_len()),
            self.slice(o.out_b, head.outputs),
            head,
            batch,
        );
        if s.output_relu {
            relu_forward(out);
        }
        out
    }

    /// Backward of the last [`forward_train`](Self::forward_train): given `dout` (gradient of the
    /// loss with respect to the outputs, `[batch, outputs]`), accumulates parameter gradients into
    /// `grads` (same layout as the parameters).
    pub fn backward(
        &self,
        grads: &mut [f32],
        cache: &mut TrainCache,
        dout: &[f32],
        rows: &[usize],
    ) {
        let s = &self.spec;
        let batch = cache.batch;
        let o = &self.offsets;
        let (p, blk, head) = (s.projection(), s.block(), s.head());
        let n = batch * s.hidden;
        assert_eq!(grads.len(), self.params.len(), "gradient buffer layout");

        let dz = &mut cache.dz[..batch * s.outputs];
        dz.copy_from_slice(&dout[..batch * s.outputs]);
        if s.output_relu {
            relu_backward(dz, &cache.out[..batch * s.outputs]);
        }
        let (gw, gb) = grad_pair(grads, o.out_w, head.weight_len(), o.out_b, head.outputs);
        linear_backward(
            Some(&mut cache.dh[..n]),
            gw,
            gb,
            dz,
            &cache.h[s.blocks * n..(s.blocks + 1) * n],
            self.slice(o.out_w, head.weight_len()),
            head,
            batch,
        );
        for i in (0..s.blocks).rev() {
            // da = dh * mask * [r > 0]; dh_in = dh + W^T da.
            let da = &mut cache.da[..n];
            da.copy_from_slice(&cache.dh[..n]);
            dropout_backward(da, &cache.masks[i * n..(i + 1) * n]);
            relu_backward(da, &cache.r[i * n..(i + 1) * n]);
            let (gw, gb) = grad_pair(
                grads,
                o.block_w[i],
                blk.weight_len(),
                o.block_b[i],
                blk.outputs,
            );
            linear_backward(
                Some(&mut cache.dtmp[..n]),
                gw,
                gb,
                da,
                &cache.h[i * n..(i + 1) * n],
                self.slice(o.block_w[i], blk.weight_len()),
                blk,
                batch,
            );
            for (d, t) in cache.dh[..n].iter_mut().zip(&cache.dtmp[..n]) {
                *d += *t;
            }
        }
        let dh0 = &mut cache.dh[..n];
        relu_backward(dh0, &cache.h[..n]);
        let (gw, gb) = grad_pair(grads, o.proj_w, p.weight_len(), o.proj_b, p.outputs);
        linear_backward(
            None,
            gw,
            gb,
            dh0,
            &cache.input,
            self.slice(o.proj_w, p.weight_len()),
            p,
            batch,
        );
        if let (Some(e), Some(off)) = (s.embedding, o.embedding) {
            let demb = &mut cache.demb[..batch * e.dim];
            linear_backward_input_cols(
                demb,
                &cache.dh[..n],
                self.slice(o.proj_w, p.weight_len()),
                p,
                s.inputs..s.inputs + e.dim,
                batch,
            );
            for b in 0..batch {
                let row = &mut grads[off + rows[b] * e.dim..off + (rows[b] + 1) * e.dim];
                for (g, d) in row.iter_mut().zip(&demb[b * e.dim..(b + 1) * e.dim]) {
                    *g += *d;
                }
            }
        }
    }
}

/// Disjoint mutable views of a weight gradient and its bias gradient.
fn grad_pair(
    grads: &mut [f32],
    w_off: usize,
    w_len: usize,
    b_off: usize,
    b_len: usize,
) -> (&mut [f32], &mut [f32]) {
    debug_assert!(
        w_off + w_len <= b_off,
        "bias follows its weight in the layout"
    );
    let (a, b) = grads.split_at_mut(b_off);
    (&mut a[w_off..w_off + w_len], &mut b[..b_len])
}

/// Preallocated buffers for inference at up to `capacity` samples per call.
#[derive(Debug, Clone)]
pub struct MlpWorkspace {
    capacity: usize,
    input: Vec<f32>,
    h: Vec<f32>,
    r: Vec<f32>,
    out: Vec<f32>,
}

impl MlpWorkspace {
    /// Buffers for `spec` and batches up to `capacity`; the only allocation inference makes.
    pub fn new(spec: &MlpSpec, capacity: usize) -> Self {
        MlpWorkspace {
            capacity,
            input: vec![0.0; capacity * spec.first_inputs()],
            h: vec![0.0; capacity * spec.hidden],
            r: vec![0.0; capacity * spec.hidden],
            out: vec![0.0; capacity * spec.outputs],
        }
    }

    /// Largest batch this workspace takes.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

/// Activations kept by [`ResidualMlp::forward_train`] for the backward pass, plus its scratch.
/// Grows to the largest batch seen and is then reused.
#[derive(Debug, Clone, Default)]
pub struct TrainCache {
    batch: usize,
    capacity: usize,
    input: Vec<f32>,
    h: Vec<f32>,
    r: Vec<f32>,
    masks: Vec<f32>,
    out: Vec<f32>,
    dz: Vec<f32>,
    dh: Vec<f32>,
    da: Vec<f32>,
    dtmp: Vec<f32>,
    demb: Vec<f32>,
}

impl TrainCache {
    fn reserve(&mut self, s: &MlpSpec, batch: usize) {
        if batch <= self.capacity && !self.h.is_empty() {
            return;
        }
        let cap = batch.max(1);
        let hid = cap * s.hidden;
        self.capacity = cap;
        self.input = vec![0.0; cap * s.first_inputs()];
        self.h = vec![0.0; (s.blocks + 1) * hid];
        self.r = vec![0.0; s.blocks * hid];
        self.masks = vec![0.0; s.blocks * hid];
        self.out = vec![0.0; cap * s.outputs];
        self.dz = vec![0.0; cap * s.outputs];
        self.dh = vec![0.0; hid];
        self.da = vec![0.0; hid];
        self.dtmp = vec![0.0; hid];
        self.demb = vec![0.0; cap * s.embedding.map_or(0, |e| e.dim)];
    }

    /// Outputs of the last training forward, `[batch, outputs]`.
    pub fn outputs(&self, spec: &MlpSpec) -> &[f32] {
        &self.out[..self.batch * spec.outputs]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::testing::{assert_close, finite_diff, SmallRng};

    fn small_spec(output_relu: bool) -> MlpSpec {
        MlpSpec {
            inputs: 6,
            embedding: Some(EmbeddingSpec { rows: 3, dim: 2 }),
            hidden: 8,
            blocks: 2,
            outputs: 3,
            output_relu,
            dropout: 0.25,
        }
    }

    #[test]
    fn layout_has_pytorch_names_and_shapes() {
        let spec = MlpSpec {
            inputs: 100,
            embedding: Some(EmbeddingSpec { rows: 5, dim: 50 }),
            hidden: 256,
            blocks: 7,
            outputs: 3,
            output_relu: true,
            dropout: 0.05,
        };
        let t = spec.tensors();
        assert_eq!(t[0].name, "embedding.weight");
        assert_eq!(t[1].name, "projection.weight");
        assert_eq!(t[1].shape, vec![256, 150]);
        assert_eq!(t[3].name, "linears.0.weight");
        assert_eq!(t.last().unwrap().name, "out.bias");
        assert_eq!(
            spec.param_count(),
            250 + 150 * 256 + 256 + 7 * (256 * 256 + 256) + 3 * 256 + 3
        );
    }

    #[test]
    fn inference_and_training_forward_agree_without_dropout() {
        let spec = small_spec(true);
        let mut rng = Rng::seed_from_u64(1);
        let mlp = ResidualMlp::init(spec, &mut rng);
        let x = SmallRng(9).vec(4 * spec.inputs);
        let rows = [0, 2, 1, 2];
        let mut ws = MlpWorkspace::new(&spec, 4);
        let a = mlp.forward(&mut ws, &x, &rows, 4).to_vec();
        let mut cache = TrainCache::default();
        let b = mlp
            .forward_train(&mut cache, &x, &rows, 4, false, &mut rng)
            .to_vec();
        assert_close(&a, &b, 1e-6);
        // Batch of one gives the same as the first row of the batch.
        let one = mlp
            .forward(&mut ws, &x[..spec.inputs], &rows[..1], 1)
            .to_vec();
        assert_close(&one, &a[..3], 1e-5);
    }

    /// The whole network's backward, with a fixed dropout mask, against finite differences of
    /// every parameter.
    #[test]
    fn backward_matches_finite_differences_for_every_parameter() {
        for output_relu in [false, true] {
            let spec = small_spec(output_relu);
            let mut rng = Rng::seed_from_u64(2);
            let mlp = ResidualMlp::init(spec, &mut rng);
            let batch = 5;
            let x = SmallRng(4).vec(batch * spec.inputs);
            let rows = [0, 1, 2, 1, 0];
            let c = SmallRng(8).vec(batch * spec.outputs);
            // Dropout drawn from one seed each time, so every evaluation sees the same mask.
            let loss = |params: &[f32]| -> f64 {
                let m = ResidualMlp::from_params(spec, params.to_vec());
                let mut cache = TrainCache::default();
                let out = m.forward_train(
                    &mut cache,
                    &x,
                    &rows,
                    batch,
                    true,
                    &mut Rng::seed_from_u64(77),
                );
                out.iter()
                    .zip(&c)
                    .map(|(y, c)| (*y as f64) * (*c as f64))
                    .sum()
            };
            let mut cache = TrainCache::default();
            mlp.forward_train(
                &mut cache,
                &x,
                &rows,
                batch,
                true,
                &mut Rng::seed_from_u64(77),
            );
            let mut grads = vec![0.0; spec.param_count()];
            mlp.backward(&mut grads, &mut cache, &c, &rows);
            let numeric = finite_diff(mlp.params(), loss);
            // ReLU kinks make a few finite differences meaningless; demand agreement on nearly all.
            let bad: Vec<usize> = (0..grads.len())
                .filter(|&i| (grads[i] - numeric[i]).abs() > 2e-2 * numeric[i].abs().max(1.0))
                .collect();
            assert!(
                bad.len() * 100 <= grads.len(),
                "{} of {} gradients disagree, e.g. index {:?}: {} vs {}",
                bad.len(),
                grads.len(),
                bad.first(),
                bad.first().map_or(0.0, |&i| grads[i]),
                bad.first().map_or(0.0, |&i| numeric[i])
            );
            // And the embedding rows that were used get gradient, the others none.
            assert!(grads[..6].iter().any(|g| *g != 0.0));
        }
    }
}
