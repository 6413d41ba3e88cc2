"""CPC: time-optimal planning with complementary progress constraints (Foehn et al. 2021).

One free total time ``t_N`` over ``N`` equal RK4 shooting intervals; per waypoint ``j``
and node ``k`` a progress ``lambda`` (1 = not yet passed), a switch ``mu`` and a slack
``nu`` (paper eq. cpc:origin, or cpc:yaw with headings)::

    lambda_{k+1} = lambda_k - mu_k,   lambda_0 = 1,  lambda_N = 0
    mu_k^j (|p_{k+1} - w_j|^2 [+ dpsi^2] - nu_k^j) = 0,   0 <= nu <= d_tol^2
    lambda_k^j <= lambda_k^{j+1}          (subsequence: waypoints in order)

The complementarity makes this NLP hard (a mathematical program with complementarity
constraints, where no constraint qualification holds): IPOPT, started on it directly,
wanders off even a good warm start. :meth:`CPCPlanner.plan` therefore solves a Scholtes
relaxation homotopy (Scholtes 2001), ``|mu (e - nu)| <= eps`` for ``eps`` in ``relax``
(default 1e-3, 1e-5, 1e-7, 1e-9 m²), each solve started from the last. The last ``eps``
lets the waypoint be passed at most ``eps / (2 d_tol)`` (2.5e-9 m) beyond ``d_tol``, far
below IPOPT's own constraint tolerance; ``eps = 0`` exactly is the degenerate problem
again, on which IPOPT often fails to converge (``Error_In_Step_Computation``).
Warm-started from :class:`~paperlib.planning.multiphase.MultiPhasePlanner` CPC reaches the
same optimum (see ``benchmarks/planner.py``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import casadi as ca
import numpy as np

from paperlib import quad
from paperlib.config import PlannerParams
from paperlib.planning import transcription as tr
from paperlib.planning.multiphase import finish
from paperlib.planning.problem import Task
from paperlib.planning.trajectory import Status, Trajectory


class CPCPlanner:
    """Complementary-progress-constraint planner (paper Sec. II-B)."""

    name = "cpc"

    def __init__(
        self,
        vehicle: quad.Vehicle,
        params: PlannerParams,
        d_tol: float,
        relax: Sequence[float] = (1e-3, 1e-5, 1e-7, 1e-9),
    ) -> None:
        if not relax or not 0.0 <= relax[-1] <= 1e-6 or any(e < 0 for e in relax):
            raise ValueError(
                f"relax {tuple(relax)}: each eps must be >= 0 and the last <= 1e-6 m² "
                "(the complementarity of CPC, relaxed by the last eps, is the problem solved)"
            )
        self.veh, self.pp, self.d_tol, self.relax = vehicle, params, d_tol, tuple(relax)
        self._F = quad.rk4_casadi(vehicle, params.rk4_substeps)
        self._solvers: dict[tuple, tuple] = {}

    def _build(self, N: int, M: int, heading: bool, end_hover: bool) -> tuple:
        key = (N, M, heading, end_hover)
        if key in self._solvers:
            return self._solvers[key]
        X = ca.MX.sym("X", quad.NX, N + 1)
        U = ca.MX.sym("U", quad.NU, N)
        tN = ca.MX.sym("tN")
        lam = ca.MX.sym("lam", M, N + 1)
        mu = ca.MX.sym("mu", M, N)
        nu = ca.MX.sym("nu", M, N)
        par = ca.MX.sym("par", quad.NX + 4 * M)  # start state, waypoints, headings
        x0 = par[: quad.NX]
        W = ca.reshape(par[quad.NX : quad.NX + 3 * M], 3, M)
        psi = par[quad.NX + 3 * M :]
        Xn = self._F.map(N, "serial")(X[:, :-1], U, ca.repmat(tN / N, 1, N))
        g = [ca.vec(Xn - X[:, 1:])]
        lb, ub = [np.zeros(quad.NX * N)], [np.zeros(quad.NX * N)]
        g.append(X[:, 0] - x0)
        lb.append(np.zeros(quad.NX))
        ub.append(np.zeros(quad.NX))
        g.append(ca.vec(lam[:, 1:] - lam[:, :-1] + mu))
        lb.append(np.zeros(M * N))
        ub.append(np.zeros(M * N))
        dist = []
        for j in range(M):
            d = X[0:3, 1:] - ca.repmat(W[:, j], 1, N)
            e = ca.sum1(d * d)
            if heading:
                err = ca.horzcat(*[tr.heading_error(X[6:10, k + 1], psi[j]) for k in range(N)])
                e = e + err**2
            dist.append(mu[j, :] * (e - nu[j, :]))
        comp = sum(len(v) for v in lb), M * N  # rows of the complementarity (relaxed by eps)
        g.append(ca.vec(ca.vertcat(*dist)))
        lb.append(np.zeros(M * N))
        ub.append(np.zeros(M * N))
        if M > 1:
            g.append(ca.vec(lam[:-1, :] - lam[1:, :]))
            lb.append(np.full((M - 1) * (N + 1), -np.inf))
            ub.append(np.zeros((M - 1) * (N + 1)))
        dummy = Task(np.zeros(3), np.zeros((M, 3)), end_hover=end_hover)
        ge, lbe, ube = tr.end_constraints(
            X[:, N], W[:, M - 1], dummy, self.d_tol, psi[M - 1] if heading else None
        )
        g, lb, ub = g + ge, lb + lbe, ub + ube
        g.append(tN)  # total time; its upper bound is the t_max of each solve (last row)
        lb.append([0.0])
        ub.append([np.inf])
        z = ca.vertcat(ca.vec(X), ca.vec(U), tN, ca.vec(lam), ca.vec(mu), ca.vec(nu))
        nlp = {"x": z, "f": tN, "g": ca.vertcat(*g), "p": par}
        tag = f"cpc_{N}_{M}{'_h' if heading else ''}{'_e' if end_hover else ''}"
        solver = tr.make_solver(
            nlp, self.pp, tag, f"{self.veh}|{self.d_tol}|{self.pp.rk4_substeps}"
        )
        xl, xu, ul, uu = tr.state_input_bounds(self.veh, N, self.pp.yaw_rate_max_rad_s)
        laml, lamu = np.zeros((M, N + 1)), np.ones((M, N + 1))
        laml[:, 0], lamu[:, -1] = 1.0, 0.0
        lbx = np.concatenate([xl, ul, [0.05], laml.ravel("F"), np.zeros(M * N), np.zeros(M * N)])
        ubx = np.concatenate(
            [xu, uu, [120.0], lamu.ravel("F"), np.ones(M * N), np.full(M * N, self.d_tol**2)]
        )
        built = (solver, lbx, ubx, np.concatenate(lb), np.concatenate(ub), comp)
        self._solvers[key] = built
        return built

    def plan(
        self,
        task: Task,
        warm_start: Trajectory | None = None,
        n_nodes: int | None = None,
        strict: bool = True,
        t_max: float = np.inf,
    ) -> Trajectory:
        """Plan ``task``; from ``warm_start`` (e.g. the multi-phase result) or a straight line.

        ``n_nodes`` defaults to the node count of ``warm_start``, else the sum of the
        per-leg counts of :func:`~paperlib.planning.transcription.nodes_for_legs`.
        """
        M = task.n_waypoints
        N = n_nodes or (len(warm_start.u) if warm_start else sum(tr.nodes_for_legs(task, self.pp)))
        t0 = time.perf_counter()
        solver, lbx, ubx, lbg, ubg, comp = self._build(
            N, M, task.headings is not None, task.end_hover
        )
        setup_s = time.perf_counter() - t0
        s = np.linspace(0.0, 1.0, N + 1)
        if warm_start is not None:
            total = warm_start.t_final
            Xg, Ug = warm_start.at(s * total, self.veh)
            Xg, Ug = Xg.T, Ug[:-1].T
            reach = warm_start.wp_times
        else:
            Xg, Ug, reach, total = tr.initial_guess(task, self.veh, s)
        k_pass = np.clip(np.round(np.asarray(reach) / total * N).astype(int) - 1, 0, N - 1)
        k_pass[-1] = N - 1
        lam = np.ones((M, N + 1))
        mu = np.zeros((M, N))
        for j, k in enumerate(k_pass):
            lam[j, k + 1 :] = 0.0
            mu[j, k] = 1.0
        z0 = np.concatenate(
            [Xg.ravel("F"), Ug.ravel("F"), [total], lam.ravel("F"), mu.ravel("F"), np.zeros(M * N)]
        )
        psi = task.headings if task.headings is not None else np.zeros(M)
        par = np.concatenate([task.initial_state, task.waypoints.ravel(), psi])
        ubg = np.concatenate([ubg[:-1], [t_max]])
        lbg = lbg.copy()  # the built bounds are cached: relax a copy
        rows = slice(comp[0], comp[0] + comp[1])
        z, iters, solve_s, stages = z0, 0, 0.0, []
        for eps in self.relax:
            lbg[rows], ubg[rows] = -eps, eps
            z, stats = tr.solve(solver, x0=z, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=par)
            iters, solve_s = iters + stats["iterations"], solve_s + stats["solve_s"]
            stages.append((eps, stats["return_status"], stats["iterations"]))
        stats.update(
            solver=self.name,
            setup_s=setup_s,
            nodes=[N],
            warm=warm_start is not None,
            iterations=iters,
            solve_s=solve_s,
            relax_stages=stages,
        )
        nx = quad.NX * (N + 1)
        X = z[:nx].reshape(N + 1, quad.NX)
        U = z[nx : nx + quad.NU * N].reshape(N, quad.NU)
        tN = float(z[nx + quad.NU * N])
        mu_s = z[nx + quad.NU * N + 1 + M * (N + 1) :][: M * N].reshape(N, M).T
        t = np.linspace(0.0, tN, N + 1)
        wp_times = t[np.argmax(mu_s, axis=1) + 1]
        traj = Trajectory(t, X, U, wp_times, task, Status.SUCCESS, stats)
        return finish(traj, self.veh, self.d_tol, self.pp, strict)
