"""The PWP's batch-1 forward in ONNX Runtime and in PyTorch eager, for benches/peers.rs.

Both peers run the network of the shipped card on the inputs robocap already encoded (the
normalized window, the wrist angle and the history block means: what `InputEncoder` writes),
so the three runtimes time the same thing: the MLP forward from the encoded vector and the
substance row to the three outputs, embedding lookup included.

The ONNX graph is built by hand from the card's architecture with the `onnx` package (no
PyTorch needed): Gather(embedding, row) -> Concat -> Gemm+Relu -> blocks of
Gemm+Relu+Add -> Gemm (+Relu), the weights read from the safetensors file as robocap reads
them. The PyTorch module is the authors' MLP_2_10_resnet_class shape with the same tensor
names, so the file loads with load_state_dict.

Run by `cargo bench --bench peers` (which passes the arguments); by hand:
    target/bench-pyenv/bin/python benches/peers/pwp_peers.py --model models/pwp.safetensors \
        --inputs target/peers/inputs.json --out target/peers/python.json
"""

import argparse
import json
import os
import sys
import time

import numpy as np
from safetensors.numpy import load_file


def load_model(path):
    card_path = os.path.splitext(path)[0] + ".json"
    with open(card_path) as f:
        card = json.load(f)
    dtype = card.get("weights_dtype", "f32")
    tensors = {k: v.astype(np.float32) for k, v in load_file(path).items()}
    return card["architecture"], tensors, dtype


def build_onnx(spec, t, path):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits = [], []

    def init(name):
        inits.append(numpy_helper.from_array(t[name], name))
        return name

    def gemm(inp, prefix, out):
        nodes.append(
            helper.make_node(
                "Gemm", [inp, init(prefix + ".weight"), init(prefix + ".bias")], [out], transB=1
            )
        )
        return out

    def relu(inp, out):
        nodes.append(helper.make_node("Relu", [inp], [out]))
        return out

    nodes.append(helper.make_node("Gather", [init("embedding.weight"), "row"], ["emb"], axis=0))
    nodes.append(helper.make_node("Concat", ["x", "emb"], ["input"], axis=1))
    h = relu(gemm("input", "projection", "p"), "h0")
    for i in range(spec["blocks"]):
        r = relu(gemm(h, f"linears.{i}", f"l{i}"), f"r{i}")
        nodes.append(helper.make_node("Add", [h, r], [f"h{i + 1}"]))
        h = f"h{i + 1}"
    y = gemm(h, "out", "z")
    if spec["output_relu"]:
        y = relu(y, "y")
    else:
        nodes.append(helper.make_node("Identity", [y], ["y"]))
    graph = helper.make_graph(
        nodes,
        "pwp",
        [
            helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, spec["inputs"]]),
            helper.make_tensor_value_info("row", TensorProto.INT64, [1]),
        ],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, spec["outputs"]])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    onnx.checker.check_model(model)
    onnx.save(model, path)
    return onnx.__version__


def time_calls(call, n, calls):
    """Per-call wall times (ns) of `calls` calls cycling through the n inputs, after a
    warm-up of n calls."""
    for i in range(n):
        call(i)
    times = np.empty(calls, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(calls):
        i = k % n
        t0 = clock()
        call(i)
        times[k] = clock() - t0
    return times


def stats(times):
    us = times / 1e3
    return {
        "calls": int(len(us)),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(np.mean(us)),
        "min_us": float(np.min(us)),
    }


def run_onnxruntime(spec, t, xs, rows, calls, onnx_path):
    import onnxruntime as ort

    onnx_version = build_onnx(spec, t, onnx_path)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    feeds = [{"x": xs[i : i + 1], "row": rows[i : i + 1]} for i in range(len(xs))]
    outs = np.stack([sess.run(["y"], f)[0][0] for f in feeds])
    times = time_calls(lambda i: sess.run(["y"], feeds[i]), len(xs), calls)
    return {
        "version": ort.__version__,
        "onnx_version": onnx_version,
        "threads": "intra_op 1, inter_op 1, sequential, ORT_ENABLE_ALL, CPUExecutionProvider",
        "onnx_file": onnx_path,
        **stats(times),
    }, outs


def run_torch(spec, t, xs, rows, calls):
    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)

    class Pwp(torch.nn.Module):
        def __init__(self):
            super().__init__()
            e = spec["embedding"]
            width = spec["inputs"] + e["dim"]
            self.embedding = torch.nn.Embedding(e["rows"], e["dim"])
            self.projection = torch.nn.Linear(width, spec["hidden"])
            self.linears = torch.nn.ModuleList(
                torch.nn.Linear(spec["hidden"], spec["hidden"]) for _ in range(spec["blocks"])
            )
            self.out = torch.nn.Linear(spec["hidden"], spec["outputs"])

        def forward(self, x, row):
            h = torch.relu(self.projection(torch.cat([x, self.embedding(row)], dim=1)))
            for lin in self.linears:
                h = h + torch.relu(lin(h))
            y = self.out(h)
            return torch.relu(y) if spec["output_relu"] else y

    model = Pwp().eval()
    model.load_state_dict({k: torch.from_numpy(v) for k, v in t.items()})
    xt = [torch.from_numpy(xs[i : i + 1]) for i in range(len(xs))]
    rt = [torch.from_numpy(rows[i : i + 1]) for i in range(len(xs))]
    with torch.inference_mode():
        outs = np.stack([model(xt[i], rt[i])[0].numpy() for i in range(len(xs))])
        times = time_calls(lambda i: model(xt[i], rt[i]), len(xs), calls)
    return {
        "version": torch.__version__,
        "threads": "torch.set_num_threads(1), inference_mode, eager",
        **stats(times),
    }, outs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--inputs", required=True, help="manifest written by benches/peers.rs")
    ap.add_argument("--out", required=True)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()

    with open(args.inputs) as f:
        manifest = json.load(f)
    spec, t, dtype = load_model(args.model)
    if dtype != "f32":
        sys.exit(f"{args.model}: weights_dtype {dtype}; the peers run the f32 model")
    width, n = manifest["width"], manifest["count"]
    xs = np.fromfile(manifest["inputs"], dtype="<f4").reshape(n, width)
    rows = np.asarray(manifest["rows"], dtype=np.int64)
    assert width == spec["inputs"], (width, spec["inputs"])

    result = {"python": sys.version.split()[0], "numpy": np.__version__}
    onnx_path = os.path.join(os.path.dirname(args.out), "pwp.onnx")
    for name, run in [
        ("onnxruntime", lambda: run_onnxruntime(spec, t, xs, rows, args.calls, onnx_path)),
        ("pytorch", lambda: run_torch(spec, t, xs, rows, args.calls)),
    ]:
        try:
            info, outs = run()
        except ImportError as e:
            result[name] = {"skipped": f"cannot import it: {e}"}
            print(f"{name}: skipped ({e})", file=sys.stderr)
            continue
        info["outputs"] = outs.astype(np.float64).round(7).tolist()
        result[name] = info
        print(f"{name} {info['version']}: median {info['median_us']:.1f} us", file=sys.stderr)
    with open(args.out, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
