//! Weight files: safetensors with PyTorch names and `[out, in]` layouts, little-endian F32
//! (or, for a model whose card says `weights_dtype`, F16 or BF16: [`super::half`]).
//!
//! Loading checks every tensor the architecture expects (name, dtype, shape, finite values)
//! and fails with an error that names the file and the tensor, so that a bad file is refused at
//! start-up, never discovered by the control loop.

use super::bounds::BoundsError;
use super::half::WeightsDtype;
use super::mlp::{MlpSpec, ResidualMlp, TensorSlot};
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What can be wrong with a weight file.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause (in the message, not a separate source, so it is printed once).
        error: std::io::Error,
    },
    /// Not a safetensors file.
    #[error("{path}: not a valid safetensors file: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A tensor the architecture needs is absent.
    #[error("{path}: tensor `{tensor}` is missing (the architecture needs it)")]
    Missing {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
    },
    /// A tensor the architecture does not have.
    #[error("{path}: tensor `{tensor}` is not part of this architecture")]
    Unexpected {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
    },
    /// A tensor of another element type.
    #[error("{path}: tensor `{tensor}` has dtype {found}, expected {expected}")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
        /// The dtype found.
        found: String,
        /// The dtype the card says (F32 unless its `weights_dtype` says otherwise).
        expected: String,
    },
    /// A tensor of another shape.
    #[error("{path}: tensor `{tensor}` has shape {found:?}, expected {expected:?}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
        /// Shape found.
        found: Vec<usize>,
        /// Shape expected.
        expected: Vec<usize>,
    },
    /// The architecture is out of bounds ([`super::bounds`]).
    #[error("{path}: {error}")]
    Bounds {
        /// The file.
        path: PathBuf,
        /// The size at fault, naming the field.
        error: BoundsError,
    },
    /// The architecture needs another number of values than the file's tensors hold.
    #[error("{path}: the architecture needs {needed} values, the file's tensors hold {found}")]
    Size {
        /// The file.
        path: PathBuf,
        /// Values the architecture lays out.
        needed: usize,
        /// Values the file's tensors hold.
        found: usize,
    },
    /// NaN or infinity inside a tensor.
    #[error("{path}: tensor `{tensor}` holds a non-finite value at flat index {index}")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
        /// Flat index of the first bad value.
        index: usize,
    },
}

/// Writes the parameters of `mlp` to `path` with `metadata` in the safetensors header.
pub fn save_mlp(
    path: &Path,
    mlp: &ResidualMlp,
    metadata: Option<HashMap<String, String>>,
) -> Result<(), WeightsError> {
    save_tensors(path, &mlp.spec().tensors(), mlp.params(), metadata)
}

/// Writes a flat parameter buffer laid out as `slots` (each tensor's name, shape and offset) to
/// `path`: the one safetensors writer behind every model robocap saves.
///
/// # Panics
/// When a slot reaches past the end of `params`.
pub fn save_tensors(
    path: &Path,
    slots: &[TensorSlot],
    params: &[f32],
    metadata: Option<HashMap<String, String>>,
) -> Result<(), WeightsError> {
    save_tensors_as(path, slots, params, metadata, WeightsDtype::F32)
}

/// [`save_tensors`] storing every value as `dtype` (rounded to nearest, ties to even).
///
/// # Panics
/// When a slot reaches past the end of `params`.
pub fn save_tensors_as(
    path: &Path,
    slots: &[TensorSlot],
    params: &[f32],
    metadata: Option<HashMap<String, String>>,
    dtype: WeightsDtype,
) -> Result<(), WeightsError> {
    let bytes: Vec<u8> = match dtype.half() {
        None => params.iter().flat_map(|v| v.to_le_bytes()).collect(),
        Some(h) => params
            .iter()
            .flat_map(|v| h.encode(*v).to_le_bytes())
            .collect(),
    };
    let width = dtype.bytes();
    let views: Vec<(String, TensorView<'_>)> = slots
        .iter()
        .map(|s| {
            let data = &bytes[s.offset * width..(s.offset + s.len()) * width];
            let view = TensorView::new(safetensors_dtype(dtype), s.shape.clone(), data)
                .expect("consistent view");
            (s.name.clone(), view)
        })
        .collect();
    let io = |error| WeightsError::Io {
        path: path.to_owned(),
        error,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let serialized = safetensors::serialize(views, metadata).map_err(|e| WeightsError::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    crate::output::write_atomic(path, &serialized).map_err(io)
}

/// The safetensors dtype of a [`WeightsDtype`].
fn safetensors_dtype(dtype: WeightsDtype) -> Dtype {
    match dtype {
        WeightsDtype::F32 => Dtype::F32,
        WeightsDtype::F16 => Dtype::F16,
        WeightsDtype::Bf16 => Dtype::BF16,
    }
}

/// Writes the parameters of `mlp` to `path`, every tensor as `dtype`.
pub fn save_mlp_as(
    path: &Path,
    mlp: &ResidualMlp,
    metadata: Option<HashMap<String, String>>,
    dtype: WeightsDtype,
) -> Result<(), WeightsError> {
    save_tensors_as(path, &mlp.spec().tensors(), mlp.params(), metadata, dtype)
}

/// Reads a weight file for the architecture `spec`, checking every tensor.
pub fn load_mlp(path: &Path, spec: MlpSpec) -> Result<ResidualMlp, WeightsError> {
    load_mlp_as(path, spec, WeightsDtype::F32)
}

/// [`load_mlp`] of a file whose tensors are all `dtype`, widened to f32 (exactly).
pub fn load_mlp_as(
    path: &Path,
    spec: MlpSpec,
    dtype: WeightsDtype,
) -> Result<ResidualMlp, WeightsError> {
    check_spec(path, &spec)?;
    let bytes = std::fs::read(path).map_err(|error| WeightsError::Io {
        path: path.to_owned(),
        error,
    })?;
    mlp_from_bytes_as(path, &bytes, spec, dtype)
}

/// Parses safetensors bytes (named `path` in errors) for the architecture `spec`.
pub fn mlp_from_bytes(
    path: &Path,
    bytes: &[u8],
    spec: MlpSpec,
) -> Result<ResidualMlp, WeightsError> {
    mlp_from_bytes_as(path, bytes, spec, WeightsDtype::F32)
}

/// [`mlp_from_bytes`] of a file whose tensors are all `dtype`, widened to f32 (exactly).
pub fn mlp_from_bytes_as(
    path: &Path,
    bytes: &[u8],
    spec: MlpSpec,
    dtype: WeightsDtype,
) -> Result<ResidualMlp, WeightsError> {
    check_spec(path, &spec)?;
    let params = tensors_from_bytes_as(path, bytes, &spec.tensors(), spec.param_count(), dtype)?;
    Ok(ResidualMlp::from_params(spec, params))
}

/// The architecture's sizes within [`super::bounds`] before any tensor is laid out.
fn check_spec(path: &Path, spec: &MlpSpec) -> Result<(), WeightsError> {
    spec.check_bounds("architecture")
        .map(|_| ())
        .map_err(|error| WeightsError::Bounds {
            path: path.to_owned(),
            error,
        })
}

/// Reads a weight file into a flat buffer of `param_count` values laid out as `slots`, checking
/// that the file holds exactly these tensors (names, F32, shapes) and only finite values.
pub fn load_tensors(
    path: &Path,
    slots: &[TensorSlot],
    param_count: usize,
) -> Result<Vec<f32>, WeightsError> {
    let bytes = std::fs::read(path).map_err(|error| WeightsError::Io {
        path: path.to_owned(),
        error,
    })?;
    tensors_from_bytes(path, &bytes, slots, param_count)
}

/// [`load_tensors`] on bytes already read (named `path` in errors).
pub fn tensors_from_bytes(
    path: &Path,
    bytes: &[u8],
    slots: &[TensorSlot],
    param_count: usize,
) -> Result<Vec<f32>, WeightsError> {
    tensors_from_bytes_as(path, bytes, slots, param_count, WeightsDtype::F32)
}

/// [`tensors_from_bytes`] of a file whose tensors are all `dtype`, widened to f32.
pub fn tensors_from_bytes_as(
    path: &Path,
    bytes: &[u8],
    slots: &[TensorSlot],
    param_count: usize,
    dtype: WeightsDtype,
) -> Result<Vec<f32>, WeightsError> {
    let expected = safetensors_dtype(dtype);
    let width = dtype.bytes();
    let file = SafeTensors::deserialize(bytes).map_err(|e| WeightsError::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    for name in file.names() {
        if !slots.iter().any(|s| s.name == *name) {
            return Err(WeightsError::Unexpected {
                path: path.to_owned(),
                tensor: name.to_string(),
            });
        }
    }
    // Every tensor the card names is checked against the file (name, dtype, shape) before the
    // buffer is allocated, so its size is what the file actually holds, never only what the
    // card claims.
    let mut views = Vec::with_capacity(slots.len());
    for slot in slots {
        let err_path = || path.to_owned();
        let view = file.tensor(&slot.name).map_err(|_| WeightsError::Missing {
            path: err_path(),
            tensor: slot.name.clone(),
        })?;
        if view.dtype() != expected {
            return Err(WeightsError::Dtype {
                path: err_path(),
                tensor: slot.name.clone(),
                found: format!("{:?}", view.dtype()),
                expected: format!("{expected:?}"),
            });
        }
        if view.shape() != slot.shape.as_slice() {
            return Err(WeightsError::Shape {
                path: err_path(),
                tensor: slot.name.clone(),
                found: view.shape().to_vec(),
                expected: slot.shape.clone(),
            });
        }
        views.push(view);
    }
    let in_file: usize = views.iter().map(|v| v.data().len() / width).sum();
    let laid_out = slots.iter().map(|s| s.offset.checked_add(s.len())).max();
    if in_file != param_count || laid_out.is_some_and(|end| end != Some(param_count)) {
        return Err(WeightsError::Size {
            path: path.to_owned(),
            needed: param_count,
            found: in_file,
        });
    }
    let mut params = vec![0.0f32; param_count];
    for (slot, view) in slots.iter().zip(&views) {
        let dst = &mut params[slot.range()];
        for (i, (d, chunk)) in dst
            .iter_mut()
            .zip(view.data().chunks_exact(width))
            .enumerate()
        {
            let v = match dtype.half() {
                None => f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]),
                Some(h) => h.decode(u16::from_le_bytes([chunk[0], chunk[1]])),
            };
            if !v.is_finite() {
                return Err(WeightsError::NonFinite {
                    path: path.to_owned(),
                    tensor: slot.name.clone(),
                    index: i,
                });
            }
            *d = v;
        }
    }
    Ok(params)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::EmbeddingSpec;
    use crate::rng::Rng;

    fn spec() -> MlpSpec {
        MlpSpec {
            inputs: 4,
            embedding: Some(EmbeddingSpec { rows: 2, dim: 3 }),
            hidden: 5,
            blocks: 2,
            outputs: 3,
            output_relu: true,
            dropout: 0.05,
        }
    }

    #[test]
    fn save_then_load_is_identical() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let mlp = ResidualMlp::init(spec(), &mut Rng::seed_from_u64(3));
        save_mlp(&path, &mlp, None).unwrap();
        let back = load_mlp(&path, spec()).unwrap();
        assert_eq!(back.params(), mlp.params());
    }

    #[test]
    fn half_files_round_trip_to_the_rounded_values_and_a_wrong_dtype_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let mlp = ResidualMlp::init(spec(), &mut Rng::seed_from_u64(3));
        for dtype in [WeightsDtype::F16, WeightsDtype::Bf16] {
            save_mlp_as(&path, &mlp, None, dtype).unwrap();
            let back = load_mlp_as(&path, spec(), dtype).unwrap();
            let rounded: Vec<f32> = mlp.params().iter().map(|v| dtype.round(*v)).collect();
            assert_eq!(back.params(), rounded.as_slice(), "{dtype:?}");
            let e = load_mlp(&path, spec()).unwrap_err().to_string();
            assert!(e.contains("expected F32") && e.contains("has dtype"), "{e}");
        }
        let bytes = std::fs::metadata(&path).unwrap().len();
        save_mlp(&path, &mlp, None).unwrap();
        assert!(bytes < std::fs::metadata(&path).unwrap().len());
    }

    #[test]
    fn errors_name_the_tensor() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let mut mlp = ResidualMlp::init(spec(), &mut Rng::seed_from_u64(3));
        save_mlp(&path, &mlp, None).unwrap();

        let mut other = spec();
        other.hidden = 6;
        let e = load_mlp(&path, other).unwrap_err().to_string();
        assert!(
            e.contains("`projection.weight`") && e.contains("shape"),
            "{e}"
        );

        let mut more_blocks = spec();
        more_blocks.blocks = 3;
        let e = load_mlp(&path, more_blocks).unwrap_err().to_string();
        assert!(e.contains("`linears.2.weight` is missing"), "{e}");

        let mut fewer = spec();
        fewer.blocks = 1;
        let e = load_mlp(&path, fewer).unwrap_err().to_string();
        assert!(e.contains("`linears.1.") && e.contains("not part"), "{e}");

        let slot = spec()
            .tensors()
            .into_iter()
            .find(|s| s.name == "out.bias")
            .unwrap();
        mlp.params_mut()[slot.offset + 1] = f32::NAN;
        save_mlp(&path, &mlp, None).unwrap();
        let e = load_mlp(&path, spec()).unwrap_err().to_string();
        assert!(e.contains("`out.bias`") && e.contains("index 1"), "{e}");

        std::fs::write(&path, b"garbage").unwrap();
        let e = load_mlp(&path, spec()).unwrap_err().to_string();
        assert!(e.contains("not a valid safetensors"), "{e}");
    }
}
