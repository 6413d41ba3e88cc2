"""The time-optimal plan of the 22-waypoint flower: the benchmark the flown flower lacks.

    python benchmarks/flower_plan.py [--nodes 50]

Plans the flower task of the ``multi_waypoint`` stage (hover at the centre, one lap
through the 22 points, hover at the centre) with the multi-phase planner at a fixed
node count per leg (the default 20 fails the planner's own re-integration check over
22 legs) and reports its t_f, peak speed and the lowest speed between the first and the
last petal: the 'no hover' check of the stage (0.5 m/s) is fair only if the time-optimal
flight passes it. Writes ``results/metrics/flower_plan_bench.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from paperlib import config
from paperlib.evaluation.tracks import flower_task
from paperlib.planning.multiphase import MultiPhasePlanner
from planner import machine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nodes", type=int, default=50, help="shooting nodes per leg")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--out", default="results/metrics/flower_plan_bench.json")
    a = ap.parse_args()
    P = config.load(a.params)
    pp = P.planner.model_copy(update={"nodes_min": a.nodes, "nodes_max": a.nodes})
    t0 = time.perf_counter()
    plan = MultiPhasePlanner(P.vehicle.to_vehicle(), pp, P.d_tol_m).plan(
        flower_task(), strict=False
    )
    wall = time.perf_counter() - t0
    speed = np.linalg.norm(plan.x[:, 3:6], axis=1)
    lap = (plan.t >= plan.wp_times[0]) & (plan.t <= plan.wp_times[-2])
    out = {
        "machine": machine(),
        "nodes_per_leg": a.nodes,
        "status": plan.status.value,
        "problems": plan.stats.get("problems", []),
        "tf_s": float(plan.t_final),
        "vmax_m_s": float(speed.max()),
        "lap_min_speed_m_s": float(speed[lap].min()),
        "wall_s": wall,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
