//! The residual MLP's batch-1 inference with its weight matrices in f16 or bf16
//! ([`super::half`]), beside the f32 path on faer ([`ResidualMlp::forward`]).
//!
//! The same network as [`super::mlp`]: `h0 = ReLU(W_p [x ++ e] + b_p)`, then per block
//! `h += ReLU(W_i h + b_i)`, then `W_o h + b_o` (+ ReLU). Only the matrices are 16-bit
//! (99.9 % of the PWP's bytes); biases and the embedding stay f32, as do all activations.

use super::half::{matvec, padded, Half, HalfMatrix, Kernel};
use super::mlp::{MlpSpec, ResidualMlp};

/// One layer: its 16-bit matrix and f32 bias.
#[derive(Debug, Clone)]
struct HalfLinear {
    w: HalfMatrix,
    b: Vec<f32>,
}

/// A [`ResidualMlp`] whose matrices are stored as 16-bit floats; batch-1 inference only.
#[derive(Debug, Clone)]
pub struct HalfMlp {
    spec: MlpSpec,
    kernel: Kernel,
    embedding: Vec<f32>,
    projection: HalfLinear,
    blocks: Vec<HalfLinear>,
    head: HalfLinear,
}

/// Preallocated activations of one [`HalfMlp::forward`]. The inputs of the products are
/// padded with zeros to the matrices' [`HalfMatrix::stride`]; the padding is never written.
#[derive(Debug, Clone)]
pub struct HalfWorkspace {
    input: Vec<f32>,
    h: Vec<f32>,
    r: Vec<f32>,
    out: Vec<f32>,
}

impl HalfWorkspace {
    /// Buffers for one sample of `spec`; the only allocation inference makes.
    pub fn new(spec: &MlpSpec) -> Self {
        HalfWorkspace {
            input: vec![0.0; padded(spec.first_inputs())],
            h: vec![0.0; padded(spec.hidden)],
            r: vec![0.0; spec.hidden],
            out: vec![0.0; spec.outputs],
        }
    }
}

impl HalfMlp {
    /// Rounds the matrices of `mlp` to `half` (exact when `mlp` was loaded from a file of that
    /// type) and picks the fastest kernel this CPU runs ([`Kernel::detect`]).
    pub fn from_mlp(mlp: &ResidualMlp, half: Half) -> Self {
        Self::with_kernel(mlp, half, Kernel::detect(half))
    }

    /// [`from_mlp`](Self::from_mlp) with a given kernel (tests compare the portable one).
    pub fn with_kernel(mlp: &ResidualMlp, half: Half, kernel: Kernel) -> Self {
        let spec = *mlp.spec();
        let slots = spec.tensors();
        let tensor = |name: &str| {
            let s = slots
                .iter()
                .find(|s| s.name == name)
                .expect("tensor in layout");
            (s.shape.clone(), &mlp.params()[s.range()])
        };
        let linear = |prefix: &str| {
            let (shape, w) = tensor(&format!("{prefix}.weight"));
            let (_, b) = tensor(&format!("{prefix}.bias"));
            HalfLinear {
                w: HalfMatrix::from_f32(half, shape[0], shape[1], w),
                b: b.to_vec(),
            }
        };
        HalfMlp {
            embedding: spec
                .embedding
                .map_or_else(Vec::new, |_| tensor("embedding.weight").1.to_vec()),
            projection: linear("projection"),
            blocks: (0..spec.blocks)
                .map(|i| linear(&format!("linears.{i}")))
                .collect(),
            head: linear("out"),
            spec,
            kernel,
        }
    }

    /// The architecture.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// The 16-bit type of the matrices.
    pub fn half(&self) -> Half {
        self.projection.w.half()
    }

    /// Which kernel runs the products (`avx2+fma+f16c`, `avx2+fma`, `portable`).
    pub fn kernel_name(&self) -> &'static str {
        self.kernel.name(self.half())
    }

    /// Every matrix in layer order, for reading them into the cache ([`Self::weight_bytes`]
    /// bytes in all).
    pub fn matrices(&self) -> impl Iterator<Item = &HalfMatrix> {
        std::iter::once(&self.projection.w)
            .chain(self.blocks.iter().map(|l| &l.w))
            .chain(std::iter::once(&self.head.w))
    }

    /// Bytes a forward reads: the matrices (2 bytes a value, padding included), biases and one
    /// embedding row.
    pub fn weight_bytes(&self) -> usize {
        let m: usize = self.matrices().map(|w| w.bits().len() * 2).sum();
        let biases = (self.spec.hidden * (1 + self.spec.blocks) + self.spec.outputs) * 4;
        m + biases + self.spec.embedding.map_or(0, |e| e.dim * 4)
    }

    /// Inference on one sample (`x: [inputs]`, `row`: its embedding row, ignored without an
    /// embedding); returns the `[outputs]` outputs, which live in `ws`. Allocates nothing.
    ///
    /// # Panics
    /// When `x` is short or `row` is out of range.
    #[track_caller]
    pub fn forward<'w>(&self, ws: &'w mut HalfWorkspace, x: &[f32], row: usize) -> &'w [f32] {
        let s = &self.spec;
        let (n_in, hidden) = (s.inputs, s.hidden);
        ws.input[..n_in].copy_from_slice(&x[..n_in]);
        if let Some(e) = s.embedding {
            assert!(row < e.rows, "embedding row");
            ws.input[n_in..n_in + e.dim]
                .copy_from_slice(&self.embedding[row * e.dim..(row + 1) * e.dim]);
        }
        let k = self.kernel;
        let p = &self.projection;
        let h = &mut ws.h[..hidden];
        matvec(k, h, &p.w, &ws.input, &p.b);
        relu(h);
        for block in &self.blocks {
            matvec(k, &mut ws.r, &block.w, &ws.h, &block.b);
            // As the f32 path: ReLU that keeps NaN, then the skip.
            relu(&mut ws.r);
            for (h, r) in ws.h[..hidden].iter_mut().zip(&ws.r) {
                *h += r;
            }
        }
        matvec(k, &mut ws.out, &self.head.w, &ws.h, &self.head.b);
        if s.output_relu {
            relu(&mut ws.out);
        }
        &ws.out
    }
}

/// `max(v, 0)` that keeps NaN (as [`super::activation::relu_forward`]).
#[inline]
fn relu(v: &mut [f32]) {
    for x in v {
        if *x < 0.0 {
            *x = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::half::WeightsDtype;
    use crate::nn::testing::SmallRng;
    use crate::nn::{EmbeddingSpec, MlpWorkspace};
    use crate::rng::Rng;

    /// The PWP's shape with its context inputs (261 + 50 embedding), 2 blocks to keep it quick.
    fn spec() -> MlpSpec {
        MlpSpec {
            inputs: 261,
            embedding: Some(EmbeddingSpec { rows: 5, dim: 50 }),
            hidden: 256,
            blocks: 2,
            outputs: 3,
            output_relu: false,
            dropout: 0.05,
        }
    }

    #[test]
    fn half_forward_matches_the_f32_forward_of_the_rounded_weights() {
        let spec = spec();
        let mlp = ResidualMlp::init(spec, &mut Rng::seed_from_u64(4));
        for (dtype, half) in [
            (WeightsDtype::F16, Half::F16),
            (WeightsDtype::Bf16, Half::Bf16),
        ] {
            // The f32 network of the rounded weights: what the half path must compute, up to
            // the order of summation.
            let rounded: Vec<f32> = mlp.params().iter().map(|v| dtype.round(*v)).collect();
            let reference = ResidualMlp::from_params(spec, rounded);
            let fast = HalfMlp::from_mlp(&reference, half);
            let slow = HalfMlp::with_kernel(&reference, half, Kernel::portable());
            let mut ws = HalfWorkspace::new(&spec);
            let mut ws_f32 = MlpWorkspace::new(&spec, 1);
            let mut rng = SmallRng(9);
            for row in 0..5 {
                let x = rng.vec(spec.inputs);
                let a = fast.forward(&mut ws, &x, row).to_vec();
                let b = slow.forward(&mut ws, &x, row).to_vec();
                let c = reference.forward(&mut ws_f32, &x, &[row], 1).to_vec();
                assert_eq!(a, b, "{dtype:?}: SIMD and portable kernels differ");
                for (a, c) in a.iter().zip(&c) {
                    assert!(
                        (a - c).abs() <= 1e-4 * c.abs().max(1.0),
                        "{dtype:?}: {a} vs {c}"
                    );
                }
            }
        }
    }
}
