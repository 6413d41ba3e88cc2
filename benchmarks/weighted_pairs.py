"""A loss weighted towards the last instants before wp1 and wp2, through train and DAgger.

    python benchmarks/weighted_pairs.py --window 0.3 --weight 4    # ~1.5 h here
    python benchmarks/weighted_pairs.py --seed 1 --bc-only --work data/weighted_pairs_s1 \
        --out results/metrics/weighted_pairs_bc_seed1.json        # ~15 min: train only

The held-out losses are a first approach that misses wp1's pass radius (then a loop
back) and an arrival at wp2 too fast to hold the hover (README: Results, where the mean
t_f goes). Both are the last instants before a waypoint, a small share of the pairs.
This trains the net as the ``train`` stage does (:func:`run_train`, ``train`` settings)
with each training pair whose time lies in the last ``--window`` seconds before its
plan's wp1 time or its final time counted ``--weight`` times (the MSE weighted by
repetition: the stage's own ``train.waypoint_window_s`` and ``train.waypoint_weight``, set
from ``--window`` and ``--weight``, see :func:`paperlib.policy.stage.training_pairs`; the
validation split is the stage's), then runs the ``dagger`` stage's rounds
(:func:`run_dagger`) from that net, weighted alike (the relabelled pairs are not). In
the pipeline the same nets come from ``dvc exp run -S train.waypoint_weight=4``. Both
nets and the pipeline's (``--model``) are flown on the ``sim_compare`` tasks (with the hold and
alone), on track7 with the transition, and by ``wp1_loops``. Nothing of the pipeline is
touched: nets, plans and stage reports go under ``--work``. ``--bc-only`` stops after
``train`` (its net flown by ``wp1_loops`` alone); with it, ``--seed`` changes the training
RNG (the pairs files fix the split; DAgger's tasks and split come from ``seed``, so not
without it). Writes ``results/metrics/weighted_pairs.json`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dagger_variants import evaluate
from paperlib import config
from paperlib.dagger.stage import run_dagger
from paperlib.policy.stage import TRAIN_VAL, near_waypoints, run_train
from planner import machine
from wp1_loops import loop_stats

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=float, default=0.3, help="seconds before each waypoint")
    ap.add_argument("--weight", type=int, default=4, help="their weight (copies; 1: the stage)")
    ap.add_argument("--model", default=str(ROOT / "models"), help="the pipeline's net")
    ap.add_argument("--data", default=str(ROOT / "data/cpc_dataset"))
    ap.add_argument("--bench", default=str(ROOT / "data/sim_compare"), help="planned tasks")
    ap.add_argument("--work", default=str(ROOT / "data/weighted_pairs"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--seed", type=int, default=None, help="training seed (default: seed)")
    ap.add_argument("--bc-only", action="store_true", help="stop after train: no DAgger")
    ap.add_argument("--out", default=str(ROOT / "results/metrics/weighted_pairs.json"))
    a = ap.parse_args()
    if a.window <= 0 or a.weight < 1:
        ap.error("--window must be positive and --weight at least 1 (1: unweighted)")
    if a.seed is not None and not a.bc_only:  # DAgger's tasks and split come from seed
        ap.error("--seed needs --bc-only")
    P = config.load(a.params)
    if a.seed is not None:  # the training RNG only: the pairs files hold the split
        P = P.model_copy(update={"seed": a.seed})
    P = P.model_copy(  # the stage's weighting (paperlib.policy.stage.training_pairs)
        update={
            "train": P.train.model_copy(
                update={"waypoint_window_s": a.window, "waypoint_weight": a.weight}
            )
        }
    )
    data, work, bench = Path(a.data), Path(a.work), Path(a.bench)
    near = near_waypoints(data / "pairs" / TRAIN_VAL[0], data, a.window)
    _, train_m = run_train(P, data / "pairs", work / "models_bc", work / "results")
    out = {
        "window_s": a.window,
        "weight": a.weight,
        "seed": P.seed,
        "train_pairs": len(near),
        "weighted_pairs": int(near.sum()),
        "weighted_share": float(near.mean()),
        "train": train_m,
        "bc_net_alone_wp1_loops": loop_stats(P, bench, work / "models_bc"),
    }
    if not a.bc_only:
        dagger_m = run_dagger(
            P,
            data,
            work / "models_bc",
            work / "models",
            work / "dagger",
            work / "results",
        )
        out |= {
            "dagger": {k: v for k, v in dagger_m.items() if k != "per_round"},
            "dagger_rounds": dagger_m["per_round"],
            "weighted_net": evaluate(P, bench, work / "models"),
            "pipeline_net": evaluate(P, bench, Path(a.model)),
        }
    out["machine"] = machine()
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
