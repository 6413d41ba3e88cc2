"""How the CPU's floating-point code paths move the pipeline's numbers, and what the pins fix.

    python benchmarks/numerics.py [--root .]

Each setting runs in a fresh interpreter (the variables are read when the libraries
load): (a) DAgger's round-0 flights, the behaviour-cloned net of ``models_bc/`` flown on
the ``dagger`` tasks (``paperlib.dagger.stage.fly``, what the stage flies first),
(b) that net's NumPy forward pass on 1000 random inputs (one sim_compare batch), and
(c) 30 epochs of Adam on a fresh ``WNCNet`` of the pipeline's architecture and random
data (torch, one thread). For each it reports the mean flown wp1 error to all digits and
SHA-256 prefixes of the flown states, of the net's outputs and of the trained weights.
Settings: this machine's defaults, the kernel pins of ``paperlib.numerics``, and one
change at a time.
Writes ``results/metrics/numerics.json``. Needs ``models_bc/`` and ``data/cpc_dataset``
(``dvc repro train``); about 5 minutes here.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

from paperlib.numerics import PINS
from planner import machine

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {
    "defaults": {},
    "pinned": PINS,
    "pinned, OpenBLAS Sandybridge kernel": {**PINS, "OPENBLAS_CORETYPE": "Sandybridge"},
    "pinned, 2 OpenBLAS threads": {**PINS, "OPENBLAS_NUM_THREADS": "2"},
    "pinned, torch without SIMD": {**PINS, "ATEN_CPU_CAPABILITY": "default"},
    "pinned, MKL compatible path": {**PINS, "MKL_CBWR": "COMPATIBLE"},
}


def _digest(a) -> str:
    import numpy as np

    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def child(root: Path) -> dict:
    """The two computations, in this interpreter's environment."""
    import numpy as np

    from paperlib import config
    from paperlib.dagger.stage import _tasks, fly
    from paperlib.policy.export import NumpyPolicy
    from paperlib.policy.train import load_checkpoint

    P = config.load(root / "params.yaml")
    model, _ = load_checkpoint(root / "models_bc" / "wncnet.ckpt")
    ids = _tasks(P, root / "data" / "cpc_dataset")
    res, fm, *_ = fly(P, model, ids)
    z = np.random.default_rng(0).standard_normal((1000, model.cfg.n_in)).astype(np.float32)
    net_out = NumpyPolicy(model)(model.in_mean.numpy() + z * model.in_std.numpy())

    return {
        "dagger_round0_tasks": len(ids),
        "dagger_round0_wp1_err_mean_m": repr(float(np.mean(fm.wp1_err_m))),
        "dagger_round0_states_sha256": _digest(res.x),
        "net_1000_inputs_sha256": _digest(net_out),
        "torch_train_weights_sha256": torch_train_digest(model.cfg),
    }


def torch_train_digest(cfg) -> str:
    """Part (c): SHA-256 prefix of a fresh ``WNCNet(cfg)`` after 30 epochs of Adam on
    random data, one thread (only torch's kernels and MKL's GEMM decide it)."""
    import torch

    from paperlib.policy.network import WNCNet

    torch.manual_seed(0)
    torch.set_num_threads(1)
    net = WNCNet(cfg)  # a fresh net of the pipeline's architecture
    X, Y = torch.randn(4096, cfg.n_in), torch.randn(4096, 4)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(30):
        for b in range(0, len(X), 512):
            opt.zero_grad()
            loss = torch.nn.functional.mse_loss(
                net.forward_normalised(X[b : b + 512]), Y[b : b + 512]
            )
            loss.backward()
            opt.step()
    return _digest(torch.cat([p.detach().flatten() for p in net.parameters()]).numpy())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(ROOT), help="a checkout whose pipeline ran train")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(ROOT / "results" / "metrics" / "numerics.json"))
    args = ap.parse_args()
    root = Path(args.root)
    if args.child:
        print(json.dumps(child(root)))
        return
    base = {k: v for k, v in os.environ.items() if k not in PINS}
    runs = {}
    for name, env in SETTINGS.items():
        cmd = [sys.executable, __file__, "--child", "--root", str(root)]
        out = subprocess.run(cmd, env={**base, **env}, capture_output=True, text=True)
        if out.returncode:
            raise SystemExit(f"setting {name!r} failed:\n{out.stderr}")
        runs[name] = {"env": env, **json.loads(out.stdout.splitlines()[-1])}
        print(name, json.dumps(runs[name]), flush=True)
    Path(args.out).write_text(json.dumps({"machine": machine(), "runs": runs}, indent=2) + "\n")


if __name__ == "__main__":
    main()
