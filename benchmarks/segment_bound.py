"""How fast the transition could be: each MINCO segment beside a time-optimal one.

    python benchmarks/segment_bound.py [--model models] [--task track7|flower]
        [--nodes 20] [--via-tol 0.2] [--thrust-margin 0] [--rate-share 1] [--v-in M/S]
        [--out PATH]

``transition_segments.py`` shows that track7's lag sits in the MINCO segments, which run
between two fixed states: the net braking at full thrust and the exit rollout's
full-thrust start. This benchmark asks what any segment between those same two states
could do. At each transition, after the stage's MINCO segment is planned, it solves the
time-optimal problem of the vehicle model (paper eq. (2), the planner's RK4, input and
rate bounds, IPOPT; ``--thrust-margin`` and ``--rate-share`` tighten the bounds) from
the flight's full state at the entry, through the waypoint (within ``--via-tol``,
default ``d_tol_m``), to the predicted exit: its position and velocity exactly and its
thrust direction (what MINCO's tail acceleration fixes). The NLP is warm-started from
the MINCO segment (states by the flatness map), as an online solve would be.

Two flights of the task (default ``params.yaml``, the stage's hold setting):

* ``stage``: the stage's flight, MINCO segments flown; the time-optimal segment is only
  solved beside each (same boundary states: the pure comparison of the two segments);
* ``time_optimal_segments``: the time-optimal segments flown instead (tracking
  controller, hand-back at their end; MINCO's where IPOPT fails). Their boundary states
  then differ from the stage's after the first transition.

Reports per flight t_f, E_max, the ratio to the stage's CPC
(``results/metrics/multi_waypoint.json``), the flown state at each hand-back against
the predicted exit, and per segment the MINCO and time-optimal durations, the speed at
the waypoint and IPOPT's iterations and wall time (the T_p such a segment would cost).
Needs ``models/`` or ``--model models_bc``; under a minute for track7 once the NLP is
compiled (45 s). Writes ``results/metrics/<task>_segment_bound.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from paperlib import config, quad
from paperlib.config import PlannerParams
from paperlib.control.tracking import TrackingController, TrajectoryReference
from paperlib.control.transition import TransitionController
from paperlib.evaluation.multi_waypoint import fly, track_metrics, with_hold
from paperlib.minco import Minco, flatness
from paperlib.planning import Task
from paperlib.planning import transcription as tr
from paperlib.planning.multiphase import finish
from paperlib.planning.trajectory import Trajectory
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown
from track_legs import TASKS

ROOT = Path(__file__).resolve().parents[1]


class SegmentNLP:
    """Minimum time from a full state through a via point to a position, velocity and tilt.

    Two phases of ``nodes`` RK4 intervals each with free durations (as
    :class:`~paperlib.planning.multiphase.MultiPhasePlanner`): the via point within
    ``via_tol`` at their junction; at the end the position and velocity exactly and the
    body z axis's x, y components (its tilt; the heading stays free).
    """

    def __init__(self, veh: quad.Vehicle, pp: PlannerParams, via_tol: float, nodes: int) -> None:
        self.veh, self.pp, self.via_tol, self.n = veh, pp, via_tol, nodes
        n, N = nodes, 2 * nodes
        F = quad.rk4_casadi(veh, pp.rk4_substeps)
        X, U, T = ca.MX.sym("X", quad.NX, N + 1), ca.MX.sym("U", quad.NU, N), ca.MX.sym("T", 2)
        par = ca.MX.sym("par", quad.NX + 11)  # head state, via, p_out, v_out, z_out[:2]
        dts = ca.horzcat(ca.repmat(T[0] / n, 1, n), ca.repmat(T[1] / n, 1, n))
        g = [ca.vec(F.map(N, "serial")(X[:, :-1], U, dts) - X[:, 1:])]
        g.append(X[:, 0] - par[: quad.NX])
        d = X[0:3, n] - par[quad.NX : quad.NX + 3]
        g.append(ca.dot(d, d))
        g.append(X[0:6, N] - par[quad.NX + 3 : quad.NX + 9])
        R = quad.rotation_components(*[X[6 + i, N] for i in range(4)])
        g.append(ca.vertcat(R[0][2], R[1][2]) - par[quad.NX + 9 :])
        n_dyn = quad.NX * N
        self.lbg = np.concatenate([np.zeros(n_dyn + quad.NX), [0.0], np.zeros(8)])
        self.ubg = np.concatenate([np.zeros(n_dyn + quad.NX), [via_tol**2], np.zeros(8)])
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U), T), "f": T[0] + T[1], "g": ca.vertcat(*g)}
        nlp["p"] = par
        self.solver = tr.make_solver(nlp, pp, f"segbound_{n}", f"{veh}|{via_tol}|{pp.rk4_substeps}")
        xl, xu, ul, uu = tr.state_input_bounds(veh, N)
        self.lbx = np.concatenate([xl, ul, [0.02, 0.02]])
        self.ubx = np.concatenate([xu, uu, [5.0, 5.0]])

    def guess(self, seg: Minco, psi: float) -> np.ndarray:
        """Nodes sampled from the MINCO segment (states by the flatness map), its durations."""
        n, (t1, t2) = self.n, seg.durations
        ts = np.concatenate(
            [np.linspace(0, t1, n, endpoint=False), np.linspace(t1, t1 + t2, n + 1)]
        )
        fs = flatness.flat_to_state(seg.vel(ts), seg.acc(ts), seg.jerk(ts), self.veh, psi)
        X = np.hstack([seg.pos(ts), seg.vel(ts), fs.q, fs.omega]).T
        U = np.zeros((quad.NU, 2 * n))
        U[0] = np.clip(fs.thrust[:-1], self.veh.thrust_min_N, self.veh.thrust_max_N)
        return np.concatenate([X.ravel("F"), U.ravel("F"), [t1, t2]])

    def solve(
        self, x0: np.ndarray, via: np.ndarray, tail: np.ndarray, seg: Minco
    ) -> tuple[Trajectory, dict]:
        """The time-optimal segment from ``x0`` (13,) via ``via`` to ``tail`` [p; v; a]."""
        veh, n, N = self.veh, self.n, 2 * self.n
        x0 = x0.copy()
        x0[quad.Q] /= np.linalg.norm(x0[quad.Q])
        wmax = np.asarray(veh.omega_max_rad_s)
        x0[quad.W] = np.clip(x0[quad.W], -0.999 * wmax, 0.999 * wmax)
        z_out = flatness.thrust_vector(tail[1], tail[2], veh)[1]
        par = np.concatenate([x0, via, tail[0], tail[1], z_out[:2]])
        z0 = self.guess(seg, float(quad.quat_yaw(x0[quad.Q])))
        z, stats = tr.solve(
            self.solver, x0=z0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg, p=par
        )
        X = z[: quad.NX * (N + 1)].reshape(N + 1, quad.NX)
        U = z[quad.NX * (N + 1) : -2].reshape(N, quad.NU)
        T = z[-2:]
        t = np.concatenate([[0.0], np.cumsum(np.repeat(T / n, n))])
        task = Task(x0[quad.P], np.vstack([via, tail[0]]), end_hover=False, start_state=x0)
        traj = Trajectory(t, X, U, np.cumsum(T), task, stats=stats | {"solver": "segment"})
        return finish(traj, veh, self.via_tol, self.pp, strict=False), stats


class BoundController(TransitionController):
    """The stage's transition controller, its MINCO segments replaced by :class:`SegmentNLP`'s."""

    def __init__(self, *args, nlp: SegmentNLP, fly_optimal: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.nlp, self.fly_optimal, self.solved = nlp, fly_optimal, []

    def _begin(self, t: float, xh: np.ndarray, thrust: float, via: list[int]) -> None:
        super()._begin(t, xh, thrust, via)
        rec = self.records[-1]
        t0 = time.perf_counter()
        traj, stats = self.nlp.solve(xh[0], self.wps[via[-1]], self.exits[via[-1]].state, rec.minco)
        row = {
            "via": via,
            "minco_s": rec.minco.total_time,
            "minco_tp_ms": rec.tp_s * 1e3,
            "optimal_s": traj.t_final,
            "status": traj.status.value,
            "problems": traj.stats.get("problems", []),
            "iterations": stats["iterations"],
            "solve_ms": (time.perf_counter() - t0) * 1e3,
            "speed_at_via_m_s": float(np.linalg.norm(traj.x[self.nlp.n, quad.V])),
            "via_dist_m": float(np.linalg.norm(traj.x[self.nlp.n, quad.P] - self.wps[via[-1]])),
            "flown": traj.ok and self.fly_optimal,
        }
        self.solved.append(row)
        if not row["flown"]:
            return  # fly the MINCO segment
        ref = TrajectoryReference(traj, self.veh, t)
        self._tracker = TrackingController(ref, self.veh, self.kp, self.period)
        self._t_end = rec.t_out = t + traj.t_final


def handback(res, ctrl: TransitionController) -> list[dict]:
    """Per segment: the flown state at its planned end against the predicted exit."""
    out = []
    for r in ctrl.records:
        k = min(int(np.searchsorted(res.t, r.t_out)), len(res.t) - 1)
        x, ex = res.x[0][k], ctrl.exits[r.via[-1]]
        out.append(
            {
                "via": r.via,
                "t_out_s": r.t_out,
                "pos_err_m": float(np.linalg.norm(x[quad.P] - ex.p)),
                "vel_err_m_s": float(np.linalg.norm(x[quad.V] - ex.v)),
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--task", choices=sorted(TASKS), default="track7")
    ap.add_argument("--nodes", type=int, default=20, help="RK4 intervals per phase")
    ap.add_argument("--via-tol", type=float, default=None, help="default d_tol_m, m")
    ap.add_argument("--thrust-margin", type=float, default=0.0, help="planned within it, N")
    ap.add_argument("--rate-share", type=float, default=1.0, help="of the body-rate bounds")
    ap.add_argument("--v-in", type=float, default=None, help="transition.v_in_m_s, m/s")
    ap.add_argument("--out", default=None, help="default results/metrics/<task>_segment_bound.json")
    a = ap.parse_args()
    P = config.load(a.params)
    if a.v_in is not None:
        tp = P.transition.model_copy(update={"v_in_m_s": a.v_in})
        P = P.model_copy(update={"transition": tp})
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    task = TASKS[a.task]()
    mw = P.multi_waypoint
    t_max = mw.flower_t_max_s if a.task == "flower" else mw.t_max_s
    via_tol = P.d_tol_m if a.via_tol is None else a.via_tol
    m, k = a.thrust_margin, a.rate_share
    planned = replace(
        veh,
        thrust_min_N=veh.thrust_min_N + m,
        thrust_max_N=veh.thrust_max_N - m,
        omega_max_rad_s=tuple(k * w for w in veh.omega_max_rad_s),
    )
    nlp = SegmentNLP(planned, P.planner, via_tol, a.nodes)
    flights = {}
    for name, cls, kw in [
        ("stage", BoundController, {"nlp": nlp, "fly_optimal": False}),
        ("time_optimal_segments", BoundController, {"nlp": nlp}),
    ]:
        ctrl = cls(
            policy,
            veh,
            task.waypoints,
            sp,
            P.transition,
            P.minco,
            P.tracking,
            start=task.start,
            **kw,
        )
        res = fly(with_hold(ctrl, task, P, sp, policy), task, veh, sp, t_max)
        tf, _, errs = track_metrics(res.t, res.x[0], task, sp.arrival_radius_m)
        speed = np.linalg.norm(res.x[0][:, quad.V], axis=1)
        inner = (res.t > 0.3) & (res.t < (tf if np.isfinite(tf) else res.t[-1]) - 0.3)
        flights[name] = {
            "tf_s": float(tf),
            "emax_m": float(np.max(errs)),
            "passed_all": bool(np.max(errs) <= mw.pass_check_m),
            "speed_min_m_s": float(speed[inner].min()),
            "handback": handback(res, ctrl),
            "segments": ctrl.solved,
        }
    stage = json.loads((ROOT / "results/metrics/multi_waypoint.json").read_text())
    cpc = stage["cpc_tf_s"] if a.task == "track7" else None
    out = {
        "task": a.task,
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "nodes_per_phase": a.nodes,
        "via_tol_m": via_tol,
        "thrust_margin_N": m,
        "rate_share": k,
        "v_in_m_s": P.transition.v_in_m_s,
        "cpc_tf_s": cpc,
        "flights": flights,
        "machine": machine(),
    }
    if cpc:
        for f in flights.values():
            f["tf_ratio"] = f["tf_s"] / cpc
    path = Path(a.out or ROOT / f"results/metrics/{a.task}_segment_bound.json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    for name, f in flights.items():
        print(name, {k: v for k, v in f.items() if k != "segments"})
        for s in f["segments"]:
            print({k: round(v, 3) if isinstance(v, float) else v for k, v in s.items()})


if __name__ == "__main__":
    main()
