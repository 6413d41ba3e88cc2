"""Recovery of a missed pass of wp1 (paperlib.control.recovery)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad
from paperlib.control.recovery import PassRecovery
from paperlib.control.wncnet import WNCNetController
from paperlib.evaluation.metrics import fly_two_waypoint
from test_transition import standin_policy

ROOT = Path(__file__).resolve().parents[1]
P = config.load(ROOT / "params.yaml")
VEH = P.vehicle.to_vehicle()
SP = P.sim
START, WP1, WP2 = np.array([0.0, 0.0, 1.0]), np.array([2.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0])
HOLD = P.hold.model_copy(update={"enabled": True, "handover": "overshoot", "recover": True})
MISS_M = 0.8  #: the offset of :func:`missing`, m (it misses wp1 by 0.5 m)


def beside(miss_m: float):
    """The stand-in net, aiming ``miss_m`` beside wp1 (+y) while its first target is wp1
    (the two targets differ): from ``START`` shifted as much (:func:`_fly`) it flies past
    wp1 that far off, and on to wp2."""

    def policy(x: np.ndarray) -> np.ndarray:
        y = np.array(x, copy=True)
        before = np.linalg.norm(y[:, 0:3] - y[:, 3:6], axis=1) > 1e-9
        y[before, 1] += miss_m
        return standin_policy(y)

    policy.pass_radius_m = P.train.pass_radius_m  # type: ignore[attr-defined]
    return policy


missing = beside(MISS_M)


def passing(x: np.ndarray) -> np.ndarray:
    """The stand-in net with a pass test: it passes through wp1."""
    return standin_policy(x)


passing.pass_radius_m = P.train.pass_radius_m  # type: ignore[attr-defined]


def _fly(policy, hold, miss_m: float = 0.0):
    start = START + np.array([0.0, miss_m, 0.0])
    return fly_two_waypoint(
        policy, start, WP1, WP2, VEH, SP, 6.0, P.hold.check_s, hold=hold, tracking=P.tracking
    )


@pytest.mark.parametrize("exit_m_s", [0.0, 2.0])
def test_a_missed_pass_is_flown_to_wp1_and_the_net_flies_on_to_wp2(exit_m_s: float) -> None:
    """To rest at wp1 (``recover_exit_m_s`` 0) or through it towards wp2."""
    _, alone, _ = _fly(missing, HOLD.model_copy(update={"recover": False}), MISS_M)
    assert np.isfinite(alone.tf_s[0]) and alone.wp1_err_m[0] > P.train.pass_radius_m + 0.1
    hold = HOLD.model_copy(update={"recover_exit_m_s": exit_m_s})
    res, fm, ctrl = _fly(missing, hold, MISS_M)
    rec = ctrl.inner
    assert isinstance(rec, PassRecovery) and rec.n_recovered.tolist() == [1]
    assert rec.t_recover[0] > alone.wp1_t_s[0]  # after the closest approach, not before
    assert fm.wp1_err_m[0] <= HOLD.recover_done_m + 0.02
    assert fm.wp1_t_s[0] > rec.t_recover[0]
    assert fm.success(P.sim_compare.success_wp1_radius_m, P.hold.check_radius_m)[0]
    assert rec.passed[0] and not rec.active[0]
    k = np.searchsorted(res.t, fm.wp1_t_s[0])  # at wp1: at rest, or passing at exit_m_s
    assert abs(np.linalg.norm(res.x[0, k, quad.V]) - exit_m_s) < 0.5
    assert np.linalg.norm(res.x[0, -1, quad.P] - WP2) < P.hold.check_radius_m


def test_a_pass_within_the_radius_is_left_to_the_net() -> None:
    res_off, fm_off, _ = _fly(passing, HOLD.model_copy(update={"recover": False}))
    assert fm_off.wp1_err_m[0] < P.train.pass_radius_m
    res, _, ctrl = _fly(passing, HOLD)
    assert ctrl.inner.n_recovered.tolist() == [0]
    np.testing.assert_array_equal(res.cmd, res_off.cmd)


def test_an_approach_farther_than_the_miss_radius_is_not_a_miss() -> None:
    off = 2 * HOLD.recover_miss_m + 0.5
    _, fm, ctrl = _fly(beside(off), HOLD, off)
    assert fm.wp1_err_m[0] > HOLD.recover_miss_m and ctrl.inner.n_recovered.tolist() == [0]


def _obs(p, v) -> np.ndarray:
    x = quad.hover_state(np.asarray(p, dtype=float))
    x[quad.V] = v
    return np.r_[x, VEH.hover_thrust_N][None]


def test_a_recovering_vehicle_with_a_nan_observation_gets_the_safe_command() -> None:
    rec = PassRecovery(WNCNetController(missing, VEH, WP1, WP2), VEH, HOLD, P.tracking, 0.01)
    rec(0.0, _obs(WP1 + np.array([0.0, 0.5, 0.0]), [2.0, 0.0, 0.0]))  # closest approach: 0.5 m
    rec(0.01, _obs(WP1 + np.array([0.1, 0.6, 0.0]), [2.0, 0.0, 0.0]))  # receding: recovered
    assert rec.active.tolist() == [True]
    cmd = rec(0.02, np.full((1, quad.NX + 1), np.nan))
    np.testing.assert_array_equal(cmd[0], [VEH.hover_thrust_N, 0.0, 0.0, 0.0])
    assert rec.flags.tolist() == [True]


def test_recovery_needs_a_net_with_a_pass_test() -> None:
    net = WNCNetController(standin_policy, VEH, WP1, WP2)  # no pass_radius_m: no pass test
    with pytest.raises(ValueError, match="pass test"):
        PassRecovery(net, VEH, HOLD, P.tracking, 0.01)


def test_a_heading_task_turns_to_the_desired_heading_at_wp1_on_the_way() -> None:
    def hover(x: np.ndarray) -> np.ndarray:  # any layout, 14 inputs here
        return np.tile([0.0, 0.0, 0.0, VEH.hover_thrust_N], (len(x), 1))

    hover.pass_radius_m = P.train.pass_radius_m  # type: ignore[attr-defined]
    psi1 = np.radians(-60.0)
    net = WNCNetController(hover, VEH, WP1, WP2, headings=np.array([psi1, 0.0]))
    rec = PassRecovery(net, VEH, HOLD, P.tracking, 0.01)
    rec(0.0, _obs(WP1 + np.array([0.0, 0.5, 0.0]), [2.0, 0.0, 0.0]))
    rec(0.01, _obs(WP1 + np.array([0.1, 0.6, 0.0]), [2.0, 0.0, 0.0]))  # yaw 0 now
    assert rec.active.tolist() == [True]
    r = rec.ref.sample(0.01 + rec.ref.T_psi[0])
    np.testing.assert_allclose(r.psi, [psi1], atol=1e-9)  # -60 deg once the turn is done
    assert abs(rec.ref.dpsi[0] - psi1) < 1e-9
