"""Planner tests: dynamics consistency, agreement of formulations, headings, failures."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad
from paperlib.dataset.tasks import sample_task
from paperlib.planning import PlanningError, Status, Task, TaskError, Trajectory, validate
from paperlib.planning import transcription as tr
from paperlib.planning.cpc import CPCPlanner
from paperlib.planning.multiphase import MultiPhasePlanner

PARAMS = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = PARAMS.vehicle.to_vehicle()
# Small, uncompiled NLPs keep the tests quick; the formulation is the one the pipeline uses.
PP = PARAMS.planner.model_copy(update={"codegen": False, "nodes_min": 20, "nodes_max": 20})
D_TOL = PARAMS.d_tol_m
STREAM_BENCH = 11  # the task stream of benchmarks/planner.py
TASK = Task([0.0, 0.0, 1.0], [[1.5, 0.8, 1.4], [2.5, -0.5, 1.0]], name="small")


@pytest.fixture(scope="module")
def mp() -> MultiPhasePlanner:
    return MultiPhasePlanner(VEH, PP, D_TOL)


@pytest.fixture(scope="module")
def fast(mp: MultiPhasePlanner) -> Trajectory:
    return mp.plan(TASK)


def test_reintegrated_plan_reaches_every_waypoint(fast: Trajectory) -> None:
    # Open-loop re-integration with the simulator's dynamics, 16 RK4 steps per interval.
    x = fast.x[0].copy()
    path = [x[:3]]
    for k, u in enumerate(fast.u):
        h = (fast.t[k + 1] - fast.t[k]) / 16
        for _ in range(16):
            x = quad.rk4_numpy(x, u, h, VEH)
            path.append(x[:3])
    path = np.array(path)
    assert np.linalg.norm(path - TASK.waypoints[0], axis=1).min() <= D_TOL + 0.01
    assert np.linalg.norm(path[-1] - TASK.waypoints[1]) < 0.02
    assert np.linalg.norm(x[quad.V]) < 0.05  # arrives (nearly) at rest
    assert fast.status is Status.SUCCESS and validate(fast, VEH, D_TOL, 0.02) == []


def test_plan_respects_bounds_and_is_time_optimal_shape(fast: Trajectory) -> None:
    assert np.all(fast.u >= VEH.u_min - 1e-6) and np.all(fast.u <= VEH.u_max + 1e-6)
    # A time-optimal flight saturates thrust for most of the time (bang-bang-like).
    at_max = np.mean(fast.u[:, 0] > 0.97 * VEH.thrust_max_N)
    assert at_max > 0.3
    assert 0 < fast.wp_times[0] < fast.wp_times[1] == pytest.approx(fast.t_final)


def test_rate_cost_smooths_the_rates_for_a_fraction_of_a_percent_of_time(
    fast: Trajectory,
) -> None:
    # Minimum time leaves the rates free on the singular arcs (full thrust, attitude held),
    # and IPOPT's rates zig-zag there; w * integral |omega|^2 picks the smooth profile.
    def variation(tr: Trajectory) -> float:  # total variation of omega_x, omega_y, rad/s
        return float(np.abs(np.diff(tr.x[:, quad.W][:, :2], axis=0)).sum())

    smooth = MultiPhasePlanner(VEH, PP, D_TOL, rate_cost=1e-3).plan(TASK)
    assert validate(smooth, VEH, D_TOL, 0.02) == []
    assert variation(smooth) < 0.5 * variation(fast)  # measured: 111 against 326 rad/s
    assert fast.t_final * 0.999 <= smooth.t_final <= fast.t_final * 1.01  # measured +0.45 %
    with pytest.raises(ValueError, match="rate_cost must be >= 0"):
        MultiPhasePlanner(VEH, PP, D_TOL, rate_cost=-1.0)


def test_fast_and_cpc_agree(mp: MultiPhasePlanner, fast: Trajectory) -> None:
    cpc = CPCPlanner(VEH, PP, D_TOL)
    warm = cpc.plan(TASK, warm_start=fast)
    assert warm.t_final == pytest.approx(fast.t_final, rel=0.01)
    # cold, from the straight line: the relaxation homotopy reaches the same optimum
    # (measured +0.04 %; a CPC solved directly may stop at a local optimum above it)
    cold = cpc.plan(TASK, strict=False)
    assert cold.ok, cold.status
    assert fast.t_final * 0.99 <= cold.t_final <= fast.t_final * 1.01


def test_relaxed_cpc_keeps_the_warm_start_optimum() -> None:
    # Task 10 of the planner benchmark: CPC solved directly (relax=(0,)) left the
    # multi-phase warm start and stopped 2.2 % above it; the relaxation homotopy does not.
    # The last relaxation leaves the waypoint within d_tol (checked by validation).
    P = PARAMS.planner.model_copy(update={"codegen": False})
    task = sample_task(PARAMS.seed, 10, PARAMS.box, 1.0, STREAM_BENCH)
    fast = MultiPhasePlanner(VEH, P, D_TOL).plan(task)
    warm = CPCPlanner(VEH, P, D_TOL).plan(task, warm_start=fast)
    assert [eps for eps, *_ in warm.stats["relax_stages"]] == [1e-3, 1e-5, 1e-7, 1e-9]
    assert fast.t_final <= warm.t_final * 1.001 and warm.t_final <= fast.t_final * 1.005
    assert warm.ok and validate(warm, VEH, D_TOL, 0.02) == []
    with pytest.raises(ValueError, match="the last <= 1e-6"):
        CPCPlanner(VEH, P, D_TOL, relax=(1e-3, 1e-5))


def test_vertical_climb_between_analytic_bounds() -> None:
    # No drag: a hover-to-hover climb of h metres takes at least sqrt(2h(1/a_up + 1/g))
    # (max upward acceleration, then free-fall deceleration) and at most the
    # vertical bang-bang time sqrt(2h(1/a_up + 1/a_dn)) with the thrust bounds.
    veh = dataclasses.replace(VEH, drag_per_s=(0.0, 0.0, 0.0))
    h = 1.0
    traj = MultiPhasePlanner(veh, PP, D_TOL).plan(Task([0, 0, 1.0], [[0, 0, 1.0 + h]]))
    a_up = veh.thrust_max_N / veh.mass_kg - quad.GRAVITY
    a_dn = quad.GRAVITY - veh.thrust_min_N / veh.mass_kg
    lower = np.sqrt(2 * h * (1 / a_up + 1 / quad.GRAVITY))
    upper = np.sqrt(2 * h * (1 / a_up + 1 / a_dn))
    assert lower * 0.99 <= traj.t_final <= upper * 1.02


def test_heading_option_meets_the_requested_heading() -> None:
    task = dataclasses.replace(TASK, headings=np.deg2rad([-60.0, 0.0]))
    pp = PP.model_copy(update={"yaw_rate_max_rad_s": VEH.omega_max_rad_s[2]})
    traj = MultiPhasePlanner(VEH, pp, D_TOL).plan(task)
    k1 = int(np.argmin(np.abs(traj.t - traj.wp_times[0])))
    yaw1 = quad.quat_yaw(traj.x[k1, quad.Q])
    dp = np.linalg.norm(traj.x[k1, :3] - task.waypoints[0])
    # paper eq. cpc:yaw: position and heading error share the tolerance d_tol^2
    assert dp**2 + quad.wrap_angle(yaw1 - task.headings[0]) ** 2 <= D_TOL**2 + 1e-6
    assert abs(np.rad2deg(quad.wrap_angle(quad.quat_yaw(traj.x[-1, quad.Q])))) < 0.1


def test_a_yaw_rate_cost_smooths_the_turn_and_costs_no_time() -> None:
    # The heading plans' yaw rate is free on the singular arcs (the yaw leaves the
    # translation alone) and IPOPT's zig-zags; w * integral omega_z^2 picks the smooth turn.
    task = dataclasses.replace(TASK, headings=np.deg2rad([-60.0, 0.0]))
    pp = PP.model_copy(update={"yaw_rate_max_rad_s": VEH.omega_max_rad_s[2]})

    def yaw_rate(tr: Trajectory) -> tuple[float, float]:  # total variation; integral of square
        wz = tr.x[:, quad.W][:, 2]
        return float(np.abs(np.diff(wz)).sum()), float(np.sum(wz[:-1] ** 2 * np.diff(tr.t)))

    free = MultiPhasePlanner(VEH, pp, D_TOL).plan(task)
    smooth = MultiPhasePlanner(VEH, pp, D_TOL, rate_cost=(0.0, 0.0, 1e-3)).plan(task)
    assert validate(smooth, VEH, D_TOL, 0.02) == []
    (tv_f, sq_f), (tv_s, sq_s) = yaw_rate(free), yaw_rate(smooth)
    assert tv_s < 0.7 * tv_f and sq_s < 0.8 * sq_f  # measured 6.6 against 13.6 rad/s; 4.5, 6.9
    assert free.t_final * 0.999 <= smooth.t_final <= free.t_final * 1.002  # measured +0.03 %
    k1 = int(np.argmin(np.abs(smooth.t - smooth.wp_times[0])))
    dp = np.linalg.norm(smooth.x[k1, :3] - task.waypoints[0])
    e1 = quad.wrap_angle(quad.quat_yaw(smooth.x[k1, quad.Q]) - task.headings[0])
    assert dp**2 + e1**2 <= D_TOL**2 + 1e-6  # the headings are still met
    assert abs(quad.wrap_angle(quad.quat_yaw(smooth.x[-1, quad.Q]))) < np.deg2rad(0.1)
    w = MultiPhasePlanner(VEH, pp, D_TOL, rate_cost=2e-3).rate_cost
    assert w == (2e-3, 2e-3, 2e-3)  # a single w weighs every axis
    with pytest.raises(ValueError, match="rate_cost must be >= 0"):
        MultiPhasePlanner(VEH, pp, D_TOL, rate_cost=(0.0, 0.0, -1.0))


def test_a_heading_hold_keeps_the_heading_around_the_pass() -> None:
    # Tilt couples roll and pitch into the yaw: the plan's heading sweeps past wp1, met at
    # the pass node alone. heading_hold=(1, tol) holds it at the nodes either side too.
    task = dataclasses.replace(TASK, headings=np.deg2rad([-60.0, 0.0]))
    pp = PP.model_copy(update={"yaw_rate_max_rad_s": VEH.omega_max_rad_s[2]})
    tol = np.deg2rad(5.0)

    def around(tr: Trajectory) -> float:  # largest heading error at the nodes next to wp1
        k = tr.stats["nodes"][0]
        return max(
            abs(quad.wrap_angle(quad.quat_yaw(tr.x[k + d, quad.Q]) - task.headings[0]))
            for d in (-1, 1)
        )

    free = MultiPhasePlanner(VEH, pp, D_TOL).plan(task)
    held = MultiPhasePlanner(VEH, pp, D_TOL, heading_hold=(1, tol)).plan(task)
    assert validate(held, VEH, D_TOL, 0.02) == []
    assert around(free) > 2 * tol  # measured 15.5 deg
    assert around(held) <= tol + 1e-6
    assert free.t_final <= held.t_final <= free.t_final * 1.005  # measured +0.17 %
    with pytest.raises(ValueError, match="heading_hold must be"):
        MultiPhasePlanner(VEH, pp, D_TOL, heading_hold=(1, 0.0))
    with pytest.raises(ValueError, match="heading_hold needs > 2"):
        MultiPhasePlanner(VEH, pp, D_TOL, heading_hold=(2, tol)).plan(task, nodes=(20, 2))


def test_infeasible_time_cap_fails_clearly() -> None:
    # 1 km in at most 0.5 s: IPOPT cannot converge. Its iteration cap is lowered from the
    # pipeline's 3000 so that the test takes seconds, not a minute and a half.
    mp = MultiPhasePlanner(VEH, PP.model_copy(update={"max_iter": 100}), D_TOL)
    far = Task([0, 0, 1.0], [[500.0, 0, 1.0], [1000.0, 0, 1.0]], name="far")
    with pytest.raises(
        PlanningError, match=r"far.*IPOPT 'Maximum_Iterations_Exceeded' after 100 iterations"
    ) as err:
        mp.plan(far, t_max=0.5)
    assert err.value.trajectory is not None and not err.value.trajectory.ok
    assert mp.plan(far, t_max=0.5, strict=False).status is Status.SOLVER_FAILED


def test_nan_and_out_of_box_waypoints_are_rejected() -> None:
    with pytest.raises(TaskError, match="waypoint 2 is not finite"):
        Task([0, 0, 1], [[1, 1, 1], [np.nan, 0, 1]])
    task = Task([0, 0, 1], [[1, 1, 1], [9, 0, 1]])
    with pytest.raises(TaskError, match=r"waypoint 2 .* outside the box"):
        task.check_in_box(PARAMS.box.min_m, PARAMS.box.max_m)


def test_validation_catches_a_tampered_trajectory(fast: Trajectory) -> None:
    x = fast.x.copy()
    x[len(x) // 2, 0] += 0.5  # a node that the dynamics cannot reach
    bad = dataclasses.replace(fast, x=x)
    assert any("re-integration" in p for p in validate(bad, VEH, D_TOL, 0.02))


def test_validation_catches_a_missed_waypoint_and_no_hover_end(fast: Trajectory) -> None:
    moved = Task(
        TASK.start, TASK.waypoints + np.array([[0.0, 0.5, 0.0], [0.0, 0.0, 0.0]]), name="moved"
    )
    assert any(
        "waypoint 1 missed" in p
        for p in validate(dataclasses.replace(fast, task=moved), VEH, D_TOL, 0.02)
    )
    x = fast.x.copy()
    x[-1, quad.V] = [0.5, 0.0, 0.0]  # the last node no longer at rest
    assert "does not end at rest" in validate(dataclasses.replace(fast, x=x), VEH, D_TOL, 0.02)


def test_save_load_and_resample(fast: Trajectory, tmp_path) -> None:
    fast.save(tmp_path / "t.npz")
    back = Trajectory.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.x, fast.x)
    assert back.status is fast.status and back.task.name == fast.task.name
    xs, _ = fast.at(fast.t[:-1], VEH)
    np.testing.assert_allclose(xs, fast.x[:-1], atol=1e-12)  # samples agree at node times
    ts, xr, ur = fast.resample(0.01, VEH)
    assert np.allclose(np.diff(ts), 0.01) and xr.shape == (len(ts), 13) and ur.shape == (len(ts), 4)
    # Mid-interval samples follow the dynamics from the preceding node to within RK4 error.
    mid = (fast.t[:-1] + fast.t[1:]) / 2
    x_mid, _ = fast.at(mid, VEH, substeps=1)
    x_fine, _ = fast.at(mid, VEH, substeps=32)
    assert np.abs(x_mid - x_fine)[:, :3].max() < 1e-5


@pytest.mark.parametrize("frac", [0.5, 1.4])
def test_plan_from_a_moving_state_is_the_rest_of_the_optimal_flight(
    mp: MultiPhasePlanner, fast: Trajectory, frac: float
) -> None:
    """Bellman: started from the optimal flight's own state at t0, the optimum is its tail.

    ``frac`` of the wp1 passing time: before wp1 (two waypoints left) and after it (only
    the hover at wp2 left).
    """
    t0 = frac * fast.wp_times[0]
    x0 = fast.at(np.array([t0]), VEH)[0][0]
    wps = fast.task.waypoints if t0 < fast.wp_times[0] else fast.task.waypoints[1:]
    task = Task(x0[quad.P], wps, start_state=x0, name="tail")
    assert np.linalg.norm(x0[quad.V]) > 1.0  # really moving
    tail = mp.plan(task)
    np.testing.assert_allclose(tail.x[0], x0, atol=1e-8)
    assert tail.t_final == pytest.approx(fast.t_final - t0, rel=0.02)
    assert validate(tail, VEH, D_TOL, 0.02) == []


def test_start_state_must_match_the_start_and_be_a_state() -> None:
    x0 = quad.hover_state([0.0, 0.0, 1.0])
    with pytest.raises(TaskError, match="is not start"):
        Task(np.array([1.0, 0.0, 1.0]), np.array([[2.0, 0, 1]]), start_state=x0)
    bad = x0.copy()
    bad[quad.Q] = [2.0, 0, 0, 0]
    with pytest.raises(TaskError, match="non-unit quaternion"):
        Task(np.array([0.0, 0.0, 1.0]), np.array([[2.0, 0, 1]]), start_state=bad)
    assert np.array_equal(Task(x0[quad.P], np.array([[2.0, 0, 1]])).initial_state, x0)


def test_compiled_nlp_gives_the_expanded_plan_and_is_compiled_once(tmp_path, monkeypatch) -> None:
    """``planner.codegen`` (the pipeline's default): the C-compiled NLP finds the plan of
    the SX-expanded one, its library is cached in ``PAPERLIB_CACHE`` and a fresh process
    (the in-memory table emptied) loads it without compiling again."""
    monkeypatch.setenv("PAPERLIB_CACHE", str(tmp_path))
    task = Task([0.0, 0.0, 1.0], [[0.8, 0.3, 1.1]], name="one leg")
    pp = PP.model_copy(update={"nodes_min": 10, "nodes_max": 10})
    ref = MultiPhasePlanner(VEH, pp, D_TOL).plan(task)
    cg = pp.model_copy(update={"codegen": True, "codegen_flags": "-O0"})  # compiles fastest
    built = MultiPhasePlanner(VEH, cg, D_TOL).plan(task)
    (lib,) = tr.cache_dir().glob("*.so")
    assert built.t_final == pytest.approx(ref.t_final, rel=1e-6)
    np.testing.assert_allclose(built.x, ref.x, atol=1e-5)
    monkeypatch.setattr(tr, "_MEMORY", {})
    monkeypatch.setattr(tr.subprocess, "run", lambda *a, **k: pytest.fail("compiled again"))
    again = MultiPhasePlanner(VEH, cg, D_TOL).plan(task)
    np.testing.assert_array_equal(again.x, built.x)
    assert list(tr.cache_dir().glob("*")) == [lib]  # no partial file left beside it
