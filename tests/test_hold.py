"""Terminal hover hold (paperlib.control.hold) and the hover error of the metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad, sim
from paperlib.control.hold import TerminalHold, _derivatives, stop_duration, stop_polynomial
from paperlib.control.tracking import RefSample, TrackingController
from paperlib.evaluation.metrics import path_metrics

ROOT = Path(__file__).resolve().parents[1]
P = config.load(ROOT / "params.yaml")
#: the radius rule of hand-over (the tests of the overshoot rule are at the end)
RADIUS = P.hold.model_copy(update={"handover": "radius"})
VEH = P.vehicle.to_vehicle()
SP = P.sim
GOAL = np.array([0.0, 0.0, 1.0])


class Point:
    """Rest at ``p``: a reference for an inner controller that flies through the goal."""

    def __init__(self, p) -> None:
        self.p = np.asarray(p, dtype=float)

    def sample(self, t: float) -> RefSample:
        z = np.zeros(3)
        return RefSample(self.p, z, z, z)


def overshooter() -> TrackingController:
    """Flies from (1.5, 0, 1) towards (-1, 0, 1), through the goal at about 3 m/s."""
    return TrackingController(Point([-1.0, 0.0, 1.0]), VEH, P.tracking, SP.control_period_s)


def test_stop_polynomial_boundary_conditions_and_derivatives() -> None:
    rng = np.random.default_rng(0)
    head = rng.normal(size=(5, 3, 3))
    goal = rng.normal(size=(5, 3))
    T = rng.uniform(0.3, 2.0, 5)
    c = stop_polynomial(head, goal, T)
    p0, v0, a0, _ = _derivatives(c, np.zeros(5))
    pT, vT, aT, _ = _derivatives(c, T)
    np.testing.assert_allclose(np.stack([p0, v0, a0], axis=1), head, atol=1e-12)
    np.testing.assert_allclose(pT, goal, atol=1e-9)
    np.testing.assert_allclose(np.stack([vT, aT]), 0.0, atol=1e-9)
    tau, h = 0.5 * T, 1e-6  # each derivative is the finite difference of the one before
    lo, hi = _derivatives(c, tau - h), _derivatives(c, tau + h)
    for k in range(3):
        np.testing.assert_allclose(
            (hi[k] - lo[k]) / (2 * h), _derivatives(c, tau)[k + 1], rtol=1e-5, atol=1e-5
        )


def test_a_polynomial_through_the_goal_ends_at_the_velocity_given() -> None:
    rng = np.random.default_rng(1)
    head, goal = rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 3))
    T, v_end = rng.uniform(0.3, 2.0, 4), rng.normal(size=(4, 3))
    c = stop_polynomial(head, goal, T, v_end)
    p0, v0, a0, _ = _derivatives(c, np.zeros(4))
    pT, vT, aT, _ = _derivatives(c, T)
    np.testing.assert_allclose(np.stack([p0, v0, a0], axis=1), head, atol=1e-12)
    np.testing.assert_allclose(pT, goal, atol=1e-9)
    np.testing.assert_allclose(vT, v_end, atol=1e-9)
    np.testing.assert_allclose(aT, 0.0, atol=1e-9)
    rest = stop_polynomial(head, goal, T, 0 * v_end)
    np.testing.assert_array_equal(rest, stop_polynomial(head, goal, T))


def test_stop_duration_is_the_shortest_within_the_thrust_bound() -> None:
    head = np.array([[[0.3, 0.0, 1.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    T = stop_duration(head, GOAL[None], VEH)[0]
    a_max = 0.8 * VEH.thrust_max_N / VEH.mass_kg

    def peak(T_: float) -> float:
        c = stop_polynomial(head, GOAL[None], np.array([T_]))
        s = np.linspace(0, T_, 201)
        a = _derivatives(c[:, None], s[None])[2][0]
        a[:, 2] += quad.GRAVITY
        return float(np.linalg.norm(a, axis=1).max())

    assert peak(T) <= a_max * 1.01
    assert peak(T - 0.05) > a_max  # one grid step shorter breaks the bound


def test_hold_stops_a_vehicle_that_would_fly_through_the_goal() -> None:
    x0 = quad.hover_state(np.array([1.5, 0.0, 1.0]))
    free = sim.simulate(x0, overshooter(), VEH, SP, 4.0)
    assert np.linalg.norm(free.x[0, -1, :3] - GOAL) > 0.9  # without the hold: ends at -1
    ctrl = TerminalHold(
        overshooter(), VEH, GOAL, np.array([1.0, 0.0, 1.0]), RADIUS, P.tracking, SP.control_period_s
    )
    res = sim.simulate(x0, ctrl, VEH, SP, 4.0)
    d = np.linalg.norm(res.x[0, :, :3] - GOAL, axis=1)
    k = int(np.searchsorted(res.t, ctrl.t_hold[0]))
    assert ctrl.held[0] and d[k] <= P.hold.radius_m + 0.05
    assert np.array_equal(res.cmd[0, : k - 5], free.cmd[0, : k - 5])  # the inner flew until then
    assert d[-1] < 0.02 and np.linalg.norm(res.x[0, -1, quad.V]) < 0.05
    assert d[k:].max() < 0.6  # it stopped, with a bounded excursion (about 3 m/s at entry)


def test_hold_waits_for_the_waypoint_before_the_goal_and_for_leaving_the_goal() -> None:
    # The 'before' waypoint is never passed and the vehicle is fast near the goal: no hold.
    x0 = quad.hover_state(np.array([1.5, 0.0, 1.0]))
    ctrl = TerminalHold(
        overshooter(), VEH, GOAL, np.array([5.0, 5.0, 1.0]), RADIUS, P.tracking, SP.control_period_s
    )
    sim.simulate(x0, ctrl, VEH, SP, 1.0)
    assert not ctrl.held[0]
    # A track that starts at its goal (the flower) is not held at the start.
    ctrl = TerminalHold(
        TrackingController(Point(GOAL), VEH, P.tracking), VEH, GOAL, GOAL, RADIUS, P.tracking, 0.01
    )
    sim.simulate(quad.hover_state(GOAL), ctrl, VEH, SP, 0.5)
    assert not ctrl.held[0]


def test_held_vehicle_with_a_nan_observation_gets_the_safe_command() -> None:
    ctrl = TerminalHold(
        overshooter(), VEH, np.stack([GOAL, GOAL]), np.stack([GOAL, GOAL]), RADIUS, P.tracking, 0.01
    )
    obs = np.concatenate(
        [np.stack([quad.hover_state(GOAL + np.array([1.2, 0, 0]))] * 2), [[1.9], [1.9]]], 1
    )
    ctrl(0.0, obs)  # far from the goal: leaves it
    obs[:, :3] = GOAL + np.array([0.1, 0.0, 0.0])
    ctrl(0.01, obs)
    assert ctrl.held.all()
    obs[1, 0] = np.nan
    cmd = ctrl(0.02, obs)
    assert np.all(np.isfinite(cmd)) and list(ctrl.flags) == [False, True]
    np.testing.assert_allclose(cmd[1], [VEH.hover_thrust_N, 0, 0, 0])


def test_hover_error_is_the_largest_distance_in_the_window_after_arrival() -> None:
    t = np.arange(0.0, 3.0, 0.01)
    x = np.zeros((1, len(t), quad.NX))
    x[..., quad.Q] = [1, 0, 0, 0]
    x[0, :, 0] = 2.0 - t  # reaches the goal (x = 0) at t = 2 and stops there
    x[0, t >= 2.0, 0] = 0.0
    x[0, t >= 2.2, 0] = 0.25  # a jump away after arriving (window 1.8-2.4 s)
    wp1, wp2 = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    fm = path_metrics(t, x, wp1, wp2, 0.2, check_s=0.6)
    assert fm.tf_s[0] == pytest.approx(1.8, abs=1e-6)
    assert fm.hover_err_m[0] == pytest.approx(0.25)
    assert fm.held(0.3)[0] and not fm.held(0.2)[0]
    assert fm.success(0.3, 0.3)[0] and not fm.success(0.3, 0.2)[0]
    # The record ends before the window does: unknown, not held.
    fm = path_metrics(t, x, wp1, wp2, 0.2, check_s=5.0)
    assert np.isnan(fm.hover_err_m[0]) and not fm.held(0.3)[0]


def test_crossing_the_goal_on_the_way_to_wp1_is_not_the_arrival() -> None:
    # Along x through the goal (x = 1) to wp1 (x = 3), then back: t_f is the return.
    t = np.arange(0.0, 4.0, 0.01)
    x = np.zeros((1, len(t), quad.NX))
    x[..., quad.Q] = [1, 0, 0, 0]
    x[0, :, 0] = np.where(t <= 1.5, 2.0 * t, 3.0 - 2.0 * (t - 1.5))
    x[0, :, 3] = np.where(t <= 1.5, 2.0, -2.0)
    wp1, wp2 = np.array([3.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    fm = path_metrics(t, x, wp1, wp2, 0.2)
    assert fm.wp1_err_m[0] == pytest.approx(0.0, abs=1e-9)
    assert fm.wp1_t_s[0] == pytest.approx(1.5, abs=1e-6)
    assert fm.tf_s[0] == pytest.approx(1.5 + 1.8 / 2.0, abs=1e-6)  # not 0.4 s, the fly-by
    assert fm.vmax_m_s[0] == pytest.approx(2.0)


def test_hold_turns_to_a_goal_heading_within_the_yaw_rate_bound() -> None:
    # Two vehicles fly through the goal at yaw 0; the hold turns them to +100 and -60 deg.
    goal_psi = np.deg2rad([100.0, -60.0])
    x0 = np.stack([quad.hover_state(np.array([1.5, 0.0, 1.0]))] * 2)
    keep = TerminalHold(
        overshooter(), VEH, GOAL, np.array([1.0, 0.0, 1.0]), RADIUS, P.tracking, 0.01
    )
    turn = TerminalHold(
        overshooter(), VEH, GOAL, np.array([1.0, 0.0, 1.0]), RADIUS, P.tracking, 0.01, goal_psi
    )
    kept, res = (sim.simulate(x0, c, VEH, SP, 4.0) for c in (keep, turn))
    yaw = quad.quat_yaw(res.x[:, -1, quad.Q])
    np.testing.assert_allclose(yaw, goal_psi, atol=np.deg2rad(1.0))
    assert np.abs(quad.quat_yaw(kept.x[:, -1, quad.Q])).max() < np.deg2rad(1.0)  # kept: 0
    d = np.linalg.norm(res.x[:, -1, :3] - GOAL, axis=1)
    assert d.max() < 0.02  # the turn does not cost the position hold
    k = int(np.searchsorted(res.t, turn.t_hold.min()))
    rate = np.abs(res.x[:, k:, quad.W][..., 2]).max()
    bound, share = VEH.omega_max_rad_s[2], P.hold.yaw_rate_share
    assert 0.8 * share * bound < rate <= bound  # peak rate: the share asked for, within the bound
    # the turn is done (within 2 deg) 0.2 s after the quintic of that peak rate ends
    end = turn.t_hold + 1.875 * np.abs(goal_psi) / (share * bound) + 0.2
    yaw_end = [quad.quat_yaw(res.x[i, np.searchsorted(res.t, end[i]), quad.Q]) for i in (0, 1)]
    np.testing.assert_allclose(yaw_end, goal_psi, atol=np.deg2rad(2.0))
    slow = RADIUS.model_copy(update={"yaw_rate_share": 0.5 * share})
    late = TerminalHold(
        overshooter(), VEH, GOAL, np.array([1.0, 0.0, 1.0]), slow, P.tracking, 0.01, goal_psi
    )
    res_slow = sim.simulate(x0, late, VEH, SP, 4.0)
    yaw_slow = [
        quad.quat_yaw(res_slow.x[i, np.searchsorted(res.t, end[i]), quad.Q]) for i in (0, 1)
    ]
    assert np.all(np.abs(quad.wrap_angle(yaw_slow - goal_psi)) > np.deg2rad(10.0))  # half as fast
    with pytest.raises(ValueError, match="headings for a batch"):
        TerminalHold(overshooter(), VEH, GOAL, GOAL, RADIUS, P.tracking, 0.01, np.zeros(3))(
            0.0, np.concatenate([x0, [[1.9], [1.9]]], axis=1)
        )


# ---- hold.handover: overshoot -------------------------------------------------------
START, WP1, WP2 = np.array([0.0, 0.0, 1.0]), np.array([2.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0])
OVERSHOOT = P.hold.model_copy(update={"enabled": True, "handover": "overshoot"})


def underdamped(x: np.ndarray) -> np.ndarray:
    """The stand-in net of ``test_transition`` with a quarter of its speed feedback: it
    overshoots the hover point by more than the hover check allows."""
    from test_transition import standin_policy

    y = np.array(x, copy=True)
    y[:, 6:9] *= 0.25
    return standin_policy(y)


def _fly(ctrl, t_max: float = 4.0):
    res = sim.simulate(quad.hover_state(START), ctrl, VEH, SP, t_max)
    fm = path_metrics(res.t, res.x, WP1, WP2, SP.arrival_radius_m, P.hold.check_s)
    return res, fm


def _overshoot_hold(policy) -> TerminalHold:
    from paperlib.control.hold import NetOvershoot
    from paperlib.control.wncnet import WNCNetController

    net = WNCNetController(policy, VEH, WP1, WP2)
    predict = NetOvershoot(policy, VEH, SP, OVERSHOOT.predict_s)
    return TerminalHold(
        net, VEH, WP2, WP1, OVERSHOOT, P.tracking, SP.control_period_s, overshoot=predict
    )


def test_overshoot_handover_holds_the_hover_a_net_loses() -> None:
    from paperlib.control.wncnet import WNCNetController

    _, alone = _fly(WNCNetController(underdamped, VEH, WP1, WP2))
    assert alone.hover_err_m[0] > P.hold.check_radius_m + 0.1  # the net alone loses it
    ctrl = _overshoot_hold(underdamped)
    res, fm = _fly(ctrl)
    assert ctrl.held[0] and ctrl.t_hold[0] < fm.tf_s[0]  # taken before the arrival
    assert fm.hover_err_m[0] <= P.hold.check_radius_m
    assert np.linalg.norm(res.x[0, -1, :3] - WP2) < 0.05


def test_overshoot_handover_leaves_a_net_that_holds_alone() -> None:
    from paperlib.control.wncnet import WNCNetController
    from test_transition import standin_policy

    res_alone, alone = _fly(WNCNetController(standin_policy, VEH, WP1, WP2))
    assert alone.hover_err_m[0] <= P.hold.check_radius_m
    ctrl = _overshoot_hold(standin_policy)
    res, _ = _fly(ctrl)
    assert not ctrl.held[0]
    np.testing.assert_array_equal(res.cmd, res_alone.cmd)


def test_the_predicted_overshoot_is_the_flown_one() -> None:
    from paperlib.control.hold import NetOvershoot
    from paperlib.control.wncnet import WNCNetController

    x = quad.hover_state(np.array([3.0, 0.0, 1.0]))
    x[quad.V] = [3.0, 0.0, 0.0]
    obs = np.r_[x, VEH.hover_thrust_N][None]
    far = NetOvershoot(underdamped, VEH, SP, 1.0)(obs, WP2[None], None)[0]
    inner = WNCNetController(underdamped, VEH, WP2, WP2, pass_radius_m=None)
    flown = sim.simulate(x, inner, VEH, SP, 1.0, thrust0=VEH.hover_thrust_N)
    d = np.linalg.norm(flown.x[0, :, :3] - WP2, axis=1)
    after = np.argmax(d < SP.arrival_radius_m)
    assert far == pytest.approx(d[after:].max(), abs=1e-9) and far > 0.4
    assert NetOvershoot(underdamped, VEH, SP, 0.05)(obs, WP2[None], None)[0] == 0.0  # not there


def test_a_prediction_advanced_in_shares_gives_the_whole_ones_verdict() -> None:
    from paperlib.control.hold import NetOvershoot

    x = quad.hover_state(np.array([3.0, 0.0, 1.0]))
    x[quad.V] = [3.0, 0.0, 0.0]
    obs = np.r_[x, VEH.hover_thrust_N][None]
    predict = NetOvershoot(underdamped, VEH, SP, 1.0)
    run = predict.start(obs, WP2[None], None)
    assert run.steps == 101
    shares = [run.advance(20) for _ in range(6)]
    assert all(v is None for v in shares[:5])  # 100 of the 101 instants
    np.testing.assert_array_equal(shares[5], predict(obs, WP2[None], None))


class Counted:
    """``underdamped``, counting its calls (the net's cost in a control step)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.calls += 1
        return underdamped(x)


def test_the_overshoot_prediction_is_spread_over_predict_every_steps() -> None:
    """No control step runs more than its share of a prediction (the deploy loop's
    deadline), and the hand-over comes ``predict_every - 1`` steps after the prediction
    started (at a multiple of ``predict_every``)."""
    net, every = Counted(), OVERSHOOT.predict_every
    ctrl = _overshoot_hold(net)
    steps = round(OVERSHOOT.predict_s / SP.control_period_s) + 1
    calls = []

    def counting(t: float, obs: np.ndarray) -> np.ndarray:
        before = net.calls
        cmd = ctrl(t, obs)
        calls.append(net.calls - before)
        return cmd

    sim.simulate(quad.hover_state(START), counting, VEH, SP, 4.0)
    assert ctrl.held[0]
    assert max(calls) <= -(-steps // every) + 1  # a share and the flying net's own call
    assert max(calls) > 2  # predictions did run
    k_hold = round(ctrl.t_hold[0] / SP.control_period_s)
    assert (k_hold - (every - 1)) % every == 0
    assert sum(calls[k_hold - every + 1 : k_hold + 1]) >= steps  # one whole prediction


def test_overshoot_handover_without_a_predictor_is_refused() -> None:
    with pytest.raises(ValueError, match="overshoot"):
        TerminalHold(overshooter(), VEH, WP2, WP1, OVERSHOOT, P.tracking, SP.control_period_s)


def test_a_batch_predicts_nothing_for_a_flight_whose_window_is_over(monkeypatch) -> None:
    """``fly_two_waypoint`` retires a vehicle from the hold's predictions ``settle_s``
    after its arrival while a longer flight beside it is still predicted, and every
    metric is that of the same batch predicted to its end."""
    from paperlib.control.hold import NetOvershoot
    from paperlib.evaluation.metrics import fly_two_waypoint
    from test_transition import standin_policy

    side = np.array([0.0, 1.0, 0.0])  # the second flight: beside the first and 8 m longer
    starts = np.stack([START, START + side - [8.0, 0.0, 0.0]])
    wp1, wp2 = np.stack([WP1, WP1 + side]), np.stack([WP2, WP2 + side])
    now, started = [0.0], []  # the time of the hold's call; (time, goals) of predictions
    call, start = TerminalHold.__call__, NetOvershoot.start

    def timed(self, t, obs):
        now[0] = t
        return call(self, t, obs)

    def spied(self, obs, goal, heading):
        started.append((now[0], goal.copy()))
        return start(self, obs, goal, heading)

    monkeypatch.setattr(TerminalHold, "__call__", timed)
    monkeypatch.setattr(NetOvershoot, "start", spied)

    def fly():
        started.clear()
        _, fm, ctrl = fly_two_waypoint(
            standin_policy, starts, wp1, wp2, VEH, SP, 8.0, P.hold.check_s,
            hold=OVERSHOOT, tracking=P.tracking,
        )  # fmt: skip
        assert not ctrl.held.any()  # the stand-in holds alone: predicted to its window's end
        last = [max((t for t, g in started if np.any(np.all(g == w, axis=1))), default=-1.0)
                for w in wp2]  # fmt: skip
        return fm, last

    fm, last = fly()
    window_end = fm.tf_s + P.hold.check_s + SP.control_period_s
    assert fm.tf_s[1] > fm.tf_s[0] + 0.5
    assert last[0] <= window_end[0] and last[1] > window_end[0] + 0.3
    monkeypatch.setattr(TerminalHold, "retire", lambda self, mask: None)
    full, last_full = fly()
    assert last_full[0] > window_end[0] + 0.3  # predicted to the batch's end
    for a, b in zip(vars(fm).values(), vars(full).values(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_retire_refuses_a_mask_of_another_batch() -> None:
    ctrl = TerminalHold(overshooter(), VEH, GOAL, WP1, RADIUS, P.tracking, SP.control_period_s)
    obs = np.tile(np.r_[quad.hover_state([1.5, 0.0, 1.0]), VEH.hover_thrust_N], (2, 1))
    ctrl(0.0, obs)
    ctrl.retire(np.array([True, False]))
    assert ctrl.retired.tolist() == [True, False]
    with pytest.raises(ValueError, match="retire"):
        ctrl.retire(np.zeros(3, dtype=bool))
