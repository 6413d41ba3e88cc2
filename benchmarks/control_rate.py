"""The net's command rate: the ``sim_compare`` flights at 100 Hz and faster.

    python benchmarks/control_rate.py [--model models] [--period 0.01 0.005 0.0025]   # ~3 min

The simulator holds each command for ``sim.control_period_s`` (10 ms: the paper's 100 Hz,
and the deploy script's setpoint rate). This flies the 1000 held-out ``sim_compare``
tasks with the net alone (the stage's ``net_alone`` flight where it flies the hold), once
per ``--period``, and reports the
stage's numbers for each (``flight_summary``: success, hover held, t_f ratio against
the planner's t_f of the committed ``results/tables/sim_compare_tasks.csv``, wp1 error).
The tasks are drawn again from the stage's seed (no plans needed); at the pipeline's
period the flights must give the table's t_f to the last digit, so the script runs
under the kernel's numerical pins (``paperlib.numerics``, it restarts itself with them)
and records whether they do (``flights_equal_table``). Writes
``results/metrics/control_rate.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from paperlib import config
from paperlib.config import SimParams
from paperlib.dataset.tasks import sample_tasks
from paperlib.evaluation.metrics import fly_two_waypoint
from paperlib.evaluation.sim_compare import benchmark_params, flight_summary
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, pinned, restart_pinned, shown

ROOT = Path(__file__).resolve().parents[1]


def held_out(P: config.Params, ids: np.ndarray) -> tuple[np.ndarray, ...]:
    """Start, wp1 and wp2 (each (B, 3)) of the ``sim_compare`` tasks ``ids``."""
    B = benchmark_params(P)
    tasks = sample_tasks(B.seed, ids, B.box, B.dataset.min_leg_m)
    starts = np.stack([t.start for t in tasks])
    return starts, *(np.stack([t.waypoints[k] for t in tasks]) for k in (0, 1))


def stage_alone_tf(tab: pd.DataFrame) -> np.ndarray:
    """The net alone's t_f (s) per task of a ``sim_compare_tasks.csv``: its ``net_tf_s``,
    or, where the stage flew the hold (``hold.enabled``), its ``alone_tf_s``."""
    return tab["alone_tf_s" if "alone_tf_s" in tab else "net_tf_s"].to_numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--table", default=str(ROOT / "results/tables/sim_compare_tasks.csv"))
    ap.add_argument("--period", type=float, nargs="+", default=[0.01, 0.005, 0.0025])
    ap.add_argument("--out", default=str(ROOT / "results/metrics/control_rate.json"))
    a = ap.parse_args()
    restart_pinned()
    P = config.load(a.params)
    tab = pd.read_csv(a.table)
    starts, wp1, wp2 = held_out(P, tab.task.to_numpy())
    cpc_tf = tab.cpc_tf_s.to_numpy()
    policy, ck = load_policy(a.model)
    veh = P.vehicle.to_vehicle()
    runs = []
    for period in a.period:
        sp = SimParams.model_validate(
            {**P.sim.model_dump(), "delay_s": ck["meta"]["delay_s"], "control_period_s": period}
        )
        t0 = time.perf_counter()
        _, fm, _ = fly_two_waypoint(
            policy,
            starts,
            wp1,
            wp2,
            veh,
            sp,
            P.sim_compare.t_max_s,
            P.hold.check_s,
        )
        run = {
            "control_period_s": period,
            **flight_summary(fm, cpc_tf, P.sim_compare.success_wp1_radius_m, P.hold.check_radius_m),
            "wall_s": time.perf_counter() - t0,
        }
        if period == P.sim.control_period_s:
            same = np.array_equal(fm.tf_s, stage_alone_tf(tab), equal_nan=True)
            run["flights_equal_table"] = bool(same)
        runs.append(run)
        print(json.dumps(run), flush=True)
    out = {
        "n_tasks": len(tab),
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "hold_enabled": False,  # the net alone
        "delay_s": ck["meta"]["delay_s"],
        "pinned": pinned(),
        "runs": runs,
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
