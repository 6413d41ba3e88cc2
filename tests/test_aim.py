"""The aim correction (paperlib.control.aim): a net with a known aiming bias passes closer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad, sim
from paperlib.control.aim import AimedWNCNetController, AimParams
from paperlib.control.wncnet import WNCNetController
from test_transition import VEH, standin_policy

WP1, WP2, START = np.array([3.0, 0.0, 1.0]), np.array([3.0, 3.0, 1.0]), np.array([0.0, 0.0, 1.0])
BIAS = np.array([0.0, -0.4, 0.2])  #: where the biased stand-in aims, relative to wp1, m


def biased_policy(x: np.ndarray) -> np.ndarray:
    """A stand-in net flying to stop at wp1 + BIAS (the stand-in of ``test_transition``
    with both targets there; its yaw stays 0, so the heading frame is the world's)."""
    y = np.array(x, copy=True)
    y[:, 0:3] += BIAS
    y[:, 3:6] = y[:, 0:3]
    return standin_policy(y)


@pytest.fixture(scope="module")
def sp() -> config.SimParams:
    return config.load(Path(__file__).resolve().parents[1] / "params.yaml").sim


def _wp1_miss(ctrl, sp) -> float:
    res = sim.simulate(quad.hover_state(START), ctrl, VEH, sp, 3.0)
    d, _ = sim.closest_approach(res.t, res.positions, WP1)
    return float(d[0])


def test_aim_correction_cancels_most_of_a_known_bias(sp) -> None:
    plain = _wp1_miss(WNCNetController(biased_policy, VEH, WP1, WP2), sp)
    assert plain == pytest.approx(np.linalg.norm(BIAS), abs=0.1)  # the bias is the miss
    aimed = AimedWNCNetController(biased_policy, VEH, WP1, WP2, sp, AimParams(1.0, 0.5, 3.0))
    assert _wp1_miss(aimed, sp) < 0.6 * plain  # measured 0.49: the aim returns to wp1 at rest


def test_zero_gain_and_far_from_wp1_fly_the_plain_controller(sp) -> None:
    obs = np.r_[quad.hover_state(START), VEH.hover_thrust_N][None]
    obs[0, quad.V] = [3.0, 0.0, 0.0]
    plain = WNCNetController(biased_policy, VEH, WP1, WP2)(0.0, obs)
    for aim in (AimParams(0.0, 0.5, 5.0), AimParams(1.0, 0.5, 2.0)):  # 3 m from wp1
        ctrl = AimedWNCNetController(biased_policy, VEH, WP1, WP2, sp, aim)
        np.testing.assert_array_equal(ctrl(0.0, obs), plain)
        np.testing.assert_array_equal(ctrl.offset, 0.0)


def test_the_predicted_miss_is_the_flown_one_and_nan_beyond_the_horizon(sp) -> None:
    x = quad.hover_state([2.0, 0.0, 1.0])
    x[quad.V] = [3.0, 0.0, 0.0]
    obs = np.r_[x, VEH.hover_thrust_N][None]
    ctrl = AimedWNCNetController(biased_policy, VEH, WP1, WP2, sp, AimParams(1.0, 0.8, 3.0))
    miss = ctrl.predicted_miss(obs, WP1[None], WP2[None], None)[0]
    flown = sim.simulate(x, WNCNetController(biased_policy, VEH, WP1, WP2, pass_radius_m=None),
                         VEH, sp, 0.8, thrust0=VEH.hover_thrust_N)  # fmt: skip
    d, _ = sim.closest_approach(flown.t, flown.positions, WP1)
    assert np.linalg.norm(miss) == pytest.approx(d[0], abs=0.01)
    assert miss @ BIAS > 0.1 * BIAS @ BIAS  # towards the bias
    short = AimedWNCNetController(biased_policy, VEH, WP1, WP2, sp, AimParams(1.0, 0.05, 3.0))
    assert np.all(np.isnan(short.predicted_miss(obs, WP1[None], WP2[None], None)))


@pytest.mark.parametrize("bad", [dict(gain=-1.0), dict(gain=np.nan), dict(horizon_s=0.0)])
def test_bad_aim_settings_are_refused(bad) -> None:
    with pytest.raises(ValueError, match="aim"):
        AimParams(**bad)
