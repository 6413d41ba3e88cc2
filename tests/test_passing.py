"""The switch after the pass: one rule for pairs, DAgger relabels and the online controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from paperlib import config, quad
from paperlib.control.wncnet import WNCNetController
from paperlib.dagger.relabel import Visit, tail_pairs
from paperlib.planning import Task
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy import network_input
from paperlib.policy.export import NumpyPolicy
from paperlib.policy.layout import INPUT_NAMES, input_names
from paperlib.policy.network import NetConfig, WNCNet
from paperlib.policy.passing import PassTest, passed_along, slots, switch_pairs
from paperlib.policy.stage import configs, load_pairs, switch_radius
from paperlib.policy.train import load_checkpoint, save_checkpoint

P = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = P.vehicle.to_vehicle()


def test_passed_after_the_closest_approach_within_the_radius() -> None:
    d = np.array([3.0, 2.0, 1.0, 0.25, 0.05, 0.2, 1.0, 2.0])
    assert passed_along(d, 0.3).tolist() == [False] * 5 + [True] * 3
    assert not passed_along(d + 0.3, 0.3).any()  # missed by 0.35 m: still ahead
    hover = np.array([1.0, 0.1, 0.1, 0.1])  # at the closest approach, not past it
    assert not passed_along(hover, 0.3).any()
    # the approach before the first instant counts
    assert passed_along(np.array([0.5, 0.6]), 0.3, closest0=0.1).all()
    assert not passed_along(np.array([0.5, 0.6]), 0.3, closest0=0.4).any()


def test_the_online_test_is_the_rule_along_a_flight() -> None:
    rng = np.random.default_rng(0)
    d = np.abs(np.cumsum(rng.normal(0, 0.1, (50, 4)), axis=0) + np.array([0.3, 0.5, 1.0, 0.0]))
    d[10, 1] = np.nan  # a lost observation: not passed then, the approach kept
    test = PassTest(0.3)
    online = np.stack([test(row) for row in d])
    for b in range(4):
        ok = np.isfinite(d[:, b])
        expect = passed_along(d[ok, b], 0.3)
        assert online[ok, b].tolist() == expect.tolist()
        assert not online[~ok, b].any()
    assert online.any() and not online.all()


def test_slots_pair_wp1_with_wp2_in_both_layouts() -> None:
    for heading in (False, True):
        names = input_names(heading)
        first, second = slots(heading)
        assert [names[i].replace("wp1", "wp2") for i in first] == [names[i] for i in second]
    assert len(slots(True)[0]) == 4 and len(slots(False)[0]) == 3


def test_pairs_after_the_pass_take_wp2_first_in_any_row_order() -> None:
    t = np.arange(0.0, 2.0, 0.1)
    wp1, wp2 = np.array([1.0, 0.05, 1.0]), np.array([2.0, 0.0, 1.0])
    p = np.stack([t, np.zeros_like(t), np.ones_like(t)], axis=1)  # along x at 1 m/s
    x = np.zeros((len(t), 13))
    x[:, quad.P], x[:, quad.Q] = p, [1, 0, 0, 0]
    one = network_input(x, np.full(len(t), 1.0), wp1, wp2)
    two = network_input(
        x, np.full(len(t), 1.0), wp1 + np.array([0, 0.5, 0]), wp2
    )  # missed by 0.5 m
    inputs = np.vstack([one, two])
    task, ts = np.repeat([4, 9], len(t)), np.tile(t, 2)
    order = np.random.default_rng(1).permutation(len(inputs))
    out = switch_pairs(inputs[order], task[order], ts[order], 0.3, heading=False)
    back = np.empty_like(out)
    back[order] = out
    passed = np.r_[t > 1.0 + 1e-9, np.zeros(len(t), bool)]  # closest at x = 1 m, t = 1 s
    np.testing.assert_array_equal(back[passed, :3], inputs[passed, 3:6])
    np.testing.assert_array_equal(back[~passed], inputs[~passed])
    assert passed.sum() == 9


def test_load_pairs_switches_by_the_radius(tmp_path) -> None:
    t = np.arange(0.0, 1.0, 0.1)
    d1 = np.abs(t - 0.5) + 0.1  # closest 0.1 m at t = 0.5 s
    df = pd.DataFrame({"task": 3, "t_s": t})
    for i, name in enumerate(INPUT_NAMES):
        df[f"in_{name}"] = d1 if i == 0 else 0.0 if i < 3 else float(i)
    for name in ("omega_x", "omega_y", "omega_z", "T"):
        df[f"out_{name}"] = 0.0
    df.to_parquet(tmp_path / "p.parquet")
    plain, _ = load_pairs(tmp_path / "p.parquet")
    switched, _ = load_pairs(tmp_path / "p.parquet", pass_radius_m=0.3)
    after = t > 0.55
    np.testing.assert_array_equal(switched[after, :3], plain[after, 3:6])
    np.testing.assert_array_equal(switched[~after], plain[~after])
    assert load_pairs(tmp_path / "p.parquet", pass_radius_m=0.05)[0].tolist() == plain.tolist()


class Recorder:
    """A policy that records its inputs and commands hover."""

    def __init__(self, pass_radius_m: float | None) -> None:
        self.pass_radius_m = pass_radius_m
        self.seen: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(x))
        return np.tile([0.0, 0.0, 0.0, VEH.hover_thrust_N], (len(x), 1))


def _obs(px: np.ndarray) -> np.ndarray:
    obs = np.zeros((len(px), quad.NX + 1))
    obs[:, 0], obs[:, 2], obs[:, quad.Q.start], obs[:, quad.NX] = px, 1.0, 1.0, VEH.hover_thrust_N
    return obs


def test_the_controller_switches_after_the_pass_and_a_new_pair_resets_it() -> None:
    wp1, wp2 = np.array([1.0, 0.0, 1.0]), np.array([3.0, 0.0, 1.0])
    pol = Recorder(0.3)
    ctrl = WNCNetController(pol, VEH, wp1, wp2)
    xs = np.arange(0.0, 2.0, 0.1)
    for k, px in enumerate(xs):
        ctrl(k * 0.01, _obs(np.array([px])))
    seen = np.vstack(pol.seen)
    after = xs > 1.0 + 1e-9
    np.testing.assert_allclose(seen[after, :3], seen[after, 3:6])
    assert not np.isclose(seen[~after, :3], seen[~after, 3:6]).all(axis=1).any()
    ctrl.set_targets(wp1 + 0.01, wp2)  # the same pair, wp1 moving: still passed
    ctrl(1.0, _obs(np.array([2.0])))
    assert ctrl.passed.tolist() == [True]
    ctrl.set_targets(wp2, wp2 + np.array([2.0, 0.0, 0.0]))  # the next pair
    ctrl(1.0, _obs(np.array([2.0])))
    assert ctrl.passed.tolist() == [False]
    np.testing.assert_allclose(pol.seen[-1][0, :3], [1.0, 0.0, 0.0])  # wp2 - p: x ahead
    # a net trained without the switch (or no radius given) never switches
    for c in (
        WNCNetController(Recorder(None), VEH, wp1, wp2),
        WNCNetController(pol, VEH, wp1, wp2, pass_radius_m=None),
    ):
        for k, px in enumerate(xs):
            c(k * 0.01, _obs(np.array([px])))
        assert not c.passed.any()


def test_the_heading_controller_takes_the_final_heading_after_the_pass() -> None:
    wp1, wp2 = np.array([1.0, 0.0, 1.0]), np.array([3.0, 0.0, 1.0])
    pol = Recorder(0.3)
    ctrl = WNCNetController(pol, VEH, wp1, wp2, headings=np.array([0.5, -0.25]))
    for k, px in enumerate([0.5, 1.0, 1.5]):
        ctrl(k * 0.01, _obs(np.array([px])))
    before, _, after = (s[0] for s in pol.seen)
    assert before[11] == pytest.approx(0.5) and before[12] == pytest.approx(-0.25)
    assert after[11] == pytest.approx(-0.25) and after[12] == pytest.approx(-0.25)


def test_the_checkpoint_carries_the_switch(tmp_path) -> None:
    Pon = P.model_copy(update={"train": P.train.model_copy(update={"switch_after_pass": True})})
    assert switch_radius(Pon) == P.train.pass_radius_m == configs(Pon)[0].pass_radius_m
    for radius in (None, 0.3):
        save_checkpoint(
            tmp_path / "w.ckpt", WNCNet(NetConfig(hidden=(4,), pass_radius_m=radius)), {}
        )
        model, ck = load_checkpoint(tmp_path / "w.ckpt")
        assert model.cfg.pass_radius_m == radius and NumpyPolicy(model).pass_radius_m == radius
        assert ("pass_radius_m" in ck["net"]) == (radius is not None)  # old checkpoints: as before


def test_relabels_after_the_pass_take_wp2_first() -> None:
    pp = P.planner.model_copy(update={"codegen": False, "nodes_min": 20, "nodes_max": 20})
    task = Task([0.0, 0.0, 1.0], [[1.5, 0.8, 1.4], [2.5, -0.5, 1.0]], name="small")
    traj = MultiPhasePlanner(VEH, pp, P.dataset.d_tol_m).plan(task)
    dt, w1, w2 = P.sim.control_period_s, *traj.task.waypoints
    delay, h = P.dataset.delay_s, traj.wp_times[0] + 0.3  # a horizon past wp1
    x = traj.at(np.array([0.0]), VEH)[0][0]  # the plan's own start: the visit it answers
    v = Visit(0, 0.0, x, w1, w2, False, None, float(np.linalg.norm(x[quad.P] - w1)))
    plain, targets = tail_pairs(traj, v, VEH, dt, delay, h)
    xi, targets2 = tail_pairs(traj, v, VEH, dt, delay, h, pass_radius_m=0.3)
    np.testing.assert_array_equal(targets, targets2)
    d1 = np.linalg.norm(plain[:, :3], axis=1)
    after = passed_along(d1, 0.3, v.closest_m)
    assert 0 < after.sum() < len(after) and not after[0]
    np.testing.assert_allclose(xi[after, :3], plain[after, 3:6])
    np.testing.assert_array_equal(xi[~after], plain[~after])
