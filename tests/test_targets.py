"""Network targets (``dataset.targets``): the plan's state at t + dt, or the commands under
which the simulator's body-rate loop replays the plan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad
from paperlib.dataset.pairs import (
    command_targets,
    make_pairs,
    mean_thrust,
    replay_sim,
    replay_window,
    states_at,
)
from paperlib.planning import Task, Trajectory
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.sim import rate_loop_reach, simulate

P = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
PP = P.planner.model_copy(update={"codegen": False, "nodes_min": 30, "nodes_max": 30})
VEH = P.vehicle.to_vehicle()
DT = P.sim.control_period_s
SIM0 = P.sim.model_copy(update={"delay_s": 0.0})
TASK = Task([0.0, 0.0, 1.0], [[2.5, 1.5, 1.5], [4.0, -1.0, 1.0]], name="targets")


@pytest.fixture(scope="module")
def plan() -> Trajectory:
    return MultiPhasePlanner(VEH, PP, P.dataset.d_tol_m).plan(TASK)


def test_rate_loop_reach_is_the_simulated_step_response() -> None:
    """About one principal axis from rest (no gyroscopic term) the share is exact."""
    reach = rate_loop_reach(P.sim)
    for axis, w_c in ((0, 2.0), (2, 0.5)):  # unsaturated: J K w_c below the torque bound
        cmd = np.r_[VEH.hover_thrust_N, np.zeros(3)]
        cmd[1 + axis] = w_c
        res = simulate(quad.hover_state([0, 0, 1]), lambda t, o, c=cmd: c[None], VEH, SIM0, DT)
        w = res.x[0, -1, quad.W]
        assert w[axis] == pytest.approx(reach[axis] * w_c, rel=1e-9)
        assert np.delete(w, axis) == pytest.approx(0.0, abs=1e-12)
    assert reach[0] > 1 - np.exp(-P.sim.rate_gain_per_s[0] * DT)  # Euler steps, not exp
    fast = P.sim.model_copy(update={"rate_gain_per_s": (400.0, 100.0, 50.0)})
    with pytest.raises(ValueError, match=r"rate_gain_per_s \* dt_s.*overshoots"):
        rate_loop_reach(fast)


def test_mean_thrust_is_the_integral_of_the_plan(plan: Trajectory) -> None:
    t0 = np.array([-0.005, 0.0, 0.37, plan.t[5] - 0.004, plan.t_final - 0.003, plan.t_final + 0.1])
    fine = t0[:, None] + (np.arange(2000) + 0.5) / 2000 * DT
    dense = plan.input_at(fine)[..., 0]
    dense[(fine < 0) | (fine > plan.t_final)] = VEH.hover_thrust_N
    np.testing.assert_allclose(mean_thrust(plan, t0, t0 + DT, VEH), dense.mean(1), atol=2e-3)


def test_rate_loop_targets_by_hand(plan: Trajectory) -> None:
    t = np.array([0.2, 0.55])
    got = command_targets(plan, t, VEH, DT, P.sim)
    x0, _ = states_at(plan, t, VEH)
    x1, _ = states_at(plan, t + DT, VEH)
    w = x0[:, quad.W] + (x1[:, quad.W] - x0[:, quad.W]) / rate_loop_reach(P.sim)
    np.testing.assert_allclose(got[:, :3], w, atol=1e-12)
    np.testing.assert_allclose(got[:, 3], mean_thrust(plan, t, t + DT, VEH), atol=1e-12)
    state = make_pairs(plan, VEH, DT, 0.03, 0.3)
    loop = make_pairs(plan, VEH, DT, 0.03, 0.3, P.sim)
    np.testing.assert_array_equal(loop.inputs, state.inputs)  # only the targets differ
    np.testing.assert_allclose(loop.targets[-1], [0, 0, 0, VEH.hover_thrust_N], atol=1e-12)
    Pr = P.model_copy(update={"dataset": P.dataset.model_copy(update={"targets": "rate_loop"})})
    assert replay_sim(P) is None and replay_sim(Pr) is P.sim


def replay_error(plan: Trajectory, replay, horizon_s: float = 0.3) -> np.ndarray:
    """Position error (m) after flying each window's targets open loop from the plan."""
    n = round(horizon_s / DT)
    starts = np.arange(0.0, plan.t_final - horizon_s, 0.1)
    ends = [replay_window(plan, t0, n, VEH, SIM0, replay) for t0 in starts]
    return np.array([np.linalg.norm(a[quad.P] - b[quad.P]) for a, b in ends])


def test_rate_loop_targets_replay_the_plan(plan: Trajectory) -> None:
    """The simulator under the targets, open loop for 0.3 s, stays closer to the plan."""
    e_state, e_loop = replay_error(plan, None), replay_error(plan, P.sim)
    assert len(e_state) >= 10
    assert e_loop.mean() < 0.5 * e_state.mean()
    assert e_loop.mean() < 0.01
