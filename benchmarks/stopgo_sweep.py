"""The stop-and-go baseline's two pass tests, swept on track7 and the flower.

    python benchmarks/stopgo_sweep.py [--model models] [--switch 0.2 0.3] [--pass 0.2 0.3 0.5]

:class:`paperlib.control.transition.StopAndGoController` flies the net alone towards
``(wp_i, wp_{i+1})`` and moves on to the next pair once ``wp_i`` counts as passed: within
``switch_radius_m`` of it, or past the plane through it normal to the next leg within
``pass_radius_m`` (:func:`paperlib.control.transition.pair_passed`). The
`multi_waypoint` stage uses the dataset's ``d_tol_m`` and the transition's
``pass_radius_m``. Each pair of radii is flown as the stage flies its baseline
(:func:`paperlib.evaluation.multi_waypoint.fly`, the hold if ``hold.enabled``), with the
delay the net was trained for. Per flight: t_f, the closest approach of every waypoint,
and on the flower the slowest speed between its first and last petal point (the
stage's 'no hover' check). Writes ``results/metrics/stopgo_sweep.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad, sim
from paperlib.control.transition import StopAndGoController
from paperlib.evaluation.multi_waypoint import fly, track_metrics, with_hold
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown
from track_legs import TASKS

ROOT = Path(__file__).resolve().parents[1]


def slowest_between(t: np.ndarray, x: np.ndarray, first: np.ndarray, last: np.ndarray) -> float:
    """Lowest speed, m/s, between the closest approaches of ``first`` and ``last``."""
    pos = x[None, :, quad.P]
    t0 = float(sim.closest_approach(t, pos, first)[1][0])
    t1 = float(sim.closest_approach(t, pos, last)[1][0])
    sel = (t >= t0) & (t <= t1)
    return float(np.linalg.norm(x[sel][:, quad.V], axis=1).min()) if sel.any() else 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--switch", type=float, nargs="+", default=[0.2, 0.3], help="m")
    ap.add_argument("--pass", dest="pass_", type=float, nargs="+", default=[0.2, 0.3, 0.5])
    ap.add_argument("--out", default=str(ROOT / "results/metrics/stopgo_sweep.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    mw = P.multi_waypoint
    rows = []
    for name, (switch, pass_) in itertools.product(TASKS, itertools.product(a.switch, a.pass_)):
        task = TASKS[name]()
        t_max = mw.flower_t_max_s if name == "flower" else mw.t_max_s
        sg = StopAndGoController(policy, veh, task.waypoints, switch, pass_)
        res = fly(with_hold(sg, task, P, sp, policy), task, veh, sp, t_max)
        tf, vmax, errs = track_metrics(res.t, res.x[0], task, sp.arrival_radius_m)
        row = {
            "task": name,
            "switch_radius_m": switch,
            "pass_radius_m": pass_,
            "tf_s": tf if np.isfinite(tf) else None,
            "vmax_m_s": vmax,
            "emax_m": float(errs.max()),
            "missed": int(np.sum(errs > mw.pass_check_m)),
            "errors_m": np.round(errs, 3).tolist(),
        }
        if name == "flower":
            v = slowest_between(res.t, res.x[0], task.waypoints[0], task.waypoints[-2])
            row["min_speed_m_s"] = v
        rows.append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "errors_m"}), flush=True)
    doc = {
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "stage_radii_m": [P.d_tol_m, P.transition.pass_radius_m],
        "pass_check_m": mw.pass_check_m,
        "flights": rows,
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
