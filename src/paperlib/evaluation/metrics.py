"""Metrics shared by every method, measured the same way (DESIGN: definitions).

* t_f: first time the path comes within the arrival radius of the final waypoint
  (interpolated between samples); for a planned trajectory it is read off its densely
  re-integrated path.
* waypoint error: minimum distance of the path to wp1 (continuous closest approach
  between samples) over the whole record; the arrival (t_f) counts only from that closest
  approach on, so a path to wp1 that crosses the final waypoint's sphere on the way has
  not arrived there (a flight record ends soon after its arrival).
* hover error: largest distance to the final waypoint over ``[t_f, t_f + check_s]``
  (NaN when the flight never arrived or its record ends before ``t_f + check_s``); the
  hover is held when it is at most ``hold.check_radius_m``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from paperlib import quad, sim
from paperlib.config import HoldParams, SimParams, TrackingParams
from paperlib.control.hold import NetOvershoot, TerminalHold
from paperlib.control.recovery import PassRecovery
from paperlib.control.wncnet import Policy, WNCNetController
from paperlib.planning import Trajectory


@dataclass(frozen=True)
class FlightMetrics:
    """Per-flight metrics, arrays of shape (B,).

    tf_s : arrival time at the final waypoint (NaN: never arrived), s.
    wp1_err_m : closest approach to wp1 over the record, m.
    vmax_m_s : peak speed before arrival (whole record if none), m/s.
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
    B = len(pos)
    tf, err, t_err, vmax = (np.full(B, np.nan) for _ in range(4))
    hover = np.full(B, np.nan)
    d2 = np.linalg.norm(pos - np.broadcast_to(wp2, (B, 3))[:, None], axis=-1)
    w1, w2 = np.broadcast_to(wp1, (B, 3)), np.broadcast_to(wp2, (B, 3))
    for b in range(B):
        d, at = sim.closest_approach(t, pos[b : b + 1], w1[b])
        err[b], t_err[b] = d[0], at[0]
        # the arrival counts from the segment of that closest approach on (a path to wp1
        # that crosses the arrival sphere first has not arrived)
        k0 = max(int(np.searchsorted(t, t_err[b], side="right")) - 1, 0)
        tf[b] = sim.first_arrival(t[k0:], pos[b : b + 1, k0:], w2[b], arrival_radius)[0]
        k = len(t) if np.isnan(tf[b]) else int(np.searchsorted(t, tf[b], side="right")) + 1
        vmax[b] = np.linalg.norm(x[b, : min(k, len(t)), quad.V], axis=-1).max()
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
    controller: Callable[..., WNCNetController] = WNCNetController,
    yaw_gain_per_s: float = 0.0,
) -> tuple[sim.SimResult, FlightMetrics, WNCNetController | TerminalHold]:
    """Fly a batch of two-waypoint tasks from hover with the WN&CNet controller.

    Each vehicle starts hovering at ``starts`` (B, 3) (yaw 0); the run ends ``settle_s``
    after every vehicle has arrived at its ``wp2``, or at ``t_max``; the hover error is
    measured over those ``settle_s``. ``headings`` (B, 2) or (2,), rad, are the desired
    headings for a net of the heading layout. With ``hold`` enabled (and ``tracking``
    given) the net is wrapped in :class:`~paperlib.control.hold.TerminalHold` (which
    turns to the final desired heading, given ``headings``), and, with ``hold.recover``
    and a net with a pass test, in :class:`~paperlib.control.recovery.PassRecovery`
    inside it. ``controller``: called as
    ``WNCNetController(policy, veh, wp1, wp2, headings=headings)`` is (a variant of it,
    such as :class:`~paperlib.control.aim.AimedWNCNetController`). ``yaw_gain_per_s``:
    the heading steer of the net (:class:`~paperlib.control.wncnet.WNCNetController`), in
    flight and in the hold's overshoot predictions.
    """
    starts = np.atleast_2d(starts)
    x0 = np.stack([quad.hover_state(p) for p in starts])
    ctrl: WNCNetController | TerminalHold
    ctrl = controller(policy, veh, wp1, wp2, headings=headings, yaw_gain_per_s=yaw_gain_per_s)
    if hold is not None and hold.enabled:
        if tracking is None:
            raise ValueError("the terminal hold needs the tracking parameters")
        final = None if headings is None else np.asarray(headings, dtype=float)[..., -1]
        if hold.recover and ctrl.pass_test is not None:  # a net with the switch after the pass
            ctrl = PassRecovery(ctrl, veh, hold, tracking, sp.control_period_s)
        over = None
        if hold.handover == "overshoot":
            over = NetOvershoot(policy, veh, sp, hold.predict_s, yaw_gain_per_s)
        ctrl = TerminalHold(ctrl, veh, wp2, wp1, hold, tracking, sp.control_period_s, final, over)
    arrived_at = np.full(len(x0), np.inf)  # the run's end: settle_s after it
    measured_to = np.full(len(x0), np.inf)  # the end of path_metrics' window as known now
    closest = np.full(len(x0), np.inf)  # to wp1 so far

    def stop(t: float, x: np.ndarray) -> np.ndarray:
        d1 = np.linalg.norm(x[:, quad.P] - wp1, axis=-1)
        measured_to[d1 < closest] = np.inf  # a new closest approach: the arrival is to come
        closest[:] = np.minimum(closest, d1)
        near = np.linalg.norm(x[:, quad.P] - wp2, axis=-1) <= sp.arrival_radius_m
        near &= d1 > closest  # past the closest approach to wp1 (path_metrics' arrival)
        arrived_at[near & ~np.isfinite(arrived_at)] = t
        measured_to[near & ~np.isfinite(measured_to)] = t + settle_s
        if isinstance(ctrl, TerminalHold):  # no hold predictions past a flight's window
            ctrl.retire(t >= measured_to)
        return t >= arrived_at + settle_s

    res = sim.simulate(x0, ctrl, veh, sp, t_max, stop=stop)
    fm = path_metrics(res.t, res.x, wp1, wp2, sp.arrival_radius_m, settle_s)
    return res, fm, ctrl
