"""Waypoint switching for multi-waypoint flights (paper Sec. II-E).

The WN&CNet only knows hover-to-hover flights through two waypoints. On a longer track

* :class:`StopAndGoController` (the baseline) flies the net towards ``(wp_i, wp_{i+1})``
  and switches to ``(wp_{i+1}, wp_{i+2})`` once it has passed ``wp_i`` (within the switch
  radius, or past it within the pass radius; a missed one once it slows at ``wp_{i+1}``),
  so it decelerates towards every ``wp_{i+1}`` it is then told to pass;
* the MINCO transition (paper Fig. minco sketch) classifies each triple of waypoints by
  :func:`classify_turn` to pick the velocity ('same direction') or the acceleration
  ('opposite direction', or the velocity there too: ``transition.opposite_by``,
  :func:`by_speed`) as the entry/exit criterion of the transition phase;
  :class:`TransitionController` flies it: net flights towards waypoint pairs joined by
  MINCO segments tracked by the flatness controller.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
from threadpoolctl import threadpool_limits

from paperlib import quad, sim
from paperlib.config import MincoParams, SimParams, TrackingParams, TransitionParams
from paperlib.control.tracking import (
    DelayPredictor,
    MincoReference,
    TrackingController,
    acceleration,
)
from paperlib.control.wncnet import Policy, WNCNetController
from paperlib.minco import Minco, optimize_time
from paperlib.minco.optimize import cost_backend

#: ``p_out`` lies at most this share of the way from the transition's waypoint to the
#: next one (:func:`predict_exit`), ...
EXIT_MAX_SHARE = 0.5
#: ... and leaves the net at least this much of that leg to fly, m (short legs: the
#: flower's petals) ...
EXIT_NET_RUN_M = 0.8
#: ... but lies at least this share of the way (legs shorter than ~1 m).
EXIT_MIN_SHARE = 0.2
#: A planned segment whose energy and penalties cost more than this share of its time
#: cost ``rho T`` (0.01-0.03 when it is feasible) is planned once more from durations
#: twice the guess, and the cheaper of the two is flown (:func:`plan_segment`).
RETRY_EXCESS = 0.1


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


def by_speed(turn: Turn, params: TransitionParams) -> bool:
    """True where the transition through a ``turn`` enters and exits by speed, not |a|.

    'Same direction' always goes by speed (paper Sec. II-E); 'opposite direction' by
    ``params.opposite_by``: the paper's acceleration, or the speed (README: transition
    criteria).
    """
    return turn is Turn.SAME or params.opposite_by == "speed"


def classify_track(waypoints: np.ndarray) -> list[Turn]:
    """:func:`classify_turn` of every interior waypoint of ``waypoints`` (K, 3): K-2 turns."""
    w = np.asarray(waypoints, dtype=float)
    return [classify_turn(w[i], w[i + 1], w[i + 2]) for i in range(len(w) - 2)]


def pair_passed(
    p: np.ndarray, v: np.ndarray, w1: np.ndarray, w2: np.ndarray, radius: float
) -> np.ndarray:
    """(B,) True where ``w1`` (B, 3) of the target pair ``(w1, w2)`` counts as passed.

    Passed: within ``radius`` of ``w1`` and past the plane through it normal to
    ``w2 - w1``; or, ``w1`` missed, within ``radius`` of ``w2`` and slower than 0.5 m/s
    (the net would hover there for good). ``p``, ``v``: (B, 3) position and velocity.
    """
    past = np.linalg.norm(p - w1, axis=-1) <= radius
    past &= np.sum((p - w1) * (w2 - w1), axis=-1) >= 0.0
    stalled = np.linalg.norm(p - w2, axis=-1) <= radius
    return past | stalled & (np.linalg.norm(v, axis=-1) < 0.5)


class StopAndGoController:
    """The net alone, switching targets at each passed waypoint (the baseline).

    Parameters
    ----------
    policy : net runtime (see :class:`paperlib.control.wncnet.WNCNetController`).
    vehicle : vehicle limits.
    waypoints : (K, 3) waypoints to pass in order, the last one to stop at, m, world.
    switch_radius_m : ``wp_i`` counts as passed when the observed position comes within
        this distance of it (default the pass tolerance of the dataset, 0.2 m).
    pass_radius_m : ... or passed by :func:`pair_passed` with this radius (the pass test
        of :class:`TransitionController`). Default: ``switch_radius_m``.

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
        pass_radius_m: float | None = None,
    ) -> None:
        self.wps = np.asarray(waypoints, dtype=float)
        if self.wps.ndim != 2 or self.wps.shape[1] != 3 or len(self.wps) < 2:
            raise ValueError(f"waypoints must have shape (K >= 2, 3), got {self.wps.shape}")
        self.radius = switch_radius_m
        self.pass_radius = switch_radius_m if pass_radius_m is None else pass_radius_m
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
        p, v = obs[:, quad.P], obs[:, quad.V]
        last = len(self.wps) - 2  # the final pair stays: its second waypoint is the stop
        w1, w2 = self._targets()
        passed = np.linalg.norm(p - w1, axis=1) <= self.radius
        passed |= pair_passed(p, v, w1, w2, self.pass_radius)
        passed &= self.index < last
        for b in np.nonzero(passed)[0]:
            self.index[b] += 1
            self.switch_times[b].append(t)
        self.net.set_targets(*self._targets())
        return self.net(t, obs)

    @property
    def passed(self) -> np.ndarray:
        """(B,) True where the net flies the last pair and its own pass switch counts the
        pair's first waypoint as passed (the terminal hold's cue: the stop is next); empty
        before the first call and for a net without the switch (the hold's own test)."""
        on_last = self.index == len(self.wps) - 2
        if len(self.net.passed) != len(on_last):  # before the first call, or no switch
            return np.zeros(0, dtype=bool)
        return on_last & self.net.passed


# --------------------------------------------------------------------------------------
# MINCO transition phase (paper Sec. II-E)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExitPoint:
    """Predicted exit of a transition: the net flown from hover at ``hover_at``.

    Attributes
    ----------
    hover_at : (3,) waypoint the rollout starts hovering at, m.
    targets : (2, 3) the net's target pair of that rollout, m.
    turn : criterion used (speed for SAME, |acceleration| for OPPOSITE).
    t_s : rollout time at which the criterion or :func:`exit_reach` first held (the
        rollout's end if neither), s.
    p, v, a : (3,) predicted position (m), velocity (m/s), acceleration (m/s^2) there.
    rollout_s : wall time of the rollout, s.
    """

    hover_at: np.ndarray
    targets: np.ndarray
    turn: Turn
    t_s: float
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    rollout_s: float

    @property
    def state(self) -> np.ndarray:
        """(3, 3) [p; v; a], the MINCO tail."""
        return np.stack([self.p, self.v, self.a])


def exit_reach(leg_m: float) -> float:
    """Farthest ``p_out`` from the transition's waypoint on a leg of ``leg_m`` to the next, m.

    ``max(min(EXIT_MAX_SHARE * leg, leg - EXIT_NET_RUN_M), EXIT_MIN_SHARE * leg)``: with a
    high ``v_out`` the exit moves out along the net's rollout, which gives the segment
    room to keep its speed through a sharp turn (track7), but past this the net would be
    handed back too close to the waypoint it must pass (README: transition exit).
    """
    return max(min(EXIT_MAX_SHARE * leg_m, leg_m - EXIT_NET_RUN_M), EXIT_MIN_SHARE * leg_m)


def predict_exit(
    policy: Policy,
    vehicle: quad.Vehicle,
    sim_params: SimParams,
    hover_at: np.ndarray,
    wp1: np.ndarray,
    wp2: np.ndarray,
    turn: Turn,
    params: TransitionParams,
    yaw: float = 0.0,
) -> ExitPoint:
    """Roll the net out from hover at ``hover_at`` towards ``(wp1, wp2)``; find ``p_out``.

    ``p_out`` is the first control instant where the speed exceeds ``v_out`` or the
    acceleration magnitude exceeds ``a_out`` (:func:`by_speed` of ``turn``), and at the
    latest where the rollout is :func:`exit_reach` from ``hover_at`` (so that the net,
    not the segment, passes ``wp1``). The rollout is one vehicle in
    :func:`paperlib.sim.simulate` with ``sim_params`` (pass the flight's own, delay
    included, so the hand-back sees what the net saw in the rollout).
    """
    t0 = time.perf_counter()
    ctrl = WNCNetController(policy, vehicle, wp1, wp2)
    start = np.asarray(hover_at, dtype=float)
    reach = exit_reach(float(np.linalg.norm(np.asarray(wp1, dtype=float) - start)))

    def far(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(x[..., quad.P] - start, axis=-1) >= reach

    def crossed(t: float, x: np.ndarray) -> np.ndarray:
        fast = np.linalg.norm(x[:, quad.V], axis=1) > max(params.v_out_m_s, 0.0) * 1.5
        return fast | far(x)

    speed = by_speed(turn, params)
    res = sim.simulate(
        quad.hover_state(hover_at, yaw),
        ctrl,
        vehicle,
        sim_params,
        params.rollout_t_max_s,
        stop=crossed if speed else lambda t, x: far(x),
    )
    x, thrust = res.x[0], res.thrust[0]
    acc = acceleration(x, thrust, vehicle)
    if speed:
        hit = np.linalg.norm(x[:, quad.V], axis=1) > params.v_out_m_s
    else:
        hit = np.linalg.norm(acc, axis=1) > params.a_out_m_s2
    hit |= far(x)
    k = int(np.argmax(hit)) if hit.any() else len(hit) - 1
    return ExitPoint(
        np.asarray(hover_at, dtype=float),
        np.stack([wp1, wp2]).astype(float),
        turn,
        float(res.t[k]),
        x[k, quad.P].copy(),
        x[k, quad.V].copy(),
        acc[k].copy(),
        time.perf_counter() - t0,
    )


def segment_params(minco: MincoParams, transition: TransitionParams) -> MincoParams:
    """The ``minco`` settings with the transition's own cap, time weight and pieces."""
    return minco.model_copy(
        update={
            "max_iter": transition.minco_max_iter,
            "rho": transition.minco_rho,
            "pieces_per_segment": transition.minco_pieces_per_segment,
            "backend": transition.minco_backend,
        }
    )


def guess_durations(head: np.ndarray, tail: np.ndarray, via: np.ndarray) -> np.ndarray:
    """Initial MINCO durations (M,) s: each piece at the mean of its end speeds, +20 %.

    The speed at a via point is guessed as the mean of the head and tail speeds. A guess
    on the slow side starts L-BFGS inside the feasible set and it converges in a handful
    of evaluations (what keeps T_p within the 10 ms of the paper); where it is not slow
    enough, :func:`plan_segment` starts again from twice it.
    """
    pts = np.vstack([head[0], np.reshape(via, (-1, 3)), tail[0]])
    s_a, s_b = float(np.linalg.norm(head[1])), float(np.linalg.norm(tail[1]))
    s = np.concatenate([[s_a], np.full(len(pts) - 2, 0.5 * (s_a + s_b)), [s_b]])
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return np.maximum(1.2 * 2.0 * d / np.maximum(s[:-1] + s[1:], 1.0), 0.1)


def plan_segment(
    head: np.ndarray, tail: np.ndarray, via: np.ndarray, vehicle: quad.Vehicle, params: MincoParams
) -> tuple[Minco, dict]:
    """The minimum-time MINCO segment from ``head`` through ``via`` (n, 3) to ``tail``.

    :func:`paperlib.minco.optimize_time` from :func:`guess_durations`. L-BFGS can stop in
    a local minimum where the penalties dominate: a segment too fast to fly, or one that
    loops for seconds to keep its limits. When the cost beyond ``rho T`` exceeds
    :data:`RETRY_EXCESS` of ``rho T`` it is solved again from twice the guess (slower,
    inside the limits) and the cheaper result is kept. ``info`` gains ``restarts`` (0/1)
    and ``solve_s`` then covers both solves.
    """
    t0 = time.perf_counter()
    guess = guess_durations(head, tail, via)
    traj, info = optimize_time(head, tail, via, vehicle, params, durations0=guess)
    restarts = 0
    if info["cost"] - params.rho * traj.total_time > RETRY_EXCESS * params.rho * traj.total_time:
        restarts = 1
        traj2, info2 = optimize_time(head, tail, via, vehicle, params, durations0=2.0 * guess)
        if info2["cost"] < info["cost"]:
            traj, info = traj2, info2
    return traj, info | {"restarts": restarts, "solve_s": time.perf_counter() - t0}


@dataclass
class TransitionRecord:
    """One transition phase as flown.

    Attributes
    ----------
    via : indices of the waypoints the MINCO segment passes.
    turn : its classification.
    t_in : simulation time of the entry, s.
    t_out : planned simulation time of the hand-back to the net, s.
    p_in, p_out : (3,) entry state position and the planned exit position, m.
    v_in : speed at the entry, m/s.
    tp_s : planning wall time T_p (state estimate + MINCO time optimisation), s.
    minco : the planned segment.
    head : (3, 3) its start state [p; v; a].
    info : the solver statistics of :func:`paperlib.minco.optimize_time`.
    """

    via: list[int]
    turn: Turn
    t_in: float
    t_out: float
    p_in: np.ndarray
    p_out: np.ndarray
    v_in: float
    tp_s: float
    minco: Minco
    head: np.ndarray
    info: dict


class Mode(Enum):
    """What flies the vehicle at a control instant."""

    NET = "net"
    MINCO = "minco"


class TransitionController:
    """WN&CNet flights joined by MINCO transition phases (paper Sec. II-E), one vehicle.

    The track ``W_0 .. W_{K-1}`` (the last one is where the vehicle stops) is flown as net
    flights towards pairs ``(W_a, W_{a+1})``. After ``W_a`` has been passed, the net
    decelerates towards ``W_{a+1}``; once the speed drops below ``v_in`` ('same direction'
    through ``W_{a+1}``, :func:`classify_turn` of ``W_a, W_{a+1}, W_{a+2}``) or the
    acceleration magnitude below ``a_in`` ('opposite direction', unless
    ``transition.opposite_by`` is ``speed``: :func:`by_speed`), a minimum-time MINCO
    segment (:func:`paperlib.minco.optimize_time`) is planned from the current state
    through ``W_{a+1}`` to the exit state predicted by :func:`predict_exit` (the net's
    rollout from hover at ``W_{a+1}`` towards ``(W_{a+2}, W_{a+3})``, computed once at
    construction since the waypoints are known). The segment is tracked by
    :class:`~paperlib.control.tracking.TrackingController`; at its end the net takes over
    with ``(W_{a+2}, W_{a+3})``. The last pair is flown by the net alone to hover at
    ``W_{K-1}``. With an odd ``K`` the flight starts with a MINCO segment from hover
    through ``W_0`` (so the pairs come out even).

    The delayed observation is predicted forward over ``tracking.delay_s`` with the
    commands this controller issued (both modes), for the entry test, the MINCO head
    state and the tracking.

    Parameters
    ----------
    policy : net runtime, see :class:`~paperlib.control.wncnet.WNCNetController`.
    vehicle : vehicle model and limits.
    waypoints : (K >= 2, 3) waypoints in order, the last one the stop, m, world.
    sim_params : the flight's simulator settings (control period; the exit rollouts).
    transition, minco, tracking : parameter sections of ``params.yaml``.
    start : (3,) hover start position, m (needed only for an odd ``K``).

    Attributes
    ----------
    records : list of :class:`TransitionRecord`, one per transition flown.
    exits : dict ``via-tuple -> ExitPoint`` precomputed predictions.
    mode : current :class:`Mode`; ``pair`` the net's current target pair index ``a``.
    log : list of ``(t, mode, a)`` at every mode change.
    """

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        waypoints: np.ndarray,
        sim_params: SimParams,
        transition: TransitionParams,
        minco: MincoParams,
        tracking: TrackingParams,
        start: np.ndarray | None = None,
    ) -> None:
        self.wps = np.asarray(waypoints, dtype=float)
        if self.wps.ndim != 2 or self.wps.shape[1] != 3 or len(self.wps) < 2:
            raise ValueError(f"waypoints must have shape (K >= 2, 3), got {self.wps.shape}")
        K = len(self.wps)
        if K % 2 == 1 and start is None:
            raise ValueError(f"an odd number of waypoints ({K}) needs the start position")
        self.policy, self.veh, self.sp = policy, vehicle, sim_params
        self.tp, self.kp = transition, tracking
        self.mp = segment_params(minco, transition)
        # Build or compile the CasADi cost of the two-piece segments now, not in a solve.
        cost_backend(2 * self.mp.pieces_per_segment, self.mp)
        self.period = sim_params.control_period_s
        # One BLAS thread for the process, set once: L-BFGS-B's tiny dense algebra runs
        # several times slower when OpenBLAS spreads it over busy cores, and switching
        # the pool around each solve costs ~2.5 ms (benchmarks/transition.py).
        threadpool_limits(1, user_api="blas")
        self.net = WNCNetController(policy, vehicle, self.wps[0], self.wps[1])
        self.predictor = DelayPredictor.from_params(vehicle, tracking, self.period)
        # Transitions pass W_{a+1} for a = first, first + 2, ...; an odd K starts with one
        # through W_0 (from hover at the start).
        first = 1 if K % 2 == 0 else 0
        self.via_points = list(range(first, K - 2, 2))
        turns = {}
        for j in self.via_points:
            prev = self.wps[j - 1] if j > 0 else np.asarray(start, dtype=float)
            turns[j] = classify_turn(prev, self.wps[j], self.wps[j + 1])
        self.turns = turns
        self.exits: dict[int, ExitPoint] = {}
        for j in self.via_points:
            self.exits[j] = predict_exit(
                policy,
                vehicle,
                sim_params,
                self.wps[j],
                self.wps[j + 1],
                self.wps[j + 2],
                turns[j],
                transition,
            )
        self.start = None if start is None else np.asarray(start, dtype=float)
        self.records: list[TransitionRecord] = []
        self.log: list[tuple[float, str, int]] = []
        self.mode = Mode.NET
        self.pair = 0  # net targets (W_a, W_{a+1})
        self._passed = False
        self._t_net = 0.0  # when the net took over
        self._tracker: TrackingController | None = None
        self._t_end = np.inf
        self._next_pair = 0
        self._started = False
        self._last_mode = Mode.NET
        self._last_passed = False  # the net flew the last pair with its first waypoint passed

    # ------------------------------------------------------------------ helpers
    def _begin(self, t: float, xh: np.ndarray, thrust: float, via: list[int]) -> None:
        """Plan and start the MINCO segment through ``via`` (T_p measured here)."""
        t0 = time.perf_counter()
        x = xh[0]
        head = np.stack([x[quad.P], x[quad.V], acceleration(x, thrust, self.veh)])
        ex = self.exits[via[-1]]
        traj, info = plan_segment(head, ex.state, self.wps[via], self.veh, self.mp)
        psi = float(quad.quat_yaw(x[quad.Q]))
        self._tracker = TrackingController(
            MincoReference(traj, psi, t), self.veh, self.kp, self.period
        )
        tp = time.perf_counter() - t0
        self._t_end = t + traj.total_time
        self._next_pair = via[-1] + 1
        self.mode = Mode.MINCO
        self.records.append(
            TransitionRecord(
                list(via),
                self.turns[via[-1]],
                t,
                self._t_end,
                x[quad.P].copy(),
                ex.p.copy(),
                float(np.linalg.norm(x[quad.V])),
                tp,
                traj,
                head,
                info,
            )
        )
        self.log.append((t, Mode.MINCO.value, via[-1]))

    def _entry_due(self, t: float, xh: np.ndarray, thrust: float) -> bool:
        a = self.pair
        if a + 1 not in self.exits or t - self._t_net < self.tp.min_leg_s:
            return False
        p, v = xh[0, quad.P], xh[0, quad.V]
        w1, w2 = self.wps[a], self.wps[a + 1]
        if not self._passed:
            self._passed = bool(pair_passed(p, v, w1, w2, self.tp.pass_radius_m))
            if not self._passed:
                return False
        if np.linalg.norm(p - w2) <= self.tp.pass_radius_m:
            return True  # at wp_{a+1} without the criterion met: the net would hover there
        if by_speed(self.turns[a + 1], self.tp):
            return float(np.linalg.norm(v)) < self.tp.v_in_m_s
        acc = acceleration(xh[0], thrust, self.veh)
        return float(np.linalg.norm(acc)) < self.tp.a_in_m_s2

    # ------------------------------------------------------------------ controller
    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        if len(obs) != 1:
            raise ValueError(f"TransitionController flies one vehicle, got a batch of {len(obs)}")
        xh = self.predictor(obs[:, : quad.NX])
        # Thrust now: the last command (thrust follows it), else the observed one.
        last = self.predictor.last
        thrust = float(obs[0, quad.NX] if last is None else last[0, 0])
        if not self._started:
            self._started = True
            if 0 in self.exits:  # odd K: a MINCO segment from hover through W_0 first
                self._begin(t, xh, thrust, [0])
            else:
                self.log.append((t, Mode.NET.value, 0))
        if self.mode is Mode.MINCO and t >= self._t_end - 1e-9:
            self.mode, self.pair, self._passed, self._t_net = Mode.NET, self._next_pair, False, t
            self.log.append((t, Mode.NET.value, self.pair))
        if self.mode is Mode.NET and self._entry_due(t, xh, thrust):
            self._begin(t, xh, thrust, [self.pair + 1])
        if self.mode is Mode.MINCO:
            assert self._tracker is not None
            cmd = self._tracker.command(t, xh)
        else:
            self.net.set_targets(self.wps[self.pair], self.wps[self.pair + 1])
            cmd = self.net(t, obs)
        self.predictor.record(cmd)
        self._last_mode = self.mode
        on_last = self.mode is Mode.NET and self.pair + 2 == len(self.wps)
        self._last_passed = on_last and bool(self.net.passed.any())
        return cmd

    @property
    def passed(self) -> np.ndarray:
        """(1,) True where, at the last call, the net flew the last pair and its own pass
        switch counted the pair's first waypoint as passed (the terminal hold's cue: only
        the stop is left; a waypoint missed by the switch is flown again, not cut). Empty
        for a net without the switch: the hold then applies its own pass test."""
        if self.net.pass_test is None:
            return np.zeros(0, dtype=bool)
        return np.array([self._last_passed])

    @property
    def flags(self) -> np.ndarray:
        """(1,) True where the last call fell back to the net's safe command."""
        return self.net.flags if self._last_mode is Mode.NET else np.zeros(1, dtype=bool)

    @property
    def tp_s(self) -> np.ndarray:
        """(n,) transition planning wall times T_p, s."""
        return np.array([r.tp_s for r in self.records])
