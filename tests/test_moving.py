"""The moving-waypoint controller (paper Table I): the net sees the waypoint's current
position, the pass's end as its second target, and the passes follow one another."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad
from paperlib.control.moving import MovingWaypointController

P = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = P.vehicle.to_vehicle()
ENDS = np.array([[-2.0, 0.0, 1.0], [2.0, 0.0, 1.0], [-2.0, 0.0, 1.0]])


def waypoint(t: float) -> np.ndarray:
    return np.array([np.cos(t), np.sin(t), 1.5])


class Spy:
    """A policy that records its inputs and commands hover."""

    def __init__(self) -> None:
        self.inputs: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.inputs.append(x.copy())
        return np.tile([0.0, 0.0, 0.0, VEH.hover_thrust_N], (len(x), 1))


def observe(p) -> np.ndarray:
    """A hover observation at ``p`` (yaw 0: the heading frame is the world frame)."""
    return np.append(quad.hover_state(np.asarray(p, dtype=float)), VEH.hover_thrust_N)[None]


def targets(spy: Spy, p) -> tuple[np.ndarray, np.ndarray]:
    """wp1 and wp2 that the last net input was made from (``dp = wp - p``)."""
    x = spy.inputs[-1][0]
    return x[0:3] + p, x[3:6] + p


def test_the_net_chases_the_waypoint_and_the_passes_follow_after_the_dwell() -> None:
    spy = Spy()
    ctrl = MovingWaypointController(spy, VEH, waypoint, ENDS, arrival_radius_m=0.2, dwell_s=0.5)
    away = np.array([0.0, -1.0, 1.2])
    for t in (0.0, 0.3, 0.6):  # in flight: waypoint(t) now, the first pass's end
        cmd = ctrl(t, observe(away))
        wp1, wp2 = targets(spy, away)
        np.testing.assert_allclose(wp1, waypoint(t), atol=1e-12)
        np.testing.assert_allclose(wp2, ENDS[1], atol=1e-12)
    np.testing.assert_allclose(cmd[0], [VEH.hover_thrust_N, 0, 0, 0])
    at_end = ENDS[1] + [0.1, 0.0, 0.0]
    for t in (1.0, 1.2, 1.4):  # arrived: the waypoint is frozen where it was, dwell
        ctrl(t, observe(at_end))
        np.testing.assert_allclose(targets(spy, at_end)[0], waypoint(0.6), atol=1e-12)
        assert ctrl.leg == 0 and not ctrl.done
    assert ctrl.arrived == [1.0]
    ctrl(1.5, observe(at_end))  # dwelt 0.5 s: the second pass, to ENDS[2]
    wp1, wp2 = targets(spy, at_end)
    assert ctrl.leg == 1 and ctrl.leg_start == [0.0, 1.5]
    np.testing.assert_allclose(wp1, waypoint(1.5), atol=1e-12)
    np.testing.assert_allclose(wp2, ENDS[2], atol=1e-12)
    home = ENDS[2] - [0.0, 0.15, 0.0]
    ctrl(2.0, observe(home))
    ctrl(2.49, observe(home))
    assert not ctrl.done
    ctrl(2.5, observe(home))
    assert ctrl.done and ctrl.arrived == [1.0, 2.0] and ctrl.leg_start == [0.0, 1.5]
    ctrl(3.0, observe(home))  # done: hover at the last end, the waypoint still frozen
    wp1, wp2 = targets(spy, home)
    np.testing.assert_allclose(wp1, waypoint(1.5), atol=1e-12)
    np.testing.assert_allclose(wp2, ENDS[2], atol=1e-12)


def test_a_lost_observation_gets_the_safe_command_and_no_arrival() -> None:
    ctrl = MovingWaypointController(Spy(), VEH, waypoint, ENDS, 0.2, 0.5)
    obs = observe(ENDS[1])
    obs[0, quad.P] = np.nan
    cmd = ctrl(0.0, obs)
    np.testing.assert_allclose(cmd[0], [VEH.hover_thrust_N, 0, 0, 0])
    assert ctrl.net.flags.tolist() == [True] and ctrl.arrived == []


@pytest.mark.parametrize("ends", [ENDS[:1], ENDS[:, :2], ENDS[0]])
def test_ends_need_two_points_in_3d(ends: np.ndarray) -> None:
    with pytest.raises(ValueError, match="ends must have shape"):
        MovingWaypointController(Spy(), VEH, waypoint, ends, 0.2, 0.5)
