"""Planning tasks: where the vehicle starts, which waypoints it must pass, how it ends."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from paperlib import quad


class TaskError(ValueError):
    """A task is malformed: non-finite numbers, wrong shapes, or a waypoint outside the box."""


@dataclass(frozen=True)
class Task:
    """A waypoint flight from hover, or from a given state.

    Attributes
    ----------
    start : (3,) start position, m, world; the vehicle hovers there at ``start_yaw``
        unless ``start_state`` is given.
    waypoints : (M, 3) waypoints in the order they must be passed, m, world.
    start_yaw : heading at the start, rad.
    headings : (M,) desired heading at each waypoint (paper eq. cpc:yaw), rad, or None.
    end_hover : if True the flight ends hovering exactly at the last waypoint (dataset
        tasks); otherwise the last waypoint is passed within tolerance like the others.
    start_state : (13,) full start state (layout of :mod:`paperlib.quad`: moving, tilted,
        rotating), or None for a hover at ``start``; its position must be ``start``.
    """

    start: np.ndarray
    waypoints: np.ndarray
    start_yaw: float = 0.0
    headings: np.ndarray | None = None
    end_hover: bool = True
    name: str = field(default="task", compare=False)
    start_state: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        start = np.asarray(self.start, dtype=float)
        wps = np.atleast_2d(np.asarray(self.waypoints, dtype=float))
        if start.shape != (3,):
            raise TaskError(f"{self.name}: start must have shape (3,), got {start.shape}")
        if wps.ndim != 2 or wps.shape[1] != 3 or len(wps) < 1:
            raise TaskError(f"{self.name}: waypoints must have shape (M, 3), got {wps.shape}")
        if not np.all(np.isfinite(start)) or not np.isfinite(self.start_yaw):
            raise TaskError(f"{self.name}: start contains a non-finite value: {start}")
        if not np.all(np.isfinite(wps)):
            j = int(np.argwhere(~np.isfinite(wps))[0, 0])
            raise TaskError(f"{self.name}: waypoint {j + 1} is not finite: {wps[j]}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "waypoints", wps)
        if self.headings is not None:
            hd = np.asarray(self.headings, dtype=float).reshape(-1)
            if hd.shape != (len(wps),) or not np.all(np.isfinite(hd)):
                raise TaskError(f"{self.name}: headings must be {len(wps)} finite angles, got {hd}")
            object.__setattr__(self, "headings", hd)
        if self.start_state is not None:
            x0 = np.asarray(self.start_state, dtype=float)
            if x0.shape != (quad.NX,) or not np.all(np.isfinite(x0)):
                raise TaskError(f"{self.name}: start_state must be {quad.NX} finite numbers")
            if abs(np.linalg.norm(x0[quad.Q]) - 1.0) > 1e-3:  # as validate() allows
                raise TaskError(f"{self.name}: start_state has a non-unit quaternion {x0[quad.Q]}")
            if np.max(np.abs(x0[quad.P] - start)) > 1e-9:
                raise TaskError(
                    f"{self.name}: start_state position {x0[quad.P]} is not start {start}"
                )
            object.__setattr__(self, "start_state", x0)

    @property
    def initial_state(self) -> np.ndarray:
        """(13,) the state at t = 0: ``start_state``, or the hover at ``start``, ``start_yaw``."""
        if self.start_state is not None:
            return self.start_state.copy()
        return quad.hover_state(self.start, self.start_yaw)

    @property
    def n_waypoints(self) -> int:
        return len(self.waypoints)

    @property
    def points(self) -> np.ndarray:
        """(M+1, 3) start followed by the waypoints."""
        return np.vstack([self.start, self.waypoints])

    @property
    def leg_lengths(self) -> np.ndarray:
        """(M,) straight-line length of each leg, m."""
        return np.linalg.norm(np.diff(self.points, axis=0), axis=1)

    def check_in_box(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Raise :class:`TaskError` naming the first point outside the box [lo, hi]."""
        lo, hi = np.asarray(lo), np.asarray(hi)
        for i, p in enumerate(self.points):
            if np.any(p < lo - 1e-9) or np.any(p > hi + 1e-9):
                what = "start" if i == 0 else f"waypoint {i}"
                raise TaskError(f"{self.name}: {what} {p} lies outside the box {lo} .. {hi}")
