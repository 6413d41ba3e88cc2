"""The symmetries of the two-waypoint problem, used to multiply the training pairs by 8.

For a vehicle that is symmetric in x and y (same inertia, drag, rate and torque bounds
on both axes) the eight signed permutations ``M`` of the world x and y axes (the dihedral
group D4: four rotations by multiples of 90 deg about z and four mirrors) map every
flight onto another flight of the same duration:

    p' = M p,  v' = M v,  R' = M R M^T,  omega' = det(M) M omega,  T' = T.

``R'`` is a proper rotation for mirrors too, drag ``R D R^T v`` and the box bounds on
``omega`` and ``tau`` are unchanged, so the image of a time-optimal trajectory of a task
is a time-optimal trajectory of the transformed task (the flight box is symmetric about
its centre axis, and the network sees only relative positions). The training stage draws
one group element per pair and per epoch (``train.symmetry_augment``); the heading layout
uses the four elements that keep ZYX headings exact (:func:`group_for`).
"""

from __future__ import annotations

import numpy as np

from paperlib import quad
from paperlib.policy.layout import (
    HEADING_INPUT_NAMES,
    INPUT_NAMES,
    OUTPUT_NAMES,
    input_names,
    network_input,
)


def _group() -> np.ndarray:
    mats = []
    for swap in (False, True):
        for sx in (1.0, -1.0):
            for sy in (1.0, -1.0):
                m = np.zeros((3, 3))
                if swap:
                    m[0, 1], m[1, 0] = sx, sy
                else:
                    m[0, 0], m[1, 1] = sx, sy
                m[2, 2] = 1.0
                mats.append(m)
    return np.stack(mats)


#: (8, 3, 3) the group elements; ``GROUP[0]`` is the identity.
GROUP: np.ndarray = _group()


def check_vehicle(veh: quad.Vehicle) -> None:
    """Raise ValueError unless ``veh`` is symmetric in x and y (the group then applies)."""
    for name in ("inertia_kgm2", "drag_per_s", "omega_max_rad_s", "torque_max_Nm"):
        v = getattr(veh, name)
        if not np.isclose(v[0], v[1], rtol=1e-9, atol=0.0):
            raise ValueError(
                f"vehicle.{name} = {list(v)} differs in x and y: the x-y symmetries do not "
                "hold, set train.symmetry_augment to false"
            )


def rotmat_to_euler(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw (..., 3), ZYX, of rotation matrices (..., 3, 3) (as quad.quat_to_euler)."""
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = quad.wrap_angle(np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return np.stack([roll, pitch, yaw], axis=-1)


def transform_state(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Image of states (..., 13) under the group element ``M`` (3, 3)."""
    x = np.asarray(x, dtype=float)
    out = x.copy()
    out[..., quad.P] = x[..., quad.P] @ M.T
    out[..., quad.V] = x[..., quad.V] @ M.T
    out[..., quad.W] = np.linalg.det(M) * x[..., quad.W] @ M.T
    R = M @ quad.quat_to_rotmat(x[..., quad.Q]) @ M.T
    q = quad.euler_to_quat(rotmat_to_euler(R))
    # Keep the sign convention of the input (q and -q are the same rotation).
    s = np.sign(np.sum(q * x[..., quad.Q], axis=-1, keepdims=True) + 1e-300)
    out[..., quad.Q] = q * np.where(s == 0, 1.0, s)
    return out


def group_for(n_in: int) -> np.ndarray:
    """The elements that apply to a layout of ``n_in`` inputs (12: all 8; 14: four).

    The heading layout carries heading errors to desired ZYX headings. Only the mirrors
    of x, of y and the half turn (the diagonal elements) map ZYX yaw exactly
    (``psi' = det(M) psi``); the quarter turns and diagonal mirrors do so only for a
    level vehicle, so they are left out there.
    """
    if n_in == len(INPUT_NAMES):
        return GROUP
    if n_in == len(HEADING_INPUT_NAMES):
        return GROUP[[M[0, 1] == 0 for M in GROUP]]
    raise ValueError(f"no network input layout has {n_in} inputs")


def transform_pairs(
    inputs: np.ndarray, targets: np.ndarray, M: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Image of network pairs under ``M``: inputs (n, 12 or 14), targets (n, 4).

    The inputs are those of a vehicle at the origin with yaw 0 (they are written in its
    heading frame); that vehicle's state is transformed by :func:`transform_state` and
    written back by :func:`paperlib.policy.layout.network_input`.
    """
    heading = inputs.shape[1] == len(HEADING_INPUT_NAMES)
    names = input_names(heading)
    if not any(np.array_equal(M, G) for G in group_for(len(names))):
        raise ValueError(f"{M.tolist()} is not a symmetry of the {len(names)}-input layout")
    xi = np.asarray(inputs, dtype=np.float64)

    def col(*cols: str) -> np.ndarray:
        return xi[:, [names.index(c) for c in cols]]

    x = np.zeros((len(xi), quad.NX))
    x[:, quad.V] = col("v_hx", "v_hy", "v_z")
    rpy = np.zeros((len(xi), 3))
    rpy[:, :2] = col("roll", "pitch")
    x[:, quad.Q] = quad.euler_to_quat(rpy)
    hd = np.linalg.det(M) * col("dpsi_wp1", "dpsi_wp2") if heading else None  # mirrors flip
    wp1, wp2 = (col(f"dp_wp{j}_hx", f"dp_wp{j}_hy", f"dp_wp{j}_z") @ M.T for j in (1, 2))
    out = network_input(transform_state(x, M), col("T")[:, 0], wp1, wp2, hd)
    yo = np.array(targets, dtype=np.float64)
    w = [OUTPUT_NAMES.index(n) for n in ("omega_x", "omega_y", "omega_z")]
    yo[:, w] = np.linalg.det(M) * yo[:, w] @ M.T
    return out.astype(inputs.dtype), yo.astype(targets.dtype)


def augment(inputs: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The images of the pairs under :func:`group_for` their layout: (G, n, .); [0] is the input."""
    imgs = [transform_pairs(inputs, targets, M) for M in group_for(inputs.shape[1])]
    return np.stack([a for a, _ in imgs]), np.stack([b for _, b in imgs])
