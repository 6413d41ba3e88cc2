"""Exports of a trained WN&CNet and the runtime paths that evaluate it.

Every runtime is a callable ``policy(x) -> y`` with ``x`` (B, n_in) or (n_in,) raw inputs and
``y`` (B, 4) or (4,) raw outputs [omega (rad/s), T (N)], float64.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from paperlib.policy.network import WNCNet
from paperlib.policy.train import load_checkpoint

#: File names inside the model directory.
CHECKPOINT, TORCHSCRIPT, ONNX = "wncnet.ckpt", "wncnet.pt", "wncnet.onnx"


def export_torchscript(model: WNCNet, path: str | Path) -> None:
    """TorchScript (the paper deploys with LibTorch); normalisation included."""
    torch.jit.save(torch.jit.script(model.eval()), str(path))


def export_onnx(model: WNCNet, path: str | Path) -> None:
    """ONNX with a dynamic batch axis; normalisation included."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            model.eval(),
            (torch.zeros(1, model.cfg.n_in),),
            str(path),
            dynamo=False,
            input_names=["x"],
            output_names=["y"],
            dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}},
        )


class _Runtime:
    #: the net's pass switch (:attr:`~paperlib.policy.network.NetConfig.pass_radius_m`);
    #: TorchScript and ONNX files hold the MLP alone, so their runtimes have None
    pass_radius_m: float | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        single = x.ndim == 1
        y = self._run(x[None] if single else x)
        return np.asarray(y, dtype=np.float64)[0] if single else np.asarray(y, dtype=np.float64)

    def _run(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class NumpyPolicy(_Runtime):
    """Plain NumPy float32 forward pass: the fastest single-sample path in Python."""

    def __init__(self, model: WNCNet) -> None:
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in model.state_dict().items()}
        self.in_mean, self.in_scale = sd["in_mean"], 1.0 / sd["in_std"]
        self.out_mean, self.out_std = sd["out_mean"], sd["out_std"]
        linear = [m for m in model.mlp if isinstance(m, torch.nn.Linear)]
        self.weights = [lin.weight.detach().numpy().T.astype(np.float32).copy() for lin in linear]
        self.biases = [lin.bias.detach().numpy().astype(np.float32).copy() for lin in linear]
        self.activation = model.cfg.activation
        self.pass_radius_m = model.cfg.pass_radius_m

    def _act(self, h: np.ndarray) -> np.ndarray:
        if self.activation == "softplus":
            # log(1 + exp(h)), overflow-free; equals torch's Softplus (linear above 20) to 1e-8
            return np.logaddexp(h, 0.0, out=h)
        if self.activation == "relu":
            return np.maximum(h, 0.0)
        return np.tanh(h)

    def _run(self, x: np.ndarray) -> np.ndarray:
        h = (x - self.in_mean) * self.in_scale
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = self._act(h @ w + b)
        return (h @ self.weights[-1] + self.biases[-1]) * self.out_std + self.out_mean


class TorchPolicy(_Runtime):
    """Eager PyTorch or a loaded TorchScript module, no autograd."""

    def __init__(self, module: torch.nn.Module) -> None:
        self.module = module.eval()
        if isinstance(module, WNCNet):
            self.pass_radius_m = module.cfg.pass_radius_m

    @classmethod
    def load_torchscript(cls, path: str | Path) -> TorchPolicy:
        return cls(torch.jit.load(str(path), map_location="cpu"))

    def _run(self, x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return self.module(torch.from_numpy(x)).numpy()


class OnnxPolicy(_Runtime):
    """ONNX Runtime session on one CPU thread."""

    def __init__(self, path: str | Path) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def _run(self, x: np.ndarray) -> np.ndarray:
        return self.session.run(None, {"x": x})[0]


def load_policy(model: str | Path) -> tuple[NumpyPolicy, dict[str, Any]]:
    """(NumpyPolicy, checkpoint) from a model directory (``wncnet.ckpt`` inside) or a ``.ckpt``.

    The checkpoint's ``meta["delay_s"]`` is the observation delay the net was trained for.
    """
    path = Path(model)
    path = path / CHECKPOINT if path.is_dir() else path
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path} (train the net: dvc repro dagger)")
    net, ck = load_checkpoint(path)
    return NumpyPolicy(net), ck
