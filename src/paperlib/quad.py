"""Quadrotor model of paper eq. (2): rigid body with linear drag, one definition for all backends.

State layout (13): ``p`` (0:3, m, world), ``v`` (3:6, m/s, world), ``q`` (6:10, unit
quaternion w, x, y, z, Hamilton, body to world), ``omega`` (10:13, rad/s, body).
Input layout (4): collective thrust ``T`` (N, along body z) and body torques
``tau`` (1:4, N m).

World frame is z-up (gravity ``[0, 0, -g]``); body z points along the thrust.

The dynamics are written once, component by component, in :func:`dynamics_components`
using only arithmetic; the same code evaluates CasADi ``SX``/``MX`` scalars (for the
planner) and NumPy arrays of any batch shape (for the simulator).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

GRAVITY = 9.81  # m/s^2, magnitude; world gravity is [0, 0, -GRAVITY]

NX = 13  #: state dimension
NU = 4  #: input dimension
P, V, Q, W = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)


@dataclass(frozen=True)
class Vehicle:
    """Physical parameters of the quadrotor (SI units).

    Attributes
    ----------
    mass_kg : vehicle mass m.
    thrust_min_N, thrust_max_N : collective thrust range.
    inertia_kgm2 : diagonal of J, body frame, (3,).
    drag_per_s : diagonal of D, linear rotor-drag coefficients divided by mass, (3,).
    omega_max_rad_s : body-rate bound |omega_i|, (3,).
    torque_max_Nm : body-torque bound |tau_i|, (3,).
    """

    mass_kg: float
    thrust_min_N: float
    thrust_max_N: float
    inertia_kgm2: tuple[float, float, float]
    drag_per_s: tuple[float, float, float]
    omega_max_rad_s: tuple[float, float, float]
    torque_max_Nm: tuple[float, float, float]

    @property
    def hover_thrust_N(self) -> float:
        """Thrust that balances gravity, m g."""
        return self.mass_kg * GRAVITY

    @property
    def thrust_to_weight(self) -> float:
        return self.thrust_max_N / self.hover_thrust_N

    @property
    def u_min(self) -> np.ndarray:
        """Lower input bounds [T, tau_x, tau_y, tau_z], (4,)."""
        return np.array([self.thrust_min_N, *(-np.asarray(self.torque_max_Nm))])

    @property
    def u_max(self) -> np.ndarray:
        """Upper input bounds [T, tau_x, tau_y, tau_z], (4,)."""
        return np.array([self.thrust_max_N, *self.torque_max_Nm])


def rotation_components(qw: Any, qx: Any, qy: Any, qz: Any) -> list[list[Any]]:
    """Rotation matrix R(q) (body to world) as a 3x3 nested list of backend scalars/arrays."""
    return [
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
        [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
    ]


def dynamics_components(x: Sequence[Any], u: Sequence[Any], veh: Vehicle) -> list[Any]:
    """Paper eq. (2), written once for every backend.

    Parameters
    ----------
    x : 13 state components (each a CasADi scalar or a NumPy array of a common shape).
    u : 4 input components [T, tau_x, tau_y, tau_z].
    veh : vehicle parameters.

    Returns
    -------
    list of 13 components of x_dot.
    """
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    thrust, tx, ty, tz = u[0], u[1], u[2], u[3]
    R = rotation_components(qw, qx, qy, qz)
    m = veh.mass_kg
    dx, dy, dz = veh.drag_per_s
    jx, jy, jz = veh.inertia_kgm2
    # Linear drag R D R^T v: body-frame velocity, scaled, rotated back.
    vb = [R[0][i] * vx + R[1][i] * vy + R[2][i] * vz for i in range(3)]
    db = [dx * vb[0], dy * vb[1], dz * vb[2]]
    drag = [R[i][0] * db[0] + R[i][1] * db[1] + R[i][2] * db[2] for i in range(3)]
    acc = [
        R[0][2] * thrust / m - drag[0],
        R[1][2] * thrust / m - drag[1],
        R[2][2] * thrust / m - drag[2] - GRAVITY,
    ]
    qdot = [
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
    ]
    wdot = [
        (tx + (jy - jz) * wy * wz) / jx,
        (ty + (jz - jx) * wz * wx) / jy,
        (tz + (jx - jy) * wx * wy) / jz,
    ]
    return [vx, vy, vz, *acc, *qdot, *wdot]


#: Batches of at most this many states (:func:`f_numpy`, :func:`quat_to_rotmat`) are
#: evaluated on Python floats, one state at a time: the same IEEE-754 operations as
#: NumPy's, so the same bits, without NumPy's per-call overhead (~7x faster for one
#: vehicle: the delay predictors of the 100 Hz deploy loop, single-vehicle simulations).
SMALL_BATCH = 4


def _per_state(fn: Any, shape: tuple[int, ...], out: tuple[int, ...], *arrays: np.ndarray):
    """``fn`` of each state's rows of ``arrays`` (broadcast to ``shape``) as lists of
    Python floats, stacked to ``(*shape, *out)``."""
    rows = [np.broadcast_to(a, (*shape, a.shape[-1])).reshape(-1, a.shape[-1]) for a in arrays]
    values = [fn(*r) for r in zip(*(r.tolist() for r in rows), strict=True)]
    return np.array(values, dtype=float).reshape(*shape, *out)


def f_numpy(x: np.ndarray, u: np.ndarray, veh: Vehicle) -> np.ndarray:
    """x_dot for a batch: ``x`` (..., 13), ``u`` (..., 4) -> (..., 13)."""
    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    if math.prod(shape) <= SMALL_BATCH:
        return _per_state(lambda xi, ui: dynamics_components(xi, ui, veh), shape, (NX,), x, u)
    comps = dynamics_components(np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), veh)
    out = np.empty((*shape, NX))
    for i, c in enumerate(comps):
        out[..., i] = c
    return out


def f_casadi(veh: Vehicle):
    """CasADi ``Function('f', [x(13), u(4)], [x_dot(13)])`` in SX from the same definition."""
    import casadi as ca

    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    xd = ca.vertcat(*dynamics_components([x[i] for i in range(NX)], [u[i] for i in range(NU)], veh))
    return ca.Function("f", [x, u], [xd], ["x", "u"], ["xdot"])


def rk4_numpy(x: np.ndarray, u: np.ndarray, dt: float, veh: Vehicle) -> np.ndarray:
    """One RK4 step under constant input (batched NumPy)."""
    k1 = f_numpy(x, u, veh)
    k2 = f_numpy(x + 0.5 * dt * k1, u, veh)
    k3 = f_numpy(x + 0.5 * dt * k2, u, veh)
    k4 = f_numpy(x + dt * k3, u, veh)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_components(x: list[Any], u: list[Any], dt: float, veh: Vehicle) -> list[Any]:
    """One RK4 step of :func:`dynamics_components` on 13 state components (CasADi
    scalars): the operations of :func:`rk4_numpy` in its order, so the same bits."""

    def shifted(k: list[Any], h: float) -> list[Any]:
        return [a + h * d for a, d in zip(x, k, strict=True)]

    k1 = dynamics_components(x, u, veh)
    k2 = dynamics_components(shifted(k1, 0.5 * dt), u, veh)
    k3 = dynamics_components(shifted(k2, 0.5 * dt), u, veh)
    k4 = dynamics_components(shifted(k3, dt), u, veh)
    return [
        a + dt / 6.0 * (b + 2 * c + 2 * d + e)
        for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)
    ]


def normalized_quaternion(x: list[Any]) -> list[Any]:
    """13 state components (CasADi scalars) with the quaternion divided by its norm, as
    :func:`paperlib.sim.simulate` does in NumPy (the same sum order, so the same bits)."""
    import casadi as ca

    q = x[Q]
    norm = ca.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return [*x[: Q.start], *(c / norm for c in q), *x[Q.stop :]]


def rk4_casadi(veh: Vehicle, substeps: int = 1):
    """CasADi ``Function('F', [x, u, dt], [x_next])``: RK4 with ``substeps`` steps, SX."""
    import casadi as ca

    f = f_casadi(veh)
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    dt = ca.SX.sym("dt")
    h = dt / substeps
    xn = x
    for _ in range(substeps):
        k1 = f(xn, u)
        k2 = f(xn + 0.5 * h * k1, u)
        k3 = f(xn + 0.5 * h * k2, u)
        k4 = f(xn + h * k3, u)
        xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [x, u, dt], [xn], ["x", "u", "dt"], ["x_next"])


# --------------------------------------------------------------------------------------
# Attitude helpers (NumPy, batched over leading axes)
# --------------------------------------------------------------------------------------


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) [w, x, y, z]."""
    q = np.asarray(q, dtype=float)
    shape = q.shape[:-1]
    if math.prod(shape) <= SMALL_BATCH:
        return _per_state(lambda qi: rotation_components(*qi), shape, (3, 3), q)
    R = rotation_components(q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    return np.stack([np.stack(row, axis=-1) for row in R], axis=-2)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw (..., 3) in rad, ZYX convention (R = Rz(yaw) Ry(pitch) Rx(roll)).

    Pitch is clipped to [-pi/2, pi/2]; at the gimbal lock (|pitch| = pi/2) roll is set
    to zero and the whole rotation about z goes into yaw. Yaw and roll lie in (-pi, pi].
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    sinp = np.clip(2 * (w * y - z * x), -1.0, 1.0)
    pitch = np.arcsin(sinp)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    lock = np.abs(sinp) > 1 - 1e-12
    if np.any(lock):
        # At the lock only yaw - sign(pitch) * roll is defined; put it all in yaw.
        yaw_l = -2 * np.sign(sinp) * np.arctan2(x, w)
        yaw = np.where(lock, wrap_angle(yaw_l), yaw)
        roll = np.where(lock, 0.0, roll)
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_to_quat(rpy: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) [w, x, y, z] from roll-pitch-yaw (..., 3), ZYX convention."""
    rpy = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(rpy[..., 0] / 2), np.sin(rpy[..., 0] / 2)
    cp, sp = np.cos(rpy[..., 1] / 2), np.sin(rpy[..., 1] / 2)
    cy, sy = np.cos(rpy[..., 2] / 2), np.sin(rpy[..., 2] / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def quat_yaw(q: np.ndarray) -> np.ndarray:
    """Heading psi (rad) of quaternions (..., 4): yaw of the ZYX decomposition."""
    return quat_to_euler(q)[..., 2]


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    w = (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
    # Rounding gives exactly pi for inputs just below an odd multiple of -pi: map it to -pi.
    return np.where(w >= np.pi, -np.pi, w)[()]


def hover_state(p: Sequence[float], yaw: float = 0.0) -> np.ndarray:
    """State (13,) of a vehicle hovering at ``p`` with heading ``yaw``."""
    x = np.zeros(NX)
    x[P] = p
    x[Q] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    return x


def check_state(x: np.ndarray, name: str = "state") -> np.ndarray:
    """Return ``x`` as a float array (..., 13); raise ``ValueError`` if it is not finite."""
    x = np.asarray(x, dtype=float)
    if x.shape[-1] != NX:
        raise ValueError(f"{name} must have last dimension {NX}, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(f"{name} contains a non-finite value at index {tuple(bad)}")
    return x
