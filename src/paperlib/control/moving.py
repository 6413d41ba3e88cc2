"""The WN&CNet flying through a moving waypoint (paper Sec. III-C, Table I).

The controller only knows the waypoint's current position: every control call (100 Hz
in the paper's flights) it asks ``waypoint(t)`` and gives the net the pair
``(waypoint(t), end of the current pass)``. The flight goes back and forth between two
hover points: pass ``k`` flies from ``ends[k]`` to ``ends[k + 1]``; the next pass starts
once the vehicle has stayed ``dwell_s`` within ``arrival_radius_m`` of its end.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from paperlib import quad
from paperlib.control.wncnet import Policy, WNCNetController


class MovingWaypointController:
    """Net flights ``ends[k] -> waypoint(t) -> ends[k + 1]``, one vehicle.

    Parameters
    ----------
    policy : net runtime (see :class:`~paperlib.control.wncnet.WNCNetController`).
    vehicle : limits.
    waypoint : ``waypoint(t) -> (3,)`` current waypoint position at time ``t`` (s), m.
    ends : (L + 1, 3) hover points; L passes, m, world.
    arrival_radius_m : a pass has arrived within this distance of its end, m.
    dwell_s : time spent there before the next pass starts, s.

    Attributes
    ----------
    leg : index of the current pass; ``leg_start`` (list) its start times, s.
    """

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        waypoint: Callable[[float], np.ndarray],
        ends: np.ndarray,
        arrival_radius_m: float,
        dwell_s: float,
    ) -> None:
        self.ends = np.asarray(ends, dtype=float)
        if self.ends.ndim != 2 or self.ends.shape[1] != 3 or len(self.ends) < 2:
            raise ValueError(f"ends must have shape (L + 1 >= 2, 3), got {self.ends.shape}")
        self.waypoint, self.radius, self.dwell = waypoint, arrival_radius_m, dwell_s
        self.net = WNCNetController(policy, vehicle, waypoint(0.0), self.ends[1])
        self.leg = 0
        self.leg_start: list[float] = [0.0]
        self.arrived: list[float] = []  #: first arrival time of each pass, s
        self._t_in: float | None = None
        self._wp = np.asarray(waypoint(0.0), dtype=float)

    @property
    def done(self) -> bool:
        """The last pass has arrived and dwelt at its end."""
        return self.leg == len(self.ends) - 1

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        if not self.done:
            end = self.ends[self.leg + 1]
            near = np.linalg.norm(obs[0, quad.P] - end) <= self.radius
            if near and self._t_in is None:
                self._t_in = t
                self.arrived.append(t)
            if self._t_in is not None and t - self._t_in >= self.dwell:
                self.leg += 1
                self._t_in = None
                if not self.done:
                    self.leg_start.append(t)
        if self._t_in is None and not self.done:
            self._wp = np.asarray(self.waypoint(t), dtype=float)
        # After an arrival the waypoint is frozen where it was (the net hovers at the end).
        self.net.set_targets(self._wp, self.ends[min(self.leg + 1, len(self.ends) - 1)])
        return self.net(t, obs)
