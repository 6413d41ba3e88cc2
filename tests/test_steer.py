"""The heading steer of the WN&CNet controller (``yaw_gain_per_s``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad, sim
from paperlib.control.wncnet import WNCNetController
from paperlib.deploy.frames import quat_mul

P = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = P.vehicle.to_vehicle()
WZ_MAX = VEH.omega_max_rad_s[2]


def _hover_policy(x: np.ndarray) -> np.ndarray:
    """A heading-layout stand-in for a net: zero rates, hover thrust ([omega, T])."""
    assert x.shape[1] == 14
    return np.tile([0.0, 0.0, 0.0, VEH.hover_thrust_N], (len(x), 1))


@pytest.mark.parametrize("gain", [0.0, 6.0])
def test_the_steer_turns_a_hover_to_its_target_heading_in_place(gain: float) -> None:
    p = np.array([0.5, -0.3, 1.2])
    far = p + np.array([5.0, 0, 0])
    hd = np.array([1.0, 1.0])
    ctrl = WNCNetController(_hover_policy, VEH, far, p, headings=hd, yaw_gain_per_s=gain)
    res = sim.simulate(quad.hover_state(p)[None], ctrl, VEH, P.sim, 2.0)
    yaw = quad.quat_yaw(res.x[0, -1, quad.Q])
    assert yaw == pytest.approx(1.0 if gain else 0.0, abs=2e-3)
    np.testing.assert_allclose(res.x[0, :, quad.P], np.tile(p, (len(res.t), 1)), atol=1e-9)
    if gain:  # the turn starts at the bound: 1 rad at 3 rad/s takes about 1/3 s, then k e
        k = np.searchsorted(res.t, 0.2)
        assert 0.3 < quad.quat_yaw(res.x[0, k, quad.Q]) < 0.2 * WZ_MAX


def test_the_steer_command_gives_the_asked_yaw_rate_at_any_tilt() -> None:
    """The ZYX yaw of the attitude moved by the commanded body rates (quaternion kinematics)
    turns at gain x error, bounded, whatever the net's roll and pitch rates."""
    rng = np.random.default_rng(4)
    n, gain, dt = 50, 5.0, 1e-6
    rpy = np.column_stack([rng.uniform(-0.9, 0.9, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    obs = np.tile(np.concatenate([quad.hover_state([0, 0, 1]), [2.0]]), (n, 1))
    obs[:, quad.Q] = quad.euler_to_quat(rpy)
    target = rng.uniform(-np.pi, np.pi, n)
    rates = rng.uniform(-4, 4, (n, 2))
    ctrl = WNCNetController(
        lambda x: np.column_stack([rates, np.full(n, 9.0), np.full(n, 2.0)]),
        VEH,
        np.full(3, 4.0),
        np.zeros(3),
        headings=np.column_stack([target, np.zeros(n)]),
        yaw_gain_per_s=gain,
    )
    cmd = ctrl(0.0, obs)
    np.testing.assert_array_equal(cmd[:, 1:3], rates)  # roll and pitch rates untouched
    assert np.all(np.abs(cmd[:, 3]) <= WZ_MAX)
    w = np.column_stack([np.zeros(n), cmd[:, 1:]])
    q = obs[:, quad.Q]
    q2 = q + 0.5 * dt * quat_mul(q, w)
    yaw_rate = quad.wrap_angle(quad.quat_yaw(q2) - rpy[:, 2]) / dt
    want = np.clip(gain * quad.wrap_angle(target - rpy[:, 2]), -WZ_MAX, WZ_MAX)
    free = np.abs(cmd[:, 3]) < WZ_MAX - 1e-9  # not cut by the omega_z bound
    assert free.sum() > n // 2
    np.testing.assert_allclose(yaw_rate[free], want[free], atol=1e-4)


def test_without_headings_or_gain_the_net_keeps_its_yaw_rate() -> None:
    obs = np.concatenate([quad.hover_state([0, 0, 1]), [2.0]])[None]
    out = np.array([[0.1, 0.2, 0.7, 2.0]])
    plain = WNCNetController(lambda x: out, VEH, np.ones(3), np.zeros(3), yaw_gain_per_s=5.0)
    assert plain(0.0, obs)[0, 3] == 0.7  # a plain-layout net has no target heading
    with pytest.raises(ValueError, match="yaw_gain_per_s"):
        WNCNetController(lambda x: out, VEH, np.ones(3), np.zeros(3), yaw_gain_per_s=-1.0)
