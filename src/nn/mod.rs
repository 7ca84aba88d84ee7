//! Neural-network layers written by hand on faer, forward beside backward.
//!
//! - [`linear`]: `y = x W^T + b` with PyTorch's `[out, in]` weights, matmuls by faer.
//! - [`activation`]: ReLU and inverted dropout.
//! - [`mlp`]: the residual MLP (optional embedding) used by every model in robocap, with an
//!   allocation-free inference pass and a training pass that keeps activations for backward.
//! - [`plain`]: a plain MLP (ReLU between layers) on a slice of a shared buffer (SLURP).
//! - [`softmax`]: softmax over classes and cross entropy on logits.
//! - [`adam`]: Adam with PyTorch's coupled weight decay, on the flat parameter buffer.
//! - [`weights`]: safetensors files with checked loading.
//! - [`half`]: f16/bf16 weights and a hand-written matrix-vector kernel (AVX2/F16C or portable).
//! - [`half_mlp`]: the residual MLP's batch-1 inference on those weights.
//! - [`bounds`]: limits on every size a model card can give, checked before any allocation.
//!
//! Every backward is checked against finite differences in the tests beside it.

pub mod activation;
pub mod adam;
pub mod bounds;
pub mod half;
pub mod half_mlp;
pub mod linear;
pub mod mlp;
pub mod plain;
pub mod softmax;
pub mod weights;

#[cfg(test)]
pub(crate) mod testing;

pub use half::WeightsDtype;
pub use half_mlp::{HalfMlp, HalfWorkspace};
pub use mlp::{EmbeddingSpec, MlpSpec, MlpWorkspace, ResidualMlp, TensorSlot, TrainCache};
