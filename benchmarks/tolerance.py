"""Time cost of the training tolerance: optimal t_f with ``dataset.d_tol_m`` vs ``d_tol_m``.

    python benchmarks/tolerance.py [-n 40]

Plans the first ``n`` dataset tasks with the multi-phase planner at the task tolerance
``d_tol_m`` (paper: 0.2 m) and at the tighter training tolerance ``dataset.d_tol_m``, and
reports the ratio of their optimal times (README: Dataset, training tolerance). Writes
``results/metrics/tolerance_bench.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from paperlib import config
from paperlib.dataset.tasks import sample_task
from paperlib.planning.multiphase import MultiPhasePlanner
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=40, help="dataset tasks planned twice")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--out", default=str(ROOT / "results/metrics/tolerance_bench.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    task_tol = MultiPhasePlanner(veh, P.planner, P.d_tol_m)
    train_tol = MultiPhasePlanner(veh, P.planner, P.dataset.d_tol_m)
    ratios = []
    for i in range(a.n):
        task = sample_task(P.seed, i, P.box, P.dataset.min_leg_m)
        wide, tight = task_tol.plan(task, strict=False), train_tol.plan(task, strict=False)
        if wide.ok and tight.ok:
            ratios.append(tight.t_final / wide.t_final)
    r = np.array(ratios)
    out = {
        "n_tasks": a.n,
        "n_both_solved": len(r),
        "d_tol_m": P.d_tol_m,
        "dataset_d_tol_m": P.dataset.d_tol_m,
        "tf_ratio_mean": float(r.mean()),
        "tf_ratio_median": float(np.median(r)),
        "tf_ratio_max": float(r.max()),
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
