"""Did a regeneration make dvc.lock's nets, byte for byte?

    python benchmarks/reproduced.py [--lock dvc.lock] [models_bc models ...]

A checkpoint records the git revision it was trained at (``revision``), so a net made
again at another commit never has the hash that ``dvc.lock`` records, even when every
weight is the same. For each model directory (a DVC output of ``dvc.lock``) this
restamps the checkpoint with each revision of the repository's history and compares the
directory's DVC hash (MD5 of the file list, as DVC computes it) with the lock's. A match
means the TorchScript and ONNX files are identical and the checkpoint differs in its
revision only. The ``dagger`` stage's checkpoint also stores each round's statistics,
the planners' wall times among them, so its bytes never match: compare its numbers
(``results/metrics/dagger.json``) instead. The TorchScript file embeds the absolute paths
of the checkout's and the venv's source files (debug information), so only a checkout at
the lock's path can match; elsewhere compare ``train.json`` and ``train_history.csv``.
Writes ``results/metrics/reproduced.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import tempfile
from pathlib import Path

import torch
import yaml

from paperlib.policy.export import CHECKPOINT
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def dir_md5(path: Path) -> str:
    """DVC's hash of a directory: MD5 of the sorted JSON list of its files' MD5s."""
    files = sorted(f for f in path.rglob("*") if f.is_file())
    entries = [
        {"md5": hashlib.md5(f.read_bytes()).hexdigest(), "relpath": f.relative_to(path).as_posix()}
        for f in files
    ]
    return hashlib.md5(json.dumps(entries, sort_keys=True).encode()).hexdigest()


def lock_outs(lock: Path) -> dict[str, str]:
    """``path -> md5`` of every output in ``lock``."""
    stages = yaml.safe_load(lock.read_text())["stages"]
    return {o["path"]: o["md5"].removesuffix(".dir") for s in stages.values() for o in s["outs"]}


def revisions() -> list[str]:
    out = subprocess.run(
        ["git", "-C", str(ROOT), "log", "--all", "--format=%H"], capture_output=True, text=True
    )
    return out.stdout.split()


def restamped_match(model_dir: Path, target: str, revs: list[str]) -> str | None:
    """The revision whose stamp makes ``model_dir`` hash to ``target`` (None: no such)."""
    ck = torch.load(model_dir / CHECKPOINT, map_location="cpu", weights_only=True)
    if dir_md5(model_dir) == target:
        return ck["revision"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / model_dir.name
        shutil.copytree(model_dir, work)
        for full in revs:
            for n in range(7, 13):  # git rev-parse --short: 7 characters or more
                torch.save({**ck, "revision": full[:n]}, work / CHECKPOINT)
                if dir_md5(work) == target:
                    return full[:n]
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", default=["models_bc", "models"])
    ap.add_argument("--lock", default=str(ROOT / "dvc.lock"))
    ap.add_argument("--out", default=str(ROOT / "results/metrics/reproduced.json"))
    a = ap.parse_args()
    outs, revs = lock_outs(Path(a.lock)), revisions()
    rows = {}
    for m in a.models:
        path = Path(m)
        key = path.name
        if key not in outs:
            raise SystemExit(f"{key} is not an output of {a.lock}")
        ck = torch.load(path / CHECKPOINT, map_location="cpu", weights_only=True)
        rev = restamped_match(path, outs[key], revs)
        rows[key] = {
            "lock_md5": outs[key],
            "regenerated_md5": dir_md5(path),
            "regenerated_revision": ck["revision"],
            "identical_but_revision": rev is not None,
            "lock_revision": rev,
        }
        print(f"{key}: " + (f"identical to dvc.lock's (trained at {rev})" if rev else "differs"))
    out = {"models": rows, "machine": machine()}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
