//! `robocap-train convert`: a trained PWP stored as f16 or bf16 weights.

use anyhow::{Context, Result};
use clap::Args;
use robocap::nn::WeightsDtype;
use robocap::pwp::PwpModel;
use sha2::{Digest, Sha256};
use std::path::PathBuf;

pub const LONG_ABOUT: &str = "\
Store a trained PWP's weights as f16 or bf16: every tensor rounded to nearest (ties to even),
the card beside the new file saying `weights_dtype`. A predictor loading it runs the
hand-written 16-bit matrix-vector kernel (AVX2 + F16C/FMA where the CPU has them, portable
otherwise) on half the bytes of the f32 weights, which then stay in a core's L2 between control
ticks. The card's metrics stay those of the model converted from (`metrics.converted_from` says
so, `metrics.converted_from_sha256` names its weight file); measure the converted one with
`robocap eval-pwp` (docs/benchmarks.md). Converting back to f32 gives the rounded values, not
the original ones.

Examples:
  robocap-train convert --model models/pwp.safetensors --dtype f16 --out models/pwp-f16.safetensors
  robocap-train convert --model models/pwp.safetensors --dtype bf16 --out /tmp/pwp-bf16.safetensors";

#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// The PWP to convert (safetensors, card beside it).
    #[arg(long)]
    pub model: PathBuf,
    /// f16, bf16 (or f32).
    #[arg(long, default_value = "f16")]
    pub dtype: WeightsDtype,
    /// Where the converted weights go (the card beside them, `<stem>.json`).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing file.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: ConvertArgs) -> Result<()> {
    anyhow::ensure!(
        args.force || !args.out.exists(),
        "{} exists; pass --force to replace it",
        args.out.display()
    );
    anyhow::ensure!(
        args.out != args.model,
        "--out is the model itself; write the converted weights beside it"
    );
    let model =
        PwpModel::load(&args.model).with_context(|| format!("loading {}", args.model.display()))?;
    let from = model.card.kind.weights_dtype;
    let mut converted = model.converted(args.dtype);
    // The weight file's hash changes with its dtype; the card keeps the source's, so that what
    // was fitted for the source (an overpour calibration's pwp_sha256) can be traced to it.
    let source =
        std::fs::read(&args.model).with_context(|| format!("reading {}", args.model.display()))?;
    converted.card.metrics.insert(
        "converted_from_sha256".into(),
        serde_json::json!(format!("{:x}", Sha256::digest(&source))),
    );
    let max_change = model
        .mlp
        .params()
        .iter()
        .zip(converted.mlp.params())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    converted
        .save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let bytes = |p: &std::path::Path| std::fs::metadata(p).map_or(0, |m| m.len());
    println!(
        "{} ({}, {} bytes) -> {} ({}, {} bytes); {} parameters, largest change {:.3e}",
        args.model.display(),
        from.name(),
        bytes(&args.model),
        args.out.display(),
        args.dtype.name(),
        bytes(&args.out),
        model.mlp.params().len(),
        max_change
    );
    Ok(())
}
