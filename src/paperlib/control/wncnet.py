"""The online WN&CNet controller: delayed observation + two target waypoints -> [T_c, omega_c].

Implements :class:`paperlib.sim.Controller` for a batch of vehicles, so the simulator,
the evaluation stages and the deploy script fly the same code.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from paperlib import quad
from paperlib.policy.layout import network_input

Policy = Callable[[np.ndarray], np.ndarray]  #: (B, 12 or 14) inputs -> (B, 4) [omega, T]


class WNCNetController:
    """Batch controller around a trained policy.

    Parameters
    ----------
    policy : runtime from :mod:`paperlib.policy.export` (raw inputs -> raw outputs).
    vehicle : limits the commands are clipped to.
    wp1, wp2 : (B, 3) or (3,) the waypoint to pass and the waypoint to stop at, m, world.
    headings : (B, 2) or (2,) desired headings at wp1 and wp2, rad, for a net of the
        heading layout (paper Sec. III-E); None for the plain net.
    max_speed_m_s, max_distance_m : an observation faster than this, or farther than this
        from both target waypoints, is treated as invalid (out of the training range).

    Attributes
    ----------
    flags : (B,) bool, True where the last call fell back to the safe command
        (hover thrust, zero rates) because the observation was NaN or out of range.
    """

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        wp1: np.ndarray,
        wp2: np.ndarray,
        max_speed_m_s: float = 30.0,
        max_distance_m: float = 50.0,
        headings: np.ndarray | None = None,
    ) -> None:
        self.policy, self.veh = policy, vehicle
        self.max_speed, self.max_distance = max_speed_m_s, max_distance_m
        self.set_targets(wp1, wp2, headings)
        self.flags = np.zeros(0, dtype=bool)
        self.n_safe = 0  #: calls x vehicles that got the safe command so far

    def set_targets(
        self, wp1: np.ndarray, wp2: np.ndarray, headings: np.ndarray | None = None
    ) -> None:
        """Change the two target waypoints (waypoint switching, moving waypoints)."""
        self.wp1 = np.asarray(wp1, dtype=float)
        self.wp2 = np.asarray(wp2, dtype=float)
        self.headings = None if headings is None else np.asarray(headings, dtype=float)

    def valid(self, obs: np.ndarray) -> np.ndarray:
        """(B,) True where the observation is finite and inside the range the net knows."""
        x, thrust = obs[:, : quad.NX], obs[:, quad.NX]
        ok = np.all(np.isfinite(obs), axis=1)
        with np.errstate(invalid="ignore"):
            p = x[:, quad.P]
            near = np.minimum(
                np.linalg.norm(p - self.wp1, axis=-1), np.linalg.norm(p - self.wp2, axis=-1)
            )
            ok &= np.linalg.norm(x[:, quad.V], axis=1) <= self.max_speed
            ok &= near <= self.max_distance
            ok &= np.abs(np.linalg.norm(x[:, quad.Q], axis=1) - 1) < 0.1
            ok &= (thrust >= 0) & (thrust <= 2 * self.veh.thrust_max_N)
        return ok

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        ok = self.valid(obs)
        cmd = np.zeros((len(obs), 4))
        cmd[:, 0] = self.veh.hover_thrust_N
        if np.any(ok):
            wp1 = self.wp1 if self.wp1.ndim == 1 else self.wp1[ok]
            wp2 = self.wp2 if self.wp2.ndim == 1 else self.wp2[ok]
            hd = self.headings
            if hd is not None and hd.ndim == 2:
                hd = hd[ok]
            x_in = network_input(obs[ok, : quad.NX], obs[ok, quad.NX], wp1, wp2, hd)
            out = self.policy(x_in)  # [omega, T]
            wmax = np.asarray(self.veh.omega_max_rad_s)
            cmd[ok, 0] = np.clip(out[:, 3], self.veh.thrust_min_N, self.veh.thrust_max_N)
            cmd[ok, 1:] = np.clip(out[:, :3], -wmax, wmax)
            bad = ~np.all(np.isfinite(cmd), axis=1)
            cmd[bad] = [self.veh.hover_thrust_N, 0.0, 0.0, 0.0]
            ok &= ~bad
        self.flags = ~ok
        self.n_safe += int(np.sum(~ok))
        return cmd
