"""Does the net fly a task from another start yaw? Held-out tasks turned about their start.

    python benchmarks/yaw_turn.py [--model models] [-n 200]

Takes the first ``n`` planned tasks of ``data/sim_compare``, turns each about the vertical
through its start by an angle and flies the net from a hover turned by the same angle
(one batch per angle, the flight's delay from the checkpoint, no terminal hold). The
turned task is the same task for the vehicle, so a net that generalises over the yaw
scores alike at every angle (README: the heading frame). Writes
``results/metrics/yaw_turn.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad, sim
from paperlib.control.wncnet import WNCNetController
from paperlib.dataset.store import read_dataset, trajectories
from paperlib.policy.export import load_policy
from planner import machine, shown

ROOT = Path(__file__).resolve().parents[1]


def turn(psi: float) -> np.ndarray:
    """Rotation matrix (3, 3) about z by ``psi`` rad."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--bench", default=str(ROOT / "data/sim_compare"), help="planned tasks")
    ap.add_argument("-n", type=int, default=200, help="tasks per angle")
    ap.add_argument("--yaws-deg", type=float, nargs="+", default=[0, 30, 67, 120, 180])
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--out", default=str(ROOT / "results/metrics/yaw_turn.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    radius = P.sim_compare.success_wp1_radius_m
    trajs = trajectories(read_dataset(a.bench))
    ids = sorted(trajs)[: a.n]
    S = np.array([trajs[i].task.start for i in ids])
    W = np.array([trajs[i].task.waypoints for i in ids])
    rows = []
    for deg in a.yaws_deg:
        psi = np.radians(deg)
        R = turn(psi)
        w1, w2 = S + (W[:, 0] - S) @ R.T, S + (W[:, 1] - S) @ R.T
        x0 = np.stack([quad.hover_state(s, psi) for s in S])
        res = sim.simulate(
            x0, WNCNetController(policy, veh, w1, w2), veh, sp, P.sim_compare.t_max_s
        )
        p = res.x[:, :, quad.P]
        e1 = np.linalg.norm(p - w1[:, None], axis=2).min(axis=1)
        tf = sim.first_arrival(res.t, p, w2, P.sim.arrival_radius_m)
        rows.append(
            {
                "yaw_deg": deg,
                "wp1_within_rate": float(np.mean(e1 <= radius)),
                "arrival_rate": float(np.mean(np.isfinite(tf))),
                "wp1_err_mean_m": float(e1.mean()),
                "tf_mean_arrived_s": float(np.mean(tf[np.isfinite(tf)])) if np.isfinite(tf).any()
                else None,
            }
        )  # fmt: skip
        print(rows[-1])
    out = {
        "model": shown(a.model),
        "n_tasks": len(ids),
        "wp1_radius_m": radius,
        "delay_s": sp.delay_s,
        "by_yaw": rows,
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
