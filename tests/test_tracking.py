"""Flatness-based tracking controller, flown by the repo's simulator (30 ms delay)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from paperlib import quad
from paperlib.config import TrackingParams, load
from paperlib.control.tracking import (
    DelayPredictor,
    MincoReference,
    RefSample,
    TrackingController,
    TrajectoryReference,
    acceleration,
)
from paperlib.minco import flatness
from paperlib.minco.minco import Minco
from paperlib.planning import Task, Trajectory
from paperlib.sim import simulate

P = load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = P.vehicle.to_vehicle()
SIM = P.sim
GAINS = TrackingParams(
    kp_per_s2=(8.0, 8.0, 10.0),
    kv_per_s=(4.0, 4.0, 5.0),
    k_att_per_s=(8.0, 8.0, 4.0),
    predict_delay=True,
    delay_s=SIM.delay_s,
)


@dataclass(frozen=True)
class Circle:
    """Horizontal circle of radius ``r`` (m) at ``speed`` (m/s), heading fixed at 0."""

    center: np.ndarray
    r: float
    speed: float

    def sample(self, t: float) -> RefSample:
        w = self.speed / self.r
        c, s = np.cos(w * t), np.sin(w * t)
        return RefSample(
            self.center + self.r * np.array([c, s, 0.0]),
            self.r * w * np.array([-s, c, 0.0]),
            self.r * w**2 * np.array([-c, -s, 0.0]),
            self.r * w**3 * np.array([s, -c, 0.0]),
        )

    def state(self, t: float) -> np.ndarray:
        r = self.sample(t)
        fs = flatness.flat_to_state(r.v, r.a, r.j, VEH)
        return np.concatenate([r.p, r.v, fs.q, fs.omega])


def hold(p: np.ndarray) -> MincoReference:
    head = np.zeros((3, 3))
    head[0] = p
    return MincoReference(Minco.from_waypoints(head, head, np.zeros((0, 3)), [1.0]))


def fly_circle(gains: TrackingParams, t_max: float = 6.0) -> float:
    circle = Circle(np.array([0.0, 0.0, 1.0]), 1.5, 2.0)
    ctrl = TrackingController(circle, VEH, gains, SIM.control_period_s)
    x0 = circle.state(0.0)
    fs0 = flatness.flat_to_state(circle.sample(0).v, circle.sample(0).a, circle.sample(0).j, VEH)
    res = simulate(x0, ctrl, VEH, SIM, t_max, thrust0=float(fs0.thrust))
    ref = np.stack([circle.sample(t).p for t in res.t])
    err = np.linalg.norm(res.positions[0] - ref, axis=1)
    return float(np.sqrt(np.mean(err**2)))


def test_holds_a_hover_exactly() -> None:
    p = np.array([0.5, -1.0, 1.2])
    ctrl = TrackingController(hold(p), VEH, GAINS, SIM.control_period_s)
    res = simulate(quad.hover_state(p), ctrl, VEH, SIM, 3.0)
    assert np.max(np.linalg.norm(res.positions[0] - p, axis=1)) < 1e-6
    np.testing.assert_allclose(res.cmd[0, :, 0], VEH.hover_thrust_N, rtol=1e-9)


def test_returns_to_the_hover_point_from_an_offset() -> None:
    p = np.array([0.0, 0.0, 1.0])
    ctrl = TrackingController(hold(p), VEH, GAINS, SIM.control_period_s)
    x0 = np.stack(
        [quad.hover_state(p + np.array([0.5, -0.3, 0.2])), quad.hover_state(p - [0.4, 0, 0])]
    )
    res = simulate(x0, ctrl, VEH, SIM, 4.0)
    assert np.all(np.linalg.norm(res.positions[:, -1] - p, axis=1) < 0.01)
    assert np.max(np.linalg.norm(res.x[:, -1, quad.V], axis=1)) < 0.02


def test_follows_a_circle_within_5_cm_rms() -> None:
    """Radius 1.5 m at 2 m/s (2.7 m/s^2 centripetal), 30 ms delay compensated."""
    assert fly_circle(GAINS) < 0.05


def test_delay_compensation_helps() -> None:
    raw = fly_circle(GAINS.model_copy(update={"predict_delay": False}), t_max=4.0)
    assert fly_circle(GAINS, t_max=4.0) < raw


def test_trajectory_reference_samples_a_planned_trajectory() -> None:
    """A Trajectory built from a MINCO through the flatness map is sampled back."""
    head = np.array([[0.0, 0, 1], [0, 0, 0], [0, 0, 0]])
    tail = np.array([[2.0, 1, 1.5], [0, 0, 0], [0, 0, 0]])
    m = Minco.from_waypoints(head, tail, np.zeros((0, 3)), [2.0])
    t = np.linspace(0, 2.0, 401)
    fs = flatness.flat_to_state(m.vel(t), m.acc(t), m.jerk(t), VEH)
    x = np.concatenate([m.pos(t), m.vel(t), fs.q, fs.omega], axis=1)
    u = np.concatenate([fs.thrust[:-1, None], np.zeros((400, 3))], axis=1)
    traj = Trajectory(t, x, u, np.array([2.0]), Task(head[0], tail[:1]))
    ref = TrajectoryReference(traj, VEH)
    for tq in (0.3, 1.0, 1.7):
        r = ref.sample(tq)
        np.testing.assert_allclose(r.p, m.pos(tq), atol=1e-4)
        np.testing.assert_allclose(r.v, m.vel(tq), atol=1e-3)
        np.testing.assert_allclose(r.a, m.acc(tq), atol=2e-2)
        np.testing.assert_allclose(r.j, m.jerk(tq), atol=0.3)
        assert r.psi == pytest.approx(0.0, abs=1e-6)
    end = ref.sample(5.0)  # after the end: holds the final state, at rest
    np.testing.assert_allclose(end.p, tail[0], atol=1e-4)
    assert np.all(end.a == 0) and np.all(end.j == 0)


# ---------------------------------------------------------------- the delay predictor


def _cmd(thrust: float, rates=(0.0, 0.0, 0.0), n: int = 1) -> np.ndarray:
    return np.tile([thrust, *rates], (n, 1)).astype(float)


def test_predictor_keeps_a_hover_in_place() -> None:
    pred = DelayPredictor(VEH, 0.03, 0.01)
    x = quad.hover_state([1.0, -2.0, 1.5], yaw=0.7)[None]
    for _ in range(5):
        pred.record(_cmd(VEH.hover_thrust_N))
    np.testing.assert_allclose(pred(x), x, atol=1e-12)


def test_predictor_matches_the_closed_form_of_a_level_climb_with_drag() -> None:
    """Level, zero rates, constant thrust: ``v' = (T/m - g) e3 - D v`` in closed form."""
    delay, thrust = 0.03, 3.0
    pred = DelayPredictor(VEH, delay, 0.01)
    x = quad.hover_state([0.0, 0.0, 1.0])
    x[quad.V] = [2.0, 0.0, -1.0]
    for _ in range(3):
        pred.record(_cmd(thrust))
    d = np.asarray(VEH.drag_per_s)
    v0 = x[quad.V]
    v_inf = np.array([0.0, 0.0, (thrust / VEH.mass_kg - quad.GRAVITY) / d[2]])
    decay = np.exp(-d * delay)
    v = v_inf + (v0 - v_inf) * decay
    p = x[quad.P] + v_inf * delay + (v0 - v_inf) * (1 - decay) / d
    out = pred(x[None])[0]
    np.testing.assert_allclose(out[quad.V], v, atol=1e-9)
    np.testing.assert_allclose(out[quad.P], p, atol=1e-9)
    np.testing.assert_allclose(out[quad.Q], [1, 0, 0, 0], atol=1e-12)


def test_predictor_turns_the_attitude_by_the_commanded_rates() -> None:
    """Rates about one body axis (no gyroscopic term): the angle is rate x time."""
    pred = DelayPredictor(VEH, 0.04, 0.01)
    x = quad.hover_state([0.0, 0.0, 1.0])[None]
    pred.record(_cmd(VEH.hover_thrust_N, (0.0, 0.0, 2.0)))
    pred.record(_cmd(VEH.hover_thrust_N, (0.0, 0.0, -1.0)))
    # two hover periods before the first command (the vehicle hovered), then +2, -1 rad/s
    yaw = 0.01 * (2.0 - 1.0)
    out = pred(x)[0]
    np.testing.assert_allclose(out[quad.Q], [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)], atol=1e-10)
    np.testing.assert_allclose(out[quad.W], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(out[quad.P], x[0, quad.P], atol=1e-12)


def test_predictor_fills_the_delay_with_hover_and_returns_a_new_array() -> None:
    x = quad.hover_state([0.0, 0.0, 1.0])
    x[quad.V] = [1.0, 2.0, 0.5]
    x = x[None]
    cmd = _cmd(4.0, (1.0, -0.5, 0.3))
    short, full = DelayPredictor(VEH, 0.03, 0.01), DelayPredictor(VEH, 0.03, 0.01)
    assert np.array_equal(short(x), x)  # nothing recorded yet: the observation itself
    short.record(cmd)
    for c in (_cmd(VEH.hover_thrust_N), _cmd(VEH.hover_thrust_N), cmd):
        full.record(c)
    np.testing.assert_array_equal(short(x), full(x))
    assert not np.array_equal(short(x), x)
    out = short(x)
    out[:] = 0.0
    assert np.all(x[0, quad.V] == [1.0, 2.0, 0.5])
    off = DelayPredictor.from_params(VEH, GAINS.model_copy(update={"predict_delay": False}), 0.01)
    off.record(cmd)
    assert off.steps == 0 and off.last is None and np.array_equal(off(x), x)


@pytest.mark.parametrize("recorded", [1, 3, 5])
def test_predictor_of_one_vehicle_is_the_batch_one_bit_for_bit(recorded: int) -> None:
    """A vehicle alone (one CasADi call, ``tracking._delay_function``) is predicted as in a
    batch above ``quad.SMALL_BATCH`` (the NumPy loop), with the delay filled by hover."""
    rng = np.random.default_rng(3)
    B = quad.SMALL_BATCH + 2
    x = np.stack([quad.hover_state(rng.normal(size=3), rng.uniform(-3, 3)) for _ in range(B)])
    x[:, 3:6], x[:, 10:13] = rng.normal(size=(B, 3)), rng.normal(size=(B, 3))
    batch = DelayPredictor(VEH, 0.03, 0.01)
    cmds = [np.c_[rng.uniform(2, 20, B), rng.normal(size=(B, 3))] for _ in range(recorded)]
    for c in cmds:
        batch.record(c)
    full = batch(x)
    assert np.abs(full - x).max() > 0.01  # it predicted something
    for b in range(B):
        one = DelayPredictor(VEH, 0.03, 0.01)
        for c in cmds:
            one.record(c[b : b + 1])
        np.testing.assert_array_equal(one(x[b : b + 1])[0], full[b])


def test_acceleration_of_a_tilted_vehicle_at_rest() -> None:
    """At rest no drag: ``a = T/m z_b - g e3``; batched like the states."""
    x = quad.hover_state([0.0, 0.0, 1.0])
    x[quad.Q] = quad.euler_to_quat(np.array([0.4, 0.0, 0.0]))  # roll 0.4 rad
    thrust = 3.0
    zb = np.array([0.0, -np.sin(0.4), np.cos(0.4)])
    want = thrust / VEH.mass_kg * zb - [0.0, 0.0, quad.GRAVITY]
    np.testing.assert_allclose(acceleration(x, thrust, VEH), want, atol=1e-12)
    batch = acceleration(np.stack([x] * 6), np.full(6, thrust), VEH)
    np.testing.assert_allclose(batch, np.tile(want, (6, 1)), atol=1e-12)
