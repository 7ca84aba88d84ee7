//! Limits on every size a model card can give, checked with checked arithmetic before anything
//! is allocated or laid out: a card is a file from outside, and `hidden = 4294967297` or
//! `blocks = 10^12` must be a clear error naming the field, not an abort or a hang.
//!
//! The limits are far above any model robocap trains (the PWP has ~21 k parameters, the
//! live classifier ~2 M) and far below what would exhaust a lab PC.

use super::mlp::MlpSpec;

/// Largest width of any layer, input or embedding row.
pub const MAX_WIDTH: usize = 1 << 16;
/// Most residual blocks.
pub const MAX_BLOCKS: usize = 256;
/// Most rows of an embedding (substances) or classes of one kind.
pub const MAX_ROWS: usize = 4096;
/// Most parameters of one model (256 MB of F32).
pub const MAX_PARAMS: usize = 1 << 26;
/// Most hidden layers of a plain MLP.
pub const MAX_LAYERS: usize = 64;

/// A size of a model card outside the limits above; each variant names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundsError {
    /// A size outside `min..=max`.
    #[error("{field} is {value}, must be {min}..={max}")]
    OutOfRange {
        /// The field, e.g. `architecture.hidden`.
        field: String,
        /// The size the card gives.
        value: usize,
        /// Smallest allowed.
        min: usize,
        /// Largest allowed.
        max: usize,
    },
    /// The product of two sizes (an embedding's rows x dim) is above [`MAX_PARAMS`] or
    /// overflows.
    #[error("{field} ({a} x {b}) is more than {MAX_PARAMS}")]
    Product {
        /// The field, e.g. `architecture.embedding`.
        field: String,
        /// First factor.
        a: usize,
        /// Second factor.
        b: usize,
    },
    /// The layers together need more than [`MAX_PARAMS`] parameters (or overflow).
    #[error("{field} needs more than {MAX_PARAMS} parameters")]
    TooManyParams {
        /// The network, e.g. `architecture` or `network (container MLP)`.
        field: String,
    },
    /// More hidden layers than [`MAX_LAYERS`].
    #[error("{field} has {layers} layers, at most {MAX_LAYERS}")]
    TooManyLayers {
        /// The list of widths, e.g. `network.hidden`.
        field: String,
        /// How many the card gives.
        layers: usize,
    },
    /// A dropout probability outside `[0, 1)`.
    #[error("{field} is {value}, must lie in [0, 1)")]
    Dropout {
        /// The field, e.g. `architecture.dropout`.
        field: String,
        /// The probability the card gives.
        value: f32,
    },
}

/// `value` of `field` in `1..=max`, or the error naming the field.
pub fn bounded(field: &str, value: usize, max: usize) -> Result<usize, BoundsError> {
    if value == 0 || value > max {
        return Err(BoundsError::OutOfRange {
            field: field.to_owned(),
            value,
            min: 1,
            max,
        });
    }
    Ok(value)
}

/// `a * b` of the named fields, or an error naming both.
pub fn product(field: &str, a: usize, b: usize) -> Result<usize, BoundsError> {
    a.checked_mul(b)
        .filter(|n| *n <= MAX_PARAMS)
        .ok_or_else(|| BoundsError::Product {
            field: field.to_owned(),
            a,
            b,
        })
}

/// `total + n` within [`MAX_PARAMS`], or [`BoundsError::TooManyParams`] naming `field`; `n` is
/// `None` when computing it overflowed.
pub fn add_params(field: &str, total: usize, n: Option<usize>) -> Result<usize, BoundsError> {
    n.and_then(|n| n.checked_add(total))
        .filter(|t| *t <= MAX_PARAMS)
        .ok_or_else(|| BoundsError::TooManyParams {
            field: field.to_owned(),
        })
}

/// Parameters of the layers whose widths are `widths` (weights and biases), checked.
pub fn layer_params(field: &str, widths: &[usize]) -> Result<usize, BoundsError> {
    let mut total = 0usize;
    for w in widths.windows(2) {
        let layer = w[0].checked_mul(w[1]).and_then(|n| n.checked_add(w[1]));
        total = add_params(field, total, layer)?;
    }
    Ok(total)
}

impl MlpSpec {
    /// Checks every size against the limits above and the total parameter count with checked
    /// arithmetic, and the dropout probability in `[0, 1)`; the message names the field under
    /// `field` (e.g. `architecture`). Every card's `validate` calls it first, and the weight
    /// loader calls it again before laying out tensors.
    pub fn check_bounds(&self, field: &str) -> Result<usize, BoundsError> {
        bounded(&format!("{field}.inputs"), self.inputs, MAX_WIDTH)?;
        bounded(&format!("{field}.hidden"), self.hidden, MAX_WIDTH)?;
        bounded(&format!("{field}.outputs"), self.outputs, MAX_WIDTH)?;
        if self.blocks > MAX_BLOCKS {
            return Err(BoundsError::OutOfRange {
                field: format!("{field}.blocks"),
                value: self.blocks,
                min: 0,
                max: MAX_BLOCKS,
            });
        }
        let mut total = 0usize;
        if let Some(e) = self.embedding {
            bounded(&format!("{field}.embedding.rows"), e.rows, MAX_ROWS)?;
            bounded(&format!("{field}.embedding.dim"), e.dim, MAX_WIDTH)?;
            total = product(&format!("{field}.embedding"), e.rows, e.dim)?;
        }
        let first = self.inputs + self.embedding.map_or(0, |e| e.dim);
        let layer = |inputs: usize, outputs: usize| {
            inputs
                .checked_mul(outputs)
                .and_then(|n| n.checked_add(outputs))
        };
        total = add_params(field, total, layer(first, self.hidden))?;
        let blocks = layer(self.hidden, self.hidden).and_then(|b| b.checked_mul(self.blocks));
        total = add_params(field, total, blocks)?;
        total = add_params(field, total, layer(self.hidden, self.outputs))?;
        if !(self.dropout.is_finite() && (0.0..1.0).contains(&self.dropout)) {
            return Err(BoundsError::Dropout {
                field: format!("{field}.dropout"),
                value: self.dropout,
            });
        }
        Ok(total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::EmbeddingSpec;

    fn spec() -> MlpSpec {
        MlpSpec {
            inputs: 100,
            embedding: Some(EmbeddingSpec { rows: 9, dim: 4 }),
            hidden: 64,
            blocks: 2,
            outputs: 3,
            output_relu: true,
            dropout: 0.1,
        }
    }

    #[test]
    fn the_count_agrees_with_the_layout() {
        assert_eq!(spec().check_bounds("a").unwrap(), spec().param_count());
    }

    #[test]
    fn absurd_sizes_are_named() {
        type Change = fn(&mut MlpSpec);
        let cases: [(Change, &str); 7] = [
            (|s| s.hidden = 4294967297, "a.hidden"),
            (|s| s.blocks = 1_000_000_000_000, "a.blocks"),
            (|s| s.inputs = 0, "a.inputs"),
            (|s| s.outputs = usize::MAX, "a.outputs"),
            (
                |s| {
                    s.embedding = Some(EmbeddingSpec {
                        rows: 1 << 40,
                        dim: 4,
                    })
                },
                "a.embedding.rows",
            ),
            (|s| s.dropout = 7.5, "a.dropout"),
            (
                |s| {
                    s.hidden = 60000;
                    s.blocks = 200
                },
                "parameters",
            ),
        ];
        for (change, field) in cases {
            let mut s = spec();
            change(&mut s);
            let e = s.check_bounds("a").unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
    }
}
