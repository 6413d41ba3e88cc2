"""Single-sample latency of each WN&CNet runtime path (paper: 950 Hz on a Cool Pi).

    python benchmarks/inference.py [--model models/wncnet.ckpt]

Uses the trained model when it exists, else a freshly initialised network of the
``train`` architecture in params.yaml (latency does not depend on the weights).
Writes ``results/metrics/inference_bench.json``. One thread.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

from paperlib import config
from paperlib.policy.export import (
    NumpyPolicy,
    OnnxPolicy,
    TorchPolicy,
    export_onnx,
    export_torchscript,
)
from paperlib.policy.network import NetConfig, WNCNet
from paperlib.policy.train import load_checkpoint
from planner import machine


def latency(fn, x: np.ndarray, n: int) -> np.ndarray:
    for _ in range(200):
        fn(x)
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(x)
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3  # us


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--model", default="models/wncnet.ckpt")
    ap.add_argument("-n", type=int, default=20000)
    ap.add_argument("--out", default="results/metrics/inference_bench.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    P = config.load(a.params)
    if Path(a.model).exists():
        model, _ = load_checkpoint(a.model)
        source = a.model
    else:
        model = WNCNet(NetConfig(tuple(P.train.hidden), P.train.activation)).eval()
        source = "untrained network of params.yaml train architecture"
    x = np.random.default_rng(0).normal(size=13).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        export_torchscript(model, Path(tmp) / "m.pt")
        export_onnx(model, Path(tmp) / "m.onnx")
        paths = {
            "eager_torch": TorchPolicy(model),
            "torchscript": TorchPolicy.load_torchscript(Path(tmp) / "m.pt"),
            "onnxruntime": OnnxPolicy(Path(tmp) / "m.onnx"),
            "numpy_float32": NumpyPolicy(model),
        }
        res = {}
        for name, fn in paths.items():
            us = latency(fn, x, a.n)
            res[name] = {
                "median_us": float(np.median(us)),
                "p99_us": float(np.percentile(us, 99)),
                "rate_khz": float(1e3 / np.median(us)),
            }
            print(name, res[name], flush=True)
    out = {
        "machine": machine(),
        "model": source,
        "architecture": f"13-{'-'.join(map(str, P.train.hidden))}-4 {P.train.activation}",
        "threads": 1,
        "paths": res,
        "fastest": min(res, key=lambda k: res[k]["median_us"]),
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
