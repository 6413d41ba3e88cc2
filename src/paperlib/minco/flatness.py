"""Differential flatness of the quadrotor of :mod:`paperlib.quad` with linear rotor drag.

Model (paper eq. (2)): ``a = -g e3 + z_b T/m - R D R^T v`` with ``D = diag(d_h, d_h, d_z)``.
With equal horizontal coefficients the drag splits into ``d_h v + (d_z - d_h)(z_b.v) z_b``,
so (Faessler, Franchi, Scaramuzza, RA-L 2017, Sec. IV, in the special case d_x = d_y)::

    f   = a + g e3 + d_h v                       (thrust-direction vector, m/s^2)
    z_b = f / |f|
    T   = m (|f| + (d_z - d_h) z_b.v)            (collective thrust, N)

and the tilt rate follows from ``f' = j + d_h a``: ``z_b' = (I - z_b z_b^T) f' / |f|``,
``omega_x = -y_b.z_b'``, ``omega_y = x_b.z_b'``. The heading is the ZYX yaw of
:func:`paperlib.quad.quat_yaw`: ``x_b = y_c x z_b / |.|``, ``y_b = z_b x x_b`` with
``y_c = [-sin psi, cos psi, 0]``; differentiating ``x_b . y_c = 0`` gives the yaw rate::

    omega_z = (omega_y z_b.y_c + psi' x_b.x_c) / (y_b.y_c),   x_c = [cos psi, sin psi, 0].

Unequal ``d_x != d_y`` is not supported (the map is then implicit); :func:`check_drag`
raises.

:class:`FlatTerms` gives thrust, tilt and tilt rate with their gradients for the MINCO
penalties.
All arrays broadcast over leading axes ``...``; world frame z up, body frame FLU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib.quad import GRAVITY, Vehicle

E3 = np.array([0.0, 0.0, 1.0])


def check_drag(veh: Vehicle) -> tuple[float, float]:
    """``(d_h, d_z - d_h)`` of the vehicle; ``ValueError`` unless ``d_x == d_y``."""
    dx, dy, dz = veh.drag_per_s
    if abs(dx - dy) > 1e-12:
        raise ValueError(f"flatness map needs drag d_x == d_y, got {veh.drag_per_s}")
    return float(dx), float(dz - dx)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _thrust_parts(v: np.ndarray, a: np.ndarray, veh: Vehicle) -> tuple[np.ndarray, ...]:
    """``f``, ``|f|`` (..., 1), ``z_b`` and the thrust T (...) of the module's flatness map."""
    dh, dd = check_drag(veh)
    v = np.asarray(v, dtype=float)
    f = np.asarray(a, dtype=float) + GRAVITY * E3 + dh * v
    nf = np.sqrt(_dot(f, f))[..., None]
    z = f / nf
    return f, nf, z, veh.mass_kg * (nf[..., 0] + dd * _dot(z, v))


def thrust_vector(v: np.ndarray, a: np.ndarray, veh: Vehicle) -> tuple[np.ndarray, ...]:
    """Thrust direction and magnitude from velocity and acceleration.

    Parameters
    ----------
    v, a : (..., 3) velocity (m/s) and acceleration (m/s^2), world frame.

    Returns
    -------
    f : (..., 3) ``a + g e3 + d_h v``, m/s^2.
    z_b : (..., 3) body z axis, world frame.
    thrust : (...) collective thrust T, N.
    """
    f, _, z, thrust = _thrust_parts(v, a, veh)
    return f, z, thrust


class FlatTerms:
    """Thrust, tilt and tilt rate along flat outputs, with gradients on demand.

    The values share one evaluation of the flatness map; each ``*_grad`` method gives the
    gradients of one of them, so a penalty computes only those of its active constraints.

    Parameters
    ----------
    v, a, j : (..., 3) velocity, acceleration and jerk, world frame.
    veh : vehicle (mass, drag; ``d_x == d_y``).

    Attributes
    ----------
    thrust : (...) collective thrust T, N.
    tilt_cos : (...) cosine of the tilt angle, ``z_b . e3``.
    tilt_rate_sq : (...) ``omega_x^2 + omega_y^2 = |z_b'|^2 = |(I - z z^T) f'|^2 / |f|^2``
        with ``f' = j + d_h a``, rad^2/s^2.
    """

    def __init__(self, v: np.ndarray, a: np.ndarray, j: np.ndarray, veh: Vehicle) -> None:
        self._dh, self._dd = check_drag(veh)
        self._m = veh.mass_kg
        self._v = np.asarray(v, dtype=float)
        self._f, self._nf, self._z, self.thrust = _thrust_parts(v, a, veh)
        self.tilt_cos = self._z[..., 2]
        self._fd = np.asarray(j, dtype=float) + self._dh * np.asarray(a, dtype=float)
        self._n = self._nf * self._nf
        self._s = _dot(self._f, self._fd)[..., None]
        self._fd2 = _dot(self._fd, self._fd)[..., None]
        self.tilt_rate_sq = (self._fd2 / self._n - self._s * self._s / (self._n * self._n))[..., 0]

    def thrust_grad(self) -> tuple[np.ndarray, np.ndarray]:
        """``dT/dv``, ``dT/da`` (..., 3); ``T/m = |f| + dd (f.v)/|f|``."""
        z, dd = self._z, self._dd
        zv = _dot(z, self._v)[..., None]
        g_f = z + dd * (self._v - zv * z) / self._nf
        return self._m * (self._dh * g_f + dd * z), self._m * g_f

    def tilt_cos_grad(self) -> tuple[np.ndarray, np.ndarray]:
        """Gradients of :attr:`tilt_cos` w.r.t. v and a (..., 3)."""
        g_f = (E3 - self.tilt_cos[..., None] * self._z) / self._nf
        return self._dh * g_f, g_f

    def tilt_rate_sq_grad(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gradients of :attr:`tilt_rate_sq` w.r.t. v, a and j (..., 3)."""
        f, fd, n, s = self._f, self._fd, self._n, self._s
        g_fd = 2.0 * (fd - s * f / n) / n
        g_f = (-2.0 * self._fd2 * f - 2.0 * s * fd) / (n * n) + 4.0 * s * s * f / (n * n * n)
        return self._dh * g_f, g_f + self._dh * g_fd, g_fd


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) [w, x, y, z] with ``w >= 0`` from rotations (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Shepperd: candidates from the largest of (tr, m00, m11, m22), all computed, one picked.
    cands = np.stack(
        [
            np.stack(
                [
                    1 + tr,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + 2 * m[..., 0, 0] - tr,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 + 2 * m[..., 1, 1] - tr,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 + 2 * m[..., 2, 2] - tr,
                ],
                axis=-1,
            ),
        ],
        axis=-2,
    )  # (..., 4, 4)
    k = np.argmax(np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1), axis=-1)
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


@dataclass(frozen=True)
class FlatState:
    """Attitude and inputs along a flat-output trajectory (leading axes ``...``).

    Attributes
    ----------
    thrust : (...) collective thrust T, N.
    R : (..., 3, 3) body-to-world rotation.
    q : (..., 4) the same as a quaternion [w, x, y, z] (w >= 0).
    omega : (..., 3) body rates, rad/s, body frame.
    """

    thrust: np.ndarray
    R: np.ndarray
    q: np.ndarray
    omega: np.ndarray


def flat_to_state(
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    veh: Vehicle,
    psi: np.ndarray | float = 0.0,
    psi_dot: np.ndarray | float = 0.0,
) -> FlatState:
    """Thrust, attitude and body rates from the flat outputs' derivatives.

    Parameters
    ----------
    v, a, j : (..., 3) velocity (m/s), acceleration (m/s^2), jerk (m/s^3), world frame.
    veh : vehicle (mass, drag; ``d_x == d_y``).
    psi, psi_dot : heading (rad) and its rate (rad/s), broadcast to (...).
    """
    dh, _ = check_drag(veh)
    f, z, thrust = thrust_vector(v, a, veh)
    psi = np.broadcast_to(np.asarray(psi, dtype=float), thrust.shape)
    psi_dot = np.broadcast_to(np.asarray(psi_dot, dtype=float), thrust.shape)
    cp, sp = np.cos(psi), np.sin(psi)
    zero = np.zeros_like(cp)
    xc = np.stack([cp, sp, zero], axis=-1)
    yc = np.stack([-sp, cp, zero], axis=-1)
    xb = np.cross(yc, z)
    xb = xb / np.linalg.norm(xb, axis=-1, keepdims=True)
    yb = np.cross(z, xb)
    fd = np.asarray(j, dtype=float) + dh * np.asarray(a, dtype=float)
    nf = np.linalg.norm(f, axis=-1)[..., None]
    zdot = (fd - _dot(z, fd)[..., None] * z) / nf
    wx = -_dot(yb, zdot)
    wy = _dot(xb, zdot)
    wz = (wy * _dot(z, yc) + psi_dot * _dot(xb, xc)) / _dot(yb, yc)
    R = np.stack([xb, yb, z], axis=-1)
    return FlatState(thrust, R, rotmat_to_quat(R), np.stack([wx, wy, wz], axis=-1))
