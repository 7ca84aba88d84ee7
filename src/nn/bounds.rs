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

/// `value` of `field` in `1..=max`, or the message naming the field.
pub fn bounded(field: &str, value: usize, max: usize) -> Result<usize, String> {
    if value == 0 || value > max {
        return Err(format!("{field} is {value}, must be 1..={max}"));
    }
    Ok(value)
}

/// `a * b` of the named fields, or a message naming both.
pub fn product(what: &str, a: usize, b: usize) -> Result<usize, String> {
    a.checked_mul(b)
        .filter(|n| *n <= MAX_PARAMS)
        .ok_or_else(|| format!("{what} ({a} x {b}) is more than {MAX_PARAMS}"))
}

/// Parameters of the layers whose widths are `widths` (weights and biases), checked.
pub fn layer_params(field: &str, widths: &[usize]) -> Result<usize, String> {
    let mut total = 0usize;
    for w in widths.windows(2) {
        let layer = w[0]
            .checked_mul(w[1])
            .and_then(|n| n.checked_add(w[1]))
            .and_then(|n| n.checked_add(total))
            .filter(|n| *n <= MAX_PARAMS);
        total = layer.ok_or_else(|| format!("{field} needs more than {MAX_PARAMS} parameters"))?;
    }
    Ok(total)
}

impl MlpSpec {
    /// Checks every size against the limits above and the total parameter count with checked
    /// arithmetic, and the dropout probability in `[0, 1)`; the message names the field under
    /// `field` (e.g. `architecture`). Every card's `validate` calls it first, and the weight
    /// loader calls it again before laying out tensors.
    pub fn check_bounds(&self, field: &str) -> Result<usize, String> {
        bounded(&format!("{field}.inputs"), self.inputs, MAX_WIDTH)?;
        bounded(&format!("{field}.hidden"), self.hidden, MAX_WIDTH)?;
        bounded(&format!("{field}.outputs"), self.outputs, MAX_WIDTH)?;
        if self.blocks > MAX_BLOCKS {
            return Err(format!(
                "{field}.blocks is {}, must be 0..={MAX_BLOCKS}",
                self.blocks
            ));
        }
        let mut total = 0usize;
        if let Some(e) = self.embedding {
            bounded(&format!("{field}.embedding.rows"), e.rows, MAX_ROWS)?;
            bounded(&format!("{field}.embedding.dim"), e.dim, MAX_WIDTH)?;
            total = product(&format!("{field}.embedding"), e.rows, e.dim)?;
        }
        let first = self.inputs + self.embedding.map_or(0, |e| e.dim);
        let too_many = || format!("{field} needs more than {MAX_PARAMS} parameters");
        let mut add = |n: Option<usize>| -> Result<(), String> {
            total = n
                .and_then(|n| n.checked_add(total))
                .filter(|t| *t <= MAX_PARAMS)
                .ok_or_else(too_many)?;
            Ok(())
        };
        add(first
            .checked_mul(self.hidden)
            .and_then(|n| n.checked_add(self.hidden)))?;
        let block = self
            .hidden
            .checked_mul(self.hidden)
            .and_then(|n| n.checked_add(self.hidden));
        add(block.and_then(|b| b.checked_mul(self.blocks)))?;
        add(self
            .hidden
            .checked_mul(self.outputs)
            .and_then(|n| n.checked_add(self.outputs)))?;
        if !(self.dropout.is_finite() && (0.0..1.0).contains(&self.dropout)) {
            return Err(format!(
                "{field}.dropout is {}, must lie in [0, 1)",
                self.dropout
            ));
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
            let e = s.check_bounds("a").unwrap_err();
            assert!(e.contains(field), "{e}");
        }
    }
}
