"""The planner's result: a frozen trajectory of NumPy arrays, its resampling and validation."""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from paperlib import quad
from paperlib.planning.problem import Task


class Status(Enum):
    """Why a plan ended."""

    SUCCESS = "success"
    SOLVER_FAILED = "solver_failed"  #: IPOPT did not report success
    INVALID = "invalid"  #: IPOPT converged but the trajectory failed validation


class PlanningError(RuntimeError):
    """A plan failed; carries the (failed) :class:`Trajectory` for inspection."""

    def __init__(self, message: str, trajectory: Trajectory | None = None) -> None:
        super().__init__(message)
        self.trajectory = trajectory


@dataclass(frozen=True)
class Trajectory:
    """A planned trajectory on shooting nodes.

    Attributes
    ----------
    t : (N+1,) node times, s, from 0.
    x : (N+1, 13) states at the nodes (layout of :mod:`paperlib.quad`).
    u : (N, 4) inputs [T (N), tau (N m)], constant on [t_k, t_k+1).
    wp_times : (M,) times at which the waypoints are passed, s.
    task : the task planned.
    status : :class:`Status`.
    stats : solver statistics (``solver``, ``iterations``, ``return_status``,
        ``solve_s``, ``setup_s``) and validation notes (``problems``).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    wp_times: np.ndarray
    task: Task
    status: Status = Status.SUCCESS
    stats: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def t_final(self) -> float:
        """Total planned time t_N, s."""
        return float(self.t[-1])

    @property
    def ok(self) -> bool:
        return self.status is Status.SUCCESS

    def input_at(self, t: np.ndarray) -> np.ndarray:
        """Piecewise-constant input (..., 4) at times ``t``; the last input holds after t_N."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.u) - 1)
        return self.u[k]

    def resample(
        self, period: float, veh: quad.Vehicle, substeps: int = 4, t_end: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States on a uniform grid by re-integrating the dynamics under the optimal inputs.

        Each sample is integrated (RK4, ``substeps`` steps) from the node that precedes it
        under that node's input, so samples agree with the nodes at node times.

        Returns
        -------
        ts : (S,) sample times 0, period, ... <= t_end (default t_N), s.
        xs : (S, 13) states; after t_N the final node state is held.
        us : (S, 4) inputs applied from each sample time.
        """
        t_end = self.t_final if t_end is None else t_end
        ts = np.arange(0.0, t_end + 1e-9, period)
        xs, us = self.at(ts, veh, substeps)
        return ts, xs, us

    def at(self, ts: np.ndarray, veh: quad.Vehicle, substeps: int = 4) -> tuple[np.ndarray, ...]:
        """States (S, 13) and inputs (S, 4) at arbitrary times ``ts`` (S,), see :meth:`resample`."""
        ts = np.asarray(ts, dtype=float)
        k = np.clip(np.searchsorted(self.t, ts, side="right") - 1, 0, len(self.u) - 1)
        tau = np.minimum(ts, self.t_final) - self.t[k]
        xs = self.x[k].copy()
        us = self.u[k]
        h = (tau / substeps)[:, None]
        for _ in range(substeps):
            xs = quad.rk4_numpy(xs, us, h, veh)
        return xs, us

    # ------------------------------------------------------------------ storage
    def save(self, path: str | Path) -> None:
        """Write to ``.npz`` (arrays plus a JSON header for the task, status and stats)."""
        meta = {
            "status": self.status.value,
            "stats": self.stats,
            "task": {
                "start_yaw": self.task.start_yaw,
                "end_hover": self.task.end_hover,
                "name": self.task.name,
            },
        }
        np.savez(
            path,
            t=self.t,
            x=self.x,
            u=self.u,
            wp_times=self.wp_times,
            start=self.task.start,
            waypoints=self.task.waypoints,
            headings=np.array([]) if self.task.headings is None else self.task.headings,
            meta=np.array(json.dumps(meta, default=float)),
        )

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            hd = z["headings"]
            task = Task(
                start=z["start"],
                waypoints=z["waypoints"],
                headings=hd if hd.size else None,
                **meta["task"],
            )
            return cls(
                t=z["t"],
                x=z["x"],
                u=z["u"],
                wp_times=z["wp_times"],
                task=task,
                status=Status(meta["status"]),
                stats=meta["stats"],
            )


@functools.lru_cache(maxsize=64)
def _open_loop(veh: quad.Vehicle, n_steps: int) -> ca.Function:
    """CasADi function (x0, U (4, n), dt (n,)) -> states (13, n) after each RK4 step."""
    return quad.rk4_casadi(veh, 1).mapaccum("open_loop", n_steps)


def validate(
    traj: Trajectory,
    veh: quad.Vehicle,
    d_tol: float,
    tol_m: float,
    substeps: int = 8,
) -> list[str]:
    """Check a trajectory against its own dynamics, bounds and waypoints.

    Returns a list of problems (empty when valid): open-loop re-integration from x_0
    under the inputs (RK4, ``substeps`` per interval) must stay within ``tol_m`` of the
    nodes; inputs and body rates within bounds; each waypoint within ``d_tol`` of the
    re-integrated path, in order; unit quaternions; hover at the end if asked.
    """
    problems: list[str] = []
    if not (np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.u))):
        return ["non-finite states or inputs"]
    dts = np.diff(traj.t)
    if np.any(dts <= 0):
        return ["node times are not increasing"]
    # Re-integrate the whole flight open loop, densely (one compiled call).
    n = len(traj.u)
    steps = _open_loop(veh, n * substeps)
    xs = steps(
        traj.x[0], np.repeat(traj.u, substeps, axis=0).T, np.repeat(dts / substeps, substeps)
    )
    xs = np.asarray(xs).T  # (n * substeps, 13): state after each fine step
    dense = np.vstack([traj.x[0, :3], xs[:, :3]])
    err = float(np.max(np.linalg.norm(xs[substeps - 1 :: substeps, :3] - traj.x[1:, :3], axis=1)))
    if err > tol_m:
        problems.append(f"re-integration position error {err:.3g} m > {tol_m} m")
    slack = 1e-5
    if np.any(traj.u < veh.u_min - slack) or np.any(traj.u > veh.u_max + slack):
        problems.append("inputs outside their bounds")
    if np.any(np.abs(traj.x[:, quad.W]) > np.asarray(veh.omega_max_rad_s) + slack):
        problems.append("body rates outside their bounds")
    qn = np.linalg.norm(traj.x[:, quad.Q], axis=1)
    if np.max(np.abs(qn - 1)) > 1e-3:
        problems.append(f"quaternion norm off by {np.max(np.abs(qn - 1)):.2g}")
    path = np.asarray(dense)
    t_dense = np.concatenate(
        [
            [0.0],
            np.repeat(traj.t[:-1], substeps)
            + np.tile((np.arange(1, substeps + 1) / substeps), len(dts)) * np.repeat(dts, substeps),
        ]
    )
    last = 0.0
    for j, w in enumerate(traj.task.waypoints):
        d = np.linalg.norm(path - w, axis=1)
        hit = np.nonzero((d <= d_tol + tol_m) & (t_dense >= last - 1e-9))[0]
        if len(hit) == 0:
            problems.append(f"waypoint {j + 1} missed by {d.min():.3f} m")
            continue
        last = t_dense[hit[0]]
    if traj.task.end_hover:
        xe = traj.x[-1]
        if np.linalg.norm(xe[quad.V]) > 1e-3 or np.linalg.norm(xe[quad.W]) > 1e-3:
            problems.append("does not end at rest")
        if np.linalg.norm(xe[:3] - traj.task.waypoints[-1]) > 1e-3:
            problems.append("does not end at the last waypoint")
    return problems
