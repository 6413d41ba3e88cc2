"""The online WN&CNet controller: delayed observation + two target waypoints -> [T_c, omega_c].

Implements :class:`paperlib.sim.Controller` for a batch of vehicles, so the simulator,
the evaluation stages and the deploy script fly the same code.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from paperlib import quad
from paperlib.policy.layout import network_input
from paperlib.policy.passing import PassTest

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
    pass_radius_m : once ``wp1`` counts as passed by this radius
        (:class:`~paperlib.policy.passing.PassTest`, on the observed positions), the net's
        first target is ``wp2`` (and its heading ``wp2``'s); ``"policy"``: the policy's own
        ``pass_radius_m`` (that of the net's training), None: never.
    yaw_gain_per_s : heading steer, not the paper's controller and not used by any stage.
        With a heading-layout net and a gain k > 0 the net's yaw-rate command is replaced
        by the one that turns the observed ZYX yaw toward the current target heading
        (wp1's until the pass, then wp2's) at the rate k * error, within the vehicle's
        yaw-rate bound, given the net's pitch rate; 0: the net's own yaw rate. Measured
        (``benchmarks/heading_steer.py``, README: Headings): the bound cannot undo what
        the pitch rate does to the yaw at these tilts, and the net, meeting headings its
        data never showed, flies slower.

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
        pass_radius_m: float | Literal["policy"] | None = "policy",
        yaw_gain_per_s: float = 0.0,
    ) -> None:
        if not (np.isfinite(yaw_gain_per_s) and yaw_gain_per_s >= 0):
            raise ValueError(f"yaw_gain_per_s must be finite and >= 0, got {yaw_gain_per_s}")
        self.policy, self.veh, self.yaw_gain = policy, vehicle, float(yaw_gain_per_s)
        self.max_speed, self.max_distance = max_speed_m_s, max_distance_m
        if pass_radius_m == "policy":
            pass_radius_m = getattr(policy, "pass_radius_m", None)
        self.pass_test = None if pass_radius_m is None else PassTest(pass_radius_m)
        self.wp2 = np.full(3, np.nan)
        self.set_targets(wp1, wp2, headings)
        self.flags = np.zeros(0, dtype=bool)
        self.passed = np.zeros(0, dtype=bool)  #: (B,) wp1 counted as passed at the last call
        self.n_safe = 0  #: calls x vehicles that got the safe command so far

    def set_targets(
        self, wp1: np.ndarray, wp2: np.ndarray, headings: np.ndarray | None = None
    ) -> None:
        """Change the two target waypoints (waypoint switching, moving waypoints).

        A new ``wp2`` starts a new pair: the pass test forgets its approach to ``wp1``;
        the same ``wp2`` (a moving ``wp1``) keeps it.
        """
        wp2 = np.asarray(wp2, dtype=float)
        if self.pass_test is not None and not np.array_equal(wp2, self.wp2):
            self.pass_test.reset(0)
        self.wp1, self.wp2 = np.asarray(wp1, dtype=float), wp2
        self.headings = None if headings is None else np.asarray(headings, dtype=float)

    def _targets(
        self, obs: np.ndarray, ok: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """wp1, wp2 and headings of the valid vehicles ``ok``, the pass switch applied."""
        n = len(obs)
        wp1 = np.broadcast_to(self.wp1, (n, 3))
        wp2 = np.broadcast_to(self.wp2, (n, 3))
        hd = None if self.headings is None else np.broadcast_to(self.headings, (n, 2))
        if self.pass_test is not None:
            with np.errstate(invalid="ignore"):
                self.passed = self.pass_test(np.linalg.norm(obs[:, quad.P] - wp1, axis=-1))
            wp1 = np.where(self.passed[:, None], wp2, wp1)
            if hd is not None:
                hd = np.where(self.passed[:, None], hd[:, [1, 1]], hd)
        return wp1[ok], wp2[ok], None if hd is None else hd[ok]

    def steer(
        self, obs: np.ndarray, heading: np.ndarray, wy: np.ndarray, wz_net: np.ndarray
    ) -> np.ndarray:
        """(n,) yaw-rate commands of the heading steer (``yaw_gain_per_s``) for observations
        ``obs`` (n, 14), target headings (n,) and the commanded body pitch rates ``wy`` (n,).

        The ZYX yaw rate is (sin(roll) omega_y + cos(roll) omega_z) / cos(pitch), body
        rates; it is solved for omega_z. Where |roll| > 70 deg the net's ``wz_net`` is kept.
        """
        roll, pitch, yaw = np.moveaxis(quad.quat_to_euler(obs[:, quad.Q]), -1, 0)
        wz_max = float(np.asarray(self.veh.omega_max_rad_s)[2])
        rate = np.clip(self.yaw_gain * quad.wrap_angle(heading - yaw), -wz_max, wz_max)
        cr = np.cos(roll)
        with np.errstate(divide="ignore", invalid="ignore"):
            wz = (rate * np.cos(pitch) - np.sin(roll) * wy) / cr
        return np.where(cr > np.cos(np.radians(70)), np.clip(wz, -wz_max, wz_max), wz_net)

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
        wp1, wp2, hd = self._targets(obs, ok)
        if np.any(ok):
            x_in = network_input(obs[ok, : quad.NX], obs[ok, quad.NX], wp1, wp2, hd)
            out = self.policy(x_in)  # [omega, T]
            wmax = np.asarray(self.veh.omega_max_rad_s)
            cmd[ok, 0] = np.clip(out[:, 3], self.veh.thrust_min_N, self.veh.thrust_max_N)
            cmd[ok, 1:] = np.clip(out[:, :3], -wmax, wmax)
            if self.yaw_gain and hd is not None:
                cmd[ok, 3] = self.steer(obs[ok], hd[:, 0], cmd[ok, 2], cmd[ok, 3])
            bad = ~np.all(np.isfinite(cmd), axis=1)
            cmd[bad] = [self.veh.hover_thrust_N, 0.0, 0.0, 0.0]
            ok &= ~bad
        self.flags = ~ok
        self.n_safe += int(np.sum(~ok))
        return cmd
