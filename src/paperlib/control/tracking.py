"""Flatness-based trajectory tracking (Faessler, Franchi, Scaramuzza, RA-L 2017).

Paper Sec. III-A flies MINCO and CPC trajectories with this controller. It implements
:class:`paperlib.sim.Controller` (delayed observation -> ``[T_c, omega_c]``), so every
method is flown by the same simulator:

1. optional delay compensation (:class:`DelayPredictor`, shared by every controller
   that predicts): the delayed state ``x(t - d)`` is predicted forward to ``t`` with the
   commands this controller issued over ``[t - d, t)`` (rates taken as tracked, thrust
   as commanded; paper eq. (2));
2. desired acceleration ``a_d = a_ref + K_p (p_ref - p) + K_v (v_ref - v)``;
3. thrust direction ``f = a_d + g e3 + d_h v`` (drag of :mod:`paperlib.minco.flatness`),
   desired attitude from ``z_d = f / |f|`` and the reference heading;
4. collective thrust projected on the current body axis
   ``T = m (f . z_b + (d_z - d_h) z_b . v)``;
5. body rates ``omega_c = R^T R_d omega_ref + K_att e_att`` with the reference rates from
   the flatness map and ``e_att = 2 sign(q_e,w) vec(q_e)``, ``q_e = q^-1 q_d``.

References (:class:`Reference`) give ``p, v, a, j, psi, psi_dot`` at a time: adapters are
:class:`MincoReference` and :class:`TrajectoryReference` (a planned CPC trajectory).
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from paperlib import quad
from paperlib.config import TrackingParams
from paperlib.minco import flatness
from paperlib.minco.minco import Minco
from paperlib.planning.trajectory import Trajectory


@dataclass(frozen=True)
class RefSample:
    """Reference flat outputs at one time (world frame).

    Attributes
    ----------
    p, v, a, j : (3,) position (m), velocity (m/s), acceleration (m/s^2), jerk (m/s^3).
    psi, psi_dot : heading (rad) and its rate (rad/s).
    """

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    psi: float = 0.0
    psi_dot: float = 0.0


class Reference(Protocol):
    """Anything that samples a reference at a time ``t`` (s); beyond its end it holds."""

    def sample(self, t: float) -> RefSample: ...


@dataclass(frozen=True)
class MincoReference:
    """A :class:`paperlib.minco.Minco` as a reference, constant heading ``psi`` (rad).

    ``t0`` (s) is the simulation time at which the trajectory starts.
    """

    traj: Minco
    psi: float = 0.0
    t0: float = 0.0

    def sample(self, t: float) -> RefSample:
        tl = float(np.clip(t - self.t0, 0.0, self.traj.total_time))
        m = self.traj
        return RefSample(m.pos(tl), m.vel(tl), m.acc(tl), m.jerk(tl), self.psi, 0.0)


class TrajectoryReference:
    """A planned :class:`paperlib.planning.Trajectory` (CPC) as a reference.

    Position and velocity come from :meth:`Trajectory.at` (re-integration under the
    planned inputs); the acceleration is the model's ``v'`` at that state and input
    (paper eq. (2)). The planned thrust is piecewise constant, so the jerk is taken as the
    slope of the node accelerations over the current interval, and the heading rate as
    the slope of the node headings (ZYX yaw).
    """

    def __init__(self, traj: Trajectory, veh: quad.Vehicle, t0: float = 0.0) -> None:
        self.traj, self.veh, self.t0 = traj, veh, t0
        u = np.vstack([traj.u, traj.u[-1:]])
        acc = quad.f_numpy(traj.x, u, veh)[:, quad.V]
        dt = np.diff(traj.t)[:, None]
        self._jerk = np.diff(acc, axis=0) / dt  # (N, 3)
        yaw = quad.quat_yaw(traj.x[:, quad.Q])
        self._yaw_rate = quad.wrap_angle(np.diff(yaw)) / dt[:, 0]  # (N,)

    def sample(self, t: float) -> RefSample:
        tr = self.traj
        tl = float(np.clip(t - self.t0, 0.0, tr.t_final))
        xs, us = tr.at(np.array([tl]), self.veh)
        if tl >= tr.t_final:  # after the end: hold the final state, at rest
            return RefSample(
                xs[0, quad.P],
                xs[0, quad.V],
                np.zeros(3),
                np.zeros(3),
                float(quad.quat_yaw(xs[0, quad.Q])),
                0.0,
            )
        k = int(np.clip(np.searchsorted(tr.t, tl, side="right") - 1, 0, len(tr.u) - 1))
        a = quad.f_numpy(xs, us, self.veh)[0, quad.V]
        psi = float(quad.quat_yaw(xs[0, quad.Q]))
        return RefSample(
            xs[0, quad.P], xs[0, quad.V], a, self._jerk[k], psi, float(self._yaw_rate[k])
        )


def _desired_rotation(z: np.ndarray, psi: float | np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) with body z along ``z`` (..., 3) and ZYX yaw ``psi`` (broadcast)."""
    psi = np.broadcast_to(np.asarray(psi, dtype=float), z.shape[:-1])
    yc = np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=-1)
    xb = np.cross(yc, z)
    xb = xb / np.linalg.norm(xb, axis=-1, keepdims=True)
    yb = np.cross(z, xb)
    return np.stack([xb, yb, z], axis=-1)


def acceleration(x: np.ndarray, thrust: np.ndarray | float, veh: quad.Vehicle) -> np.ndarray:
    """World acceleration (..., 3) m/s^2 of states ``x`` (..., 13) under ``thrust`` (...) N.

    The velocity rate of paper eq. (2) (:func:`paperlib.quad.f_numpy`), which torques do
    not enter: ``a = T/m z_b - g e3 - R D R^T v``.
    """
    x, thrust = np.asarray(x, dtype=float), np.asarray(thrust, dtype=float)
    u = np.zeros((*np.broadcast_shapes(x.shape[:-1], thrust.shape), quad.NU))
    u[..., 0] = thrust
    return quad.f_numpy(x, u, veh)[..., quad.V]


@functools.lru_cache(maxsize=16)
def _delay_function(vehicle: quad.Vehicle, steps: int, h: float, substeps: int) -> Any:
    """CasADi ``Function(x (13), commands (4, steps), zero (3)) -> x (13)``: the roll-forward
    of :class:`DelayPredictor` for one vehicle, its NumPy operations in their order (the
    same bits, ``tests/test_tracking.py``) in one call. ``zero``: the torques, fed as an
    input so that CasADi does not simplify them away."""
    import casadi as ca

    x0, C, tau = ca.SX.sym("x", quad.NX), ca.SX.sym("C", 4, steps), ca.SX.sym("tau", 3)
    x = [x0[i] for i in range(quad.NX)]
    for k in range(steps):
        u = [C[0, k], tau[0], tau[1], tau[2]]
        for _ in range(substeps):
            x[quad.W] = [C[1 + i, k] for i in range(3)]
            x = quad.rk4_components(x, u, h, vehicle)
        x = quad.normalized_quaternion(x)
    return ca.Function("delay", [x0, C, tau], [ca.vertcat(*x)])


class DelayPredictor:
    """The state now, predicted from an observation ``delay_s`` old.

    The delayed states are rolled forward through the commands given to :meth:`record`
    over the last ``delay_s``: rates taken as tracked, thrust as commanded (paper eq. (2)
    under zero torque, :func:`paperlib.quad.rk4_numpy`, two steps a period). Before the
    first command the vehicle is taken to have hovered; with no command recorded yet, or
    ``steps == 0``, the observation is returned as it is. One instance per flight.
    """

    SUBSTEPS = 2

    def __init__(self, vehicle: quad.Vehicle, delay_s: float, period_s: float) -> None:
        self.veh, self.period = vehicle, period_s
        self.steps = round(delay_s / period_s)  #: control periods predicted over
        self._past: deque[np.ndarray] = deque(maxlen=max(self.steps, 1))
        if self.steps:  # build the single-vehicle roll-forward now, not at the first tick
            _delay_function(vehicle, self.steps, period_s / self.SUBSTEPS, self.SUBSTEPS)

    @classmethod
    def from_params(
        cls, vehicle: quad.Vehicle, params: TrackingParams, period_s: float
    ) -> DelayPredictor:
        """The predictor of ``params`` (``predict_delay`` off: one that predicts nothing)."""
        return cls(vehicle, params.delay_s if params.predict_delay else 0.0, period_s)

    @property
    def last(self) -> np.ndarray | None:
        """The last command recorded (B, 4), or None."""
        return self._past[-1] if self._past else None

    def record(self, cmd: np.ndarray) -> None:
        """Remember ``cmd`` (B, 4) ``[T_c, omega_c]`` as issued this period."""
        if self.steps:
            self._past.append(np.array(cmd, dtype=float))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Delayed states ``x`` (B, 13) predicted forward to now (a new array)."""
        x = np.array(x, dtype=float)
        if not self.steps or not self._past:
            return x
        cmds = list(self._past)
        hover = np.zeros_like(cmds[0])
        hover[:, 0] = self.veh.hover_thrust_N
        cmds = [hover] * (self.steps - len(cmds)) + cmds
        h = self.period / self.SUBSTEPS
        if len(x) <= quad.SMALL_BATCH:  # the same steps in one CasADi call per vehicle
            F = _delay_function(self.veh, self.steps, h, self.SUBSTEPS)
            C, zero = np.stack(cmds, axis=2), np.zeros(3)  # (B, 4, steps)
            return np.stack([np.asarray(F(x[b], C[b], zero)).ravel() for b in range(len(x))])
        for cmd in cmds:
            u = np.concatenate([cmd[:, :1], np.zeros((len(x), 3))], axis=1)
            for _ in range(self.SUBSTEPS):
                x[:, quad.W] = cmd[:, 1:]
                x = quad.rk4_numpy(x, u, h, self.veh)
            x[:, quad.Q] /= np.linalg.norm(x[:, quad.Q], axis=1, keepdims=True)
        return x


class TrackingController:
    """Differential-flatness feedforward + PD position feedback, batch of ``B`` vehicles.

    Parameters
    ----------
    reference : see :class:`Reference` (one reference shared by the batch).
    vehicle : mass, drag (``d_x == d_y``) and command limits.
    params : gains and delay compensation (:class:`paperlib.config.TrackingParams`).
    control_period_s : period at which the controller is called (for the predictor), s.
    """

    def __init__(
        self,
        reference: Reference,
        vehicle: quad.Vehicle,
        params: TrackingParams,
        control_period_s: float = 0.01,
    ) -> None:
        self.ref, self.veh, self.p = reference, vehicle, params
        self.dh, self.dd = flatness.check_drag(vehicle)
        self.period = control_period_s
        self.predictor = DelayPredictor.from_params(vehicle, params, control_period_s)

    # ------------------------------------------------------------------ prediction
    def predict(self, x: np.ndarray) -> np.ndarray:
        """Delayed states (B, 13) predicted forward over the delay (:class:`DelayPredictor`)."""
        return self.predictor(x)

    # ------------------------------------------------------------------ control law
    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        x = self.predict(obs[:, : quad.NX])
        cmd = self.command(t, x)
        self.record(cmd)
        return cmd

    def record(self, cmd: np.ndarray) -> None:
        """Remember ``cmd`` (B, 4) as issued this period (for :meth:`predict`).

        A controller that flies with other commands before handing over to this one
        records them here, so the prediction is right from the first hand-over call.
        """
        self.predictor.record(cmd)

    def command(self, t: float, x: np.ndarray) -> np.ndarray:
        """``[T_c, omega_c]`` (B, 4) for states ``x`` (B, 13) at time ``t`` (no prediction)."""
        veh, g = self.veh, self.p
        r = self.ref.sample(t)
        p, v, q = x[:, quad.P], x[:, quad.V], x[:, quad.Q]
        a_des = r.a + np.asarray(g.kp_per_s2) * (r.p - p) + np.asarray(g.kv_per_s) * (r.v - v)
        f = a_des + quad.GRAVITY * flatness.E3 + self.dh * v
        z_des = f / np.linalg.norm(f, axis=1, keepdims=True)
        R = quad.quat_to_rotmat(q)
        zb = R[:, :, 2]
        thrust = veh.mass_kg * (np.sum(f * zb, axis=1) + self.dd * np.sum(zb * v, axis=1))
        R_des = _desired_rotation(z_des, r.psi)
        R_e = np.einsum("bji,bjk->bik", R, R_des)  # R^T R_des
        q_e = flatness.rotmat_to_quat(R_e)  # w >= 0
        e_att = 2.0 * q_e[:, 1:]
        w_ff = flatness.flat_to_state(r.v, r.a, r.j, veh, r.psi, r.psi_dot).omega
        w_ff = np.broadcast_to(w_ff, (len(x), 3))
        omega = np.einsum("bij,bj->bi", R_e, w_ff) + np.asarray(g.k_att_per_s) * e_att
        wmax = np.asarray(veh.omega_max_rad_s)
        out = np.empty((len(x), 4))
        out[:, 0] = np.clip(thrust, veh.thrust_min_N, veh.thrust_max_N)
        out[:, 1:] = np.clip(omega, -wmax, wmax)
        return out
