"""Where a track's time goes with the transition: each MINCO segment beside the planner.

    python benchmarks/transition_segments.py [--model models] [--task track7|flower]

Flies the task as the ``multi_waypoint`` stage does (:func:`fly_transition`, the
default ``params.yaml``) and plans it with the multi-phase planner (the task tolerance
``d_tol_m``; on track7 within 0.3 % of the stage's warm CPC). Reports

* per waypoint: when the flight and the plan pass it (first local minimum of the
  distance below ``--near`` m, in order) and their speeds there; the growing difference
  is the time the flight has lost by then;
* per transition segment: its planned duration beside the plan's time between the
  plan's closest points to the segment's entry ``p_in`` and exit ``p_out``, the speeds
  at the segment's via point, its head and tail states, and what the plan asks of the
  vehicle (peak thrust against ``thrust_max_N``, tilt, tilt rate against
  ``minco.tilt_rate_max_rad_s``);
* for one-piece segments, the cost's minimum on a grid of the two durations (0.02 s
  steps) beside the L-BFGS result: L-BFGS has found the best two durations when these
  agree, and then the segment is as fast as its polynomial and boundary states allow;
* the summary: the flight's lag at arrival, split into the segments' excess over the
  plan between the same points and the rest (the net's flights).

Needs ``models/`` (``dvc repro train``). Under a minute. Writes
``results/metrics/<task>_segments.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad
from paperlib.control.transition import segment_params
from paperlib.evaluation.metrics import planned_metrics
from paperlib.evaluation.multi_waypoint import fly_transition
from paperlib.minco import Minco, flatness
from paperlib.minco.optimize import Penalty, total_cost
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown
from track_legs import TASKS

ROOT = Path(__file__).resolve().parents[1]


def passes(t: np.ndarray, x: np.ndarray, wps: np.ndarray, near: float) -> list[dict]:
    """Time, distance and speed where ``x`` (N, 13) passes each of ``wps`` in order."""
    out, k0 = [], 0
    for w in wps:
        d = np.linalg.norm(x[k0:, quad.P] - w, axis=1)
        inside = np.nonzero(d < near)[0]
        if not len(inside):
            out.append({"t_s": None, "dist_m": float(d.min()), "speed_m_s": None})
            continue
        s = e = inside[0]
        while e + 1 < len(d) and d[e + 1] < near:
            e += 1
        k = k0 + s + int(np.argmin(d[s : e + 1]))
        out.append(
            {
                "t_s": float(t[k]),
                "dist_m": float(np.linalg.norm(x[k, quad.P] - w)),
                "speed_m_s": float(np.linalg.norm(x[k, quad.V])),
            }
        )
        k0 = k + 1
    return out


def closest(t: np.ndarray, x: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """Time, distance and speed of the sample of ``x`` (N, 13) closest to ``p``."""
    d = np.linalg.norm(x[:, quad.P] - p, axis=1)
    k = int(np.argmin(d))
    return float(t[k]), float(d[k]), float(np.linalg.norm(x[k, quad.V]))


def demands(traj: Minco, veh: quad.Vehicle, n: int = 400) -> dict:
    """Peak thrust (N), tilt (deg) and tilt rate (rad/s) the segment asks for; its slowest speed."""
    ts = np.linspace(0.0, traj.total_time, n)
    ft = flatness.FlatTerms(traj.vel(ts), traj.acc(ts), traj.jerk(ts), veh)
    return {
        "thrust_max_N": float(ft.thrust.max()),
        "tilt_max_deg": float(np.degrees(np.arccos(np.clip(ft.tilt_cos.min(), -1, 1)))),
        "tilt_rate_max_rad_s": float(np.sqrt(ft.tilt_rate_sq.max())),
        "speed_min_m_s": float(np.linalg.norm(traj.vel(ts), axis=1).min()),
    }


def grid_minimum(
    head: np.ndarray, tail: np.ndarray, via: np.ndarray, veh: quad.Vehicle, mp, T_max: float
) -> dict:
    """The two durations of least :func:`total_cost` on a 0.02 s grid up to ``T_max``."""
    pen = Penalty.make(veh, mp)
    grid = np.arange(0.04, T_max + 1e-9, 0.02)
    best = (np.inf, 0.0, 0.0)
    for t1 in grid:
        for t2 in grid:
            tr = Minco.from_waypoints(head, tail, via, np.array([t1, t2]))
            c = total_cost(tr, pen, mp)[0]
            if c < best[0]:
                best = (c, t1, t2)
    return {
        "grid_durations_s": [float(best[1]), float(best[2])],
        "grid_total_s": float(best[1] + best[2]),
        "grid_cost_over_rho": float(best[0] / mp.rho),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--task", choices=sorted(TASKS), default="track7")
    ap.add_argument("--near", type=float, default=0.5, help="pass search radius, m")
    ap.add_argument("--out", default=None, help="default results/metrics/<task>_segments.json")
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    task = TASKS[a.task]()
    plan = MultiPhasePlanner(veh, P.planner, P.d_tol_m).plan(task, strict=False)
    ts = np.arange(0.0, plan.t_final + 1e-9, 0.002)
    xs = plan.at(ts, veh)[0]
    t_max = P.multi_waypoint.flower_t_max_s if a.task == "flower" else P.multi_waypoint.t_max_s
    f, tc = fly_transition(policy, task, P, sp, t_max)
    flown = passes(f.t, f.x, task.waypoints, a.near)
    planned = passes(ts, xs, task.waypoints, a.near)
    waypoints = [
        {"index": i, "flight": fl, "plan": pl}
        | (
            {"lag_s": fl["t_s"] - pl["t_s"]}
            if fl["t_s"] is not None and pl["t_s"] is not None
            else {}
        )
        for i, (fl, pl) in enumerate(zip(flown, planned, strict=True))
    ]
    mp = segment_params(P.minco, P.transition)
    segments = []
    for r in tc.records:
        ex = tc.exits[r.via[-1]]
        t_a, d_a, v_a = closest(ts, xs, r.p_in)
        t_b, d_b, v_b = closest(ts, xs, ex.p)
        w = task.waypoints[r.via[0]]
        t_w = r.minco.junction_times[1] if r.minco.n_pieces == 2 else None
        row = {
            "via": r.via,
            "turn": r.turn.value,
            "t_in_s": r.t_in,
            "duration_s": r.minco.total_time,
            "plan_between_s": t_b - t_a,
            "excess_s": r.minco.total_time - (t_b - t_a),
            "plan_dist_to_p_in_m": d_a,
            "plan_dist_to_p_out_m": d_b,
            "head_speed_m_s": float(np.linalg.norm(r.head[1])),
            "head_acc_m_s2": float(np.linalg.norm(r.head[2])),
            "tail_speed_m_s": float(np.linalg.norm(ex.v)),
            "tail_acc_m_s2": float(np.linalg.norm(ex.a)),
            "plan_speed_at_p_in_m_s": v_a,
            "plan_speed_at_p_out_m_s": v_b,
            "plan_speed_at_waypoint_m_s": closest(ts, xs, w)[2],
            "restarts": r.info.get("restarts", 0),
            "cost_over_rho": r.info["cost"] / mp.rho,
        }
        if t_w is not None:
            row["segment_speed_at_waypoint_m_s"] = float(np.linalg.norm(r.minco.vel(t_w)))
            row |= grid_minimum(r.head, ex.state, w[None], veh, mp, 1.2)
        segments.append(row | demands(r.minco, veh))
    seg_excess = float(sum(s["excess_s"] for s in segments))
    plan_tf = float(planned_metrics(plan, veh, sp.arrival_radius_m).tf_s[0])
    lag = float(f.tf_s - plan_tf)
    out = {
        "task": a.task,
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "flight_tf_s": float(f.tf_s),
        "plan_tf_s": plan_tf,
        "lag_s": lag,
        "segments_excess_s": seg_excess,
        "rest_s": lag - seg_excess,
        "thrust_limit_N": veh.thrust_max_N,
        "tilt_rate_bound_rad_s": mp.tilt_rate_max_rad_s,
        "waypoints": waypoints,
        "segments": segments,
        "machine": machine(),
    }
    path = Path(a.out or ROOT / f"results/metrics/{a.task}_segments.json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    summary = {k: v for k, v in out.items() if k not in ("waypoints", "segments")}
    print(json.dumps(summary, indent=2))
    for s in segments:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in s.items()})


if __name__ == "__main__":
    main()
