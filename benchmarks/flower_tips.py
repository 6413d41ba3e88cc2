"""Where the flower's slow-downs come from: its transition segments, replanned.

    python benchmarks/flower_tips.py [--model models] [--out results/metrics/flower_tips.json]

The flower (`multi_waypoint` stage) fails its 'no hover' check because the speed drops
below ``multi_waypoint.flower_min_speed_m_s`` inside the MINCO transition segments at the
petal tips. The flower is flown once with the transition (:func:`fly_transition`).
Each segment flown is then planned again from the same head state, through the same tip,
to the same predicted exit, with the NumPy cost in four ways:

* ``default``: the transition's own settings (``segment_params``);
* ``min_speed``: the same, plus a cubic penalty on ``v_min^2 - |v|^2`` (weight ``w``),
  which the pipeline does not have;
* ``free_points``: two pieces between the fixed points (one free inner point each);
* ``free_points_min_speed``: both.

Per segment and variant: planned duration, slowest planned speed, peak planned thrust
(the vehicle gives ``thrust_max_N``) and cost evaluations; and the slowest flown speed
in the segment's time window. The summary leaves out a segment that starts from hover
(the flower's first, from the start point). A segment's only decision variables in
``default`` are its two durations, so a penalty can move its slowest speed only as far
as the durations can. Writes ``results/metrics/flower_tips.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import dataclass, fields
from pathlib import Path
from unittest import mock

import numpy as np

from paperlib import config
from paperlib.control.transition import guess_durations, segment_params
from paperlib.evaluation.multi_waypoint import fly_transition
from paperlib.evaluation.tracks import flower_task
from paperlib.minco import flatness, optimize
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown

ROOT = Path(__file__).resolve().parents[1]
_PENALTY = optimize.Penalty  # the pipeline's, kept: ``min_speed_penalty`` patches the name


@dataclass(frozen=True)
class MinSpeedPenalty(optimize.Penalty):
    """:class:`paperlib.minco.optimize.Penalty` plus ``w max(0, v_min^2 - |v|^2)^3``."""

    v_min: float = 0.0
    w_min: float = 0.0

    def __call__(self, v: np.ndarray, a: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, ...]:
        pen, gv, ga, gj = super().__call__(v, a, j)
        c, d = optimize._cube(self.v_min**2 - np.sum(v * v, axis=-1), self.w_min)
        return pen + c, gv - 2.0 * d[..., None] * v, ga, gj


def min_speed_penalty(v_min: float, w: float) -> type:
    """A stand-in for ``optimize.Penalty`` whose ``make`` adds the min-speed term."""

    class _Make:
        @staticmethod
        def make(veh, p) -> MinSpeedPenalty:
            base = _PENALTY.make(veh, p)
            kw = {f.name: getattr(base, f.name) for f in fields(base)}
            return MinSpeedPenalty(**kw, v_min=v_min, w_min=w)

    return _Make


def replan(rec, exit_state, wp, veh, mp, v_min: float, w: float) -> dict:
    """One segment planned again; its duration, slowest speed, peak thrust, evaluations."""
    d0 = guess_durations(rec.head, exit_state, wp)
    if w > 0:
        with mock.patch.object(optimize, "Penalty", min_speed_penalty(v_min, w)):
            traj, info = optimize.optimize_time(rec.head, exit_state, wp, veh, mp, d0)
    else:
        traj, info = optimize.optimize_time(rec.head, exit_state, wp, veh, mp, d0)
    t = np.linspace(0.0, traj.total_time, 801)
    v = traj.vel(t)
    thrust = flatness.FlatTerms(v, traj.acc(t), traj.jerk(t), veh).thrust
    return {
        "duration_s": float(traj.total_time),
        "min_speed_m_s": float(np.linalg.norm(v, axis=1).min()),
        "thrust_max_N": float(thrust.max()),
        "nfev": info["nfev"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--v-min", type=float, default=0.8, help="min-speed penalty bound, m/s")
    ap.add_argument("--w-min", type=float, default=1e7, help="min-speed penalty weight")
    ap.add_argument("--out", default=str(ROOT / "results" / "metrics" / "flower_tips.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    task = flower_task()
    flight, tc = fly_transition(policy, task, P, sp, P.multi_waypoint.flower_t_max_s)
    base = segment_params(P.minco, P.transition).model_copy(update={"backend": "numpy"})
    free = base.model_copy(update={"pieces_per_segment": 2, "max_iter": 400})
    variants = {
        "default": (base, 0.0),
        "min_speed": (base, a.w_min),
        "free_points": (free, 0.0),
        "free_points_min_speed": (free, a.w_min),
    }
    rows = []
    for rec in tc.records:
        ex = tc.exits[rec.via[-1]]
        wp = task.waypoints[rec.via]
        prev = task.waypoints[rec.via[0] - 1] if rec.via[0] > 0 else task.start
        d_in, d_out = wp[0] - prev, task.waypoints[rec.via[0] + 1] - wp[0]
        cos = float(d_in @ d_out / (np.linalg.norm(d_in) * np.linalg.norm(d_out)))
        window = (flight.t >= rec.t_in) & (flight.t <= rec.t_out)
        row = {
            "via": rec.via,
            "turn_deg": float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))),
            "entry_speed_m_s": rec.v_in,
            "entry_to_tip_m": float(np.linalg.norm(rec.head[0] - wp[0])),
            "tip_to_exit_m": float(np.linalg.norm(ex.p - wp[0])),
            "exit_speed_m_s": float(np.linalg.norm(ex.v)),
            "flown_min_speed_m_s": float(flight.speed[window].min()) if window.any() else None,
        }
        for name, (mp, w) in variants.items():
            row[name] = replan(rec, ex.state, wp, veh, mp, a.v_min, w)
        rows.append(row)
        print(json.dumps(row))
    tips = [r for r in rows if r["entry_speed_m_s"] > 0.5]  # not the launch from hover
    summary = {
        name: {
            "min_speed_m_s_min": min(r[name]["min_speed_m_s"] for r in tips),
            "min_speed_m_s_median": float(np.median([r[name]["min_speed_m_s"] for r in tips])),
            "thrust_max_N_max": max(r[name]["thrust_max_N"] for r in tips),
            "duration_s_sum": float(sum(r[name]["duration_s"] for r in tips)),
            "nfev_median": float(np.median([r[name]["nfev"] for r in tips])),
        }
        for name in variants
    }
    doc = {
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "v_min_m_s": a.v_min,
        "w_min": a.w_min,
        "thrust_max_N": veh.thrust_max_N,
        "flower_min_speed_check_m_s": P.multi_waypoint.flower_min_speed_m_s,
        "n_tip_segments": len(tips),
        "flown_min_speed_m_s": min(r["flown_min_speed_m_s"] or np.inf for r in tips),
        "summary": summary,
        "segments": rows,
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
