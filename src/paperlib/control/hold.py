"""Terminal hover hold: the flatness controller takes the final hover from another controller.

The WN&CNet reaches its final waypoint time-optimally but, trained on hover-to-hover
plans whose only hover states are the exact hover at the end, it does not *stay* there
under the 30 ms delay: a flight that arrives a few centimetres off or a little too fast
meets states the data never showed and drifts away within about a second (README:
Hover hold). :class:`TerminalHold` wraps any controller (net, stop-and-go, transition)
and, once the delay-predicted state comes within ``radius_m`` of the goal (having been
farther than twice that from it: a track may start at its goal) after passing
the waypoint before it (within ``pass_radius_m``; or, that waypoint missed, slower than
``speed_m_s``), hands the vehicle for good to
:class:`~paperlib.control.tracking.TrackingController`. It tracks the minimum-jerk stop
(:func:`stop_polynomial`, the shortest on a grid within the thrust limit) from the
hand-over state to rest at the goal. The heading stays the one it had at the hand-over,
or, given a goal ``heading`` (a task with a desired final heading, paper Sec. III-E),
turns to it along a quintic smoothstep whose peak yaw rate is ``yaw_rate_share`` of the
vehicle's bound (:func:`heading_duration`).

With ``hold.handover: overshoot`` the hand-over rule is another: the hold takes only the
vehicles that would lose the hover. Past the waypoint before the goal (the inner
controller's own pass switch where it has one: ``passed`` of the net, and of the track
controllers on their last pair), every ``predict_every``-th step starts a prediction of
the net's own closed loop ``predict_s`` ahead from the observation (:class:`NetOvershoot`),
run a share per step over ``predict_every`` steps (a deploy tick's budget), and then
hands over where, after entering the arrival ball, it would get farther than
``overshoot_m`` from the goal (README: Hover hold).
"""

from __future__ import annotations

import numpy as np

from paperlib import quad, sim
from paperlib.config import HoldParams, SimParams, TrackingParams
from paperlib.control.tracking import RefSample, TrackingController, acceleration
from paperlib.control.wncnet import Policy, WNCNetController


class OvershootRun:
    """One prediction of :class:`NetOvershoot` in progress: the net's closed loop
    (:class:`paperlib.sim.Rollout`) advanced a few control instants at a time."""

    def __init__(self, rollout: sim.Rollout, goal: np.ndarray, arrival_radius_m: float) -> None:
        self.rollout, self.goal, self.radius = rollout, goal, arrival_radius_m
        self.steps = rollout.n_ctrl  #: control instants of the whole prediction

    def advance(self, n: int) -> np.ndarray | None:
        """Run ``n`` more control instants; once the horizon is done, (n,) the largest
        distance to the goal after entering the arrival ball (0: not arriving), else None."""
        if not self.rollout.advance(n):
            return None
        x = self.rollout.result().x
        d = np.linalg.norm(x[:, :, quad.P] - self.goal[:, None], axis=-1)
        inside = d < self.radius
        after = np.arange(d.shape[1])[None] >= np.argmax(inside, axis=1)[:, None]
        return np.where(inside.any(axis=1), np.where(after, d, 0.0).max(axis=1), 0.0)


class NetOvershoot:
    """The overshoot predictor of a net: its closed loop with both targets at the goal
    (after the pass), simulated ``horizon_s`` ahead from the (delayed) observation with
    the simulator the net flies (:class:`paperlib.sim.Rollout`) and its heading steer
    ``yaw_gain_per_s`` (:class:`~paperlib.control.wncnet.WNCNetController`)."""

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        sim_params: SimParams,
        horizon_s: float,
        yaw_gain_per_s: float = 0.0,
    ) -> None:
        self.policy, self.veh, self.sp, self.horizon_s = policy, vehicle, sim_params, horizon_s
        self.yaw_gain = yaw_gain_per_s
        sim.prepare(vehicle, sim_params)  # build the single-vehicle integrator now, not in flight

    def start(self, obs: np.ndarray, goal: np.ndarray, heading: np.ndarray | None) -> OvershootRun:
        """The prediction from observations ``obs`` (n, 14) to goals (n, 3), final headings
        (n,) or None; nothing is simulated before :meth:`OvershootRun.advance`."""
        hd = None if heading is None else np.stack([heading, heading], axis=1)
        inner = WNCNetController(
            self.policy, self.veh, goal, goal, headings=hd, pass_radius_m=None,
            yaw_gain_per_s=self.yaw_gain,
        )  # fmt: skip
        x0, thrust0 = obs[:, : quad.NX], obs[:, quad.NX]
        run = sim.Rollout(x0, inner, self.veh, self.sp, self.horizon_s, thrust0=thrust0)
        return OvershootRun(run, goal, self.sp.arrival_radius_m)

    def __call__(self, obs: np.ndarray, goal: np.ndarray, heading: np.ndarray | None) -> np.ndarray:
        """The whole prediction at once: (n,) the largest distance after the arrival."""
        run = self.start(obs, goal, heading)
        far = run.advance(run.steps)
        assert far is not None
        return far


def stop_polynomial(
    head: np.ndarray, goal: np.ndarray, T: np.ndarray, v_end: np.ndarray | None = None
) -> np.ndarray:
    """Quintic coefficients (B, 6, 3) from ``head`` (B, 3, 3) [p; v; a] to rest at ``goal``.

    The minimum-jerk polynomial (a one-piece MINCO, s = 3) with ``p(0), v(0), a(0)`` of
    ``head`` and ``p(T) = goal`` (B, 3), ``v(T) = a(T) = 0``, durations ``T`` (B,) s;
    given ``v_end`` (B, 3), m/s, ``v(T) = v_end`` instead (through ``goal``, not to rest).
    """
    p0, v0, a0 = head[:, 0], head[:, 1], head[:, 2]
    T = np.asarray(T, dtype=float)[:, None]
    dp = goal - (p0 + v0 * T + 0.5 * a0 * T**2)
    dv = -(v0 + a0 * T) if v_end is None else v_end - (v0 + a0 * T)
    da = -a0
    c3 = (10 * dp - 4 * dv * T + 0.5 * da * T**2) / T**3
    c4 = (-15 * dp + 7 * dv * T - da * T**2) / T**4
    c5 = (6 * dp - 3 * dv * T + 0.5 * da * T**2) / T**5
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5], axis=1)


_K = np.arange(6)
#: _FALLING[d, k] = k! / (k - d)! (0 for k < d): the d-th derivative's factor of tau^k.
_FALLING = np.array(
    [[np.prod(np.arange(k - d + 1, k + 1)) if k >= d else 0.0 for k in _K] for d in range(4)]
)


def _derivatives(c: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """p, v, a, j (..., 3) of quintics ``c`` (..., 6, 3) at ``tau`` (...)."""
    out = []
    for d in range(4):
        powers = tau[..., None] ** np.maximum(_K - d, 0)  # the factor is 0 where k < d
        out.append(np.einsum("...k,...kc->...c", _FALLING[d] * powers, c))
    return tuple(out)


def stop_duration(
    head: np.ndarray,
    goal: np.ndarray,
    veh: quad.Vehicle,
    thrust_share: float = 0.8,
    v_end: np.ndarray | None = None,
) -> np.ndarray:
    """Shortest duration (B,) s on a 0.05 s grid (0.2-3 s) whose stop (through ``goal`` at
    ``v_end``, given) needs at most ``thrust_share`` of the vehicle's maximum thrust, or
    the thrust it starts with if that is more (drag ignored: it only helps)."""
    grid = np.arange(0.2, 3.0001, 0.05)
    B = len(head)
    best = np.full(B, grid[-1])
    found = np.zeros(B, dtype=bool)
    s = np.linspace(0.0, 1.0, 21)
    a0 = head[:, 2] + [0.0, 0.0, quad.GRAVITY]
    a_max = np.maximum(thrust_share * veh.thrust_max_N / veh.mass_kg, np.linalg.norm(a0, axis=1))
    for T in grid:
        c = stop_polynomial(head, goal, np.full(B, T), v_end)
        _, _, a, _ = _derivatives(c[:, None], (s * T)[None, :].repeat(B, 0))
        a[..., 2] += quad.GRAVITY
        ok = np.linalg.norm(a, axis=-1).max(axis=1) <= a_max + 1e-9
        best[ok & ~found] = T
        found |= ok
        if found.all():
            break
    return best


def heading_duration(turn: np.ndarray, veh: quad.Vehicle, rate_share: float) -> np.ndarray:
    """Duration (B,) s of a quintic smoothstep through the heading change ``turn`` (B,) rad
    whose peak yaw rate (15/8 |turn| / T) is ``rate_share`` of the vehicle's yaw-rate bound."""
    return 1.875 * np.abs(turn) / (rate_share * veh.omega_max_rad_s[2])


class StopReference:
    """Per-vehicle rest at ``goal`` (B, 3), entered along a stop polynomial once started.

    The heading goes from ``psi0`` by ``dpsi`` (rad) along a quintic smoothstep of
    ``T_psi`` s from the start (``dpsi`` 0: the heading is held).
    """

    def __init__(self, goal: np.ndarray) -> None:
        B = len(goal)
        self.goal = goal
        self.c = np.zeros((B, 6, 3))
        self.c[:, 0] = goal
        self.t0 = np.zeros(B)
        self.T = np.ones(B)
        self.psi0 = np.zeros(B)
        self.dpsi = np.zeros(B)
        self.T_psi = np.ones(B)

    def start(
        self,
        mask: np.ndarray,
        t: float,
        head: np.ndarray,
        veh: quad.Vehicle,
        psi: np.ndarray,
        psi_goal: np.ndarray | None = None,
        *,
        rate_share: float,
        v_end: np.ndarray | None = None,
    ) -> None:
        """Vehicles ``mask`` stop from ``head`` (n, 3, 3) at time ``t`` (s), heading ``psi``
        (n,) rad now, turning to ``psi_goal`` (n,) rad if given, at a peak yaw rate of
        ``rate_share`` of the bound; given ``v_end`` (n, 3), m/s, they pass the goal at
        that velocity instead of stopping (the reference rests there after it)."""
        T = stop_duration(head, self.goal[mask], veh, v_end=v_end)
        self.c[mask] = stop_polynomial(head, self.goal[mask], T, v_end)
        self.t0[mask], self.T[mask], self.psi0[mask] = t, T, psi
        turn = np.zeros(len(T)) if psi_goal is None else quad.wrap_angle(psi_goal - psi)
        self.dpsi[mask] = turn
        self.T_psi[mask] = np.maximum(heading_duration(turn, veh, rate_share), 1e-3)

    def sample(self, t: float) -> RefSample:
        tau = np.clip(t - self.t0, 0.0, self.T)
        p, v, a, j = _derivatives(self.c, tau)
        j[tau >= self.T] = 0.0  # at rest after the stop (a quintic's end jerk is not zero)
        s = np.clip((t - self.t0) / self.T_psi, 0.0, 1.0)
        psi = self.psi0 + self.dpsi * s**3 * (10 - 15 * s + 6 * s**2)
        psi_dot = self.dpsi * 30 * s**2 * (1 - s) ** 2 / self.T_psi
        return RefSample(p, v, a, j, psi, psi_dot)


class TerminalHold:
    """``inner`` flies until the vehicle nears ``goal``; then the tracked stop holds it there.

    Parameters
    ----------
    inner : the controller flying the task (:class:`paperlib.sim.Controller`).
    vehicle : vehicle model and limits.
    goal : (3,) or (B, 3) final waypoint(s) to hold, m, world.
    before : (3,) or (B, 3) the waypoint passed just before the goal, m, world.
    hold : hand-over radius and speed (:class:`paperlib.config.HoldParams`).
    tracking : gains and delay prediction of the hold controller.
    control_period_s : controller period, s.
    heading : (), or (B,) heading to turn to in the hold, rad (None: keep the heading
        of the hand-over).
    overshoot : the predictor of ``hold.handover: overshoot`` (:class:`NetOvershoot`);
        required by that rule, unused by the other.

    Attributes
    ----------
    held : (B,) True once a vehicle has been handed over (never handed back).
    retired : (B,) vehicles whose flight is no longer measured (:meth:`retire`).
    t_hold : (B,) hand-over time (NaN: not handed over), s.
    flags : (B,) the inner controller's safe-command flags (False once held).
    """

    def __init__(
        self,
        inner: sim.Controller,
        vehicle: quad.Vehicle,
        goal: np.ndarray,
        before: np.ndarray,
        hold: HoldParams,
        tracking: TrackingParams,
        control_period_s: float,
        heading: np.ndarray | float | None = None,
        overshoot: NetOvershoot | None = None,
    ) -> None:
        if hold.handover == "overshoot" and overshoot is None:
            raise ValueError("hold.handover 'overshoot' needs a predictor (NetOvershoot)")
        self.inner, self.veh, self.hp, self.overshoot = inner, vehicle, hold, overshoot
        self._steps = 0  #: calls so far (``predict_every``)
        self.heading = None if heading is None else np.atleast_1d(np.asarray(heading, float))
        if self.heading is not None and (
            self.heading.ndim != 1 or not np.all(np.isfinite(self.heading))
        ):
            raise ValueError(f"heading must be finite with shape () or (B,), got {heading}")
        self.goal = np.atleast_2d(np.asarray(goal, dtype=float))
        if self.goal.shape[1:] != (3,) or not np.all(np.isfinite(self.goal)):
            raise ValueError(f"goal must be finite with shape (3,) or (B, 3), got {self.goal}")
        self.before = np.atleast_2d(np.asarray(before, dtype=float))
        if self.before.shape[1:] != (3,) or len(self.before) not in (1, len(self.goal)):
            raise ValueError(f"before must match goal's shape, got {self.before.shape}")
        self.ref = StopReference(self.goal.copy())
        self.tracker = TrackingController(self.ref, vehicle, tracking, control_period_s)
        self.held = np.zeros(0, dtype=bool)
        self.passed = np.zeros(0, dtype=bool)  #: the waypoint before the goal was passed
        self.retired = np.zeros(0, dtype=bool)
        self.left = np.zeros(0, dtype=bool)  #: been farther than 2 radius_m from the goal
        self.t_hold = np.zeros(0)
        self.flags = np.zeros(0, dtype=bool)
        self._thrust: np.ndarray | None = None
        self._run: OvershootRun | None = None  #: the overshoot prediction in progress
        self._cand = np.zeros(0, dtype=int)  #: the vehicles it predicts

    @classmethod
    def for_track(
        cls,
        inner: sim.Controller,
        vehicle: quad.Vehicle,
        start: np.ndarray,
        points: np.ndarray,
        hold: HoldParams,
        tracking: TrackingParams,
        control_period_s: float,
        overshoot: NetOvershoot | None = None,
    ) -> TerminalHold:
        """The hold at the last of ``points`` (K, 3), flown from ``start`` (3,) through them."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        before = points[-2] if len(points) > 1 else start
        return cls(
            inner, vehicle, points[-1], before, hold, tracking, control_period_s,
            overshoot=overshoot,
        )  # fmt: skip

    def _setup(self, n: int) -> None:
        if len(self.goal) not in (1, n):
            raise ValueError(f"{len(self.goal)} goals for a batch of {n} vehicles")
        if self.heading is not None and len(self.heading) not in (1, n):
            raise ValueError(f"{len(self.heading)} headings for a batch of {n} vehicles")
        self.ref = self.tracker.ref = StopReference(np.broadcast_to(self.goal, (n, 3)).copy())
        self.held = np.zeros(n, dtype=bool)
        self.passed = np.zeros(n, dtype=bool)
        self.retired = np.zeros(n, dtype=bool)
        self._run = None
        self.left = np.zeros(n, dtype=bool)
        self.t_hold = np.full(n, np.nan)

    def retire(self, mask: np.ndarray) -> None:
        """Start no prediction for vehicles ``mask`` (B,) (until the next call replaces it):
        a batch run keeps flying the vehicles whose measured flight is over
        (``fly_two_waypoint``: ``settle_s`` after the arrival) with the others, where their
        predictions would only cost time."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.retired.shape:
            raise ValueError(f"retire: mask of shape {mask.shape} for {len(self.retired)} vehicles")
        self.retired = mask.copy()

    def _overshooting(
        self, obs: np.ndarray, x: np.ndarray, dist: np.ndarray, finite: np.ndarray
    ) -> np.ndarray:
        """(B,) the vehicles the ``overshoot`` rule hands over now.

        Every ``predict_every``-th step with no prediction in progress starts one for the
        vehicles past the waypoint before the goal, within reach of the goal in
        ``predict_s``; it runs over this and the next ``predict_every - 1`` steps (a share
        of it per step, as a real-time loop can afford) and then hands over those it
        predicts farther than ``overshoot_m`` from the goal after arriving.
        """
        new = np.zeros(len(obs), dtype=bool)
        every = self.hp.predict_every
        if self._run is None and self._steps % every == 0 and self.overshoot is not None:
            passed = getattr(self.inner, "passed", None)  # the net's own pass switch
            if passed is None or len(passed) != len(obs):
                passed = self.passed
            reach = np.linalg.norm(x[:, quad.V], axis=1) * self.hp.predict_s
            reach += self.hp.check_radius_m
            with np.errstate(invalid="ignore"):
                ok = passed & self.passed & finite & ~self.held & ~self.retired
                cand = np.flatnonzero(ok & (dist < reach))
            if len(cand):
                hd = None
                if self.heading is not None:
                    hd = np.broadcast_to(self.heading, (len(obs),))[cand]
                self._run = self.overshoot.start(obs[cand], self.ref.goal[cand], hd)
                self._cand = cand
        if self._run is not None:
            far = self._run.advance(-(-self._run.steps // every))
            if far is not None:
                new[self._cand[far > self.hp.overshoot_m]] = True
                new &= finite & ~self.held
                self._run = None
        return new

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        if len(self.held) != len(obs):
            self._setup(len(obs))
        x = self.tracker.predict(obs[:, : quad.NX])
        finite = np.all(np.isfinite(x), axis=1)
        with np.errstate(invalid="ignore"):
            dist = np.linalg.norm(x[:, quad.P] - self.ref.goal, axis=1)
            self.left |= dist > 2 * self.hp.radius_m
            near = self.left & (dist <= self.hp.radius_m)
            slow = np.linalg.norm(x[:, quad.V], axis=1) <= self.hp.speed_m_s
            d_before = np.linalg.norm(x[:, quad.P] - self.before, axis=1)
            self.passed |= d_before <= self.hp.pass_radius_m
        if self.hp.handover == "radius":
            new = near & (self.passed | slow) & finite & ~self.held
        else:
            new = self._overshooting(obs, x, dist, finite)
        self._steps += 1
        if np.any(new):
            self.held |= new
            self.t_hold[new] = t
            xn = x[new]
            thrust = obs[new, quad.NX] if self._thrust is None else self._thrust[new]
            acc = acceleration(xn, thrust, self.veh)
            goal_psi = None
            if self.heading is not None:
                goal_psi = np.broadcast_to(self.heading, (len(obs),))[new]
            head = np.stack([xn[:, quad.P], xn[:, quad.V], acc], axis=1)
            self.ref.start(
                new,
                t,
                head,
                self.veh,
                quad.quat_yaw(xn[:, quad.Q]),
                goal_psi,
                rate_share=self.hp.yaw_rate_share,
            )
        if np.all(self.held):
            cmd = np.zeros((len(obs), 4))
            self.flags = np.zeros(len(obs), dtype=bool)
        else:
            cmd = np.array(self.inner(t, obs), dtype=float)
            self.flags = np.array(getattr(self.inner, "flags", np.zeros(len(obs), dtype=bool)))
        h = self.held
        if np.any(h):
            xs = np.where(finite[:, None], x, quad.hover_state(np.zeros(3)))
            cmd[h] = self.tracker.command(t, xs)[h]
            lost = h & ~finite  # a held vehicle with a broken observation: safe command
            cmd[lost] = [self.veh.hover_thrust_N, 0.0, 0.0, 0.0]
            self.flags = self.flags & ~h | lost
        self.tracker.record(cmd)
        self._thrust = cmd[:, 0].copy()  # thrust follows the command (the predictor's model)
        return cmd
