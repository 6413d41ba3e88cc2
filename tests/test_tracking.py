"""Flatness-based tracking controller, flown by the repo's simulator (30 ms delay)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from paperlib import quad
from paperlib.config import TrackingParams, load
from paperlib.control.tracking import (
    MincoReference,
    RefSample,
    TrackingController,
    TrajectoryReference,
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
