"""Frame conversions between MAVLink (NED world, FRD body) and the project (ENU world, FLU body).

This module is the deploy script's only frame edge: every MAVLink number is converted
here on the way in and on the way out, nothing else in :mod:`paperlib` sees NED or FRD.

Conventions (the ROS/MAVROS ones):

* world: project ``(x, y, z) = (East, North, Up)``; MAVLink local ``(N, E, D)``. The map is
  ``p_enu = R_EN p_ned`` with ``R_EN = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (swap x and y,
  negate z); it is its own inverse. A vehicle heading North (NED yaw 0) has project yaw
  +pi/2; NED yaw ``psi_ned`` is project yaw ``pi/2 - psi_ned``.
* body: project ``(forward, left, up)`` (z along thrust); MAVLink ``(forward, right, down)``.
  The map is ``diag(1, -1, -1)`` (a half turn about x), also its own inverse, so body
  rates convert as ``omega_frd = (wx, -wy, -wz)``.
* attitude: Hamilton quaternions ``(w, x, y, z)``, body to world, in both conventions:
  ``q_enu_flu = q_EN * q_ned_frd * q_FB`` with ``q_EN = (0, 1/sqrt2, 1/sqrt2, 0)`` (the
  rotation ``R_EN``) and ``q_FB = (0, 1, 0, 0)`` (the half turn about body x). The inverse
  uses the conjugates, so a round trip returns the same quaternion, sign included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib import quad

_S = 1.0 / np.sqrt(2.0)
Q_ENU_NED = np.array([0.0, _S, _S, 0.0])  #: rotation taking NED vectors to ENU
Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])  #: rotation taking FLU vectors to FRD
_SWAP = np.array([1, 0, 2])
_FLIP_Z = np.array([1.0, 1.0, -1.0])
_FLIP_YZ = np.array([1.0, -1.0, -1.0])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (..., 4) ``(w, x, y, z)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse of a unit quaternion), (..., 4)."""
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def vec_ned_to_enu(v: np.ndarray) -> np.ndarray:
    """World vectors (..., 3) NED -> ENU (the same map converts ENU -> NED)."""
    return np.asarray(v, dtype=float)[..., _SWAP] * _FLIP_Z


vec_enu_to_ned = vec_ned_to_enu


def rates_frd_to_flu(w: np.ndarray) -> np.ndarray:
    """Body vectors (..., 3) FRD -> FLU (the same map converts FLU -> FRD)."""
    return np.asarray(w, dtype=float) * _FLIP_YZ


rates_flu_to_frd = rates_frd_to_flu


def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude (..., 4) body FRD -> world NED into body FLU -> world ENU."""
    return quat_mul(quat_mul(Q_ENU_NED, q_ned_frd), Q_FRD_FLU)


def quat_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quat_ned_frd_to_enu_flu`."""
    return quat_mul(quat_mul(quat_conj(Q_ENU_NED), q_enu_flu), quat_conj(Q_FRD_FLU))


@dataclass(frozen=True)
class NedState:
    """A vehicle state in MAVLink frames.

    Attributes
    ----------
    pos_m : (3,) position, local NED, m.
    vel_m_s : (3,) velocity, local NED, m/s.
    q : (4,) attitude ``(w, x, y, z)``, body FRD to world NED.
    rates_rad_s : (3,) body rates, FRD, rad/s.
    """

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    q: np.ndarray
    rates_rad_s: np.ndarray


def state_from_ned(s: NedState) -> np.ndarray:
    """Project state (13,) (layout of :mod:`paperlib.quad`, ENU/FLU) from a MAVLink state."""
    x = np.empty(quad.NX)
    x[quad.P] = vec_ned_to_enu(s.pos_m)
    x[quad.V] = vec_ned_to_enu(s.vel_m_s)
    x[quad.Q] = quat_ned_frd_to_enu_flu(s.q)
    x[quad.W] = rates_frd_to_flu(s.rates_rad_s)
    return x


def state_to_ned(x: np.ndarray) -> NedState:
    """MAVLink state from a project state (13,); inverse of :func:`state_from_ned`."""
    x = np.asarray(x, dtype=float)
    return NedState(
        pos_m=vec_enu_to_ned(x[quad.P]),
        vel_m_s=vec_enu_to_ned(x[quad.V]),
        q=quat_enu_flu_to_ned_frd(x[quad.Q]),
        rates_rad_s=rates_flu_to_frd(x[quad.W]),
    )


def yaw_ned_from_enu(yaw_enu: float) -> float:
    """Heading in NED (rad from North, clockwise) from project yaw (rad from East, ccw)."""
    return float(quad.wrap_angle(np.pi / 2 - yaw_enu))
