"""The heading net trained with the last instants before wp1 and wp2, or its yaw rate, weighted.

    python benchmarks/heading_weighted.py --window 0.3 --weight 4 --bc-only
    python benchmarks/heading_weighted.py --weight 1 --yaw-weight 4 --bc-only \
        --out results/metrics/heading_yaw_weighted_bc.json

``benchmarks/weighted_pairs.py`` found that counting the free-heading training pairs of
the last ``--window`` seconds before each plan's wp1 time and final time ``--weight``
times cut the free-heading net's misses at wp1 by 40 %. The heading net's losses are at
the same instants: its heading at wp1 and its final heading (README: Headings). This
trains the heading net as the ``heading`` stage does (:func:`run_train` on the stage's
own pairs plus :func:`~paperlib.evaluation.heading.extra_pairs`, the ``heading``
settings) with those pairs of the heading dataset weighted the same way (their
``heading.own_pairs_repeat`` copies times ``--weight``: the stage's own
``train.waypoint_weight``, :func:`paperlib.policy.stage.training_pairs`; the free-heading
pairs and the validation split as in the stage), then, unless ``--bc-only``, runs the
stage's heading DAgger rounds from it, weighted alike. The nets are flown on the stage's
held-out heading tasks as the stage flies them and compared with the committed
``results/metrics/heading.json`` (its ``bc`` entry for ``--bc-only``).

``--yaw-weight W`` is the heading term of the loss (issue 7): the only output that
turns the vehicle is the commanded yaw rate ``omega_z``, so its squared error (on the
normalised outputs, as the stage's MSE) counts ``W`` times the others', the weights
scaled to a mean of 1 (the stage's loss at ``W`` = 1). It applies to the training and
its validation loss (early stopping), and to the DAgger fine-tuning.

The heading dataset and held-out plans are the stage's (``--data``, default
``data/heading``; made or completed here by the stage's generator, which resumes by
fingerprint); nets and reports go under ``--work``. Writes
``results/metrics/heading_weighted.json`` (or ``--out``). Needs ``data/cpc_dataset`` and
``data/dagger`` (``dvc repro dagger``). Time on the 2-core machine of the README: with
``--bc-only`` about 2 h when ``data/heading`` must be made first (its 2000 plans ~68 min,
the 200 held-out plans ~7 min, the training on ~2.9 M pairs ~45 min), about 50 min when
it is there; without ``--bc-only`` the heading DAgger rounds come on top.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path
from unittest import mock

import numpy as np
import torch

from paperlib import config
from paperlib.dagger.stage import run_dagger
from paperlib.dataset import build_pairs, generate
from paperlib.evaluation.heading import (
    dagger_params,
    extra_pairs,
    fly_batch,
    heading_params,
    held_out,
)
from paperlib.policy import train as train_module
from paperlib.policy.export import NumpyPolicy, load_policy
from paperlib.policy.layout import OUTPUT_NAMES
from paperlib.policy.stage import TRAIN_VAL, near_waypoints, run_train
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def committed(path: str) -> dict | None:
    """A results file as committed in git (the stage's numbers), None if not there."""
    try:
        text = subprocess.run(
            ["git", "show", f"HEAD:{path}"], cwd=ROOT, capture_output=True, check=True, text=True
        ).stdout
    except (subprocess.CalledProcessError, FileNotFoundError):
        return None
    return json.loads(text)


class OutputWeightedMSE(torch.nn.Module):
    """Mean over samples and outputs of ``w_k (y_k - t_k)^2``, ``w`` scaled to mean 1."""

    def __init__(self, weights: np.ndarray) -> None:
        super().__init__()
        w = torch.as_tensor(np.asarray(weights, dtype=np.float32))
        self.register_buffer("w", w / w.mean())

    def forward(self, y: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return torch.mean(self.w.to(y.device) * (y - target) ** 2)


def yaw_weights(yaw_weight: float) -> np.ndarray:
    """Per-output loss weights: ``yaw_weight`` on ``omega_z``, 1 on the others."""
    w = np.ones(len(OUTPUT_NAMES))
    w[OUTPUT_NAMES.index("omega_z")] = yaw_weight
    return w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=float, default=0.3, help="seconds before each waypoint")
    ap.add_argument("--weight", type=int, default=4, help="their weight (copies; 1: the stage)")
    ap.add_argument("--data", default=str(ROOT / "data/heading"), help="the stage's data")
    ap.add_argument("--free-pairs", default=str(ROOT / "data/cpc_dataset/pairs"))
    ap.add_argument("--free-dagger", default=str(ROOT / "data/dagger"))
    ap.add_argument("--work", default=str(ROOT / "data/heading_weighted"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--bc-only", action="store_true", help="no heading DAgger rounds")
    ap.add_argument("--yaw-weight", type=float, default=1.0, help="loss weight of omega_z")
    ap.add_argument("--out", default=str(ROOT / "results/metrics/heading_weighted.json"))
    a = ap.parse_args()
    if a.window <= 0 or a.weight < 1:
        ap.error("--window must be positive and --weight at least 1 (1: unweighted)")
    if not a.yaw_weight > 0:
        ap.error("--yaw-weight must be positive (1: the stage's loss)")
    P = config.load(a.params)
    if not P.heading.free_pairs:
        ap.error("this compares with the stage's recipe, which has heading.free_pairs true")
    P = P.model_copy(  # the stage's weighting (paperlib.policy.stage.training_pairs)
        update={
            "train": P.train.model_copy(
                update={"waypoint_window_s": a.window, "waypoint_weight": a.weight}
            )
        }
    )
    Ph = heading_params(P)
    data, work = Path(a.data), Path(a.work)
    generate(Ph, data / "dataset")
    build_pairs(Ph, data / "dataset")
    pairs = data / "dataset" / "pairs"
    near = near_waypoints(pairs / TRAIN_VAL[0], data / "dataset", a.window)
    extra = extra_pairs(P, pairs, a.free_pairs, a.free_dagger)
    ho = held_out(P, data / "bench")
    stage = committed("results/metrics/heading.json")
    out = {
        "window_s": a.window,
        "weight": a.weight,
        "yaw_weight": a.yaw_weight,
        "own_pairs": len(near),
        "own_pairs_weighted": int(near.sum()),
        "own_weighted_share": float(near.mean()),
        "extra_train_pairs": len(extra[0][0])  # the free pairs, the copies of the own ones
        + int(near.sum()) * P.heading.own_pairs_repeat * (a.weight - 1),
        "n_tasks": len(ho.ids),
    }
    if stage is not None:
        out["stage_bc_net"] = stage["bc"]
        out["stage_net"] = {k: stage[k] for k in stage["bc"]}

    def write() -> None:  # after each net: a later failure keeps what is done
        Path(a.out).write_text(json.dumps(out | {"machine": machine()}, indent=2) + "\n")

    # The stage's trainer builds its loss as ``torch.nn.MSELoss()``.
    w = yaw_weights(a.yaw_weight)
    weighted = mock.patch.object(train_module.torch.nn, "MSELoss", lambda: OutputWeightedMSE(w))
    with weighted:
        result, out["train"] = run_train(
            Ph, pairs, work / "model", work / "results", True, True, "heading_train", extra
        )
    bc = NumpyPolicy(result.model)
    out["bc_net"] = fly_batch(P, bc, ho)[5]
    write()
    if not a.bc_only:
        with weighted:
            dagger_m = run_dagger(
                dagger_params(P),
                data / "dataset",
                work / "model",
                work / "model_dagger",
                work / "dagger",
                work / "results",
                heading=True,
                tag="heading_dagger",
                extra=extra,
            )
        out["dagger"] = {k: v for k, v in dagger_m.items() if k != "per_round"}
        policy = load_policy(work / "model_dagger")[0]
        out["dagger_net"] = fly_batch(P, policy, ho)[5]
        write()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
