"""Metrics shared by every method, measured the same way (DESIGN: definitions).

* t_f: first time the path comes within the arrival radius of the final waypoint
  (interpolated between samples); for a planned trajectory it is read off its densely
  re-integrated path.
* waypoint error: minimum distance of the path to the waypoint (continuous closest
  approach between samples), before the arrival at the final waypoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib import quad, sim
from paperlib.config import SimParams
from paperlib.control.wncnet import Policy, WNCNetController
from paperlib.planning import Trajectory


@dataclass(frozen=True)
class FlightMetrics:
    """Per-flight metrics, arrays of shape (B,).

    tf_s : arrival time at the final waypoint (NaN: never arrived), s.
    wp1_err_m : closest approach to wp1 before arrival (whole flight if none), m.
    vmax_m_s : peak speed before arrival, m/s.
    wp1_t_s : time of that closest approach to wp1, s.
    """

    tf_s: np.ndarray
    wp1_err_m: np.ndarray
    vmax_m_s: np.ndarray
    wp1_t_s: np.ndarray

    def success(self, wp1_radius_m: float) -> np.ndarray:
        """(B,) arrived at the final waypoint and passed wp1 within ``wp1_radius_m``."""
        return np.isfinite(self.tf_s) & (self.wp1_err_m <= wp1_radius_m)


def path_metrics(
    t: np.ndarray, x: np.ndarray, wp1: np.ndarray, wp2: np.ndarray, arrival_radius: float
) -> FlightMetrics:
    """Metrics of paths ``x`` (B, K, 13) sampled at ``t`` (K,); waypoints (3,) or (B, 3)."""
    pos = x[..., quad.P]
    tf = sim.first_arrival(t, pos, wp2, arrival_radius)
    before = t[None, :] <= np.where(np.isfinite(tf), tf, np.inf)[:, None]
    # Closest approach restricted to samples before arrival (one past it, to keep the
    # segment that crosses into the arrival sphere).
    last = np.maximum(before.sum(axis=1), 2)
    err, t_err, vmax = np.empty(len(pos)), np.empty(len(pos)), np.empty(len(pos))
    w1 = np.broadcast_to(wp1, (len(pos), 3))
    for b in range(len(pos)):
        k = min(last[b] + 1, len(t))
        d, at = sim.closest_approach(t[:k], pos[b : b + 1, :k], w1[b])
        err[b], t_err[b] = d[0], at[0]
        vmax[b] = np.linalg.norm(x[b, :k, quad.V], axis=-1).max()
    return FlightMetrics(tf, err, vmax, t_err)


def planned_metrics(
    traj: Trajectory, veh: quad.Vehicle, arrival_radius: float, period: float = 0.002
) -> FlightMetrics:
    """:func:`path_metrics` of a planned trajectory re-integrated at ``period``."""
    ts, xs, _ = traj.resample(period, veh)
    wps = traj.task.waypoints
    return path_metrics(ts, xs[None], wps[0], wps[-1], arrival_radius)


def fly_two_waypoint(
    policy: Policy,
    starts: np.ndarray,
    wp1: np.ndarray,
    wp2: np.ndarray,
    veh: quad.Vehicle,
    sp: SimParams,
    t_max: float,
    settle_s: float = 0.3,
    headings: np.ndarray | None = None,
) -> tuple[sim.SimResult, FlightMetrics, WNCNetController]:
    """Fly a batch of two-waypoint tasks from hover with the WN&CNet controller.

    Each vehicle starts hovering at ``starts`` (B, 3) (yaw 0); the run ends ``settle_s``
    after every vehicle has arrived at its ``wp2``, or at ``t_max``. ``headings`` (B, 2)
    or (2,), rad, are the desired headings for a net of the heading layout.
    """
    starts = np.atleast_2d(starts)
    x0 = np.stack([quad.hover_state(p) for p in starts])
    ctrl = WNCNetController(policy, veh, wp1, wp2, headings=headings)
    arrived_at = np.full(len(x0), np.inf)

    def stop(t: float, x: np.ndarray) -> np.ndarray:
        near = np.linalg.norm(x[:, quad.P] - wp2, axis=-1) <= sp.arrival_radius_m
        arrived_at[near & ~np.isfinite(arrived_at)] = t
        return t >= arrived_at + settle_s

    res = sim.simulate(x0, ctrl, veh, sp, t_max, stop=stop)
    return res, path_metrics(res.t, res.x, wp1, wp2, sp.arrival_radius_m), ctrl
