"""Metrics shared by every method, measured the same way (DESIGN: definitions).

* t_f: first time the path comes within the arrival radius of the final waypoint
  (interpolated between samples); for a planned trajectory it is read off its densely
  re-integrated path.
* waypoint error: minimum distance of the path to the waypoint (continuous closest
  approach between samples), before the arrival at the final waypoint.
* hover error: largest distance to the final waypoint over ``[t_f, t_f + check_s]``
  (NaN when the flight never arrived or its record ends before ``t_f + check_s``); the
  hover is held when it is at most ``hold.check_radius_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib import quad, sim
from paperlib.config import HoldParams, SimParams, TrackingParams
from paperlib.control.hold import TerminalHold
from paperlib.control.wncnet import Policy, WNCNetController
from paperlib.planning import Trajectory


@dataclass(frozen=True)
class FlightMetrics:
    """Per-flight metrics, arrays of shape (B,).

    tf_s : arrival time at the final waypoint (NaN: never arrived), s.
    wp1_err_m : closest approach to wp1 before arrival (whole flight if none), m.
    vmax_m_s : peak speed before arrival, m/s.
    wp1_t_s : time of that closest approach to wp1, s.
    hover_err_m : largest distance to the final waypoint in the ``check_s`` after the
        arrival (NaN: not arrived, or not recorded that long), m.
    """

    tf_s: np.ndarray
    wp1_err_m: np.ndarray
    vmax_m_s: np.ndarray
    wp1_t_s: np.ndarray
    hover_err_m: np.ndarray

    def held(self, radius_m: float) -> np.ndarray:
        """(B,) arrived and stayed within ``radius_m`` of the final waypoint after it."""
        with np.errstate(invalid="ignore"):
            return self.hover_err_m <= radius_m

    def success(self, wp1_radius_m: float, hover_radius_m: float | None = None) -> np.ndarray:
        """(B,) arrived at the final waypoint and passed wp1 within ``wp1_radius_m`` (and,
        given ``hover_radius_m``, held the hover there)."""
        ok = np.isfinite(self.tf_s) & (self.wp1_err_m <= wp1_radius_m)
        return ok if hover_radius_m is None else ok & self.held(hover_radius_m)


def path_metrics(
    t: np.ndarray,
    x: np.ndarray,
    wp1: np.ndarray,
    wp2: np.ndarray,
    arrival_radius: float,
    check_s: float = 0.0,
) -> FlightMetrics:
    """Metrics of paths ``x`` (B, K, 13) sampled at ``t`` (K,); waypoints (3,) or (B, 3).

    ``check_s`` (s) is the window after the arrival of the hover error.
    """
    pos = x[..., quad.P]
    tf = sim.first_arrival(t, pos, wp2, arrival_radius)
    before = t[None, :] <= np.where(np.isfinite(tf), tf, np.inf)[:, None]
    # Closest approach restricted to samples before arrival (one past it, to keep the
    # segment that crosses into the arrival sphere).
    last = np.maximum(before.sum(axis=1), 2)
    err, t_err, vmax = np.empty(len(pos)), np.empty(len(pos)), np.empty(len(pos))
    hover = np.full(len(pos), np.nan)
    d2 = np.linalg.norm(pos - np.broadcast_to(wp2, (len(pos), 3))[:, None], axis=-1)
    w1 = np.broadcast_to(wp1, (len(pos), 3))
    for b in range(len(pos)):
        k = min(last[b] + 1, len(t))
        d, at = sim.closest_approach(t[:k], pos[b : b + 1, :k], w1[b])
        err[b], t_err[b] = d[0], at[0]
        vmax[b] = np.linalg.norm(x[b, :k, quad.V], axis=-1).max()
        if np.isfinite(tf[b]) and t[-1] >= tf[b] + check_s - 1e-9:
            window = (t >= tf[b]) & (t <= tf[b] + check_s + 1e-9)
            hover[b] = d2[b, window].max() if window.any() else d2[b, -1]
    return FlightMetrics(tf, err, vmax, t_err, hover)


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
    hold: HoldParams | None = None,
    tracking: TrackingParams | None = None,
) -> tuple[sim.SimResult, FlightMetrics, WNCNetController | TerminalHold]:
    """Fly a batch of two-waypoint tasks from hover with the WN&CNet controller.

    Each vehicle starts hovering at ``starts`` (B, 3) (yaw 0); the run ends ``settle_s``
    after every vehicle has arrived at its ``wp2``, or at ``t_max``; the hover error is
    measured over those ``settle_s``. ``headings`` (B, 2) or (2,), rad, are the desired
    headings for a net of the heading layout. With ``hold`` enabled (and ``tracking``
    given) the net is wrapped in :class:`~paperlib.control.hold.TerminalHold`.
    """
    starts = np.atleast_2d(starts)
    x0 = np.stack([quad.hover_state(p) for p in starts])
    ctrl: WNCNetController | TerminalHold
    ctrl = WNCNetController(policy, veh, wp1, wp2, headings=headings)
    if hold is not None and hold.enabled:
        if tracking is None:
            raise ValueError("the terminal hold needs the tracking parameters")
        ctrl = TerminalHold(ctrl, veh, wp2, wp1, hold, tracking, sp.control_period_s)
    arrived_at = np.full(len(x0), np.inf)

    def stop(t: float, x: np.ndarray) -> np.ndarray:
        near = np.linalg.norm(x[:, quad.P] - wp2, axis=-1) <= sp.arrival_radius_m
        arrived_at[near & ~np.isfinite(arrived_at)] = t
        return t >= arrived_at + settle_s

    res = sim.simulate(x0, ctrl, veh, sp, t_max, stop=stop)
    fm = path_metrics(res.t, res.x, wp1, wp2, sp.arrival_radius_m, settle_s)
    return res, fm, ctrl
