"""The ``multi_waypoint`` stage: paper Tables I-III and the flower (Sec. III-C, III-D).

* the 7-waypoint track (Table II): CPC (multi-phase + warm CPC, flown by the tracking
  controller), minimum-time MINCO through all waypoints (flown), the WN&CNet with the
  MINCO transition, and the stop-and-go baseline; Table III with the paper's values;
* the four moving-waypoint flights of Table I, ``moving_laps`` passes each;
* one lap of the 22-waypoint flower with the transition, flown without a hover.

Every method is flown by the same simulator from hover at the start; t_f is the first
arrival within ``sim.arrival_radius_m`` of the endpoint, E_max the largest of the
waypoints' closest approaches before it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from paperlib import quad, sim
from paperlib.config import Params, SimParams
from paperlib.control.hold import NetOvershoot, TerminalHold
from paperlib.control.moving import MovingWaypointController
from paperlib.control.tracking import MincoReference, TrackingController, TrajectoryReference
from paperlib.control.transition import StopAndGoController, TransitionController
from paperlib.control.wncnet import Policy
from paperlib.evaluation.metrics import planned_metrics
from paperlib.evaluation.tracks import (
    MOVING_FLIGHTS,
    PAPER_TRACK7,
    MovingTrack,
    flower_task,
    track7_task,
)
from paperlib.minco import optimize_time
from paperlib.planning import Task
from paperlib.planning.cpc import CPCPlanner
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy.export import load_policy


@dataclass
class Flight:
    """One flown track and its metrics (arrays at the control instants)."""

    method: str
    t: np.ndarray
    x: np.ndarray  # (K, 13)
    tf_s: float
    vmax_m_s: float
    errors_m: np.ndarray  # closest approach of each waypoint before arrival
    tp: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def emax_m(self) -> float:
        return float(np.max(self.errors_m))

    @property
    def speed(self) -> np.ndarray:
        return np.linalg.norm(self.x[:, quad.V], axis=1)


def track_metrics(t: np.ndarray, x: np.ndarray, task: Task, radius: float) -> tuple:
    """``(t_f, v_max, errors (M-1,))`` of a path ``x`` (K, 13): see the module doc."""
    pos = x[None, :, quad.P]
    # A track that ends where it starts (the flower) arrives only after it has left.
    away = np.linalg.norm(pos[0] - task.waypoints[-1], axis=1) > 2 * radius
    k0 = int(np.argmax(away)) if away.any() else len(t) - 1
    tf = float(sim.first_arrival(t[k0:], pos[:, k0:], task.waypoints[-1], radius)[0])
    k = len(t) if not np.isfinite(tf) else min(int(np.searchsorted(t, tf)) + 2, len(t))
    errs = np.array([sim.closest_approach(t[:k], pos[:, :k], w)[0][0] for w in task.waypoints[:-1]])
    return tf, float(np.linalg.norm(x[:k, quad.V], axis=1).max()), errs


def fly(
    ctrl: Any, task: Task, veh: quad.Vehicle, sp: SimParams, t_max: float, settle_s: float = 0.3
) -> sim.SimResult:
    """Fly ``ctrl`` from hover at the task's start until ``settle_s`` after arrival or ``t_max``."""
    arrived = [np.inf]
    end = task.waypoints[-1]
    left = [np.linalg.norm(task.start - end) > 2 * sp.arrival_radius_m]

    def stop(t: float, x: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(x[0, quad.P] - end)
        left[0] = left[0] or d > 2 * sp.arrival_radius_m
        if left[0] and not np.isfinite(arrived[0]) and d <= sp.arrival_radius_m:
            arrived[0] = t
        return np.array([t >= arrived[0] + settle_s or not np.all(np.abs(x[0, quad.P]) < 50)])

    return sim.simulate(quad.hover_state(task.start, task.start_yaw), ctrl, veh, sp, t_max, stop)


def _flight(method: str, res: sim.SimResult, task: Task, sp: SimParams, tp: str, **extra) -> Flight:
    tf, vmax, errs = track_metrics(res.t, res.x[0], task, sp.arrival_radius_m)
    return Flight(method, res.t, res.x[0], tf, vmax, errs, tp, extra)


def with_hold(ctrl: Any, task: Task, P: Params, sp: SimParams, policy: Policy) -> Any:
    """``ctrl`` wrapped in the terminal hover hold at the task's end (if ``hold.enabled``;
    ``hold.handover: overshoot`` predicts the net ``policy``)."""
    if not P.hold.enabled:
        return ctrl
    veh = P.vehicle.to_vehicle()
    over = None
    if P.hold.handover == "overshoot":
        over = NetOvershoot(policy, veh, sp, P.hold.predict_s)
    return TerminalHold.for_track(
        ctrl, veh, task.start, task.waypoints, P.hold, P.tracking, sp.control_period_s, over
    )


def fly_transition(
    policy: Policy, task: Task, P: Params, sp: SimParams, t_max: float
) -> tuple[Flight, TransitionController]:
    """The WN&CNet with MINCO transitions on ``task`` (and the terminal hold, if enabled)."""
    veh = P.vehicle.to_vehicle()
    t0 = time.perf_counter()
    ctrl = TransitionController(
        policy, veh, task.waypoints, sp, P.transition, P.minco, P.tracking, start=task.start
    )
    rollout_s = time.perf_counter() - t0
    res = fly(with_hold(ctrl, task, P, sp, policy), task, veh, sp, t_max)
    tp = ctrl.tp_s
    label = f"{np.median(tp) * 1e3:.1f} ms median" if len(tp) else "-"
    f = _flight("WN&CNet + MINCO transition", res, task, sp, label, rollout_s=rollout_s)
    return f, ctrl


def run_track7(policy: Policy, P: Params, sp: SimParams) -> tuple[list[Flight], dict[str, Any]]:
    """Fly the 7-waypoint track with the four methods (paper Tables II-III)."""
    veh = P.vehicle.to_vehicle()
    task, mw = track7_task(), P.multi_waypoint
    flights, m = [], {}
    if mw.run_cpc:
        t0 = time.perf_counter()
        fast = MultiPhasePlanner(veh, P.planner, P.d_tol_m).plan(task, strict=False)
        cpc = CPCPlanner(veh, P.planner, P.d_tol_m).plan(task, warm_start=fast, strict=False)
        tp_cpc = time.perf_counter() - t0
        m["cpc_tf_s"] = float(planned_metrics(cpc, veh, sp.arrival_radius_m).tf_s[0])
        m["cpc_status"] = cpc.status.value
        m["cpc_tp_s"] = tp_cpc
        m["multiphase_tf_s"] = float(planned_metrics(fast, veh, sp.arrival_radius_m).tf_s[0])
        ctrl = TrackingController(
            TrajectoryReference(cpc, veh), veh, P.tracking, sp.control_period_s
        )
        res = fly(ctrl, task, veh, sp, mw.t_max_s)
        flights.append(
            _flight("CPC (tracked)", res, task, sp, f"{tp_cpc:.1f} s", planned=m["cpc_tf_s"])
        )
    head = np.stack([task.start, np.zeros(3), np.zeros(3)])
    tail = np.stack([task.waypoints[-1], np.zeros(3), np.zeros(3)])
    traj, info = optimize_time(head, tail, task.waypoints[:-1], veh, P.minco)
    m["minco_planned_s"] = traj.total_time
    m["minco_tp_ms"] = info["solve_s"] * 1e3
    ctrl = TrackingController(MincoReference(traj), veh, P.tracking, sp.control_period_s)
    res = fly(ctrl, task, veh, sp, mw.t_max_s)
    flights.append(
        _flight("MINCO (tracked)", res, task, sp, f"{info['solve_s'] * 1e3:.0f} ms",
                planned=traj.total_time)
    )  # fmt: skip
    f, tc = fly_transition(policy, task, P, sp, mw.t_max_s)
    flights.append(f)
    m["transition_tp_ms"] = (tc.tp_s * 1e3).tolist()
    m["transition_rollout_s"] = f.extra["rollout_s"]
    m["transitions"] = [
        {
            "via": r.via,
            "turn": r.turn.value,
            "t_in_s": r.t_in,
            "t_out_s": r.t_out,
            "v_in_m_s": r.v_in,
        }
        for r in tc.records
    ]
    sg = StopAndGoController(policy, veh, task.waypoints, P.d_tol_m, P.transition.pass_radius_m)
    res = fly(with_hold(sg, task, P, sp, policy), task, veh, sp, mw.t_max_s)
    flights.append(_flight("WN&CNet stop-and-go", res, task, sp, "per step"))
    m["terminal_hold"] = P.hold.enabled
    return flights, m


def fly_moving(policy: Policy, track: MovingTrack, P: Params, sp: SimParams) -> dict[str, Any]:
    """One Table I flight: ``moving_laps`` passes between start and end through the waypoint."""
    veh = P.vehicle.to_vehicle()
    mw = P.multi_waypoint
    ends = np.stack([track.start if k % 2 == 0 else track.end for k in range(mw.moving_laps + 1)])
    ctrl = MovingWaypointController(
        policy, veh, track.position, ends, sp.arrival_radius_m, mw.moving_dwell_s
    )

    def stop(t: float, x: np.ndarray) -> np.ndarray:
        return np.array([ctrl.done or not np.all(np.abs(x[0, quad.P]) < 50)])

    res = sim.simulate(quad.hover_state(track.start), ctrl, veh, sp, mw.moving_t_max_s, stop)
    t, p = res.t, res.x[0, :, quad.P]
    rel = p - track.position(t)  # relative to the waypoint where it is at that time
    bounds = [*ctrl.leg_start, t[-1]]
    errs = []
    for k in range(len(ctrl.leg_start)):
        sel = (t >= bounds[k]) & (t <= bounds[k + 1])
        if sel.sum() >= 2:
            errs.append(float(sim.closest_approach(t[sel], rel[None, sel], np.zeros(3))[0][0]))
    return {
        "name": track.name,
        "emax_m": max(errs) if errs else float("nan"),
        "errors_m": errs,
        "passes_arrived": len(ctrl.arrived),
        "passes": mw.moving_laps,
        "paper_emax_m": track.paper_emax_m,
        "t": t,
        "p": p,
        "wp": track.position(t),
    }


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of consecutive True values in ``mask`` (1-D)."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int(np.max(ends - starts)) if len(starts) else 0


def run_flower(policy: Policy, P: Params, sp: SimParams, pass_m: float) -> tuple[Flight, dict]:
    """One lap of the flower with the transition; completion and the no-hover check."""
    task = flower_task()
    f, tc = fly_transition(policy, task, P, sp, P.multi_waypoint.flower_t_max_s)
    pos = f.x[None, :, quad.P]
    t_first = float(sim.closest_approach(f.t, pos, task.waypoints[0])[1][0])
    t_last = float(sim.closest_approach(f.t, pos, task.waypoints[-2])[1][0])
    sel = (f.t >= t_first) & (f.t <= t_last)
    v_min = float(f.speed[sel].min()) if sel.any() else 0.0
    slow = sel & (f.speed < P.multi_waypoint.flower_min_speed_m_s)
    done = bool(np.isfinite(f.tf_s) and np.all(f.errors_m <= pass_m) and t_last > t_first)
    no_hover = bool(done and v_min >= P.multi_waypoint.flower_min_speed_m_s)
    m = {
        "flower_completed": bool(done and no_hover),
        "flower_all_passed": done,
        "flower_min_speed_m_s": v_min,
        "flower_slow_max_s": longest_run(slow) * sp.control_period_s,
        "flower_tf_s": f.tf_s if np.isfinite(f.tf_s) else None,
        "flower_emax_m": f.emax_m,
        "flower_tp_ms_median": float(np.median(tc.tp_s) * 1e3) if len(tc.tp_s) else None,
    }
    return f, m


def _num(v: float) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def run_multi_waypoint(P: Params, model_dir: str | Path, results_dir: str | Path) -> dict[str, Any]:
    """Run the stage; write metrics, tables and the figure under ``results_dir``."""
    policy, ck = load_policy(model_dir)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    pass_m = P.multi_waypoint.pass_check_m
    flights, m = run_track7(policy, P, sp)
    by = {f.method.split(" ")[0] + (" sg" if "stop" in f.method else ""): f for f in flights}
    net, sg, mc = by["WN&CNet"], by["WN&CNet sg"], by["MINCO"]
    cpc = by.get("CPC")
    tp = np.asarray(m["transition_tp_ms"])
    m.update(
        {
            "cpc_tf_s": _num(m.get("cpc_tf_s")),
            "cpc_flown_tf_s": _num(cpc.tf_s) if cpc else None,
            "minco_tf_s": _num(mc.tf_s),
            "net_tf_s": _num(net.tf_s),
            "stopgo_tf_s": _num(sg.tf_s),
            "net_vmax": net.vmax_m_s,
            "net_emax_m": net.emax_m,
            "net_errors_m": net.errors_m.tolist(),
            "net_all_within_m": bool(np.all(net.errors_m <= pass_m)),
            "pass_check_m": pass_m,
            "transition_tp_ms_median": float(np.median(tp)) if len(tp) else None,
            "transition_tp_ms_max": float(np.max(tp)) if len(tp) else None,
        }
    )
    for key, f in (("net", net), ("minco", mc)):
        ref = m["cpc_tf_s"]
        m[f"{key}_cpc_tf_ratio"] = _num(f.tf_s / ref) if ref else None
    moving = [fly_moving(policy, tr, P, sp) for tr in MOVING_FLIGHTS]
    m["moving_emax_m"] = [_num(r["emax_m"]) for r in moving]
    m["moving_passes_arrived"] = [r["passes_arrived"] for r in moving]
    flower, fm = run_flower(policy, P, sp, pass_m)
    m.update(fm)

    res_dir = Path(results_dir)
    for sub in ("metrics", "tables", "figures"):
        (res_dir / sub).mkdir(parents=True, exist_ok=True)
    paper = {"CPC": "cpc", "MINCO": "minco", "WN&CNet": "wncnet"}
    rows = []
    for f in flights:
        pk = paper.get(f.method.split(" ")[0]) if "stop" not in f.method else None
        pp = PAPER_TRACK7.get(pk, {}) if pk else {}
        rows.append(
            {
                "method": f.method,
                "t_f [s]": _num(f.tf_s),
                "t_f paper [s]": pp.get("tf_s"),
                "t_f planned [s]": f.extra.get("planned"),
                "v_max [m/s]": f.vmax_m_s,
                "v_max paper [m/s]": pp.get("vmax_m_s"),
                "E_max [m]": f.emax_m,
                "E_max paper [m]": pp.get("emax_m"),
                "T_p": f.tp,
                "T_p paper": pp.get("tp"),
            }
        )
    table = pd.DataFrame(rows)
    table.to_csv(res_dir / "tables" / "multi_waypoint.csv", index=False)
    mv = pd.DataFrame(
        [
            {"flight": r["name"], "E_max [m]": r["emax_m"], "E_max paper [m]": r["paper_emax_m"],
             "passes arrived": f"{r['passes_arrived']}/{r['passes']}"}
            for r in moving
        ]
    )  # fmt: skip
    mv.to_csv(res_dir / "tables" / "multi_waypoint_moving.csv", index=False)
    (res_dir / "tables" / "multi_waypoint.md").write_text(
        "Paper Table III (7-waypoint track)\n\n"
        + table.to_markdown(index=False, floatfmt=".3f")
        + "\n\nPaper Table I (moving waypoints)\n\n"
        + mv.to_markdown(index=False, floatfmt=".3f")
        + "\n"
    )
    serial = {k: v for k, v in m.items()}
    (res_dir / "metrics" / "multi_waypoint.json").write_text(json.dumps(serial, indent=2) + "\n")
    _figure(flights, moving, flower, track7_task(), flower_task()).savefig(
        res_dir / "figures" / "multi_waypoint.png", dpi=110
    )
    plt.close("all")
    return m


def _figure(flights, moving, flower, task, ftask):
    fig, axs = plt.subplots(2, 3, figsize=(15, 8.5))
    ax = axs[0, 0]
    for f in flights:
        ax.plot(f.x[:, 0], f.x[:, 1], lw=1.1, label=f.method)
    ax.scatter(*task.waypoints[:, :2].T, c="r", s=20, zorder=3)
    for i, w in enumerate(task.waypoints[:-1]):
        ax.annotate(str(i + 1), w[:2], color="r")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="7-waypoint track (top view)", aspect="equal")
    ax.legend(fontsize=7)
    ax = axs[0, 1]
    for f in flights:
        ax.plot(f.t, f.speed, lw=1.1, label=f.method)
    ax.set(xlabel="t [s]", ylabel="speed [m/s]", title="velocity profiles")
    ax = axs[0, 2]
    for f in flights:
        ax.plot(f.t, f.x[:, 2], lw=1.1)
    ax.set(xlabel="t [s]", ylabel="z [m]", title="height")
    ax = axs[1, 0]
    for r in moving:
        line = ax.plot(r["p"][:, 0], r["p"][:, 1], lw=0.9, label=r["name"])[0]
        ax.plot(r["wp"][:, 0], r["wp"][:, 1], ls=":", color=line.get_color())
    ax.set(xlabel="x [m]", ylabel="y [m]", title="moving waypoints (dotted: waypoint)")
    ax.legend(fontsize=7)
    ax = axs[1, 1]
    ax.plot(flower.x[:, 0], flower.x[:, 1], lw=1.1)
    ax.scatter(*ftask.waypoints[:-1, :2].T, c="r", s=12)
    ax.set(xlabel="x [m]", ylabel="y [m]", title="flower, 22 waypoints", aspect="equal")
    ax = axs[1, 2]
    ax.plot(flower.t, flower.speed)
    ax.set(xlabel="t [s]", ylabel="speed [m/s]", title="flower speed")
    fig.tight_layout()
    return fig
