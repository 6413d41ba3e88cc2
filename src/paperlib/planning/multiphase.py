"""Fast time-optimal planner: one phase per waypoint, each with its own free duration.

The same optimum as CPC (Foehn et al. 2021) without progress variables: the flight is
split at the waypoints into phases of ``n_j`` RK4 shooting intervals of length
``T_j / n_j``; the objective is ``sum_j T_j``; the tolerance constraint
``|p - w_j|^2 (+ heading error^2) <= d_tol^2`` (paper eqs. cpc:origin, cpc:yaw) is
imposed at the phase junction. Since the waypoint order is fixed, each waypoint is
passed at exactly one junction, which is what the complementarity constraints of CPC
enforce at the cost of a harder NLP. One compiled NLP per node-count tuple is reused
across tasks (waypoints and start are NLP parameters).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import casadi as ca
import numpy as np

from paperlib import quad
from paperlib.config import PlannerParams
from paperlib.planning import transcription as tr
from paperlib.planning.problem import Task
from paperlib.planning.trajectory import PlanningError, Status, Trajectory, validate


class MultiPhasePlanner:
    """Time-optimal planner with one free duration per leg.

    Parameters
    ----------
    vehicle : the quadrotor.
    params : planner settings (nodes, IPOPT, code generation).
    d_tol : waypoint pass tolerance, m.
    rate_cost : w of ``w * integral |omega|^2 dt`` added to the total time, s^2/rad^2 (0:
        minimum time), or one w per body axis (x, y, z). Minimum-time plans are bang-bang
        in the torques, and on their singular arcs (full thrust, attitude nearly fixed)
        any rate profile of the same time is optimal, so IPOPT returns rates that zig-zag
        by several rad/s; a small ``w`` picks the smooth one for a fraction of a percent
        of time. The yaw leaves the translation alone (the drag and inertia are symmetric
        in x and y), so a cost on the yaw rate alone, ``(0, 0, w)``, picks the smoothest
        turn to the desired headings for well under 0.1 % of time.
    heading_hold : ``(K, tol)``: with desired headings, the heading error also stays
        within ``tol`` rad at the K nodes on either side of each pass (default ``(0, 0)``:
        at the pass alone, paper eq. cpc:yaw). Tilt couples roll and pitch into the yaw,
        so a plan's heading can sweep past a waypoint at several rad/s (median 4.4, up to
        43, on heading dataset plans) and a flight passing it a few ms off meets another
        heading; held over the neighbouring nodes it costs well under 0.1 % of time.
    """

    name = "multiphase"

    def __init__(
        self,
        vehicle: quad.Vehicle,
        params: PlannerParams,
        d_tol: float,
        rate_cost: float | Sequence[float] = 0.0,
        heading_hold: tuple[int, float] = (0, 0.0),
    ) -> None:
        w = np.broadcast_to(np.asarray(rate_cost, dtype=float), (3,))
        if not np.all(w >= 0):
            raise ValueError(f"rate_cost must be >= 0, got {rate_cost}")
        self.veh, self.pp, self.d_tol = vehicle, params, d_tol
        self.rate_cost = tuple(float(v) for v in w)
        k, tol = heading_hold
        if not (int(k) == k >= 0 and (k == 0 or tol > 0)):
            raise ValueError(f"heading_hold must be (K >= 0 nodes, tol > 0), got {heading_hold}")
        self.heading_hold = (int(k), float(tol) if k else 0.0)
        self._F = quad.rk4_casadi(vehicle, params.rk4_substeps)
        self._solvers: dict[tuple, tuple] = {}

    # ------------------------------------------------------------------ NLP
    def _build(self, ns: tuple[int, ...], heading: bool, end_hover: bool) -> tuple:
        key = (ns, heading, end_hover)
        if key in self._solvers:
            return self._solvers[key]
        M, N = len(ns), sum(ns)
        X = ca.MX.sym("X", quad.NX, N + 1)
        U = ca.MX.sym("U", quad.NU, N)
        T = ca.MX.sym("T", M)
        par = ca.MX.sym("par", quad.NX + 4 * M)  # start state, waypoints, headings
        x0 = par[: quad.NX]
        W = ca.reshape(par[quad.NX : quad.NX + 3 * M], 3, M)
        psi = par[quad.NX + 3 * M :]
        dts = ca.horzcat(*[ca.repmat(T[j] / ns[j], 1, ns[j]) for j in range(M)])
        Xn = self._F.map(N, "serial")(X[:, :-1], U, dts)
        g = [ca.vec(Xn - X[:, 1:])]
        lb, ub = [np.zeros(quad.NX * N)], [np.zeros(quad.NX * N)]
        g.append(X[:, 0] - x0)
        lb.append(np.zeros(quad.NX))
        ub.append(np.zeros(quad.NX))
        ends = np.cumsum(ns)
        for j in range(M - 1):
            d = X[0:3, ends[j]] - W[:, j]
            e = ca.dot(d, d)
            if heading:
                e = e + tr.heading_error(X[6:10, ends[j]], psi[j]) ** 2
            g.append(e)
            lb.append([0.0])
            ub.append([self.d_tol**2])
            k_hold, tol = self.heading_hold
            for k in range(-k_hold, k_hold + 1) if heading else ():
                if k:  # the heading held at the nodes around the pass
                    g.append(tr.heading_error(X[6:10, ends[j] + k], psi[j]) ** 2)
                    lb.append([0.0])
                    ub.append([tol**2])
        dummy = Task(np.zeros(3), np.zeros((M, 3)), end_hover=end_hover)
        ge, lbe, ube = tr.end_constraints(
            X[:, N], W[:, M - 1], dummy, self.d_tol, psi[M - 1] if heading else None
        )
        g, lb, ub = g + ge, lb + lbe, ub + ube
        g.append(ca.sum1(T))  # total time; its upper bound is the t_max of each solve (last row)
        lb.append([0.0])
        ub.append([np.inf])
        z = ca.vertcat(ca.vec(X), ca.vec(U), T)
        f = ca.sum1(T)
        cache_key = f"{self.veh}|{self.d_tol}|{self.pp.rk4_substeps}"
        w = self.rate_cost
        if len(set(w)) == 1 and w[0] > 0:  # w * integral |omega|^2 dt, rectangle rule
            f = f + w[0] * ca.sum2(dts * ca.sum1(X[quad.W, :-1] ** 2))
            cache_key += f"|w{w[0]!r}"
        elif any(w):  # one w per axis
            f = f + ca.sum2(dts * ca.mtimes(ca.DM(w).T, X[quad.W, :-1] ** 2))
            cache_key += f"|w{w!r}"
        if heading and self.heading_hold[0]:
            cache_key += f"|hold{self.heading_hold!r}"
        nlp = {"x": z, "f": f, "g": ca.vertcat(*g), "p": par}
        tag = f"mp_{'_'.join(map(str, ns))}{'_h' if heading else ''}{'_e' if end_hover else ''}"
        solver = tr.make_solver(nlp, self.pp, tag, cache_key)
        xl, xu, ul, uu = tr.state_input_bounds(self.veh, N, self.pp.yaw_rate_max_rad_s)
        lbx = np.concatenate([xl, ul, np.full(M, 0.02)])
        ubx = np.concatenate([xu, uu, np.full(M, 60.0)])
        built = (solver, lbx, ubx, np.concatenate(lb), np.concatenate(ub))
        self._solvers[key] = built
        return built

    # ------------------------------------------------------------------ API
    def plan(
        self,
        task: Task,
        nodes: tuple[int, ...] | None = None,
        strict: bool = True,
        t_max: float = np.inf,
    ) -> Trajectory:
        """Plan ``task``; raise :class:`PlanningError` on failure (or return it, ``strict=False``).

        Parameters
        ----------
        task : the flight.
        nodes : shooting intervals per leg; default from the leg lengths.
        t_max : upper bound on the total time, s.
        """
        ns = nodes or tr.nodes_for_legs(task, self.pp)
        if len(ns) != task.n_waypoints:
            raise ValueError(f"nodes {ns} must give one count per waypoint ({task.n_waypoints})")
        if task.headings is not None and min(ns) <= self.heading_hold[0]:
            raise ValueError(f"nodes {ns}: heading_hold needs > {self.heading_hold[0]} a leg")
        t0 = time.perf_counter()
        solver, lbx, ubx, lbg, ubg = self._build(ns, task.headings is not None, task.end_hover)
        setup_s = time.perf_counter() - t0
        M, N = len(ns), sum(ns)
        # Initial guess: nodes spaced so each phase gets its share of the guessed time.
        Xg, Ug, reach, _ = tr.initial_guess(task, self.veh, np.linspace(0, 1, 2))
        bounds = np.concatenate([[0.0], reach])
        tn = np.concatenate(
            [np.linspace(bounds[j], bounds[j + 1], ns[j], endpoint=False) for j in range(M)]
            + [[bounds[-1]]]
        )
        Xg, Ug, _, _ = tr.initial_guess(task, self.veh, tn / bounds[-1])
        z0 = np.concatenate([Xg.ravel("F"), Ug.ravel("F"), np.diff(bounds)])
        psi = task.headings if task.headings is not None else np.zeros(M)
        par = np.concatenate([task.initial_state, task.waypoints.ravel(), psi])
        ubg = np.concatenate([ubg[:-1], [t_max]])
        z, stats = tr.solve(solver, x0=z0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=par)
        stats.update(solver=self.name, setup_s=setup_s, nodes=list(ns))
        X = z[: quad.NX * (N + 1)].reshape(N + 1, quad.NX)
        U = z[quad.NX * (N + 1) : quad.NX * (N + 1) + quad.NU * N].reshape(N, quad.NU)
        T = z[-M:]
        t = np.concatenate([[0.0], np.cumsum(np.repeat(T / np.asarray(ns), ns))])
        traj = Trajectory(t, X, U, np.cumsum(T), task, Status.SUCCESS, stats)
        return finish(traj, self.veh, self.d_tol, self.pp, strict)


def finish(
    traj: Trajectory, veh: quad.Vehicle, d_tol: float, pp: PlannerParams, strict: bool
) -> Trajectory:
    """Attach the verdict of IPOPT and of :func:`validate`; raise if ``strict`` and not good."""
    stats = dict(traj.stats)
    if not stats["success"]:
        status = Status.SOLVER_FAILED
        stats["problems"] = [f"IPOPT: {stats['return_status']}"]
    else:
        stats["problems"] = validate(traj, veh, d_tol, pp.validate_tol_m)
        status = Status.INVALID if stats["problems"] else Status.SUCCESS
    out = Trajectory(traj.t, traj.x, traj.u, traj.wp_times, traj.task, status, stats)
    if strict and not out.ok:
        raise PlanningError(
            f"{stats['solver']} failed on {traj.task.name} (start {traj.task.start.round(3)}, "
            f"waypoints {traj.task.waypoints.round(3).tolist()}): {status.value}, "
            f"IPOPT '{stats['return_status']}' after {stats['iterations']} iterations; "
            f"{'; '.join(stats['problems'])}",
            out,
        )
    return out
