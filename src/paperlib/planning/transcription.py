"""Pieces shared by the planner formulations: bounds, heading error, initial guess, solvers.

An NLP is assembled in CasADi MX from one small RK4 interval function mapped over the
nodes, so its C code is small; :func:`make_solver` compiles that code once into a
shared library cached on disk (keyed by a hash of the generated C) and reuses it
across tasks and processes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from paperlib import quad
from paperlib.config import PlannerParams
from paperlib.planning.problem import Task

_MEMORY: dict[str, ca.Function] = {}


def cache_dir() -> Path:
    """Where compiled NLPs live: ``$PAPERLIB_CACHE`` or ``~/.cache/paperlib``."""
    root = os.environ.get("PAPERLIB_CACHE") or Path.home() / ".cache" / "paperlib"
    return Path(root) / f"nlp-casadi{ca.__version__}"


def ipopt_options(pp: PlannerParams) -> dict[str, Any]:
    return {
        "ipopt.print_level": 0,
        "print_time": 0,
        "ipopt.sb": "yes",
        "ipopt.tol": pp.tol,
        "ipopt.max_iter": pp.max_iter,
        "ipopt.max_wall_time": pp.max_cpu_s,
        "ipopt.linear_solver": pp.linear_solver,
        "ipopt.mu_strategy": "adaptive",
    }


def _source_hash() -> str:
    """Hash of the code that defines the NLPs: a change to it invalidates compiled solvers."""
    here = Path(__file__).parent
    files = [here.parent / "quad.py", *sorted(here.glob("*.py"))]
    return hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()[:12]


def make_solver(nlp: dict[str, ca.MX], pp: PlannerParams, name: str, key: str) -> ca.Function:
    """IPOPT solver for ``nlp``.

    With ``pp.codegen`` the NLP functions are generated as C, compiled once and cached on
    disk under a name made of ``name``, ``key`` (everything the NLP depends on besides
    the code: vehicle, node counts, tolerance) and a hash of the planner's source files;
    otherwise the NLP is SX-expanded and evaluated by CasADi's virtual machine.
    """
    opts = ipopt_options(pp)
    if not pp.codegen:
        return ca.nlpsol(name, "ipopt", nlp, {**opts, "expand": True})
    digest = hashlib.sha256(f"{key}|{pp.codegen_flags}|{_source_hash()}".encode()).hexdigest()
    lib = cache_dir() / f"{name}-{digest[:16]}.so"
    if str(lib) in _MEMORY:
        return _MEMORY[str(lib)]
    if not lib.exists():
        lib.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            cwd = os.getcwd()
            try:
                os.chdir(tmp)
                ca.nlpsol(name, "ipopt", nlp).generate_dependencies(f"{name}.c")
            finally:
                os.chdir(cwd)
            part = lib.with_suffix(f".{os.getpid()}.part")
            cmd = ["gcc", "-fPIC", "-shared", *pp.codegen_flags.split(), f"{tmp}/{name}.c"]
            subprocess.run([*cmd, "-o", str(part)], check=True, capture_output=True)
            os.replace(part, lib)  # atomic: concurrent workers never see half a library
    solver = ca.nlpsol(name, "ipopt", str(lib), opts)
    _MEMORY[str(lib)] = solver
    return solver


def heading_error(q: ca.MX, psi_des: ca.MX) -> ca.MX:
    """Wrapped heading error atan2(sin, cos) of (psi(q) - psi_des), rad, for CasADi."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    s = 2 * (qw * qz + qx * qy)
    c = 1 - 2 * (qy * qy + qz * qz)
    return ca.atan2(
        s * ca.cos(psi_des) - c * ca.sin(psi_des), c * ca.cos(psi_des) + s * ca.sin(psi_des)
    )


def nodes_for_legs(task: Task, pp: PlannerParams) -> tuple[int, ...]:
    """Shooting nodes per leg from its length, rounded up to ``pp.nodes_step``."""
    n = np.ceil(pp.nodes_per_m * task.leg_lengths / pp.nodes_step) * pp.nodes_step
    return tuple(int(v) for v in np.clip(n, pp.nodes_min, pp.nodes_max))


def state_input_bounds(
    veh: quad.Vehicle, n_nodes: int, yaw_rate_max: float = np.inf
) -> tuple[np.ndarray, ...]:
    """Bounds on X (13, n+1) and U (4, n), column-major flattened as in the NLP.

    ``yaw_rate_max`` tightens the vehicle's yaw-rate bound. Without a heading
    constraint the yaw motion of a time-optimal plan only exploits the box-shaped rate
    and torque bounds (the body diagonal is stronger than the x axis) and differs from
    task to task for no physical reason; fixing the yaw rate (0) gives the network
    consistent targets at a cost of well under 1 % in flight time.
    """
    xl = np.full((quad.NX, n_nodes + 1), -np.inf)
    xu = np.full((quad.NX, n_nodes + 1), np.inf)
    wmax = np.asarray(veh.omega_max_rad_s, dtype=float).copy()
    wmax[2] = min(wmax[2], yaw_rate_max)
    wmax = wmax[:, None]
    xl[quad.W], xu[quad.W] = -wmax, wmax
    xl[quad.Q], xu[quad.Q] = -1.05, 1.05
    ul = np.tile(veh.u_min[:, None], (1, n_nodes))
    uu = np.tile(veh.u_max[:, None], (1, n_nodes))
    return xl.ravel("F"), xu.ravel("F"), ul.ravel("F"), uu.ravel("F")


def end_constraints(xN: ca.MX, w_last: ca.MX, task: Task, d_tol: float, psi: ca.MX | None):
    """Terminal constraints: hover exactly at the last waypoint, or pass it within d_tol."""
    g, lb, ub = [], [], []
    if task.end_hover:
        g += [xN[0:3] - w_last, xN[3:6], xN[7:9], xN[10:13]]
        lb += [np.zeros(11)]
        ub += [np.zeros(11)]
        if psi is not None:
            g.append(heading_error(xN[6:10], psi))
            lb.append([0.0])
            ub.append([0.0])
    else:
        d = xN[0:3] - w_last
        e = ca.dot(d, d) + (heading_error(xN[6:10], psi) ** 2 if psi is not None else 0)
        g.append(e)
        lb.append([0.0])
        ub.append([d_tol**2])
    return g, lb, ub


def initial_guess(task: Task, veh: quad.Vehicle, t_nodes: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rest-to-rest bang-bang motion along the polyline of waypoints, attitude from flatness.

    Parameters
    ----------
    t_nodes : (N+1,) node times scaled to [0, 1] of the whole flight.

    Returns
    -------
    X (13, N+1), U (4, N), leg_times (M,) and the guessed total time, s.
    """
    pts = task.points
    legs = task.leg_lengths
    cum = np.concatenate([[0.0], np.cumsum(legs)])
    length = max(cum[-1], 1e-3)
    a = 0.5 * quad.GRAVITY * np.sqrt(max(veh.thrust_to_weight**2 - 1, 0.1))
    total = 2 * np.sqrt(length / a)
    tn = np.asarray(t_nodes) * total
    half = total / 2
    s = np.where(tn < half, 0.5 * a * tn**2, length - 0.5 * a * (total - tn) ** 2)
    sd = np.where(tn < half, a * tn, a * (total - tn))
    sdd = np.where(tn < half, a, -a)
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(legs) - 1)
    dirs = np.diff(pts, axis=0) / np.maximum(legs, 1e-9)[:, None]
    pos = pts[seg] + dirs[seg] * (s - cum[seg])[:, None]
    vel = dirs[seg] * sd[:, None]
    acc = dirs[seg] * sdd[:, None] + np.array([0, 0, quad.GRAVITY])
    zb = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    # Attitude with body z along zb and zero heading (minimal rotation from z).
    ez = np.array([0.0, 0.0, 1.0])
    axis = np.cross(ez, zb)
    cth = zb @ ez
    q = np.column_stack([1 + cth, axis])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if task.headings is not None:
        yaw = np.interp(s, cum, np.concatenate([[task.start_yaw], task.headings]))
    else:
        yaw = np.full_like(s, task.start_yaw)
    qz = np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])
    q = _qmul(q, qz)
    X = np.zeros((quad.NX, len(tn)))
    X[quad.P], X[quad.V], X[quad.Q] = pos.T, vel.T, q.T
    thrust = np.clip(veh.mass_kg * np.linalg.norm(acc, axis=1), veh.thrust_min_N, veh.thrust_max_N)
    U = np.zeros((quad.NU, len(tn) - 1))
    U[0] = thrust[:-1]
    # Time at which the guessed motion reaches each waypoint.
    reach = np.where(
        cum[1:] < length / 2,
        np.sqrt(2 * cum[1:] / a),
        total - np.sqrt(np.maximum(2 * (length - cum[1:]) / a, 0)),
    )
    return X, U, reach, total


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def solve(solver: ca.Function, **kw: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """Run ``solver`` and return the primal solution and statistics."""
    t0 = time.perf_counter()
    res = solver(**kw)
    st = solver.stats()
    stats = {
        "iterations": int(st.get("iter_count", -1)),
        "return_status": str(st.get("return_status", "unknown")),
        "success": bool(st.get("success", False)),
        "solve_s": time.perf_counter() - t0,
    }
    return np.asarray(res["x"]).ravel(), stats
