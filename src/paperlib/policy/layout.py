"""The one definition of the WN&CNet input/output layout (paper eqs. 6-7, Sec. II-D).

Input (13): relative position of waypoint 1 and waypoint 2 to the vehicle
``dp = wp - p`` (m, world), velocity ``v`` (m/s, world), attitude as ZYX roll, pitch,
yaw (rad; yaw wrapped to [-pi, pi)) and collective thrust ``T`` (N), all observed at
``t - d``. Output (4): commanded body rates ``omega`` (rad/s, body) and thrust ``T``
(N) at ``t + dt``. The dataset, the training and the online controller all use these
functions, so the layout cannot drift between them.

The heading variant (paper Sec. III-E, :data:`HEADING_INPUT_NAMES`, 14 inputs) replaces
the yaw by the wrapped heading error ``psi_wj - psi`` to the desired heading at each of
the two waypoints, as the relative positions replace the position.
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
HEADING_INPUT_NAMES: tuple[str, ...] = (*INPUT_NAMES[:11], "dpsi_wp1", "dpsi_wp2", "T")
OUTPUT_NAMES: tuple[str, ...] = ("omega_x", "omega_y", "omega_z", "T")
N_IN: int = len(INPUT_NAMES)
N_OUT: int = len(OUTPUT_NAMES)


def input_names(heading: bool) -> tuple[str, ...]:
    """The input layout: :data:`HEADING_INPUT_NAMES` if ``heading``, else :data:`INPUT_NAMES`."""
    return HEADING_INPUT_NAMES if heading else INPUT_NAMES


def layout_of(names: tuple[str, ...] | list[str]) -> bool:
    """``heading`` flag of a stored input layout; ValueError if it is neither layout."""
    names = tuple(names)
    if names not in (INPUT_NAMES, HEADING_INPUT_NAMES):
        raise ValueError(f"unknown network input layout {list(names)}")
    return names == HEADING_INPUT_NAMES


def network_input(
    x: np.ndarray,
    thrust: np.ndarray,
    wp1: np.ndarray,
    wp2: np.ndarray,
    headings: np.ndarray | None = None,
) -> np.ndarray:
    """Network input (..., 13), or (..., 14) with ``headings``, from observed states.

    Parameters
    ----------
    x : (..., 13) vehicle states (layout of :mod:`paperlib.quad`), observed at t - d.
    thrust : (...) collective thrust applied at that time, N.
    wp1, wp2 : (..., 3) or (3,) the waypoint to pass and the waypoint to stop at, m, world.
    headings : (..., 2) or (2,) desired headings at wp1 and wp2, rad; None for the
        plain layout.

    Returns
    -------
    (..., 13) ``[wp1 - p, wp2 - p, v, roll, pitch, yaw, T]`` in the order of
    :data:`INPUT_NAMES`, or with headings (..., 14) ``[wp1 - p, wp2 - p, v, roll, pitch,
    wrap(psi_1 - yaw), wrap(psi_2 - yaw), T]`` (:data:`HEADING_INPUT_NAMES`); float64.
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
    if headings is None:
        att = rpy
    else:
        hd = np.broadcast_to(np.asarray(headings, dtype=float), (*p.shape[:-1], 2))
        att = np.concatenate([rpy[..., :2], quad.wrap_angle(hd - rpy[..., 2:3])], axis=-1)
    return np.concatenate([wp1 - p, wp2 - p, x[..., quad.V], att, thrust[..., None]], axis=-1)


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
