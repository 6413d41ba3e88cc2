"""The heading net trained with the last instants before wp1 and wp2 weighted (issue 7).

    python benchmarks/heading_weighted.py --window 0.3 --weight 4 --bc-only

``benchmarks/weighted_pairs.py`` found that counting the free-heading training pairs of
the last ``--window`` seconds before each plan's wp1 time and final time ``--weight``
times cut the free-heading net's misses at wp1 by 40 %. The heading net's losses are at
the same instants: its heading at wp1 and its final heading (README: Headings). This
trains the heading net as the ``heading`` stage does (:func:`run_train` on the stage's
own pairs plus :func:`~paperlib.evaluation.heading.extra_pairs`, the ``heading``
settings) with those pairs of the heading dataset weighted the same way (their
``heading.own_pairs_repeat`` copies times ``--weight``; the free-heading pairs and the
validation split as in the stage), then, unless ``--bc-only``, runs the stage's heading
DAgger rounds from it with the same extra pairs. The nets are flown on the stage's
held-out heading tasks as the stage flies them and compared with the committed
``results/metrics/heading.json`` (its ``bc`` entry for ``--bc-only``).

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

import numpy as np

from paperlib import config
from paperlib.dagger.stage import run_dagger
from paperlib.dataset import build_pairs, generate, read_dataset, trajectories
from paperlib.dataset.headings import attach
from paperlib.evaluation.heading import (
    _fly_batch,
    dagger_params,
    eval_params,
    extra_pairs,
    heading_params,
)
from paperlib.evaluation.metrics import planned_metrics
from paperlib.evaluation.sim_compare import load_policy
from paperlib.policy.export import NumpyPolicy
from paperlib.policy.stage import TRAIN_VAL, load_pairs, run_train, switch_radius
from planner import machine
from weighted_pairs import near_waypoints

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
    ap.add_argument("--out", default=str(ROOT / "results/metrics/heading_weighted.json"))
    a = ap.parse_args()
    if a.window <= 0 or a.weight < 1:
        ap.error("--window must be positive and --weight at least 1 (1: unweighted)")
    P = config.load(a.params)
    if not P.heading.free_pairs:
        ap.error("this compares with the stage's recipe, which has heading.free_pairs true")
    Ph, Pe = heading_params(P), eval_params(P)
    data, work = Path(a.data), Path(a.work)
    generate(Ph, data / "dataset")
    build_pairs(Ph, data / "dataset")
    pairs = data / "dataset" / "pairs"
    near = near_waypoints(pairs / TRAIN_VAL[0], data / "dataset", a.window)
    (ei, eo), val = extra_pairs(P, pairs, a.free_pairs, a.free_dagger)
    xi, yo = load_pairs(pairs / TRAIN_VAL[0], True, switch_radius(P))
    copies = P.heading.own_pairs_repeat * (a.weight - 1)
    extra = (
        (np.concatenate([ei, *[xi[near]] * copies]), np.concatenate([eo, *[yo[near]] * copies])),
        val,
    )
    generate(Pe, data / "bench")
    trajs = attach(trajectories(read_dataset(data / "bench")), Pe)
    tasks = [trajs[i].task for i in sorted(trajs)]
    starts = np.stack([t.start for t in tasks])
    wp1 = np.stack([t.waypoints[0] for t in tasks])
    wp2 = np.stack([t.waypoints[1] for t in tasks])
    hd = np.stack([t.headings for t in tasks])
    veh = Ph.vehicle.to_vehicle()
    cpc_tf = np.array(
        [planned_metrics(trajs[i], veh, P.sim.arrival_radius_m).tf_s[0] for i in sorted(trajs)]
    )
    stage = committed("results/metrics/heading.json")
    out = {
        "window_s": a.window,
        "weight": a.weight,
        "own_pairs": len(xi),
        "own_pairs_weighted": int(near.sum()),
        "own_weighted_share": float(near.mean()),
        "extra_train_pairs": len(extra[0][0]),
        "n_tasks": len(tasks),
    }
    if stage is not None:
        out["stage_bc_net"] = stage["bc"]
        out["stage_net"] = {k: stage[k] for k in stage["bc"]}

    def write() -> None:  # after each net: a later failure keeps what is done
        Path(a.out).write_text(json.dumps(out | {"machine": machine()}, indent=2) + "\n")

    result, out["train"] = run_train(
        Ph, pairs, work / "model", work / "results", True, True, "heading_train", extra
    )
    bc = NumpyPolicy(result.model)
    out["bc_net"] = _fly_batch(P, bc, starts, wp1, wp2, hd, cpc_tf)[5]
    write()
    if not a.bc_only:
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
        out["dagger_net"] = _fly_batch(P, policy, starts, wp1, wp2, hd, cpc_tf)[5]
        write()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
