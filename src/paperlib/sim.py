"""Batch closed-loop simulator of the quadrotor of :mod:`paperlib.quad` (paper Sec. III-B).

A controller sees a delayed observation and commands collective thrust and body rates;
an inner proportional body-rate loop turns the rate command into torques. Everything is
vectorised over a batch of ``B`` independent vehicles (a single vehicle is ``B = 1``).

Timing. The true state is integrated with :func:`paperlib.quad.rk4_numpy` at step
``sim.dt_s``. The controller runs every ``sim.control_period_s`` (a whole multiple of the
step) and its command is held constant until the next call. At every integration step:

* thrust: the command is clipped to ``[thrust_min_N, thrust_max_N]``; the actual thrust
  follows it through a first-order lag of time constant ``sim.thrust_tau_s`` (exact
  exponential update; the RK4 step uses the exact mean thrust over the step), or equals
  it when the time constant is 0;
* torque: ``tau = J K (omega_c - omega)`` from the true body rate at the start of the
  step, ``omega_c`` clipped to ``+-omega_max_rad_s``, ``tau`` clipped to ``+-torque_max_Nm``;
* the quaternion is renormalised after the step.

The observation at time ``t`` is ``[x(t - d), T(t - d)]`` with ``d = sim.delay_s`` (a
whole multiple of the step), taken from a FIFO of the per-step observations; before
``t = 0`` the history is the initial state with the initial thrust.

Batches of at most :data:`paperlib.quad.SMALL_BATCH` vehicles (a single flight, the
predictions of the terminal hold and the aim correction) integrate each control period
in one call of a CasADi function of the same operations (:func:`_period_function`): the
same bits, 2x faster for one vehicle's closed loop.
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from paperlib import quad
from paperlib.config import SimParams

NOBS = quad.NX + 1  #: observation dimension: state (13) and actual collective thrust (N)


class Controller(Protocol):
    """Policy called at the control instants.

    ``obs`` (B, 14) is the delayed observation ``[state (13, quad.py layout), thrust T (N)]``;
    the return (B, 4) is ``[T_c (N), omega_c (3, rad/s, body frame)]``.
    """

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SimResult:
    """Recorded closed-loop run, sampled at the K control instants.

    Attributes
    ----------
    t : (K,) control instants (s), ``t[0] = 0``.
    x : (B, K, 13) true states at those instants (quad.py layout, world/body frames).
    thrust : (B, K) actual collective thrust at those instants (N).
    cmd : (B, K, 4) clipped command ``[T_c (N), omega_c (rad/s, body)]`` applied from that
        instant to the next (the last row is the command the controller returned there).
    obs : (B, K, 14) delayed observation given to the controller at that instant.
    """

    t: np.ndarray
    x: np.ndarray
    thrust: np.ndarray
    cmd: np.ndarray
    obs: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        """(B, K, 3) true positions (m, world frame)."""
        return self.x[..., quad.P]


def rate_loop_torque(
    w_c: np.ndarray, w: np.ndarray, vehicle: quad.Vehicle, sim: SimParams
) -> np.ndarray:
    """Body-rate P loop (paper Sec. III-B): ``tau = J K (omega_c - omega)``, clipped (..., 3)."""
    JK = np.asarray(vehicle.inertia_kgm2) * np.asarray(sim.rate_gain_per_s)
    tau_max = np.asarray(vehicle.torque_max_Nm)
    return np.clip(JK * (w_c - w), -tau_max, tau_max)


def rate_loop_reach(sim: SimParams) -> np.ndarray:
    """Share (3,) of a rate-command step the body rate covers in one control period.

    The loop of :func:`rate_loop_torque` applied at every integration step, unsaturated
    and without the gyroscopic term: ``1 - (1 - K dt)^n`` for ``n`` steps per period.
    """
    n = _steps(sim.control_period_s, sim.dt_s, "control_period_s")
    k_dt = np.asarray(sim.rate_gain_per_s) * sim.dt_s
    if np.any(k_dt >= 1.0):
        raise ValueError(
            f"sim.rate_gain_per_s * dt_s = {k_dt.tolist()}: the rate loop overshoots within "
            "one step (needs < 1), so no rate command replays a plan"
        )
    return 1.0 - (1.0 - k_dt) ** n


def _steps(value: float, dt: float, name: str) -> int:
    n = round(value / dt)
    if abs(value / dt - n) > 1e-6:  # same criterion as config.SimParams
        raise ValueError(f"sim.{name} ({value}) must be a whole multiple of dt_s ({dt})")
    return n


def _thrust_lag(sim: SimParams) -> tuple[float, float]:
    """Per-step factors of the thrust lag: the gap to the command left after one step,
    and the step's mean thrust as a share of the start-of-step gap (both 0 without lag)."""
    if sim.thrust_tau_s <= 0:
        return 0.0, 0.0
    lag = float(np.exp(-sim.dt_s / sim.thrust_tau_s))
    return lag, sim.thrust_tau_s / sim.dt_s * (1.0 - lag)


@functools.lru_cache(maxsize=16)
def _period_function(vehicle: quad.Vehicle, sim: SimParams) -> Any:
    """CasADi ``Function(x (13), T (n), omega_c (3)) -> x (13, n)``: the ``n`` integration
    steps of one control period of :func:`simulate` for one vehicle, under the steps'
    thrusts ``T``, the state after each.

    The operations of the NumPy loop in the same order (the rate loop, the RK4 step of
    :func:`paperlib.quad.rk4_numpy` on :func:`paperlib.quad.dynamics_components`, the
    quaternion renormalised), so the same bits (``tests/test_sim.py``), in one call instead
    of ~100 NumPy calls: a single vehicle's period in ~30 us instead of ~250 us. (The
    thrust lag stays in NumPy: CasADi would simplify its recurrence and round otherwise.)
    """
    import casadi as ca

    n_sub = _steps(sim.control_period_s, sim.dt_s, "control_period_s")
    dt = sim.dt_s
    JK = (np.asarray(vehicle.inertia_kgm2) * np.asarray(sim.rate_gain_per_s)).tolist()
    tau_max = list(vehicle.torque_max_Nm)
    x0, T, wc = ca.SX.sym("x", quad.NX), ca.SX.sym("T", n_sub), ca.SX.sym("omega_c", 3)

    x, xs = [x0[i] for i in range(quad.NX)], []
    for k in range(n_sub):
        tau = [
            ca.fmin(ca.fmax(JK[i] * (wc[i] - x[quad.W.start + i]), -tau_max[i]), tau_max[i])
            for i in range(3)
        ]
        x = quad.normalized_quaternion(quad.rk4_components(x, [T[k], *tau], dt, vehicle))
        xs.append(ca.vertcat(*x))
    return ca.Function("period", [x0, T, wc], [ca.horzcat(*xs)])


def prepare(vehicle: quad.Vehicle, sim: SimParams) -> None:
    """Build the single-vehicle integrator of ``vehicle`` and ``sim`` now (tens of ms),
    so that a time-critical first call (the deploy loop's first prediction) does not."""
    _period_function(vehicle, sim)


class Rollout:
    """A closed-loop run of :func:`simulate`, advanced a few control instants at a time
    (a prediction spread over the ticks of a real-time loop: the same bits as one call).

    The arguments are those of :func:`simulate`; :meth:`advance` runs the next control
    instants, :attr:`done` says the run is over, :meth:`result` gives what it recorded.
    """

    def __init__(
        self,
        x0: np.ndarray,
        controller: Controller,
        vehicle: quad.Vehicle,
        sim: SimParams,
        t_max: float,
        stop: Callable[[float, np.ndarray], np.ndarray] | None = None,
        thrust0: float | np.ndarray | None = None,
    ) -> None:
        x = quad.check_state(np.atleast_2d(np.asarray(x0, dtype=float)), "x0").copy()
        if x.ndim != 2:
            raise ValueError(f"x0 must have shape (B, 13) or (13,), got {np.shape(x0)}")
        if not (np.isfinite(t_max) and t_max >= 0):
            raise ValueError(f"t_max must be finite and >= 0, got {t_max}")
        B = x.shape[0]
        self.n_sub = _steps(sim.control_period_s, sim.dt_s, "control_period_s")
        n_delay = _steps(sim.delay_s, sim.dt_s, "delay_s")
        if self.n_sub < 1:
            raise ValueError(
                f"sim.control_period_s ({sim.control_period_s}) is below dt_s ({sim.dt_s})"
            )
        #: control instants of the whole run (fewer if ``stop`` ends it)
        self.n_ctrl = int(np.floor(t_max / sim.control_period_s + 1e-9)) + 1

        T0 = vehicle.hover_thrust_N if thrust0 is None else thrust0
        thrust = np.broadcast_to(np.asarray(T0, dtype=float), (B,)).copy()
        if not np.all(np.isfinite(thrust)):
            raise ValueError(f"thrust0 must be finite, got {T0}")
        self.x, self.thrust = x, thrust
        self.controller, self.veh, self.sim, self.stop = controller, vehicle, sim, stop
        self.lag, self.lag_mean = _thrust_lag(sim)
        self.period = _period_function(vehicle, sim) if B <= quad.SMALL_BATCH else None
        # history[0] is the observation of d seconds ago once the current one is appended.
        self.history: deque[np.ndarray] = deque([self._observe()] * n_delay, maxlen=n_delay + 1)
        self.rec_x = np.empty((B, self.n_ctrl, quad.NX))
        self.rec_T = np.empty((B, self.n_ctrl))
        self.rec_cmd = np.empty((B, self.n_ctrl, 4))
        self.rec_obs = np.empty((B, self.n_ctrl, NOBS))
        self.k = 0  #: control instants run so far
        self.done = self.n_ctrl == 0

    def _observe(self) -> np.ndarray:
        return np.concatenate([self.x, self.thrust[:, None]], axis=1)

    def advance(self, n: int) -> bool:
        """Run the next ``n`` control instants (fewer where the run ends); True once done."""
        for _ in range(n):
            if self.done:
                break
            self._instant()
        return self.done

    def _instant(self) -> None:
        veh, k = self.veh, self.k
        t = k * self.sim.control_period_s
        self.history.append(self._observe())
        obs = self.history[0].copy()
        cmd = np.asarray(self.controller(t, obs.copy()), dtype=float)
        B = len(self.x)
        if cmd.shape != (B, 4):
            raise ValueError(f"controller at t={t:.4f} s returned shape {cmd.shape}, want {(B, 4)}")
        if not np.all(np.isfinite(cmd)):
            raise ValueError(f"controller at t={t:.4f} s returned a non-finite command")
        T_c = np.clip(cmd[:, 0], veh.thrust_min_N, veh.thrust_max_N)
        w_max = np.asarray(veh.omega_max_rad_s)
        w_c = np.clip(cmd[:, 1:], -w_max, w_max)
        self.rec_x[:, k], self.rec_T[:, k], self.rec_obs[:, k] = self.x, self.thrust, obs
        self.rec_cmd[:, k, 0], self.rec_cmd[:, k, 1:] = T_c, w_c
        self.k = k + 1
        if self.k == self.n_ctrl or (self.stop is not None and np.all(self.stop(t, self.x.copy()))):
            self.done = True
            return
        x, thrust, lag, lag_mean, n_sub = self.x, self.thrust, self.lag, self.lag_mean, self.n_sub
        if self.period is not None:  # the same steps, the states in one CasADi call per vehicle
            ts, T_steps = np.empty((B, n_sub)), np.empty((B, n_sub))
            for i in range(n_sub):  # the thrust lag does not depend on the state
                T_steps[:, i] = T_c + (thrust - T_c) * lag_mean
                ts[:, i] = thrust = T_c + (thrust - T_c) * lag
            xs = np.stack([np.asarray(self.period(x[b], T_steps[b], w_c[b])) for b in range(B)])
            for i in range(n_sub - 1):
                self.history.append(np.concatenate([xs[:, :, i], ts[:, i : i + 1]], axis=1))
            self.x, self.thrust = xs[:, :, -1].copy(), ts[:, -1].copy()
            return
        for i in range(n_sub):
            if i > 0:
                self.x, self.thrust = x, thrust
                self.history.append(self._observe())
            tau = rate_loop_torque(w_c, x[:, quad.W], veh, self.sim)
            T_step = T_c + (thrust - T_c) * lag_mean
            x = quad.rk4_numpy(
                x, np.concatenate([T_step[:, None], tau], axis=1), self.sim.dt_s, veh
            )
            x[:, quad.Q] /= np.linalg.norm(x[:, quad.Q], axis=1, keepdims=True)
            thrust = T_c + (thrust - T_c) * lag
        self.x, self.thrust = x, thrust

    def result(self) -> SimResult:
        """What the run recorded so far (all of it once :attr:`done`)."""
        K = self.k
        t_rec = np.arange(K) * self.sim.control_period_s
        return SimResult(
            t_rec, self.rec_x[:, :K], self.rec_T[:, :K], self.rec_cmd[:, :K], self.rec_obs[:, :K]
        )


def simulate(
    x0: np.ndarray,
    controller: Controller,
    vehicle: quad.Vehicle,
    sim: SimParams,
    t_max: float,
    stop: Callable[[float, np.ndarray], np.ndarray] | None = None,
    thrust0: float | np.ndarray | None = None,
) -> SimResult:
    """Simulate ``B`` vehicles in closed loop with ``controller``.

    Parameters
    ----------
    x0 : (B, 13) or (13,) initial true states (quad.py layout).
    controller : see :class:`Controller`; called at ``t = 0, Tc, 2 Tc, ...``.
    vehicle : physical parameters and limits.
    sim : integration step, control period, rate gain, thrust lag, delay.
    t_max : final time (s); the last control instant is at or before ``t_max``.
    stop : optional ``stop(t, x (B, 13)) -> (B,) bool``, checked at the control instants;
        the run ends at the first instant where it is True for every vehicle.
    thrust0 : actual thrust at ``t = 0`` (N), scalar or (B,); default hover thrust ``m g``.

    Returns
    -------
    SimResult with leading batch axis ``B`` (also for a (13,) ``x0``).
    """
    run = Rollout(x0, controller, vehicle, sim, t_max, stop, thrust0)
    run.advance(run.n_ctrl)
    return run.result()


# --------------------------------------------------------------------------------------
# Waypoint passes on the piecewise-linear interpolation of a recorded path
# --------------------------------------------------------------------------------------


def _segments(t: np.ndarray, path: np.ndarray, point: np.ndarray):
    """Segment increments ``d`` (B, S, 3), ``start - point`` (B, S, 3), start times, durations."""
    t = np.asarray(t, dtype=float)
    path = np.asarray(path, dtype=float)
    if path.ndim != 3 or path.shape[-1] != 3 or path.shape[1] != t.shape[0] or t.ndim != 1:
        raise ValueError(f"need t (K,) and path (B, K, 3), got {t.shape} and {path.shape}")
    point = np.broadcast_to(np.asarray(point, dtype=float), (path.shape[0], 3))
    if path.shape[1] == 1:  # a single sample: one degenerate segment
        path, t = np.concatenate([path, path], axis=1), np.concatenate([t, t])
    return np.diff(path, axis=1), path[:, :-1] - point[:, None, :], t[:-1], np.diff(t)


def closest_approach(
    t: np.ndarray, path: np.ndarray, point: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum distance of the piecewise-linear path to ``point`` and when it occurs.

    Parameters
    ----------
    t : (K,) sample times (s), increasing.
    path : (B, K, 3) positions (m) at those times; linearly interpolated between samples.
    point : (3,) or (B, 3) waypoint position (m).

    Returns
    -------
    dist : (B,) minimum distance (m).
    t_at : (B,) time of the minimum (s), interpolated within the segment (first if tied).
    """
    d, ap, t0, dts = _segments(t, path, point)
    dd = np.einsum("bsi,bsi->bs", d, d)
    s = np.clip(-np.einsum("bsi,bsi->bs", ap, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    dist = np.linalg.norm(ap + s[..., None] * d, axis=-1)
    j = np.argmin(dist, axis=1)
    b = np.arange(dist.shape[0])
    return dist[b, j], t0[j] + s[b, j] * dts[j]


def first_arrival(t: np.ndarray, path: np.ndarray, point: np.ndarray, radius: float) -> np.ndarray:
    """First time the piecewise-linear path is within ``radius`` of ``point``.

    Solves ``|a + s d - point| = radius`` for the entry ``s`` in [0, 1] on each segment.

    Parameters
    ----------
    t : (K,) sample times (s), increasing.
    path : (B, K, 3) positions (m).
    point : (3,) or (B, 3) centre of the sphere (m).
    radius : sphere radius (m), > 0.

    Returns
    -------
    (B,) arrival time (s); ``t[0]`` if the path starts inside, NaN if it never enters.
    """
    d, ap, t0, dts = _segments(t, path, point)
    dd = np.einsum("bsi,bsi->bs", d, d)
    half_b = np.einsum("bsi,bsi->bs", ap, d)
    c = np.einsum("bsi,bsi->bs", ap, ap) - radius**2
    disc = half_b**2 - dd * c
    # Smaller root (-b - sqrt(disc)) / dd written as c / (-b + sqrt(disc)), stable for b < 0.
    sq = np.sqrt(np.maximum(disc, 0.0))
    entering = (c > 0) & (half_b < 0) & (disc >= 0)
    s = np.where(entering, c / np.where(entering, sq - half_b, 1.0), np.inf)
    s = np.where(c <= 0, 0.0, s)
    hit = s <= 1.0
    j = np.argmax(hit, axis=1)
    b = np.arange(hit.shape[0])
    return np.where(hit[b, j], t0[j] + np.where(hit[b, j], s[b, j], 0.0) * dts[j], np.nan)
