"""Why the hover at wp2 is lost: the speed at the hold's hand-over against the stopping bound.

    python benchmarks/hover_failures.py [--model models] [-n 1000]

Flies the first ``n`` planned tasks of ``data/sim_compare`` as the ``sim_compare`` stage
does (the net with the terminal hold) and, for every vehicle handed over, reads its state
at the hand-over: the distance ``d`` to wp2, the unit vector ``u`` towards it and the
closing speed ``v_c``. Along ``u`` the vehicle decelerates at most at
``a_max = T_max / m + g u_z + D_max |v|`` (all thrust against the motion, gravity's share,
the largest drag at the hand-over speed; tilting takes no time), so it passes wp2 by at
least ``v_c^2 / (2 a_max) - d``. Where that exceeds ``hold.check_radius_m``, no controller
could have held the hover from the hand-over: the net arrived too fast.

For the other hover failures it measures how far the hold's stop reference (a quintic,
thrust within 80 % of the maximum) leaves wp2 after arriving (entering the
``sim.arrival_radius_m`` ball; since 24 December, when the hand-over moved metres before
wp2: before, the farthest point 0.05 s after the hand-over), against the flown path, and
how far a stop
planned to use the whole thrust range would: a three-piece minimum-time MINCO from the
hand-over state to rest at wp2 (``minco`` settings with ``rho`` 1e4, thrust and tilt
weights 1e6, no thrust margin), counted where its thrust stays within 2 % of the maximum.
A vehicle whose fast pass misses the 0.2 m arrival sphere arrives when it comes back
(``arrived_after_overshoot``). Writes ``results/metrics/hover_failures.json`` (README:
Hover hold).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad
from paperlib.control import hold as hold_mod
from paperlib.control.tracking import acceleration
from paperlib.dataset.store import read_dataset, trajectories
from paperlib.evaluation.metrics import fly_two_waypoint
from paperlib.minco import optimize_time
from paperlib.minco.flatness import thrust_vector
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown

ROOT = Path(__file__).resolve().parents[1]


def _median(a: np.ndarray) -> float | None:
    return float(np.median(a)) if len(a) else None


def past_arrival(path: np.ndarray, goal: np.ndarray, radius: float) -> float:
    """Largest distance (m) of ``path`` (n, 3) from ``goal`` once it has entered the
    ``radius`` ball (the hover check's view of a stop); inf if it never enters."""
    d = np.linalg.norm(path - goal, axis=1)
    inside = d < radius
    return float(d[np.argmax(inside) :].max()) if inside.any() else np.inf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--bench", default=str(ROOT / "data/sim_compare"), help="planned tasks")
    ap.add_argument("-n", type=int, default=1000, help="tasks flown")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--out", default=str(ROOT / "results/metrics/hover_failures.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    if not P.hold.enabled:
        raise SystemExit("hold.enabled is false: there is no hand-over to study")
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    trajs = trajectories(read_dataset(a.bench))
    ids = sorted(trajs)[: a.n]
    S = np.array([trajs[i].task.start for i in ids])
    W = np.array([trajs[i].task.waypoints for i in ids])
    res, fm, ctrl = fly_two_waypoint(
        policy, S, W[:, 0], W[:, 1], veh, sp, P.sim_compare.t_max_s, P.hold.check_s,
        hold=P.hold, tracking=P.tracking,
    )  # fmt: skip
    r_hover = P.hold.check_radius_m
    arrived = np.isfinite(fm.tf_s)
    failed = arrived & ~fm.held(r_hover)
    handed = np.isfinite(ctrl.t_hold)
    k = np.searchsorted(res.t, np.where(handed, ctrl.t_hold, 0.0))
    k = np.minimum(k, len(res.t) - 1)
    x, thrust = res.x[np.arange(len(ids)), k], res.thrust[np.arange(len(ids)), k]
    rel = W[:, 1] - x[:, quad.P]
    d = np.linalg.norm(rel, axis=1)
    v_c = np.einsum("ij,ij->i", x[:, quad.V], rel) / np.maximum(d, 1e-9)
    v_c, speed = np.maximum(v_c, 0.0), np.linalg.norm(x[:, quad.V], axis=1)
    u_z = rel[:, 2] / np.maximum(d, 1e-9)
    a_max = veh.thrust_max_N / veh.mass_kg + quad.GRAVITY * u_z + max(veh.drag_per_s) * speed
    overshoot = v_c**2 / (2 * a_max) - d
    beyond = failed & handed & (overshoot > r_hover)
    rest = np.where(failed & handed & ~beyond)[0]
    mp = P.minco.model_copy(
        update={"pieces_per_segment": 3, "rho": 1e4, "w_thrust": 1e6, "w_tilt": 1e6,
                "thrust_margin_N": 0.0, "max_iter": 300}
    )  # fmt: skip
    ref_out, flown_out, minco_out, minco_s = [], [], [], []
    for i in rest:
        head = np.stack([x[i, quad.P], x[i, quad.V], acceleration(x[i], thrust[i], veh)])
        tail = np.stack([W[i, 1], np.zeros(3), np.zeros(3)])
        traj, info = optimize_time(head, tail, np.zeros((0, 3)), veh, mp)
        minco_s.append(info["solve_s"])
        tau = np.linspace(0.0, traj.total_time, 400)
        ok = thrust_vector(traj.vel(tau), traj.acc(tau), veh)[2].max() <= 1.02 * veh.thrust_max_N
        far = past_arrival(traj.pos(tau), W[i, 1], sp.arrival_radius_m)
        minco_out.append(far if ok else np.inf)
        # the hold's stop reference, and the flown path from the hand-over
        c, T = ctrl.ref.c[i], ctrl.ref.T[i]
        tau = np.linspace(0.0, T, 400)
        p = hold_mod._derivatives(np.repeat(c[None], len(tau), 0), tau)[0]
        ref_out.append(past_arrival(p, W[i, 1], sp.arrival_radius_m))
        after = res.t >= ctrl.t_hold[i]
        flown_out.append(past_arrival(res.x[i, after][:, quad.P], W[i, 1], sp.arrival_radius_m))
    ref_out, flown_out, minco_out = np.array(ref_out), np.array(flown_out), np.array(minco_out)
    held = arrived & fm.held(r_hover) & handed
    out = {
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "n_tasks": len(ids),
        "hover_check_radius_m": r_hover,
        "hold_radius_m": P.hold.radius_m,
        "braking_bound_median_m_s2": _median(a_max[handed]),
        "arrived": int(arrived.sum()),
        "hover_lost": int(failed.sum()),
        "hover_lost_not_handed_over": int((failed & ~handed).sum()),
        "hover_lost_beyond_stopping_bound": int(beyond.sum()),
        "handover_closing_speed_median_m_s": {
            "held": _median(v_c[held]),
            "lost": _median(v_c[failed & handed]),
        },
        "handover_distance_median_m": {
            "held": _median(d[held]),
            "lost": _median(d[failed & handed]),
        },
        "arrived_after_overshoot": int((held & (overshoot > r_hover)).sum()),
        "rest_lost": len(rest),
        "rest_reference_farthest_median_m": _median(ref_out),
        "rest_reference_beyond_check_radius": int((ref_out > r_hover).sum()),
        "rest_flown_farthest_median_m": _median(flown_out),
        "rest_full_thrust_stop_feasible": int(np.isfinite(minco_out).sum()),
        "rest_full_thrust_stop_within_check_radius": int((minco_out <= r_hover).sum()),
        "rest_full_thrust_stop_farthest_median_m": _median(minco_out[np.isfinite(minco_out)]),
        "rest_full_thrust_stop_plan_ms_median": _median(np.array(minco_s) * 1e3),
        "delay_s": sp.delay_s,
        "machine": machine(),
    }
    print(json.dumps(out, indent=2))
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
