"""The one definition of the WN&CNet input/output layout (paper eqs. 6-7, Sec. II-D).

Input (12): relative position of waypoint 1 and waypoint 2 to the vehicle
``dp = wp - p`` (m), velocity ``v`` (m/s), roll and pitch (rad, ZYX) and collective
thrust ``T`` (N), all observed at ``t - d``. Positions and velocity are expressed in the
*heading frame*: the world frame turned about z by the vehicle's ZYX yaw. Output (4):
commanded body rates ``omega`` (rad/s, body) and thrust ``T`` (N) at ``t + dt``. The
dataset, the training and the online controller all use these functions, so the layout
cannot drift between them.

The paper feeds world-frame ``dp``, ``v`` and roll-pitch-yaw (13 inputs). The dynamics
(paper eq. 2, drag equal in x and y) do not change when the world turns about gravity,
so the optimal command depends on the yaw only through the heading frame: written in
that frame the net is yaw-equivariant by construction. With the world-frame layout the
training hovers all start at yaw 0, and a net trained on them passed wp1 within 0.3 m on
94 % of held-out tasks from yaw 0 but on 20 % from yaw 30 deg (README: the heading
frame); every flight after the first leg of a multi-waypoint track starts at another yaw.

The heading variant (paper Sec. III-E, :data:`HEADING_INPUT_NAMES`, 14 inputs) adds the
wrapped heading error ``psi_wj - psi`` to the desired heading at each of the two
waypoints, which is invariant under the same turn.
"""

from __future__ import annotations

import numpy as np

from paperlib import quad

#: ``_hx``, ``_hy``: components along the heading frame's x and y axes.
INPUT_NAMES: tuple[str, ...] = (
    "dp_wp1_hx",
    "dp_wp1_hy",
    "dp_wp1_z",
    "dp_wp2_hx",
    "dp_wp2_hy",
    "dp_wp2_z",
    "v_hx",
    "v_hy",
    "v_z",
    "roll",
    "pitch",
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
    """Network input (..., 12), or (..., 14) with ``headings``, from observed states.

    Parameters
    ----------
    x : (..., 13) vehicle states (layout of :mod:`paperlib.quad`), observed at t - d.
    thrust : (...) collective thrust applied at that time, N.
    wp1, wp2 : (..., 3) or (3,) the waypoint to pass and the waypoint to stop at, m, world.
    headings : (..., 2) or (2,) desired headings at wp1 and wp2, rad; None for the
        plain layout.

    Returns
    -------
    (..., 12) ``[Rz(psi)^T (wp1 - p), Rz(psi)^T (wp2 - p), Rz(psi)^T v, roll, pitch, T]``
    in the order of :data:`INPUT_NAMES` (``psi`` the ZYX yaw), or with headings
    (..., 14) ``[..., roll, pitch, wrap(psi_1 - psi), wrap(psi_2 - psi), T]``
    (:data:`HEADING_INPUT_NAMES`); float64.
    """
    x = quad.check_state(x, "x")
    thrust = np.asarray(thrust, dtype=float)
    if thrust.shape != x.shape[:-1]:
        raise ValueError(
            f"thrust must have shape {x.shape[:-1]} (states' batch), got {thrust.shape}"
        )
    p = x[..., quad.P]
    rpy = quad.quat_to_euler(x[..., quad.Q])
    wp1 = np.broadcast_to(np.asarray(wp1, dtype=float), p.shape)
    wp2 = np.broadcast_to(np.asarray(wp2, dtype=float), p.shape)
    c, s = np.cos(rpy[..., 2:3]), np.sin(rpy[..., 2:3])

    def heading_frame(u: np.ndarray) -> np.ndarray:  # Rz(psi)^T u
        return np.concatenate(
            [c * u[..., :1] + s * u[..., 1:2], c * u[..., 1:2] - s * u[..., :1], u[..., 2:]],
            axis=-1,
        )

    att = rpy[..., :2]
    if headings is not None:
        hd = np.broadcast_to(np.asarray(headings, dtype=float), (*p.shape[:-1], 2))
        att = np.concatenate([att, quad.wrap_angle(hd - rpy[..., 2:3])], axis=-1)
    rel = heading_frame(np.stack([wp1 - p, wp2 - p, x[..., quad.V]]))  # one call for all three
    return np.concatenate([rel[0], rel[1], rel[2], att, thrust[..., None]], axis=-1)


def as_heading_inputs(inputs: np.ndarray) -> np.ndarray:
    """Plain-layout inputs (n, 12) as heading-layout inputs (n, 14) with zero heading errors.

    The input of a flight whose desired headings at both waypoints are the vehicle's
    current yaw: the free-heading plans keep their yaw (planner yaw-rate bound 0), so
    their pairs are also pairs of the heading net (README: Headings, free-heading pairs).
    """
    inputs = np.asarray(inputs)
    if inputs.ndim != 2 or inputs.shape[1] != N_IN:
        raise ValueError(f"plain-layout inputs must have shape (n, {N_IN}), got {inputs.shape}")
    col = {n: k for k, n in enumerate(INPUT_NAMES)}
    zero = np.zeros(len(inputs), dtype=inputs.dtype)
    return np.stack([inputs[:, col[n]] if n in col else zero for n in HEADING_INPUT_NAMES], 1)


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
