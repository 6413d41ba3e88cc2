"""Waypoint-switching logic: the turn classifier and the stop-and-go baseline."""

from __future__ import annotations

import numpy as np
import pytest

from paperlib import quad
from paperlib.control.transition import StopAndGoController, Turn, classify_track, classify_turn
from paperlib.evaluation.tracks import TRACK7_WAYPOINTS

VEH = quad.Vehicle(
    0.195, 0.1, 4.2, (1.5e-4, 1.5e-4, 2.6e-4), (0.3, 0.3, 0.1), (10, 10, 3), (0.05, 0.05, 0.01)
)


@pytest.mark.parametrize(
    ("wp3", "turn"),
    [
        ([2.0, 0.0, 0.0], Turn.SAME),  # straight on
        ([1.5, 1.0, 0.0], Turn.SAME),  # 63 deg turn: still forward
        ([1.0, 1.0, 0.0], Turn.OPPOSITE),  # right angle: dot product exactly 0
        ([0.0, 0.2, 0.0], Turn.OPPOSITE),  # back almost the way it came
        ([1.0, 0.0, -1.0], Turn.OPPOSITE),  # straight down
    ],
)
def test_classify_turn_hand_made(wp3: list[float], turn: Turn) -> None:
    assert classify_turn(np.zeros(3), np.array([1.0, 0, 0]), np.array(wp3)) is turn


def test_classify_track7() -> None:
    """Paper Table II track: a zig-zag between x = +-2.5 m, so mostly 'opposite'."""
    turns = classify_track(TRACK7_WAYPOINTS)
    assert len(turns) == len(TRACK7_WAYPOINTS) - 2
    w = TRACK7_WAYPOINTS
    for i, turn in enumerate(turns):
        d = (w[i + 1] - w[i]) @ (w[i + 2] - w[i + 1])
        assert (turn is Turn.SAME) == (d > 0)


def hover_policy(x: np.ndarray) -> np.ndarray:
    """Stand-in for the net: [omega, T] = hover, whatever the input."""
    out = np.zeros((len(x), 4))
    out[:, 3] = VEH.hover_thrust_N
    return out


def obs_at(*positions: list[float]) -> np.ndarray:
    x = np.stack([quad.hover_state(p) for p in positions])
    return np.concatenate([x, np.full((len(x), 1), VEH.hover_thrust_N)], axis=1)


def test_stop_and_go_switches_after_passing_each_waypoint() -> None:
    wps = np.array([[1.0, 0, 1], [2.0, 0, 1], [3.0, 0, 1], [4.0, 0, 1]])
    ctrl = StopAndGoController(hover_policy, VEH, wps, switch_radius_m=0.2)
    ctrl(0.0, obs_at([0, 0, 1], [0, 0, 1]))
    np.testing.assert_array_equal(ctrl.index, [0, 0])
    ctrl(0.1, obs_at([0.85, 0, 1], [0.5, 0, 1]))  # vehicle 0 within 0.15 m of wp_0
    np.testing.assert_array_equal(ctrl.index, [1, 0])
    np.testing.assert_allclose(ctrl.net.wp1, [wps[1], wps[0]])
    np.testing.assert_allclose(ctrl.net.wp2, [wps[2], wps[1]])
    ctrl(0.2, obs_at([1.9, 0, 1], [1.0, 0.3, 1]))  # 0.3 m off wp_0: not passed
    np.testing.assert_array_equal(ctrl.index, [2, 0])
    for t in (0.3, 0.4):  # the last pair is kept: wp_3 is where it stops
        ctrl(t, obs_at([3.0, 0, 1], [1.0, 0.1, 1]))
    np.testing.assert_array_equal(ctrl.index, [2, 1])
    assert ctrl.switch_times == [[0.1, 0.2], [0.3]]


def test_stop_and_go_rejects_a_single_waypoint() -> None:
    with pytest.raises(ValueError, match="K >= 2"):
        StopAndGoController(hover_policy, VEH, np.zeros((1, 3)))
