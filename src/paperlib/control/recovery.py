"""Recovery of a missed pass: the tracked stop at wp1, then the net on to wp2.

A net's first approach that misses the pass radius of wp1 keeps wp1 as its first target,
and the net, in states its data never showed, swings back and forth through wp1
(6.8 % of the held-out flights; a loop costs 2 s and more, and some never end: README,
Results: where the mean t_f goes). :class:`PassRecovery` wraps the net and, once such an
approach recedes (the closest approach so far within ``hold.recover_miss_m`` but beyond
the net's pass radius, and the vehicle ``hold.recover_recede_m`` farther than that now),
hands the vehicle to :class:`~paperlib.control.tracking.TrackingController` on the
minimum-jerk stop at wp1 (:class:`~paperlib.control.hold.StopReference`, the hold's;
with ``hold.recover_exit_m_s`` > 0 it passes wp1 at that speed towards wp2 instead).
Within ``hold.recover_done_m`` of wp1 (or once the stop's time is over) it hands back to
the net with wp1 counted as passed, so the net flies on to the hover at wp2 (README:
Hover hold, the pass recovery).
"""

from __future__ import annotations

import numpy as np

from paperlib import quad
from paperlib.config import HoldParams, TrackingParams
from paperlib.control.hold import StopReference
from paperlib.control.tracking import TrackingController, acceleration
from paperlib.control.wncnet import WNCNetController

#: a stop whose vehicle never comes within ``recover_done_m`` hands back this long after
#: the stop's planned end, s
GRACE_S = 0.3


class PassRecovery:
    """``net`` flies; a vehicle whose first approach to wp1 misses is flown to rest at wp1.

    Parameters
    ----------
    net : the WN&CNet controller (its pass test decides what was passed).
    vehicle : vehicle model and limits.
    hold : ``recover_miss_m``, ``recover_recede_m``, ``recover_done_m``,
        ``recover_exit_m_s`` and the hold's yaw-rate share (:class:`paperlib.config.HoldParams`).
    tracking : gains and delay prediction of the tracking controller.
    control_period_s : controller period, s.

    Attributes
    ----------
    active : (B,) vehicles flown by the tracking controller now.
    n_recovered : (B,) recoveries per vehicle (at most one: wp1 counts as passed after it).
    t_recover : (B,) start of the recovery (NaN: none), s.
    """

    def __init__(
        self,
        net: WNCNetController,
        vehicle: quad.Vehicle,
        hold: HoldParams,
        tracking: TrackingParams,
        control_period_s: float,
    ) -> None:
        if net.pass_test is None:
            raise ValueError("PassRecovery needs a net with a pass test (pass_radius_m)")
        self.net, self.veh, self.hp = net, vehicle, hold
        self.wp2 = np.atleast_2d(np.asarray(net.wp2, dtype=float))
        self.ref = StopReference(np.atleast_2d(np.asarray(net.wp1, dtype=float)).copy())
        self.tracker = TrackingController(self.ref, vehicle, tracking, control_period_s)
        self.active = np.zeros(0, dtype=bool)
        self.n_recovered = np.zeros(0, dtype=int)
        self.t_recover = np.zeros(0)
        self._thrust: np.ndarray | None = None

    @property
    def passed(self) -> np.ndarray:
        """(B,) wp1 counted as passed (the net's pass switch)."""
        return self.net.passed

    @property
    def flags(self) -> np.ndarray:
        """(B,) the net's safe-command flags."""
        return self.net.flags

    def _setup(self, n: int) -> None:
        goal = np.broadcast_to(np.asarray(self.net.wp1, dtype=float), (n, 3)).copy()
        self.ref = self.tracker.ref = StopReference(goal)
        self.active = np.zeros(n, dtype=bool)
        self.n_recovered = np.zeros(n, dtype=int)
        self.t_recover = np.full(n, np.nan)

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        if len(self.active) != len(obs):
            self._setup(len(obs))
        cmd = np.array(self.net(t, obs), dtype=float)
        finite = np.all(np.isfinite(obs[:, : quad.NX]), axis=1)
        closest = self.net.pass_test.closest
        hp = self.hp
        with np.errstate(invalid="ignore"):
            d_obs = np.linalg.norm(obs[:, quad.P] - self.ref.goal, axis=1)
            miss = (closest > self.net.pass_test.radius) & (closest <= hp.recover_miss_m)
            miss &= d_obs > closest + hp.recover_recede_m
        new = miss & finite & ~self.net.passed & ~self.active & (self.n_recovered == 0)
        if np.any(new) or np.any(self.active):  # the delay prediction only where it is used
            x = self.tracker.predict(obs[:, : quad.NX])
            if np.any(new):
                self._start(new, t, obs, x)
            with np.errstate(invalid="ignore"):
                d = np.linalg.norm(x[:, quad.P] - self.ref.goal, axis=1)
                over = t > self.ref.t0 + self.ref.T + GRACE_S
                done = self.active & ((d <= hp.recover_done_m) | over | self.net.passed)
            if np.any(done):  # back to the net, wp1 passed: its first target is wp2 from now on
                self.active &= ~done
                self.net.pass_test.closest[done] = 0.0
            a = self.active & finite
            if np.any(a):
                xs = np.where(finite[:, None], x, quad.hover_state(np.zeros(3)))
                cmd[a] = self.tracker.command(t, xs)[a]
        self.tracker.record(cmd)
        self._thrust = cmd[:, 0].copy()
        return cmd

    def _start(self, new: np.ndarray, t: float, obs: np.ndarray, x: np.ndarray) -> None:
        """The recovery of vehicles ``new`` (B,) from their predicted states ``x`` (B, 13)."""
        hp, xn = self.hp, x[new]
        thrust = obs[new, quad.NX] if self._thrust is None else self._thrust[new]
        head = np.stack([xn[:, quad.P], xn[:, quad.V], acceleration(xn, thrust, self.veh)], 1)
        psi = quad.quat_yaw(xn[:, quad.Q])
        v_end = None
        if hp.recover_exit_m_s > 0:  # through wp1 towards wp2
            leg = np.broadcast_to(self.wp2, (len(obs), 3))[new] - self.ref.goal[new]
            u = leg / np.maximum(np.linalg.norm(leg, axis=1, keepdims=True), 1e-9)
            v_end = hp.recover_exit_m_s * u
        psi_wp1 = None  # a heading task: turn to wp1's desired heading on the way
        if self.net.headings is not None:
            psi_wp1 = np.broadcast_to(self.net.headings, (len(obs), 2))[new, 0]
        rate = hp.yaw_rate_share
        self.ref.start(new, t, head, self.veh, psi, psi_wp1, rate_share=rate, v_end=v_end)
        self.active |= new
        self.n_recovered[new] += 1
        self.t_recover[new] = t
