"""Waypoint-switching logic: the turn classifier and the stop-and-go baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import quad
from paperlib.control.tracking import acceleration
from paperlib.control.transition import (
    RETRY_EXCESS,
    StopAndGoController,
    TransitionController,
    Turn,
    by_speed,
    classify_track,
    classify_turn,
    exit_reach,
    guess_durations,
    plan_segment,
    predict_exit,
    segment_params,
)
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


def test_stop_and_go_passes_a_near_miss_and_leaves_a_stall() -> None:
    wps = np.array([[1.0, 0, 1], [2.0, 0, 1], [3.0, 0, 1], [4.0, 0, 1]])
    ctrl = StopAndGoController(hover_policy, VEH, wps, switch_radius_m=0.2, pass_radius_m=0.5)
    obs = obs_at([0.9, 0.4, 1], [1.1, 0.4, 1], [1.0, 0.6, 1], [1.9, 0.3, 1])
    obs[:, quad.V] = [6.0, 0.0, 0.0]  # flying on along the leg, 0.4-0.6 m off wp_0
    obs[3, quad.V] = [0.2, 0.0, 0.0]  # ... but vehicle 3 is slowing down at wp_1
    ctrl(0.0, obs)
    # 0.41 m off, not yet past wp_0 | 0.41 m off and past it | 0.6 m off | stalled at wp_1
    np.testing.assert_array_equal(ctrl.index, [0, 1, 0, 1])
    obs[3, quad.V] = [1.0, 0.0, 0.0]  # at wp_1 (now its wp_i) within 0.2 m: passed again
    obs[3, quad.P] = [2.1, 0.1, 1.0]
    ctrl(0.01, obs)
    np.testing.assert_array_equal(ctrl.index, [0, 1, 0, 2])


def test_stop_and_go_rejects_a_single_waypoint() -> None:
    with pytest.raises(ValueError, match="K >= 2"):
        StopAndGoController(hover_policy, VEH, np.zeros((1, 3)))


# --------------------------------------------------------------------------------------
# TransitionController
# --------------------------------------------------------------------------------------


def standin_policy(x: np.ndarray) -> np.ndarray:
    """Stateless stand-in for a trained net (same I/O, paper eqs. 6-7).

    PD towards ``wp1`` (with a pass-through speed along the leg) until the plane through
    ``wp1`` normal to the leg is crossed, then PD to hover at ``wp2``; the desired
    acceleration becomes thrust and body rates by aligning the body z axis. Everything is
    in the heading frame of the inputs (yaw 0 there); the yaw rate is left at zero.
    """
    dp1, dp2, v = x[:, 0:3], x[:, 3:6], x[:, 6:9]
    rpy = np.concatenate([x[:, 9:11], np.zeros((len(x), 1))], axis=1)
    leg = dp2 - dp1
    before = (np.sum(dp1 * leg, axis=1) > 0) & (np.linalg.norm(dp1, axis=1) > 0.05)
    u = leg / np.maximum(np.linalg.norm(leg, axis=1, keepdims=True), 1e-9)
    aim = np.where(before[:, None], dp1, dp2)
    vref = np.where(before[:, None], 2.0 * u, 0.0)
    a = 6.0 * aim + 4.0 * (vref - v)
    a *= np.minimum(1.0, 12.0 / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9))
    f = a + np.array([0.0, 0.0, quad.GRAVITY])
    R = quad.quat_to_rotmat(quad.euler_to_quat(rpy))
    zb = R[:, :, 2]
    zd = f / np.linalg.norm(f, axis=1, keepdims=True)
    e = np.einsum("bji,bj->bi", R, np.cross(zb, zd))
    out = np.zeros((len(x), 4))
    out[:, :2] = 12.0 * e[:, :2]
    out[:, 3] = VEH.mass_kg * np.sum(f * zb, axis=1)
    return out


@pytest.fixture(scope="module")
def params():
    from paperlib import config

    return config.load(Path(__file__).resolve().parents[1] / "params.yaml")


def _fly_transition(policy, P, wps, start, t_max):
    from paperlib import sim

    ctrl = TransitionController(
        policy, VEH, wps, P.sim, P.transition, P.minco, P.tracking, start=start
    )
    res = sim.simulate(quad.hover_state(start), ctrl, VEH, P.sim, t_max)
    return ctrl, res


def _check_flight(ctrl, res, wps, radius, v_min):
    from paperlib import sim

    t, pos = res.t, res.positions
    tf = sim.first_arrival(t, pos, wps[-1], 0.2)[0]
    assert np.isfinite(tf), "never arrived at the final waypoint"
    for w in wps[:-1]:
        d, _ = sim.closest_approach(t, pos, w)
        assert d[0] <= radius, (w, d[0])
    speed = np.linalg.norm(res.x[0, :, quad.V], axis=1)
    # Between leaving the start and the final approach it never hovers.
    t_first = sim.closest_approach(t, pos, wps[0])[1][0]
    t_last = sim.closest_approach(t, pos, wps[-2])[1][0]
    sel = (t >= t_first) & (t <= t_last)
    assert speed[sel].min() > v_min, speed[sel].min()
    assert len(ctrl.records) >= 1
    assert np.all(ctrl.tp_s > 0) and np.all(np.isfinite(ctrl.tp_s))
    return tf


def test_transition_standin_passes_every_waypoint_without_stopping(params) -> None:
    """Same-direction track, even K: net -> transition through wp_1 -> net to the stop."""
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.5, 1.2], [4.5, 0.5, 1.0], [6.0, 0.0, 1.0]])
    ctrl, res = _fly_transition(standin_policy, params, wps, np.array([0.0, 0, 1]), 6.0)
    tf = _check_flight(ctrl, res, wps, 0.3, 0.5)
    rec = ctrl.records[0]
    assert rec.via == [1] and rec.turn is Turn.SAME
    np.testing.assert_allclose(rec.minco.pos(0.0), rec.p_in)
    np.testing.assert_allclose(rec.minco.pos(rec.minco.durations[0]), wps[1], atol=1e-9)
    np.testing.assert_allclose(rec.minco.pos(rec.minco.total_time), ctrl.exits[1].p, atol=1e-9)
    assert [m for _, m, _ in ctrl.log] == ["net", "minco", "net"]
    assert tf < 4.0


class SwitchedStandin:
    """``standin_policy`` with the pass switch of a trained net (``pass_radius_m``)."""

    pass_radius_m = 0.3

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return standin_policy(x)


@pytest.mark.parametrize("kind", ["transition", "stop_and_go"])
def test_the_hold_cue_comes_only_after_the_last_pair_passes_its_first_waypoint(
    params, kind: str
) -> None:
    """``passed``, the terminal hold's cue of a track controller, is the net's own pass
    switch on the last pair: false through the track, true only after the closest approach
    to the waypoint before the stop (so the hold cannot cut a loop back to it)."""
    from paperlib import sim

    wps = np.array([[1.5, 0, 1.0], [3.0, 0.5, 1.2], [4.5, 0.5, 1.0], [6.0, 0.0, 1.0]])
    start = np.array([0.0, 0, 1])
    if kind == "transition":
        ctrl = TransitionController(
            SwitchedStandin(), VEH, wps, params.sim, params.transition, params.minco,
            params.tracking, start=start,
        )  # fmt: skip
    else:
        ctrl = StopAndGoController(SwitchedStandin(), VEH, wps, 0.2, 0.5)
    cue = []

    def flown(t: float, obs: np.ndarray) -> np.ndarray:
        cmd = ctrl(t, obs)
        cue.append(bool(ctrl.passed.any()))
        return cmd

    res = sim.simulate(quad.hover_state(start), flown, VEH, params.sim, 6.0)
    cue = np.array(cue)
    d = np.linalg.norm(res.obs[0, :, :3] - wps[-2], axis=1)  # what the net sees
    assert cue.any() and d.min() <= SwitchedStandin.pass_radius_m
    first = np.argmax(cue)
    assert first > np.argmin(d[: first + 1]) and d[first] > d[: first + 1].min()
    assert not cue[: np.argmin(d)].any()  # never before the closest approach
    plain = StopAndGoController(standin_policy, VEH, wps)  # no switch: the hold's own test
    plain(0.0, res.obs[:, 0])
    assert len(plain.passed) == 0


def test_transition_odd_track_starts_with_minco(params) -> None:
    """Odd K: the flight starts with a MINCO segment from hover through W_0."""
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.3, 1.1], [4.5, 0.0, 1.0]])
    ctrl, res = _fly_transition(standin_policy, params, wps, np.array([0.0, 0, 1]), 6.0)
    assert ctrl.records[0].via == [0] and ctrl.records[0].t_in == 0.0
    _check_flight(ctrl, res, wps, 0.45, 0.3)  # the stand-in passes wp_1 ~0.35 m off


def test_transition_real_net_if_trained(params) -> None:
    ckpt = Path(__file__).resolve().parents[1] / "models" / "wncnet.ckpt"
    if not ckpt.exists():
        pytest.skip("models/wncnet.ckpt not trained yet (dvc repro dagger)")
    from paperlib.policy.export import load_policy

    policy, _ = load_policy(ckpt.parent)
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.5, 1.2], [4.5, 0.5, 1.0], [6.0, 0.0, 1.0]])
    _, res = _fly_transition(policy, params, wps, np.array([0.0, 0, 1]), 6.0)
    # The machinery must run and measure T_p whatever the net's quality.
    assert res.x.shape[1] > 1 and np.all(np.isfinite(res.x))


def test_guess_durations_positive() -> None:
    head = np.array([[0, 0, 1.0], [2, 0, 0], [0, 0, 0]])
    tail = np.array([[2, 0, 1.0], [2, 0, 0], [0, 0, 0]])
    T = guess_durations(head, tail, np.array([[1.0, 0, 1]]))
    np.testing.assert_allclose(T, [0.6, 0.6])


def test_transition_enters_at_the_waypoint_when_the_criterion_never_comes(params) -> None:
    """A net that reaches wp_{a+1} still braking hard (|a| > a_in) enters the transition
    there instead of trying to hover (which the net does not do reliably)."""
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.0, 1.0], [1.5, 0.5, 1.0], [0.0, 0.0, 1.0]])
    tp = params.transition.model_copy(update={"opposite_by": "acceleration"})
    ctrl = TransitionController(
        standin_policy, VEH, wps, params.sim, tp, params.minco, params.tracking
    )
    assert ctrl.turns[1] is Turn.OPPOSITE
    ctrl._passed = True  # wp_0 passed
    thrust = 4.0  # tilted full thrust: |a| well above a_in
    x = quad.hover_state(wps[1] + [0.1, 0.0, 0.0])
    x[quad.Q] = quad.euler_to_quat(np.array([0.0, -0.8, 0.0]))
    assert np.linalg.norm(acceleration(x, thrust, VEH)) > params.transition.a_in_m_s2
    assert ctrl._entry_due(1.0, x[None], thrust)
    x[quad.P] = wps[1] + [-1.0, 0.0, 0.0]  # the same state 1 m before it: not yet
    assert not ctrl._entry_due(1.0, x[None], thrust)


@pytest.mark.parametrize("by", ["acceleration", "speed"])
def test_an_opposite_turn_enters_and_exits_by_the_chosen_criterion(params, by: str) -> None:
    """'opposite direction' by |a| (the paper) or by speed (``transition.opposite_by``)."""
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.0, 1.0], [1.5, 0.5, 1.0], [0.0, 0.0, 1.0]])
    # thresholds the stand-in reaches (up to 12 m/s^2, a pass speed of 2 m/s)
    tp = params.transition.model_copy(
        update={"opposite_by": by, "a_out_m_s2": 6.0, "v_out_m_s": 1.5}
    )
    ctrl = TransitionController(
        standin_policy, VEH, wps, params.sim, tp, params.minco, params.tracking
    )
    assert ctrl.turns[1] is Turn.OPPOSITE and by_speed(Turn.SAME, tp)
    ex = ctrl.exits[1]
    if by == "speed":
        assert np.linalg.norm(ex.v) > tp.v_out_m_s
    else:
        assert np.linalg.norm(ex.a) > tp.a_out_m_s2
    ctrl._passed = True
    x = quad.hover_state(wps[1] + [-1.0, 0.0, 0.0])  # 1 m before wp_1
    x[quad.V] = [tp.v_in_m_s - 0.5, 0.0, 0.0]  # slower than v_in ...
    x[quad.Q] = quad.euler_to_quat(np.array([0.0, -0.8, 0.0]))  # ... braking: |a| > a_in
    thrust = 4.0
    assert np.linalg.norm(acceleration(x, thrust, VEH)) > tp.a_in_m_s2
    assert ctrl._entry_due(1.0, x[None], thrust) == (by == "speed")


def test_longest_run_measures_the_longest_slow_stretch() -> None:
    from paperlib.evaluation.multi_waypoint import longest_run

    assert longest_run(np.array([0, 1, 1, 0, 1, 1, 1, 0], dtype=bool)) == 3
    assert longest_run(np.array([1, 1], dtype=bool)) == 2  # runs touching both ends count
    assert longest_run(np.zeros(5, dtype=bool)) == 0
    assert longest_run(np.zeros(0, dtype=bool)) == 0


def test_transition_cost_backends_fly_the_same_flight(params, monkeypatch, tmp_path) -> None:
    """compiled (the default) vs the numpy reference; compiled at construction, not in flight."""
    from paperlib.minco import symbolic

    monkeypatch.setenv("PAPERLIB_CACHE", str(tmp_path))
    symbolic.compiled.cache_clear()
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.5, 1.2], [4.5, 0.5, 1.0], [6.0, 0.0, 1.0]])
    start = np.array([0.0, 0, 1])
    try:
        flights = {}
        for backend in ("compiled", "numpy"):
            tp = params.transition.model_copy(update={"minco_backend": backend})
            P = params.model_copy(update={"transition": tp})
            flights[backend] = _fly_transition(standin_policy, P, wps, start, 6.0)
            if backend == "compiled":  # the controller compiled the two-piece cost
                assert list(tmp_path.rglob("minco_cost_2_*.so"))
    finally:
        symbolic.compiled.cache_clear()
    (cc, rc), (cn, rn) = flights["compiled"], flights["numpy"]
    assert len(cc.records) == len(cn.records) >= 1
    for a, b in zip(cc.records, cn.records, strict=True):
        assert a.t_in == b.t_in
        np.testing.assert_allclose(a.minco.durations, b.minco.durations, rtol=1e-5)
    np.testing.assert_allclose(rc.positions, rn.positions, atol=1e-4)


def test_exit_reach_takes_the_binding_rule() -> None:
    assert exit_reach(3.0) == pytest.approx(1.5)  # half the leg
    assert exit_reach(1.2) == pytest.approx(0.4)  # the net keeps its last 0.8 m
    assert exit_reach(0.9) == pytest.approx(0.18)  # a fifth of a short leg


@pytest.mark.parametrize("leg", [3.0, 1.2])
def test_exit_is_held_back_where_v_out_comes_late(params, leg: float) -> None:
    """With a ``v_out`` the rollout never reaches, ``p_out`` is the first instant at
    :func:`exit_reach` along the leg: the net is handed back before the next waypoint."""
    tp = params.transition.model_copy(update={"v_out_m_s": 50.0})
    hover_at, wp1 = np.array([0.0, 0, 1]), np.array([leg, 0, 1])
    ex = predict_exit(
        standin_policy, VEH, params.sim, hover_at, wp1, np.array([leg, 1.0, 1]), Turn.SAME, tp
    )
    d = np.linalg.norm(ex.p - hover_at)
    step = np.linalg.norm(ex.v) * params.sim.control_period_s
    assert exit_reach(leg) <= d <= exit_reach(leg) + step
    assert 0.5 < np.linalg.norm(ex.v) < tp.v_out_m_s and ex.v[0] > 0


# A head state the flower reached at ``v_out`` 5 m/s (README: transition exit): from
# ``guess_durations`` L-BFGS stops in a segment that loops for 11 s to keep its limits.
LOOP_HEAD = np.array(
    [[0.3576, 1.5905, 1.1375], [-2.8074, -1.5107, 0.273], [5.6182, 16.4778, 3.1689]]
)
LOOP_TAIL = np.array(
    [[-0.4839, 1.9017, 1.2356], [-1.0954, -3.8394, -0.3245], [-1.4607, 0.0652, -6.5553]]
)
LOOP_VIA = np.array([[-0.3558, 2.4746, 1.2]])


def _excess(info: dict, traj, rho: float) -> float:
    return info["cost"] / (rho * traj.total_time) - 1.0


def test_plan_segment_restarts_out_of_a_looping_local_minimum(params) -> None:
    from paperlib.minco import optimize_time

    veh, mp = params.vehicle.to_vehicle(), segment_params(params.minco, params.transition)
    g = guess_durations(LOOP_HEAD, LOOP_TAIL, LOOP_VIA)
    bad, info0 = optimize_time(LOOP_HEAD, LOOP_TAIL, LOOP_VIA, veh, mp, durations0=g)
    assert _excess(info0, bad, mp.rho) > RETRY_EXCESS and bad.total_time > 5.0  # the trap
    traj, info = plan_segment(LOOP_HEAD, LOOP_TAIL, LOOP_VIA, veh, mp)
    assert info["restarts"] == 1 and info["cost"] < info0["cost"]
    assert _excess(info, traj, mp.rho) < RETRY_EXCESS and traj.total_time < 2.0
    np.testing.assert_allclose(traj.pos(traj.durations[0]), LOOP_VIA[0], atol=1e-9)
    np.testing.assert_allclose(traj.pos(traj.total_time), LOOP_TAIL[0], atol=1e-9)


def test_plan_segment_keeps_a_feasible_first_solve(params) -> None:
    from paperlib.minco import optimize_time

    veh, mp = params.vehicle.to_vehicle(), segment_params(params.minco, params.transition)
    head = np.array([[0, 0, 1.0], [3, 0, 0], [0, 0, 0]])
    tail = np.array([[3, 0.5, 1.0], [3, 0, 0], [0, 0, 0]])
    via = np.array([[1.5, 0.3, 1.0]])
    ref, _ = optimize_time(head, tail, via, veh, mp, durations0=guess_durations(head, tail, via))
    traj, info = plan_segment(head, tail, via, veh, mp)
    assert info["restarts"] == 0
    np.testing.assert_allclose(traj.durations, ref.durations)
