"""Waypoint switching for multi-waypoint flights (paper Sec. II-E).

The WN&CNet only knows hover-to-hover flights through two waypoints. On a longer track

* :class:`StopAndGoController` (the baseline) flies the net towards ``(wp_i, wp_{i+1})``
  and switches to ``(wp_{i+1}, wp_{i+2})`` once it has passed ``wp_i`` within the switch
  radius, so it decelerates towards every ``wp_{i+1}`` it is then told to pass;
* the MINCO transition (paper Fig. minco sketch) classifies each triple of waypoints by
  :func:`classify_turn` to pick the velocity ('same direction') or the acceleration
  ('opposite direction') as the entry/exit criterion of the transition phase.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from paperlib import quad
from paperlib.control.wncnet import Policy, WNCNetController


class Turn(Enum):
    """Kind of the flight through ``wp_2`` between ``wp_1`` and ``wp_3`` (paper Sec. II-E)."""

    SAME = "same"  #: (wp2 - wp1).(wp3 - wp2) > 0: velocity shows the 'v' shape
    OPPOSITE = "opposite"  #: otherwise: acceleration shows the 'v' shape


def classify_turn(wp1: np.ndarray, wp2: np.ndarray, wp3: np.ndarray) -> Turn:
    """'Same direction' when ``(wp2 - wp1) . (wp3 - wp2) > 0``, else 'opposite direction'.

    Parameters
    ----------
    wp1, wp2, wp3 : (3,) consecutive waypoints, m, world frame.
    """
    d = float(np.dot(np.asarray(wp2) - wp1, np.asarray(wp3) - wp2))
    return Turn.SAME if d > 0 else Turn.OPPOSITE


def classify_track(waypoints: np.ndarray) -> list[Turn]:
    """:func:`classify_turn` of every interior waypoint of ``waypoints`` (K, 3): K-2 turns."""
    w = np.asarray(waypoints, dtype=float)
    return [classify_turn(w[i], w[i + 1], w[i + 2]) for i in range(len(w) - 2)]


class StopAndGoController:
    """The net alone, switching targets at each passed waypoint (the baseline).

    Parameters
    ----------
    policy : net runtime (see :class:`paperlib.control.wncnet.WNCNetController`).
    vehicle : vehicle limits.
    waypoints : (K, 3) waypoints to pass in order, the last one to stop at, m, world.
    switch_radius_m : ``wp_i`` counts as passed when the observed position comes within
        this distance of it (default the pass tolerance of the dataset, 0.2 m).

    Attributes
    ----------
    index : (B,) index ``i`` of the current target pair ``(wp_i, wp_{i+1})``.
    switch_times : list per vehicle of the times (s) at which it switched.
    """

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        waypoints: np.ndarray,
        switch_radius_m: float = 0.2,
    ) -> None:
        self.wps = np.asarray(waypoints, dtype=float)
        if self.wps.ndim != 2 or self.wps.shape[1] != 3 or len(self.wps) < 2:
            raise ValueError(f"waypoints must have shape (K >= 2, 3), got {self.wps.shape}")
        self.radius = switch_radius_m
        self.net = WNCNetController(policy, vehicle, self.wps[0], self.wps[1])
        self.index = np.zeros(0, dtype=int)
        self.switch_times: list[list[float]] = []

    def _targets(self) -> tuple[np.ndarray, np.ndarray]:
        return self.wps[self.index], self.wps[self.index + 1]

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        if len(self.index) != len(obs):
            self.index = np.zeros(len(obs), dtype=int)
            self.switch_times = [[] for _ in range(len(obs))]
        p = obs[:, quad.P]
        last = len(self.wps) - 2  # the final pair stays: its second waypoint is the stop
        passed = (np.linalg.norm(p - self.wps[self.index], axis=1) <= self.radius) & (
            self.index < last
        )
        for b in np.nonzero(passed)[0]:
            self.index[b] += 1
            self.switch_times[b].append(t)
        self.net.set_targets(*self._targets())
        return self.net(t, obs)
