"""Closed-loop simulator (paperlib.sim) against closed forms, and waypoint-pass detection."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad, sim

PARAMS = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = PARAMS.vehicle.to_vehicle()
SIM = PARAMS.sim
G = quad.GRAVITY
#: no drag, no idle thrust: free fall and constant-thrust flight have closed forms
BARE = dataclasses.replace(VEH, thrust_min_N=0.0, drag_per_s=(0.0, 0.0, 0.0))


def sim_params(**changes) -> config.SimParams:
    """The repo's sim section with ``changes`` (validated by pydantic)."""
    return config.SimParams(**{**SIM.model_dump(), **changes})


class Const:
    """Open-loop constant command, (4,) or (B, 4); records what it was given."""

    def __init__(self, cmd):
        self.cmd = np.asarray(cmd, dtype=float)
        self.seen: list[tuple[float, np.ndarray]] = []

    def __call__(self, t: float, obs: np.ndarray) -> np.ndarray:
        self.seen.append((t, obs.copy()))
        return np.broadcast_to(self.cmd, (obs.shape[0], 4)).copy()


def hover_cmd(veh: quad.Vehicle = VEH) -> Const:
    return Const([veh.hover_thrust_N, 0.0, 0.0, 0.0])


def feedback(t: float, obs: np.ndarray) -> np.ndarray:
    """Crude altitude-hold and levelling law on the delayed observation (closed loop)."""
    x = obs[:, : quad.NX]
    thrust = VEH.hover_thrust_N * (1.0 + 2.0 * (1.0 - x[:, 2]) - 1.0 * x[:, 5])
    rates = -5.0 * x[:, 7:10] * np.sign(x[:, 6:7]) - 0.5 * x[:, 10:13] + 0.3 * np.sin(3 * t)
    return np.column_stack([thrust, rates])


# ------------------------------------------------------------------------------ physics


@pytest.mark.parametrize("thrust_tau_s", [0.0, 0.05])
def test_hover_stays_put(thrust_tau_s):
    x0 = np.stack([quad.hover_state([0.0, 0.0, 1.0]), quad.hover_state([2.0, -1.0, 1.5], 1.2)])
    res = sim.simulate(x0, hover_cmd(), VEH, sim_params(thrust_tau_s=thrust_tau_s), t_max=10.0)
    K = 1001
    assert res.t.shape == (K,) and res.t[0] == 0.0 and res.t[-1] == pytest.approx(10.0)
    assert res.x.shape == (2, K, 13) and res.thrust.shape == (2, K)
    assert res.cmd.shape == (2, K, 4) and res.obs.shape == (2, K, 14)
    np.testing.assert_array_equal(res.positions, res.x[..., :3])
    assert np.abs(res.positions - x0[:, None, :3]).max() < 1e-3
    assert np.abs(res.x[..., quad.V]).max() < 1e-6 and np.abs(res.x[..., quad.W]).max() < 1e-6
    np.testing.assert_allclose(res.x[..., quad.Q], np.broadcast_to(x0[:, None, 6:10], (2, K, 4)))
    np.testing.assert_allclose(res.thrust, VEH.hover_thrust_N)


def test_free_fall():
    x0 = quad.hover_state([1.0, 2.0, 100.0])
    res = sim.simulate(x0, Const([0.0, 0.0, 0.0, 0.0]), BARE, SIM, t_max=2.0, thrust0=0.0)
    t = res.t
    np.testing.assert_allclose(res.x[0, :, 2], 100.0 - G * t**2 / 2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.x[0, :, 5], -G * t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.x[0, :, :2], [[1.0, 2.0]] * len(t), atol=1e-12)
    np.testing.assert_array_equal(res.thrust, 0.0)


def test_drag_decelerates_level_coasting_vehicle():
    veh = dataclasses.replace(VEH, drag_per_s=(0.3, 0.5, 0.1))
    # Vehicle 0 faces +x: world x is body x (d_x). Vehicle 1 has yaw pi/2: world x is
    # body -y, so R D R^T v decays with d_y.
    x0 = np.stack([quad.hover_state([0.0, 0.0, 1.0]), quad.hover_state([0.0, 0.0, 1.0], np.pi / 2)])
    x0[:, 3] = 3.0
    res = sim.simulate(x0, hover_cmd(veh), veh, SIM, t_max=3.0)
    t = res.t
    for b, d in enumerate((0.3, 0.5)):
        np.testing.assert_allclose(res.x[b, :, 3], 3.0 * np.exp(-d * t), rtol=1e-9)
        np.testing.assert_allclose(res.x[b, :, 0], 3.0 / d * (1 - np.exp(-d * t)), rtol=1e-9)
        np.testing.assert_allclose(
            res.x[b, :, [1, 2, 4, 5]], [[0], [1], [0], [0]] * np.ones_like(t), atol=1e-9
        )


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_body_rate_step_is_first_order(axis):
    dt = 1e-4  # fine step: the discrete P loop approaches the continuous one
    params = sim_params(dt_s=dt, control_period_s=1e-3)
    K_gain = SIM.rate_gain_per_s[axis]
    w_c = 0.1  # rad/s: J K w_c is far below the torque limit
    assert VEH.inertia_kgm2[axis] * K_gain * w_c < 0.2 * VEH.torque_max_Nm[axis]
    cmd = np.zeros(4)
    cmd[0], cmd[1 + axis] = VEH.hover_thrust_N, w_c
    res = sim.simulate(quad.hover_state([0, 0, 1]), Const(cmd), VEH, params, t_max=0.2)
    t, w = res.t, res.x[0, :, quad.W]
    np.testing.assert_allclose(w[:, axis] / w_c, 1 - np.exp(-K_gain * t), rtol=0, atol=2e-3)
    np.testing.assert_array_equal(np.delete(w, axis, axis=1), 0.0)
    # Attitude: rotation angle about the axis is the integral of the rate.
    q = res.x[0, :, quad.Q]
    angle = 2 * np.arctan2(q[:, 1 + axis], q[:, 0])
    expected = w_c * (t - (1 - np.exp(-K_gain * t)) / K_gain)
    np.testing.assert_allclose(angle, expected, rtol=0, atol=2e-5)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=1e-14)


def test_thrust_lag_first_order():
    tau, T_c = 0.05, 3.0
    params = sim_params(thrust_tau_s=tau)
    res = sim.simulate(quad.hover_state([0, 0, 1]), Const([T_c, 0, 0, 0]), BARE, params, t_max=0.5)
    t, T0, m = res.t, BARE.hover_thrust_N, BARE.mass_kg
    np.testing.assert_allclose(res.thrust[0], T_c + (T0 - T_c) * np.exp(-t / tau), rtol=1e-12)
    # Level vehicle: v_z is the integral of T/m - g.
    vz = (T_c / m - G) * t + (T0 - T_c) / m * tau * (1 - np.exp(-t / tau))
    np.testing.assert_allclose(res.x[0, :, 5], vz, rtol=0, atol=1e-10)


# ------------------------------------------------------------------------------ timing


def test_delay_buffer_in_control_periods():
    """delay_s = 3 control periods: obs[k] is exactly [x, T] recorded at instant k - 3."""
    params = sim_params(thrust_tau_s=0.02)
    n = round(params.delay_s / params.control_period_s)
    assert n == 3
    rng = np.random.default_rng(0)
    x0 = np.stack([quad.hover_state(rng.normal(size=3), rng.uniform(-3, 3)) for _ in range(2)])
    thrust0 = np.array([1.5, 2.5])
    seen = []

    def ctrl(t, obs):
        seen.append(obs.copy())
        return feedback(t, obs)

    res = sim.simulate(x0, ctrl, VEH, params, t_max=1.0, thrust0=thrust0)
    true_obs = np.concatenate([res.x, res.thrust[..., None]], axis=-1)
    np.testing.assert_array_equal(res.obs[:, n:], true_obs[:, :-n])
    start = np.concatenate([x0, thrust0[:, None]], axis=1)
    np.testing.assert_array_equal(res.obs[:, :n], np.repeat(start[:, None], n, axis=1))
    np.testing.assert_array_equal(np.stack(seen, axis=1), res.obs)
    assert np.ptp(res.thrust) > 0.1  # the thrust part of the observation is exercised


def test_delay_buffer_between_control_instants():
    """delay_s = 5 integration steps (not a whole control period): compare with a fine run."""
    cmd = Const([VEH.hover_thrust_N * 1.3, 0.4, -0.3, 0.2])
    x0 = quad.hover_state([0.0, 0.0, 1.0], 0.3)
    delayed = sim.simulate(x0, cmd, VEH, sim_params(delay_s=0.0125, thrust_tau_s=0.02), 0.5)
    fine = sim.simulate(
        x0, cmd, VEH, sim_params(delay_s=0.0, control_period_s=0.0025, thrust_tau_s=0.02), 0.5
    )
    fine_obs = np.concatenate([fine.x, fine.thrust[..., None]], axis=-1)
    np.testing.assert_array_equal(fine.obs, fine_obs)  # zero delay: the current state
    idx = np.arange(len(delayed.t)) * 4 - 5  # fine index of t_k - 12.5 ms
    expected = fine_obs[:, np.maximum(idx, 0)]
    np.testing.assert_allclose(delayed.obs, expected, rtol=0, atol=1e-12)
    assert (idx < 0).sum() == 2 and np.all(expected[:, :2] == fine_obs[:, :1])


def test_stop_and_t_max():
    x0 = np.stack([quad.hover_state([0, 0, 100.0]), quad.hover_state([0, 0, 100.5])])
    ctrl = Const([0.0, 0, 0, 0])

    def below_99(t, x):
        return x[:, 2] < 99.0

    res = sim.simulate(x0, ctrl, BARE, SIM, t_max=5.0, stop=below_99)
    # The higher vehicle is the last to cross z = 99 at sqrt(2 * 1.5 / g) = 0.553 s.
    assert res.t[-1] == pytest.approx(np.ceil(np.sqrt(3.0 / G) / 0.01) * 0.01)
    assert np.all(res.x[:, -1, 2] < 99.0) and res.x[1, -2, 2] >= 99.0
    assert len(sim.simulate(x0, ctrl, BARE, SIM, t_max=0.055).t) == 6
    assert sim.simulate(x0, ctrl, BARE, SIM, t_max=0.05).t[-1] == pytest.approx(0.05)
    assert sim.simulate(x0, ctrl, BARE, SIM, t_max=0.0).x.shape == (2, 1, 13)


@pytest.mark.parametrize(("thrust_tau_s", "delay_s"), [(0.02, 0.03), (0.0, 0.0175)])
def test_batch_equals_single(thrust_tau_s, delay_s):
    """A vehicle flown alone (one CasADi call per control period, ``sim._period_function``)
    flies its flight in a batch (the NumPy loop, batches above ``quad.SMALL_BATCH``) bit
    for bit: thrust lag, a delay between control instants, clipped torques."""
    rng = np.random.default_rng(1)
    B = quad.SMALL_BATCH + 2
    x0 = np.stack([quad.hover_state(rng.normal(size=3), rng.uniform(-3, 3)) for _ in range(B)])
    x0[:, 3:6] = rng.normal(size=(B, 3))
    x0[:, 10:13] = rng.normal(scale=0.5, size=(B, 3))
    thrust0 = np.linspace(1.0, 3.0, B)
    params = sim_params(thrust_tau_s=thrust_tau_s, delay_s=delay_s)
    batch = sim.simulate(x0, feedback, VEH, params, t_max=1.0, thrust0=thrust0)
    tau = np.abs(sim.rate_loop_torque(batch.cmd[..., 1:], batch.x[..., quad.W], VEH, params))
    assert np.any(tau == np.asarray(VEH.torque_max_Nm))  # the torque limit was met
    for b in range(B):
        one = sim.simulate(x0[b], feedback, VEH, params, t_max=1.0, thrust0=thrust0[b])
        assert one.x.shape[0] == 1
        np.testing.assert_array_equal(one.t, batch.t)
        for name in ("x", "thrust", "cmd", "obs"):
            np.testing.assert_array_equal(getattr(one, name)[0], getattr(batch, name)[b], name)
    assert np.ptp(batch.positions) > 0.1  # it actually moved


@pytest.mark.parametrize("B", [1, quad.SMALL_BATCH + 1])
def test_rollout_in_steps_is_the_whole_run(B):
    """A run advanced a few control instants at a time (a prediction spread over deploy
    ticks) is :func:`simulate`'s run bit for bit, and ends where ``stop`` ends it."""
    rng = np.random.default_rng(2)
    x0 = np.stack([quad.hover_state(rng.normal(size=3)) for _ in range(B)])
    x0[:, 3:6] = rng.normal(size=(B, 3))
    params = sim_params(thrust_tau_s=0.02, delay_s=0.015)

    def stop(t, x):
        return np.full(len(x), t >= 0.42)

    whole = sim.simulate(x0, feedback, VEH, params, 1.0, stop=stop, thrust0=2.0)
    run = sim.Rollout(x0, feedback, VEH, params, 1.0, stop=stop, thrust0=2.0)
    chunks = [run.advance(7) for _ in range(9)]
    assert chunks[:6] == [False] * 6 and all(chunks[6:])  # 43 instants: done in the 7th
    part = run.result()
    assert len(part.t) == len(whole.t) == 43
    for name in ("t", "x", "thrust", "cmd", "obs"):
        np.testing.assert_array_equal(getattr(part, name), getattr(whole, name), name)


# ------------------------------------------------------------------------------ limits


def test_thrust_clipping():
    x0 = np.stack([quad.hover_state([0, 0, 1.0])] * 2)
    veh = dataclasses.replace(BARE, thrust_min_N=0.1)
    ctrl = Const([[10.0, 0, 0, 0], [-1.0, 0, 0, 0]])
    res = sim.simulate(x0, ctrl, veh, SIM, t_max=1.0)
    np.testing.assert_array_equal(res.cmd[:, :, 0], [[4.2], [0.1]] * np.ones_like(res.t))
    np.testing.assert_array_equal(res.thrust[:, 1:], res.cmd[:, :-1, 0])
    for b, T in enumerate((4.2, 0.1)):
        z = 1.0 + 0.5 * (T / veh.mass_kg - G) * res.t**2
        np.testing.assert_allclose(res.x[b, :, 2], z, rtol=0, atol=1e-9)


@pytest.mark.parametrize("axis", [0, 2])
def test_rate_and_torque_clipping(axis):
    dt = SIM.dt_s
    params = sim_params(control_period_s=dt)  # record every integration step
    cmd = np.zeros(4)
    cmd[0], cmd[1 + axis] = VEH.hover_thrust_N, 100.0
    res = sim.simulate(quad.hover_state([0, 0, 1]), Const(cmd), VEH, params, t_max=1.0)
    w = res.x[0, :, 10 + axis]
    w_max, J = VEH.omega_max_rad_s[axis], VEH.inertia_kgm2[axis]
    acc_max = VEH.torque_max_Nm[axis] / J
    np.testing.assert_array_equal(res.cmd[0, :, 1 + axis], w_max)  # omega_c clipped
    assert w[1] == pytest.approx(acc_max * dt, rel=1e-12)  # saturated torque at the start
    assert np.all(np.abs(np.diff(w)) <= acc_max * dt * (1 + 1e-12))  # |tau| <= tau_max always
    assert np.all(w <= w_max * (1 + 1e-12))
    assert w[-1] == pytest.approx(w_max, rel=1e-6)  # converges to the clipped command


# ------------------------------------------------------------------------------ errors


def test_nan_x0_raises():
    x0 = quad.hover_state([0, 0, 1])
    x0[7] = np.nan
    with pytest.raises(ValueError, match="x0"):
        sim.simulate(x0, hover_cmd(), VEH, SIM, t_max=1.0)
    with pytest.raises(ValueError, match="x0"):
        sim.simulate(np.zeros((2, 12)), hover_cmd(), VEH, SIM, t_max=1.0)


def test_bad_controller_output_raises():
    x0 = quad.hover_state([0, 0, 1])

    def late_nan(t, obs):
        out = np.tile([VEH.hover_thrust_N, 0, 0, 0.0], (obs.shape[0], 1))
        return out * np.nan if t > 0.025 else out

    with pytest.raises(ValueError, match=r"t=0\.0300 s .*non-finite"):
        sim.simulate(x0, late_nan, VEH, SIM, t_max=1.0)

    def late_shape(t, obs):
        return np.zeros((obs.shape[0], 4 if t < 0.015 else 3))

    with pytest.raises(ValueError, match=r"t=0\.0200 s .*shape \(1, 3\)"):
        sim.simulate(x0, late_shape, VEH, SIM, t_max=1.0)
    with pytest.raises(ValueError, match=r"t=0\.0000 s .*shape \(4,\)"):
        sim.simulate(x0, lambda t, obs: np.zeros(4), VEH, SIM, t_max=1.0)


# ------------------------------------------------------------------------------ waypoint passes


def test_pass_between_samples():
    # Samples at x = -1 and +1 miss the waypoint (0, 0.05, 0) by > 1 m; the segment passes
    # it at 5 cm, halfway, at t = 0.2 (non-uniform sample times).
    t = np.array([0.0, 0.4, 2.0])
    path = np.array([[[-1.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]]])
    wp = np.array([0.0, 0.05, 0.0])
    assert np.linalg.norm(path[0] - wp, axis=1).min() > 1.0
    dist, t_at = sim.closest_approach(t, path, wp)
    np.testing.assert_allclose(dist, [0.05], rtol=1e-12)
    np.testing.assert_allclose(t_at, [0.2], rtol=1e-12)
    # Entry into the 10 cm sphere: (2 s - 1)^2 + 0.05^2 = 0.1^2.
    s = (1 - np.sqrt(0.1**2 - 0.05**2)) / 2
    np.testing.assert_allclose(sim.first_arrival(t, path, wp, 0.1), [0.4 * s], rtol=1e-12)
    assert np.isnan(sim.first_arrival(t, path, wp, 0.04)).all()


def test_pass_batch_and_edge_cases():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    path = np.array(
        [
            [[0.0, 0, 0], [2.0, 0, 0], [2.0, 2.0, 0], [0.0, 2.0, 0]],  # passes (1, 0, 0) at t=0.5
            [[5.0, 5, 5], [5.0, 5, 5], [5.0, 5, 5], [5.0, 5, 5]],  # parked far away
            [[1.0, 0, 0.01], [3.0, 0, 0.01], [3.0, 0, 0], [3.0, 0, 0]],  # starts inside
            [[0.0, 0, 0], [0.0, 0, 4.0], [0.0, 0, 0], [2.0, 0, 0]],  # arrives on segment 3
        ]
    )
    wp = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0.0]])
    dist, t_at = sim.closest_approach(t, path, wp)
    np.testing.assert_allclose(dist, [0.0, np.linalg.norm([4.0, 5, 5]), 0.01, 0.0], atol=1e-12)
    np.testing.assert_allclose(t_at[[0, 2, 3]], [0.5, 0.0, 2.5], atol=1e-12)
    arr = sim.first_arrival(t, path, wp, 0.2)
    np.testing.assert_allclose(arr[[0, 2, 3]], [0.4, 0.0, 2.4], atol=1e-12)
    assert np.isnan(arr[1])
    # Two passes: the first one counts.
    back_and_forth = np.array([[[0.0, 0, 0], [2.0, 0, 0], [0.0, 0, 0]]])
    np.testing.assert_allclose(
        sim.first_arrival(t[:3], back_and_forth, np.array([1.5, 0, 0]), 0.1), [0.7]
    )
    # A single sample is a point.
    one = sim.closest_approach(t[:1], path[:1, :1], np.array([0.0, 3.0, 4.0]))
    np.testing.assert_allclose(one, ([5.0], [0.0]))
    assert np.isnan(sim.first_arrival(t[:1], path[:1, :1], np.array([0.0, 3.0, 4.0]), 1.0))


def test_pass_matches_dense_sampling():
    rng = np.random.default_rng(2)
    B, K = 20, 12
    t = np.cumsum(rng.uniform(0.05, 0.2, K)) - 0.05
    path = np.cumsum(rng.normal(size=(B, K, 3)), axis=1)
    wp = path[:, K // 2] + rng.normal(scale=0.7, size=(B, 3))
    radius = 0.5
    # Independent reference: 4000 interpolated points per segment.
    u = np.linspace(0.0, 1.0, 4001)[:-1]
    dense_t = np.concatenate([t[:-1, None] + u * np.diff(t)[:, None]], axis=0).ravel()
    dense_t = np.append(dense_t, t[-1])
    dense = np.stack(
        [np.stack([np.interp(dense_t, t, path[b, :, i]) for i in range(3)], -1) for b in range(B)]
    )
    d_dense = np.linalg.norm(dense - wp[:, None], axis=-1)
    dist, t_at = sim.closest_approach(t, path, wp)
    assert np.all(dist <= d_dense.min(axis=1) + 1e-12)
    np.testing.assert_allclose(dist, d_dense.min(axis=1), atol=1e-3)
    np.testing.assert_allclose(t_at, dense_t[d_dense.argmin(axis=1)], atol=2e-3)
    arr = sim.first_arrival(t, path, wp, radius)
    inside = d_dense <= radius
    ever = inside.any(axis=1)
    assert 3 < ever.sum() < B  # both outcomes occur
    np.testing.assert_array_equal(np.isnan(arr), ~ever)
    np.testing.assert_allclose(arr[ever], dense_t[inside.argmax(axis=1)][ever], atol=1e-4)


def test_quaternion_stays_unit_under_fast_spin():
    # RK4 alone lets |q| drift by ~1e-13 per step at 10 rad/s; renormalisation keeps it at 1.
    cmd = Const([VEH.hover_thrust_N, 10.0, -10.0, 3.0])
    res = sim.simulate(quad.hover_state([0, 0, 1]), cmd, VEH, SIM, t_max=3.0)
    np.testing.assert_allclose(np.linalg.norm(res.x[0, :, quad.Q], axis=1), 1.0, rtol=0, atol=2e-15)
