"""Quadrotor model (paperlib.quad): backends agree, physics holds, attitude helpers invert."""

from __future__ import annotations

import numpy as np
import pytest

from paperlib import quad

VEH = quad.Vehicle(
    mass_kg=0.195,
    thrust_min_N=0.1,
    thrust_max_N=4.2,
    inertia_kgm2=(1.5e-4, 1.7e-4, 2.6e-4),  # three distinct values: gyroscopic terms matter
    drag_per_s=(0.3, 0.25, 0.1),
    omega_max_rad_s=(10.0, 10.0, 3.0),
    torque_max_Nm=(0.05, 0.05, 0.01),
)


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    x = rng.normal(size=(n, quad.NX))
    x[:, quad.Q] /= np.linalg.norm(x[:, quad.Q], axis=1, keepdims=True)
    return x


def random_inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    u = rng.uniform(VEH.u_min, VEH.u_max, size=(n, quad.NU))
    return u


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), from elementary rotations."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


# ------------------------------------------------------------------------------ dynamics


def test_casadi_equals_numpy():
    rng = np.random.default_rng(0)
    f = quad.f_casadi(VEH)
    x, u = random_states(rng, 50), random_inputs(rng, 50)
    ref = quad.f_numpy(x, u, VEH)
    got = np.stack([np.asarray(f(xi, ui)).ravel() for xi, ui in zip(x, u, strict=True)])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_rk4_casadi_equals_numpy():
    rng = np.random.default_rng(1)
    F = quad.rk4_casadi(VEH, substeps=1)
    x, u = random_states(rng, 10), random_inputs(rng, 10)
    ref = quad.rk4_numpy(x, u, 0.01, VEH)
    got = np.stack([np.asarray(F(xi, ui, 0.01)).ravel() for xi, ui in zip(x, u, strict=True)])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_dynamics_match_matrix_form():
    """Eq. (2) in matrix form with independent ingredients (rotation from Euler angles)."""
    rng = np.random.default_rng(2)
    J, D = np.diag(VEH.inertia_kgm2), np.diag(VEH.drag_per_s)
    for _ in range(20):
        rpy = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        x = np.concatenate([rng.normal(size=6), quad.euler_to_quat(rpy), rng.normal(size=3)])
        u = random_inputs(rng, 1)[0]
        R, v, w = rot_zyx(*rpy), x[quad.V], x[quad.W]
        xd = quad.f_numpy(x, u, VEH)
        np.testing.assert_allclose(xd[quad.P], v, atol=1e-14)
        acc = R @ np.array([0, 0, u[0] / VEH.mass_kg]) - [0, 0, quad.GRAVITY] - R @ D @ R.T @ v
        np.testing.assert_allclose(xd[quad.V], acc, atol=1e-12)
        wdot = np.linalg.solve(J, u[1:] - np.cross(w, J @ w))
        np.testing.assert_allclose(xd[quad.W], wdot, rtol=1e-12, atol=1e-9)
        # Body rates: R_dot = R [omega]_x (finite difference of R along q_dot).
        h = 1e-7
        R_dot = (quad.quat_to_rotmat(x[quad.Q] + h * xd[quad.Q]) - R) / h
        np.testing.assert_allclose(R_dot, R @ skew(w), atol=1e-5)


@pytest.mark.parametrize("shape", [(), (1,), (quad.SMALL_BATCH,), (2, 2), (0,)])
def test_small_batches_give_the_bits_of_the_array_path(shape):
    """A small batch (Python floats, one state at a time) equals, bit for bit, the same
    states inside a batch large enough for the NumPy array path (also through RK4), so a
    single-vehicle flight is the batch simulator's flight."""
    rng = np.random.default_rng(5)
    n = quad.SMALL_BATCH + 1
    x, u = 10.0 * random_states(rng, n), random_inputs(rng, n)
    x[:, quad.W] *= 20.0
    k = int(np.prod(shape))
    xs, us = x[:k].reshape(*shape, quad.NX), u[:k].reshape(*shape, quad.NU)
    for small, big in (
        (quad.f_numpy(xs, us, VEH), quad.f_numpy(x, u, VEH)),
        (quad.rk4_numpy(xs, us, 0.005, VEH), quad.rk4_numpy(x, u, 0.005, VEH)),
    ):
        assert small.shape == (*shape, quad.NX)
        assert np.array_equal(small.reshape(-1, quad.NX), big[:k])
    R = quad.quat_to_rotmat(xs[..., quad.Q])
    assert R.shape == (*shape, 3, 3)
    assert np.array_equal(R.reshape(-1, 3, 3), quad.quat_to_rotmat(x[:, quad.Q])[:k])
    # One input broadcast over the batch, as the hold's predictor passes it.
    one = quad.f_numpy(x[:2], u[0], VEH)
    assert np.array_equal(one, quad.f_numpy(x, np.broadcast_to(u[0], u.shape), VEH)[:2])


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, np.pi])
def test_hover_is_equilibrium(yaw):
    x = quad.hover_state([1.0, -2.0, 1.5], yaw=yaw)
    u = np.array([VEH.hover_thrust_N, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(quad.f_numpy(x, u, VEH), 0.0, atol=1e-12)
    assert VEH.hover_thrust_N == pytest.approx(0.195 * 9.81)


def test_quaternion_derivative_preserves_norm():
    rng = np.random.default_rng(3)
    x = random_states(rng, 1000)
    x[:, quad.W] *= 10.0
    xd = quad.f_numpy(x, random_inputs(rng, 1000), VEH)
    # d|q|^2/dt = 2 q . q_dot = 0 for a unit quaternion.
    np.testing.assert_allclose(np.einsum("ij,ij->i", x[:, quad.Q], xd[:, quad.Q]), 0.0, atol=1e-13)
    # ... and |q_dot| = |omega| / 2 (q_dot = q (x) [0, omega] / 2).
    np.testing.assert_allclose(
        np.linalg.norm(xd[:, quad.Q], axis=1), np.linalg.norm(x[:, quad.W], axis=1) / 2, rtol=1e-12
    )


# ------------------------------------------------------------------------------ attitude


def test_euler_quat_round_trip_random():
    rng = np.random.default_rng(4)
    n = 2000
    rpy = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    q = quad.euler_to_quat(rpy)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(quad.wrap_angle(quad.quat_to_euler(q) - rpy), 0.0, atol=1e-9)
    # q and -q are the same rotation: same angles.
    np.testing.assert_allclose(quad.wrap_angle(quad.quat_to_euler(-q) - rpy), 0.0, atol=1e-9)
    np.testing.assert_allclose(quad.quat_yaw(q), rpy[:, 2], atol=1e-9)
    # Quaternion -> Euler -> quaternion gives back +-q.
    q2 = quad.euler_to_quat(quad.quat_to_euler(q))
    sign = np.sign(np.einsum("ij,ij->i", q, q2))[:, None]
    np.testing.assert_allclose(q2 * sign, q, atol=1e-9)


def test_euler_to_quat_is_zyx():
    rng = np.random.default_rng(5)
    for rpy in rng.uniform(-3, 3, size=(20, 3)):
        np.testing.assert_allclose(
            quad.quat_to_rotmat(quad.euler_to_quat(rpy)), rot_zyx(*rpy), atol=1e-14
        )


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_gimbal_lock_preserves_rotation(pitch):
    rng = np.random.default_rng(6)
    n = 500
    rpy = np.column_stack(
        [rng.uniform(-np.pi, np.pi, n), np.full(n, pitch), rng.uniform(-np.pi, np.pi, n)]
    )
    for q in (quad.euler_to_quat(rpy), -quad.euler_to_quat(rpy)):
        e = quad.quat_to_euler(q)
        assert np.all(np.isfinite(e))
        np.testing.assert_allclose(e[:, 1], pitch, atol=1e-7)
        np.testing.assert_array_equal(e[:, 0], 0.0)  # documented choice: roll = 0 at the lock
        # Roll/yaw split is not unique, the rotation is: compare with independent matrices.
        R_back = quad.quat_to_rotmat(quad.euler_to_quat(e))
        np.testing.assert_allclose(R_back, np.stack([rot_zyx(*a) for a in rpy]), atol=1e-7)


@pytest.mark.parametrize("offset", [1e-9, 1e-7, 1e-6, 1e-5, 1e-3])
def test_near_gimbal_lock_preserves_rotation(offset):
    rng = np.random.default_rng(7)
    rpy = np.column_stack(
        [rng.uniform(-np.pi, np.pi, 200), np.full(200, np.pi / 2 - offset), rng.uniform(-3, 3, 200)]
    )
    q = quad.euler_to_quat(rpy)
    R_back = quad.quat_to_rotmat(quad.euler_to_quat(quad.quat_to_euler(q)))
    # Within ~1.4e-6 rad of the lock (|sin(pitch)| > 1 - 1e-12) quat_to_euler treats the
    # attitude as locked (roll := 0), which costs up to ~2 * offset in the rotation.
    atol = 1e-7 + 3 * offset if offset < 1.5e-6 else 1e-9
    np.testing.assert_allclose(R_back, quad.quat_to_rotmat(q), atol=atol)


@pytest.mark.parametrize("yaw", [np.pi, -np.pi, np.nextafter(np.pi, 0), 3 * np.pi])
def test_yaw_wrap(yaw):
    q = quad.euler_to_quat([0.0, 0.0, yaw])
    e = quad.quat_to_euler(q)
    np.testing.assert_allclose(e[:2], 0.0, atol=1e-15)
    assert -np.pi <= e[2] <= np.pi
    assert abs(quad.wrap_angle(e[2] - yaw)) < 1e-12
    np.testing.assert_allclose(
        quad.quat_to_rotmat(quad.euler_to_quat(e)), rot_zyx(0, 0, yaw), atol=1e-14
    )


def test_identity():
    np.testing.assert_array_equal(quad.euler_to_quat([0.0, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0])
    for q in ([1.0, 0, 0, 0], [-1.0, 0, 0, 0]):
        np.testing.assert_allclose(quad.quat_to_euler(np.array(q)), 0.0, atol=1e-15)
        np.testing.assert_array_equal(quad.quat_to_rotmat(np.array(q)), np.eye(3))
    np.testing.assert_array_equal(quad.hover_state([0, 0, 0])[quad.Q], [1.0, 0.0, 0.0, 0.0])


def test_rotmat_orthonormal():
    rng = np.random.default_rng(8)
    q = rng.normal(size=(1000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quad.quat_to_rotmat(q)
    assert R.shape == (1000, 3, 3)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)
    # R v is the Hamilton product q (0, v) q* (body to world), written out here
    v = rng.normal(size=(1000, 3))

    def hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        w1, x1, y1, z1 = a.T
        w2, x2, y2, z2 = b.T
        return np.stack(
            [
                w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            ],
            axis=1,
        )

    qv = np.column_stack([np.zeros(1000), v])
    rotated = hamilton(hamilton(q, qv), q * [1, -1, -1, -1])
    np.testing.assert_allclose(rotated[:, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, v), rotated[:, 1:], atol=1e-13)


def test_wrap_angle_range():
    rng = np.random.default_rng(9)
    a = np.concatenate(
        [
            rng.uniform(-100.0, 100.0, 10_000),
            [k * np.pi for k in range(-7, 8)],
            [np.nextafter(k * np.pi, s) for k in range(-7, 8) for s in (-np.inf, np.inf)],
        ]
    )
    w = quad.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    turns = (a - w) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    assert quad.wrap_angle(np.pi) == -np.pi
    assert quad.wrap_angle(-np.pi) == -np.pi
    assert quad.wrap_angle(0.5) == 0.5
    assert quad.wrap_angle(2 * np.pi + 0.5) == pytest.approx(0.5, abs=1e-15)


def test_check_state():
    with pytest.raises(ValueError, match="x0 contains a non-finite value"):
        quad.check_state(np.full(13, np.nan), "x0")
    with pytest.raises(ValueError, match="last dimension 13"):
        quad.check_state(np.zeros(12))
