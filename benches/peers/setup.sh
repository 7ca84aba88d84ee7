#!/usr/bin/env bash
# The Python peers of `cargo bench --bench peers` (docs/benchmarks.md): ONNX Runtime, the onnx
# package that builds its graph, and PyTorch, in a venv of their own under target/ so that CI's
# target/pyenv stays light. Safe to run again: it installs only what is missing.
#
#   bash benches/peers/setup.sh && cargo bench --bench peers
#
# PyTorch comes from PyPI, whose Linux x86_64 wheel brings its CUDA libraries (some GB); set
# ROBOCAP_PEERS_NO_TORCH=1 to leave it out (the bench then says PyTorch was skipped).
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=target/bench-pyenv
pip() { "$venv/bin/pip" install --quiet --disable-pip-version-check "$@"; }
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -c 'import numpy, safetensors, onnx, onnxruntime' 2>/dev/null ||
  pip numpy safetensors onnx onnxruntime
if [ -z "${ROBOCAP_PEERS_NO_TORCH:-}" ]; then
  "$venv/bin/python" -c 'import torch' 2>/dev/null || pip torch
fi
"$venv/bin/python" - <<'PY'
import importlib
for m in ["numpy", "safetensors", "onnx", "onnxruntime", "torch"]:
    try:
        print(f"{m} {importlib.import_module(m).__version__}")
    except ImportError as e:
        print(f"{m}: not installed ({e})")
PY
