"""Whether this CPU trains the nets of ``dvc.lock``: a one-minute check, no pipeline data.

    python benchmarks/mkl_branches.py

Runs part (c) of ``benchmarks/numerics.py`` (30 epochs of Adam on a fresh ``WNCNet`` of
the pipeline's architecture, random data, one thread) in a fresh interpreter per setting:
the kernel's pins (``paperlib.numerics.PINS``), then the pins with each branch of MKL's
conditional numerical reproducibility (``MKL_CBWR``). torch's matrix products all go
through MKL's SGEMM (``MKL_VERBOSE=1`` lists them; oneDNN is not called), so this
training is decided by torch's elementwise kernels and MKL's GEMM alone. The SHA-256
prefix of the weights is compared with the one of the lock's machine
(``results/metrics/numerics.json``, setting "pinned"); equal means this CPU's ``train``
stage should give the lock's net, as it did on both AMD machines checked (README:
Reproducibility). Writes ``results/metrics/mkl_branches.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from paperlib.numerics import PINS, pins_apply
from planner import machine

ROOT = Path(__file__).resolve().parents[1]
BRANCHES = ("AUTO", "AVX512", "AVX2,STRICT", "AVX", "SSE4_2", "COMPATIBLE")


def settings() -> dict[str, dict[str, str]]:
    """The pins, then the pins with one other ``MKL_CBWR`` branch each."""
    no_cbwr = {k: v for k, v in PINS.items() if k != "MKL_CBWR"}
    out = {"pinned": dict(PINS), "pinned, no MKL_CBWR": no_cbwr}
    return out | {f"pinned, MKL_CBWR={b}": {**PINS, "MKL_CBWR": b} for b in BRANCHES}


def child(params: Path) -> str:
    from numerics import torch_train_digest
    from paperlib import config
    from paperlib.policy.stage import configs

    return torch_train_digest(configs(config.load(params))[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--reference", default=str(ROOT / "results" / "metrics" / "numerics.json"))
    ap.add_argument("--out", default=str(ROOT / "results" / "metrics" / "mkl_branches.json"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(child(Path(args.params)))
        return
    ref_file = json.loads(Path(args.reference).read_text())
    ref = ref_file["runs"]["pinned"]["torch_train_weights_sha256"]
    base = {k: v for k, v in os.environ.items() if k not in PINS}
    runs = {}
    for name, env in settings().items():
        cmd = [sys.executable, __file__, "--child", "--params", args.params]
        out = subprocess.run(cmd, env={**base, **env}, capture_output=True, text=True)
        if out.returncode:
            raise SystemExit(f"setting {name!r} failed:\n{out.stderr}")
        digest = out.stdout.split()[-1]
        runs[name] = {"env": env, "torch_train_weights_sha256": digest, "as_lock": digest == ref}
        print(f"{name:28s} {digest}  {'= lock' if digest == ref else ''}", flush=True)
    result = {
        "machine": machine(),
        "pins_apply": pins_apply(),
        "reference": {"machine": ref_file["machine"], "torch_train_weights_sha256": ref},
        "pinned_as_lock": runs["pinned"]["as_lock"],
        "runs": runs,
    }
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    verdict = "reproduces" if result["pinned_as_lock"] else "does not reproduce"
    print(f"this CPU {verdict} the lock's torch training under the pins")


if __name__ == "__main__":
    main()
