#!/usr/bin/env python3
"""Independent float64 numpy forward pass of a robocap PWP, checked against Rust outputs.

Usage: python3 tests/pwp_reference.py MODEL.safetensors CASES.json

MODEL.safetensors holds the weights under their PyTorch names; the model card MODEL.json
beside it gives the normalization, the sample rate and the architecture. CASES.json is
    {"cases": [{"window": [100 floats], "substance": int, "rust": [dw_g, o_start_s, o_end_s]}]}
with each window sample-major (all electrodes of the oldest sample first), in raw counts.

The network, written out from the paper rather than from the Rust code:
    x   = ((window - mean[e]) / std[e]) ++ embedding[substance]
    h   = ReLU(W_p x + b_p)
    h   = h + ReLU(W_i h + b_i)           for each of the residual blocks (dropout off)
    y   = W_o h + b_o, then ReLU when output_relu
    out = [y0 grams, y1 / sample_rate_hz s, y2 / sample_rate_hz s]

A case agrees when |rust - numpy| <= 1e-5 * max(1, |numpy|) for every output (so an absolute
1e-5 near zero). Exit status: 0 when all agree, 1 when any disagrees (one line per value), 2 on
bad input.
"""

import json
import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

TOLERANCE = 1e-5
OUTPUTS = ("dw_g", "o_start_s", "o_end_s")


def relu(v):
    return np.maximum(v, 0.0)


def f32_then_f64(values):
    """Values exactly as the Rust side holds them (f32), widened to float64."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def forward(weights, card, window, substance):
    arch = card["architecture"]
    electrodes = card["electrodes"]
    mean = f32_then_f64(card["normalization"]["mean"])
    std = f32_then_f64(card["normalization"]["std"])
    counts = f32_then_f64(window).reshape(card["window_samples"], electrodes)
    x = ((counts - mean) / std).reshape(-1)
    x = np.concatenate([x, weights["embedding.weight"][substance]])
    h = relu(weights["projection.weight"] @ x + weights["projection.bias"])
    for i in range(arch["blocks"]):
        h = h + relu(weights[f"linears.{i}.weight"] @ h + weights[f"linears.{i}.bias"])
    y = weights["out.weight"] @ h + weights["out.bias"]
    if arch["output_relu"]:
        y = relu(y)
    rate = card["sample_rate_hz"]
    return np.array([y[0], y[1] / rate, y[2] / rate])


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    model_path, cases_path = Path(argv[1]), Path(argv[2])
    weights = {k: v.astype(np.float64) for k, v in load_file(str(model_path)).items()}
    card = json.loads(model_path.with_suffix(".json").read_text())
    cases = json.loads(cases_path.read_text())["cases"]
    if not cases:
        print(f"{cases_path}: no cases", file=sys.stderr)
        return 2
    expected_len = card["window_samples"] * card["electrodes"]

    failures = []
    max_err = 0.0
    max_abs = 0.0
    for i, case in enumerate(cases):
        if len(case["window"]) != expected_len:
            print(f"case {i}: window has {len(case['window'])} values, "
                  f"expected {expected_len}", file=sys.stderr)
            return 2
        ref = forward(weights, card, case["window"], case["substance"])
        rust = np.asarray(case["rust"], dtype=np.float64)
        max_abs = max(max_abs, float(np.max(np.abs(ref))))
        for name, r, n in zip(OUTPUTS, rust, ref):
            err = abs(r - n)
            max_err = max(max_err, err)
            tol = TOLERANCE * max(1.0, abs(n))
            if not err <= tol:  # also catches NaN
                failures.append(
                    f"case {i} (substance {case['substance']}) {name}: rust {r:.9g} "
                    f"numpy {n:.9g} |diff| {err:.3e} > tol {tol:.3e}")

    print(f"max |rust - numpy| = {max_err:.3e} over {len(cases)} cases x {len(OUTPUTS)} outputs "
          f"(largest |numpy| output {max_abs:.4g})")
    if failures:
        print(f"DISAGREE: {len(failures)} value(s) outside tolerance:")
        for line in failures:
            print("  " + line)
        return 1
    print(f"{len(cases)} cases agree")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
