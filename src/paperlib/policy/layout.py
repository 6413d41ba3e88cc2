"""The one definition of the WN&CNet input/output layout (paper eqs. 6-7, Sec. II-D).

Input (13): relative position of waypoint 1 and waypoint 2 to the vehicle
``dp = wp - p`` (m, world), velocity ``v`` (m/s, world), attitude as ZYX roll, pitch,
yaw (rad; yaw wrapped to [-pi, pi)) and collective thrust ``T`` (N), all observed at
``t - d``. Output (4): commanded body rates ``omega`` (rad/s, body) and thrust ``T``
(N) at ``t + dt``. The dataset, the training and the online controller all use these
functions, so the layout cannot drift between them.
"""

from __future__ import annotations

import numpy as np

from paperlib import quad

INPUT_NAMES: tuple[str, ...] = (
    "dp_wp1_x",
    "dp_wp1_y",
    "dp_wp1_z",
    "dp_wp2_x",
    "dp_wp2_y",
    "dp_wp2_z",
    "v_x",
    "v_y",
    "v_z",
    "roll",
    "pitch",
    "yaw",
    "T",
)
OUTPUT_NAMES: tuple[str, ...] = ("omega_x", "omega_y", "omega_z", "T")
N_IN: int = len(INPUT_NAMES)
N_OUT: int = len(OUTPUT_NAMES)


def network_input(
    x: np.ndarray, thrust: np.ndarray, wp1: np.ndarray, wp2: np.ndarray
) -> np.ndarray:
    """Network input (..., 13) from observed states.

    Parameters
    ----------
    x : (..., 13) vehicle states (layout of :mod:`paperlib.quad`), observed at t - d.
    thrust : (...) collective thrust applied at that time, N.
    wp1, wp2 : (..., 3) or (3,) the waypoint to pass and the waypoint to stop at, m, world.

    Returns
    -------
    (..., 13) ``[wp1 - p, wp2 - p, v, roll, pitch, yaw, T]`` in the order of
    :data:`INPUT_NAMES`; float64.
    """
    x = quad.check_state(x, "x")
    thrust = np.asarray(thrust, dtype=float)
    if thrust.shape != x.shape[:-1]:
        raise ValueError(
            f"thrust must have shape {x.shape[:-1]} (states' batch), got {thrust.shape}"
        )
    p = x[..., quad.P]
    rpy = quad.quat_to_euler(x[..., quad.Q])
    rpy[..., 2] = quad.wrap_angle(rpy[..., 2])
    wp1 = np.broadcast_to(np.asarray(wp1, dtype=float), p.shape)
    wp2 = np.broadcast_to(np.asarray(wp2, dtype=float), p.shape)
    return np.concatenate([wp1 - p, wp2 - p, x[..., quad.V], rpy, thrust[..., None]], axis=-1)


def network_target(x: np.ndarray, thrust: np.ndarray) -> np.ndarray:
    """Network target (..., 4) ``[omega, T]`` (rad/s body, N) from states at t + dt.

    Parameters
    ----------
    x : (..., 13) states at t + dt.
    thrust : (...) collective thrust at t + dt, N.
    """
    x = quad.check_state(x, "x")
    thrust = np.asarray(thrust, dtype=float)
    if thrust.shape != x.shape[:-1]:
        raise ValueError(
            f"thrust must have shape {x.shape[:-1]} (states' batch), got {thrust.shape}"
        )
    return np.concatenate([x[..., quad.W], thrust[..., None]], axis=-1)
