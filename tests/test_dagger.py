"""DAgger: visited states, relabelling by the planner, resumable plans, fine-tuning."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from paperlib import config, quad
from paperlib.dagger import Visit, plan_visits, relabel_visits, stored_pairs, visited_states
from paperlib.dagger.stage import visits_fingerprint
from paperlib.dataset.pairs import delay_steps, make_pairs
from paperlib.dataset.tasks import split_tasks
from paperlib.evaluation.metrics import path_metrics
from paperlib.planning import Task, Trajectory
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy import network_input
from paperlib.policy.network import NetConfig
from paperlib.policy.stage import switch_radius
from paperlib.policy.train import TrainConfig, train
from paperlib.sim import SimResult

P0 = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
PP = P0.planner.model_copy(update={"codegen": False, "nodes_min": 20, "nodes_max": 20})
P = P0.model_copy(update={"planner": PP, "dataset": P0.dataset.model_copy(update={"n_workers": 1})})
VEH = P.vehicle.to_vehicle()
DT = P.sim.control_period_s
TASK = Task([0.0, 0.0, 1.0], [[1.5, 0.8, 1.4], [2.5, -0.5, 1.0]], name="small")


@pytest.fixture(scope="module")
def optimal() -> Trajectory:
    return MultiPhasePlanner(VEH, PP, P.dataset.d_tol_m).plan(TASK)


def _visit_on(traj: Trajectory, k0: int) -> Visit:
    """The plan's state at control instant ``k0``, with its approach to wp1 so far."""
    xs = traj.at(np.arange(k0 + 1) * DT, VEH)[0]
    w1, w2 = traj.task.waypoints
    closest = float(np.linalg.norm(xs[:, quad.P] - w1, axis=1).min())
    return Visit(0, k0 * DT, xs[-1], w1, w2, k0 * DT > traj.wp_times[0], closest_m=closest)


def test_relabelled_optimal_state_gives_the_optimal_pairs(optimal: Trajectory) -> None:
    """Bellman: from a state of the optimal flight, the new pairs are that flight's pairs."""
    k0 = int(0.5 * optimal.wp_times[0] / DT)
    visit = _visit_on(optimal, k0)
    assert np.linalg.norm(visit.x[quad.V]) > 1.0 and not visit.passed
    # the paper's inputs: the horizon reaches past wp1, whose switch (train.switch_after_pass)
    # tests/test_passing.py checks on relabels
    Pp = P.model_copy(update={"train": P.train.model_copy(update={"switch_after_pass": False})})
    xi, yo, log = relabel_visits(Pp, [visit])
    h = round(P.dagger.horizon_s / DT)
    assert xi.shape == (h, 12) and yo.shape == (h, 4) and log["n_pairs"].tolist() == [h]
    assert log["status"].tolist() == ["success"]
    ref = make_pairs(optimal, VEH, DT, P.dataset.delay_s, P.dataset.hover_tail_s)
    j = k0 + delay_steps(P.dataset.delay_s, DT) + np.arange(h)  # the same controller times

    # Heading-frame vectors turn with the yaw, which drifts apart a little between the two
    # plans (the yaw is free): compare what a turn about z keeps, lengths and heights.
    def kept(a: np.ndarray) -> np.ndarray:  # (n, 6): |dp1|, dp1_z, |dp2|, dp2_z, |v|, v_z
        cols = []
        for k in (0, 3, 6):
            cols += [np.linalg.norm(a[:, k : k + 3], axis=1), a[:, k + 2]]
        return np.stack(cols, axis=1)

    new, old = kept(xi), kept(ref.inputs[j])
    dp = np.abs(new[:, :4] - old[:, :4]).max()
    dv = np.abs(new[:, 4:] - old[:, 4:]).max()
    assert dp < 0.005 and dv < 0.05, (dp, dv)  # one step off: 0.05 m and 0.2 m/s
    np.testing.assert_allclose(xi[0, :9], ref.inputs[j[0], :9], atol=1e-6)  # the visit itself
    # Body-rate targets: the rate switches fall a node apart in two discretisations, so
    # the median (one step off: about 0.5 rad/s).
    assert np.median(np.abs(yo[:, :3] - ref.targets[j, :3])) < 0.15


def test_a_state_after_wp1_is_planned_to_the_hover_alone(optimal: Trajectory) -> None:
    visit = _visit_on(optimal, int((optimal.wp_times[0] + 0.1) / DT))
    assert visit.passed and visit.planning_task().n_waypoints == 1
    xi, _, log = relabel_visits(P, [visit])
    remaining = optimal.t_final - visit.t_s
    assert log["t_final_s"].iloc[0] == pytest.approx(remaining, rel=0.03)
    ref = network_input(visit.x, np.array(0.0), visit.wp1, visit.wp2)
    assert P.train.switch_after_pass and visit.closest_m <= switch_radius(P)
    np.testing.assert_allclose(xi[0, :3], ref[3:6], atol=1e-6)  # the switch: wp2 first
    Pp = P.model_copy(update={"train": P.train.model_copy(update={"switch_after_pass": False})})
    xi_plain = relabel_visits(Pp, [visit])[0]
    np.testing.assert_allclose(xi_plain[0, :3], ref[:3], atol=1e-6)  # without it: wp1


def _straight_flight() -> tuple[SimResult, np.ndarray, np.ndarray]:
    """One vehicle along x at 2 m/s past wp1 (0.1 m off the line) to wp2."""
    t = np.arange(0, 2.5, DT)
    x = np.zeros((1, len(t), 13))
    x[0, :, 0], x[0, :, 2], x[0, :, 3] = 2.0 * t, 1.0, 2.0
    x[0, :, quad.Q] = [2.0, 0.0, 0.0, 0.0]  # not normalised
    x[0, :, quad.W] = [20.0, -20.0, 1.0]  # beyond the planner's bounds
    n = len(t)
    res = SimResult(t, x, np.zeros((1, n)), np.zeros((1, n, 4)), np.zeros((1, n, 14)))
    return res, np.array([[2.0, 0.1, 1.0]]), np.array([[4.0, 0.0, 1.0]])


def test_visited_states_until_arrival_with_the_passed_flag() -> None:
    res, wp1, wp2 = _straight_flight()
    fm = path_metrics(res.t, res.x, wp1[0], wp2[0], 0.2)
    bound = np.array([10.0, 10.0, 0.0])
    vs = visited_states(res, fm, np.array([7]), wp1, wp2, 200, 0.3, bound, seed=1, round_=0)
    t = np.array([v.t_s for v in vs])
    assert len(vs) == 200 and t.max() <= fm.tf_s[0] + 1e-9 and fm.tf_s[0] == pytest.approx(1.9)
    # passed after the closest approach (x = 2 m at t = 1 s), not on entering the 0.3 m
    # radius (t = 0.86 s): until then a plan through wp1 is the right label
    assert all(v.passed == (v.t_s > 1.0 + DT / 2) for v in vs)
    assert any(0.86 < v.t_s < 1.0 and not v.passed for v in vs)
    assert 0 < np.mean([v.passed for v in vs]) < 1
    for v in vs[:5]:
        np.testing.assert_allclose(v.x[quad.Q], [1, 0, 0, 0])
        np.testing.assert_allclose(v.x[quad.W], [10.0, -10.0, 0.0])
        assert v.task == 7 and np.array_equal(v.wp2, wp2[0])
    again = visited_states(res, fm, np.array([7]), wp1, wp2, 200, 0.3, bound, seed=1, round_=0)
    other = visited_states(res, fm, np.array([7]), wp1, wp2, 200, 0.3, bound, seed=1, round_=1)
    assert [v.t_s for v in again] == t.tolist() and [v.t_s for v in other] != t.tolist()


def test_plans_are_kept_and_reused_by_fingerprint(optimal: Trajectory, tmp_path) -> None:
    visits = [_visit_on(optimal, 10), _visit_on(optimal, 40)]
    xi, yo, log = plan_visits(P, visits, tmp_path, progress=False)
    (chunk,) = tmp_path.glob("*/chunk_*.npz")
    stamp = chunk.stat().st_mtime_ns
    xi2, yo2, log2 = plan_visits(P, visits, tmp_path, progress=False)  # nothing replanned
    assert chunk.stat().st_mtime_ns == stamp
    assert np.array_equal(xi, xi2) and np.array_equal(yo, yo2) and log.equals(log2)
    h = round(P.dagger.horizon_s / DT)
    assert log["row0"].tolist() == [0, h] and len(xi) == 2 * h
    plan_visits(P, visits[:1], tmp_path, progress=False)  # other visits: other plans
    assert not chunk.exists() and len(list(tmp_path.glob("*/chunk_*.npz"))) == 1


def test_stored_pairs_are_the_rounds_pairs_split_by_task(optimal: Trajectory, tmp_path) -> None:
    """What a finished run left under its work directory: each round's relabelled pairs,
    those of validation tasks in the validation split (as the stage trained on them)."""
    is_val = split_tasks(P.seed, P.dataset.n_tasks, P.dataset.val_fraction)
    tr_task, va_task = int(np.flatnonzero(~is_val)[0]), int(np.flatnonzero(is_val)[0])
    visits = [
        dataclasses.replace(_visit_on(optimal, 10), task=tr_task),
        dataclasses.replace(_visit_on(optimal, 40), task=va_task),
    ]
    xi, yo, log = plan_visits(P, visits, tmp_path / "round_0", progress=False)
    Pr = P.model_copy(update={"dagger": P.dagger.model_copy(update={"rounds": 1})})
    (ti, to), (vi, vo) = stored_pairs(Pr, tmp_path)
    a, n = log["row0"].to_numpy(), log["n_pairs"].to_numpy()
    assert np.array_equal(ti, xi[a[0] : a[0] + n[0]]) and np.array_equal(to, yo[: n[0]])
    assert np.array_equal(vi, xi[a[1] : a[1] + n[1]]) and np.array_equal(vo, yo[a[1] :])
    Pr2 = P.model_copy(update={"dagger": P.dagger.model_copy(update={"rounds": 2})})
    with pytest.raises(ValueError, match="round 1 must hold the plans of one set"):
        stored_pairs(Pr2, tmp_path)


def test_fine_tuning_starts_from_the_given_net() -> None:
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(512, 12)).astype(np.float32)
    yo = (xi[:, :4] * 2 + 1).astype(np.float32)
    net = NetConfig(hidden=(16,), activation="softplus")
    base = train(xi, yo, xi, yo, net, TrainConfig(epochs=3, batch_size=64), progress=False).model
    ref = {k: v.clone() for k, v in base.state_dict().items()}
    # Shifted data: fresh training would take new normalisation statistics; fine-tuning keeps
    # the init's, and with a vanishing learning rate reproduces the init exactly.
    fresh = train(xi + 5, yo, xi + 5, yo, net, TrainConfig(epochs=1, lr=1e-12), progress=False)
    assert torch.allclose(fresh.model.in_mean, base.in_mean + 5, atol=1e-4)
    tuned = train(
        xi + 5, yo, xi + 5, yo, net, TrainConfig(epochs=1, lr=1e-12), progress=False, init=base
    )
    for k, v in tuned.model.state_dict().items():
        torch.testing.assert_close(v, ref[k], atol=1e-6, rtol=0)
    assert all(torch.equal(v, ref[k]) for k, v in base.state_dict().items())  # init untouched
    with pytest.raises(ValueError, match="does not match"):
        train(xi, yo, xi, yo, NetConfig(hidden=(8,)), TrainConfig(epochs=1), False, init=base)


def test_a_heading_visit_is_planned_with_its_headings_in_the_heading_layout() -> None:
    """Bellman with headings: from a state of the optimal heading-constrained flight the
    plan takes the rest of that flight's time, and the pairs carry the heading errors."""
    from paperlib.evaluation.heading import heading_params

    Ph = heading_params(P)
    hd = np.array([0.6, -0.4])
    opt = MultiPhasePlanner(VEH, Ph.planner, Ph.dataset.d_tol_m).plan(
        dataclasses.replace(TASK, headings=hd)
    )
    k0 = int(0.5 * opt.wp_times[0] / DT)
    x0 = opt.at(np.array([k0 * DT]), VEH)[0][0]
    visit = Visit(0, k0 * DT, x0, *TASK.waypoints, passed=False, headings=hd)
    np.testing.assert_allclose(visit.planning_task().headings, hd)
    xi, yo, log = relabel_visits(Ph, [visit])
    h = round(P.dagger.horizon_s / DT)
    assert xi.shape == (h, 14) and yo.shape == (h, 4), xi.shape
    assert log["status"].tolist() == ["success"]
    assert log["t_final_s"].iloc[0] == pytest.approx(opt.t_final - visit.t_s, rel=0.03)
    yaw = quad.quat_to_euler(x0[quad.Q])[2]
    np.testing.assert_allclose(xi[0, 11:13], quad.wrap_angle(hd - yaw), atol=1e-9)
    passed = dataclasses.replace(visit, passed=True)
    np.testing.assert_allclose(passed.planning_task().headings, hd[1:])


def test_the_targets_enter_the_visits_fingerprint(optimal: Trajectory) -> None:
    """Rate-loop targets are other pairs from the same plans: their rounds are not reused."""
    visits = [_visit_on(optimal, 10)]
    Pr = P.model_copy(update={"dataset": P.dataset.model_copy(update={"targets": "rate_loop"})})
    assert visits_fingerprint(Pr, visits) != visits_fingerprint(P, visits)
    xi, yo, _ = relabel_visits(Pr, visits)
    xs, ys, _ = relabel_visits(P, visits)
    np.testing.assert_array_equal(xi, xs)  # the same plan, the same inputs
    assert np.abs(yo[:, :3] - ys[:, :3]).max() > 0.1  # other rate targets
