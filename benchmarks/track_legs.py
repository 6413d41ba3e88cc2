"""The two-waypoint flights a multi-waypoint track hands the net, flown alone from hover.

    python benchmarks/track_legs.py [--model models] [--task track7|flower]

:class:`paperlib.control.transition.TransitionController` flies a track as net flights
towards waypoint pairs ``(W_a, W_{a+1})`` (``a`` = 0, 2, 4, ... for an even number of
waypoints, 1, 3, ... for an odd one), and predicts each transition's exit from the net
flown from hover at ``W_{a-1}`` (the start for the first pair). Each of these
two-waypoint tasks (hover at ``W_{a-1}``, pass ``W_a``, hover at ``W_{a+1}``) is planned
by the multi-phase planner (the task tolerance ``d_tol_m``) and flown by the net alone
(no hold) in :mod:`paperlib.sim`, with the delay the net was trained for. Per task: the
planner's and the net's t_f, the net's wp1 error, both peak speeds, both speeds where
the path first comes within 1 m of ``W_{a+1}`` (how hard each has braked by then) and
how far the net gets from ``W_{a+1}`` after that (its overshoot; the plan's stays below
1 m). A task the net overshoots alone is a transition that starts too fast. Writes
``results/metrics/<task>_legs.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad
from paperlib.control.transition import TransitionController
from paperlib.evaluation.metrics import fly_two_waypoint, planned_metrics
from paperlib.evaluation.tracks import flower_task, track7_task
from paperlib.planning import Task
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown

ROOT = Path(__file__).resolve().parents[1]
TASKS = {"track7": track7_task, "flower": flower_task}


def legs(tc: TransitionController, start: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``(a, hover)`` of each net flight of ``tc``: the pair ``(W_a, W_{a+1})`` and the
    hover its exit rollout starts from (the track's ``start`` for a first pair 0)."""
    first = [(0, np.asarray(start, dtype=float))] if 0 not in tc.exits else []
    return first + [(j + 1, tc.exits[j].hover_at) for j in tc.via_points]


def braking(x: np.ndarray, wp2: np.ndarray, near_m: float = 1.0) -> tuple[float, float]:
    """Speed where ``x`` (N, 13) first comes within ``near_m`` of ``wp2``, and the farthest
    it gets from ``wp2`` after that (NaN, NaN if it never comes that close)."""
    d = np.linalg.norm(x[:, quad.P] - wp2, axis=1)
    inside = np.nonzero(d <= near_m)[0]
    if not len(inside):
        return float("nan"), float("nan")
    k = inside[0]
    return float(np.linalg.norm(x[k, quad.V])), float(d[k:].max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--task", choices=sorted(TASKS), default="track7")
    ap.add_argument("--out", default=None, help="default results/metrics/<task>_legs.json")
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    planner = MultiPhasePlanner(veh, P.planner, P.d_tol_m)
    task = TASKS[a.task]()
    tc = TransitionController(
        policy, veh, task.waypoints, sp, P.transition, P.minco, P.tracking, start=task.start
    )
    rows = []
    for i, start in legs(tc, task.start):
        wp1, wp2 = task.waypoints[i], task.waypoints[i + 1]
        traj = planner.plan(Task(start, np.stack([wp1, wp2])))
        cpc = planned_metrics(traj, veh, sp.arrival_radius_m)
        _, xs, _ = traj.resample(sp.control_period_s, veh)
        res, net, _ = fly_two_waypoint(
            policy, start, wp1, wp2, veh, sp, P.sim_compare.t_max_s, P.hold.check_s
        )
        v_cpc, _ = braking(xs, wp2)
        v_net, far = braking(res.x[0], wp2)
        rows.append(
            {
                "pair": [i, i + 1],
                "start_m": np.round(start, 3).tolist(),
                "cpc_tf_s": float(cpc.tf_s[0]),
                "net_tf_s": float(net.tf_s[0]),
                "net_wp1_err_m": float(net.wp1_err_m[0]),
                "cpc_vmax_m_s": float(cpc.vmax_m_s[0]),
                "net_vmax_m_s": float(net.vmax_m_s[0]),
                "cpc_speed_1m_before_wp2_m_s": v_cpc,
                "net_speed_1m_before_wp2_m_s": v_net,
                "net_farthest_from_wp2_after_m": far,
            }
        )
        print(json.dumps(rows[-1]))
    out = Path(a.out or ROOT / "results" / "metrics" / f"{a.task}_legs.json")
    model_sha256 = hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest()
    doc = {
        "task": a.task,
        "model": shown(a.model),
        "model_sha256": model_sha256,
        "legs": rows,
        "machine": machine(),
    }
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
