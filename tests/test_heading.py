"""The heading stage's measures (``paperlib.evaluation.heading``) on hand-made flights."""

from __future__ import annotations

import numpy as np

from paperlib import quad
from paperlib.evaluation.heading import heading_arrows, heading_errors
from paperlib.evaluation.metrics import FlightMetrics


def _path(t: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """States (1, K, 13) at rest at the origin with the given yaw curve."""
    x = np.stack([quad.hover_state([0.0, 0.0, 1.0], float(y)) for y in yaw])
    return x[None]


def test_heading_errors_read_wp1_at_the_pass_and_the_final_one_after_the_settling() -> None:
    t = np.arange(0.0, 3.0, 0.01)
    yaw = np.where(t < 1.0, np.radians(-50.0), np.radians(179.0))  # turns at t = 1 s
    x = np.concatenate([_path(t, yaw), _path(t, yaw)])
    nan = np.full(2, np.nan)
    fm = FlightMetrics(
        tf_s=np.array([1.5, np.nan]),  # the second flight never arrives
        wp1_err_m=np.zeros(2),
        vmax_m_s=np.zeros(2),
        wp1_t_s=np.array([0.5, 0.5]),
        hover_err_m=nan,
    )
    headings = np.radians([[-60.0, -179.0], [-60.0, -179.0]])
    e1, e2 = heading_errors(t, x, fm, headings, settle_s=1.0)
    np.testing.assert_allclose(e1, [10.0, 10.0], atol=1e-9)  # -50 against -60 deg
    np.testing.assert_allclose(e2[0], 2.0, atol=1e-9)  # 179 against -179 deg: across +-180
    assert np.isnan(e2[1])
    # read 1 s after the arrival, not at it: an arrival at 0.2 s reads the yaw at 1.2 s
    fm.tf_s[0] = 0.2
    assert np.isclose(heading_errors(t, x, fm, headings, 1.0)[1][0], 2.0)
    assert np.isclose(heading_errors(t, x, fm, headings, 0.5)[1][0], 129.0)  # still at -50


def test_heading_arrows_are_horizontal_along_the_yaw_when_the_body_is_pitched() -> None:
    rng = np.random.default_rng(0)
    rpy = np.column_stack([rng.uniform(-0.8, 0.8, (20, 2)), rng.uniform(-np.pi, np.pi, 20)])
    x = np.zeros((20, 13))
    x[:, quad.Q] = quad.euler_to_quat(rpy)
    a = heading_arrows(x, 0.35)
    assert a.shape == (3, 20)
    np.testing.assert_allclose(a[2], 0.0)
    np.testing.assert_allclose(np.hypot(a[0], a[1]), 0.35)
    body_x = quad.quat_to_rotmat(x[:, quad.Q])[:, :, 0]
    assert np.abs(body_x[:, 2]).max() > 0.3  # the body x axis itself leaves the plane
    # the arrow is the body x axis seen from above (ZYX: yaw is its horizontal direction)
    cross = a[0] * body_x[:, 1] - a[1] * body_x[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)
    assert np.all(a[0] * body_x[:, 0] + a[1] * body_x[:, 1] > 0)
