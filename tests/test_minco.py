"""MINCO (minimum jerk), its adjoint gradients, the flatness map and time optimisation."""

from __future__ import annotations

import numpy as np
import pytest

from paperlib import quad
from paperlib.config import MincoParams
from paperlib.evaluation.tracks import TRACK7_END, TRACK7_START, TRACK7_WAYPOINTS
from paperlib.minco import flatness, symbolic
from paperlib.minco.minco import Minco, T_to_tau, grad_tau, tau_to_T
from paperlib.minco.optimize import BufferedCost, Penalty, optimize_time, total_cost

VEH = quad.Vehicle(
    mass_kg=0.195,
    thrust_min_N=0.1,
    thrust_max_N=4.2,
    inertia_kgm2=(1.5e-4, 1.5e-4, 2.6e-4),
    drag_per_s=(0.3, 0.3, 0.1),
    omega_max_rad_s=(10.0, 10.0, 3.0),
    torque_max_Nm=(0.05, 0.05, 0.01),
)

PARAMS = MincoParams(
    rho=500.0,
    v_max_m_s=6.0,
    tilt_max_rad=1.2,
    tilt_rate_max_rad_s=8.0,
    thrust_margin_N=0.2,
    w_speed=1e3,
    w_thrust=1e4,
    w_tilt=1e4,
    w_rate=1e2,
    pieces_per_segment=1,
    samples_per_piece=16,
    init_speed_m_s=3.0,
    max_iter=200,
    gtol=1e-6,
    ftol=1e-10,
    backend="numpy",
)


def random_problem(seed: int, M: int = 4):
    rng = np.random.default_rng(seed)
    head = rng.normal(size=(3, 3))
    tail = rng.normal(size=(3, 3))
    wps = rng.normal(size=(M - 1, 3))
    T = rng.uniform(0.5, 2.0, M)
    return head, tail, wps, T


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-12))


def central_fd(f, x: np.ndarray, h: float) -> np.ndarray:
    g = np.zeros(x.size)
    for k in range(x.size):
        e = np.zeros(x.size)
        e[k] = h
        g[k] = (f((x.ravel() + e).reshape(x.shape)) - f((x.ravel() - e).reshape(x.shape))) / (2 * h)
    return g.reshape(x.shape)


# ------------------------------------------------------------------------- MINCO itself
@pytest.mark.parametrize("M", [1, 2, 5])
def test_meets_boundary_states_and_waypoints_exactly(M: int) -> None:
    head, tail, wps, T = random_problem(M, M)
    m = Minco.from_waypoints(head, tail, wps, T)
    tf = m.total_time
    np.testing.assert_allclose(np.stack([m.pos(0.0), m.vel(0.0), m.acc(0.0)]), head, atol=1e-10)
    np.testing.assert_allclose(np.stack([m.pos(tf), m.vel(tf), m.acc(tf)]), tail, atol=1e-10)
    np.testing.assert_allclose(m.pos(m.junction_times[1:-1]), wps.reshape(-1, 3), atol=1e-10)


def test_is_c4_at_the_junctions() -> None:
    """Minimum-jerk optimality: derivatives 0..4 continuous (Wang et al. Thm. 2)."""
    m = Minco.from_waypoints(*random_problem(3))
    for i, tj in enumerate(m.junction_times[1:-1]):
        from paperlib.minco.minco import basis

        left = basis(m.durations[i], 5) @ m.coeffs[i]
        right = basis(0.0, 5) @ m.coeffs[i + 1]
        np.testing.assert_allclose(left, right, atol=1e-8, err_msg=f"junction at {tj}")


def test_minimum_jerk_rest_to_rest_is_the_classic_quintic() -> None:
    """One piece rest-to-rest: p = p0 + d (10 s^3 - 15 s^4 + 6 s^5), energy 720 d^2 / T^5."""
    d, T = np.array([2.0, -1.0, 0.5]), 1.7
    head = np.zeros((3, 3))
    tail = np.zeros((3, 3))
    tail[0] = d
    m = Minco.from_waypoints(head, tail, np.zeros((0, 3)), [T])
    s = np.linspace(0, 1, 11)
    np.testing.assert_allclose(m.pos(s * T), np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, d))
    assert m.energy_and_grad()[0] == pytest.approx(720 * d @ d / T**5, rel=1e-12)


def test_energy_closed_form_matches_quadrature() -> None:
    m = Minco.from_waypoints(*random_problem(4))
    t = np.linspace(0, m.total_time, 400_001)
    j = m.jerk(t)
    assert m.energy_and_grad()[0] == pytest.approx(np.trapezoid(np.sum(j * j, axis=1), t), rel=1e-7)


def test_energy_gradients_match_finite_differences() -> None:
    head, tail, wps, T = random_problem(5)

    def energy(head=head, tail=tail, wps=wps, T=T) -> float:
        return Minco.from_waypoints(head, tail, wps, T).energy_and_grad()[0]

    m = Minco.from_waypoints(head, tail, wps, T)
    gT, gq, gh, gt = m.propagate_grad(*m.energy_and_grad()[1:])
    assert rel_err(gT, central_fd(lambda x: energy(T=x), T, 1e-6)) < 1e-5
    assert rel_err(gq, central_fd(lambda x: energy(wps=x), wps, 1e-6)) < 1e-5
    assert rel_err(gh, central_fd(lambda x: energy(head=x), head, 1e-6)) < 1e-5
    assert rel_err(gt, central_fd(lambda x: energy(tail=x), tail, 1e-6)) < 1e-5


def test_penalised_cost_gradients_match_finite_differences() -> None:
    """All four penalties active (tight limits) plus rho T and energy, through the adjoint."""
    head = np.array([[0.0, 0, 1], [3, 0, 0], [0, 0, 0]])
    tail = np.array([[2.0, 2, 1], [0, 3, 0], [0, 0, 0]])
    wps = np.array([[1.5, 0.5, 1.2], [2.0, 1.2, 1.0]])
    T = np.array([0.4, 0.3, 0.5])
    tight = PARAMS.model_copy(
        update={
            "v_max_m_s": 2.0,
            "tilt_rate_max_rad_s": 1.0,
            "tilt_max_rad": 0.3,
            "thrust_margin_N": 1.6,
        }
    )
    pen = Penalty.make(VEH, tight)

    def cost(T=T, wps=wps) -> float:
        return total_cost(Minco.from_waypoints(head, tail, wps, T), pen, tight)[0]

    _, gT, gq = total_cost(Minco.from_waypoints(head, tail, wps, T), pen, tight)
    # each penalty contributes
    for key in ("w_speed", "w_thrust", "w_tilt", "w_rate"):
        off = Penalty.make(VEH, tight.model_copy(update={key: 0.0}))
        assert total_cost(Minco.from_waypoints(head, tail, wps, T), off, tight)[0] < cost()
    assert rel_err(gT, central_fd(lambda x: cost(T=x), T, 1e-7)) < 1e-5
    assert rel_err(gq, central_fd(lambda x: cost(wps=x), wps, 1e-7)) < 1e-5


def test_cost_gradients_with_only_some_constraints_active_match_finite_differences() -> None:
    """The penalty skips the gradients of constraints violated nowhere: still exact."""
    head = np.array([[0.0, 0, 1], [3, 0, 0], [0, 0, 0]])
    tail = np.array([[2.0, 2, 1], [0, 3, 0], [0, 0, 0]])
    wps = np.array([[1.5, 0.5, 1.2], [2.0, 1.2, 1.0]])
    T = np.array([0.4, 0.3, 0.5])
    pen = Penalty.make(VEH, PARAMS)
    m = Minco.from_waypoints(head, tail, wps, T)
    t = np.linspace(0, m.total_time, 400)
    ft = flatness.FlatTerms(m.vel(t), m.acc(t), m.jerk(t), VEH)
    active = {
        "thrust": bool(np.any(ft.thrust > pen.t_hi) or np.any(ft.thrust < pen.t_lo)),
        "tilt": bool(np.any(ft.tilt_cos < pen.cos_tilt_max)),
        "rate": bool(np.any(ft.tilt_rate_sq > pen.rate_max**2)),
        "speed": bool(np.any(np.linalg.norm(m.vel(t), axis=1) > pen.v_max)),
    }
    assert any(active.values()) and not all(active.values()), active

    def cost(T=T, wps=wps) -> float:
        return total_cost(Minco.from_waypoints(head, tail, wps, T), pen, PARAMS)[0]

    _, gT, gq = total_cost(m, pen, PARAMS)
    assert rel_err(gT, central_fd(lambda x: cost(T=x), T, 1e-7)) < 1e-5
    assert rel_err(gq, central_fd(lambda x: cost(wps=x), wps, 1e-7)) < 1e-5


def test_flat_terms_gradients_match_finite_differences() -> None:
    rng = np.random.default_rng(3)
    v, a, j = rng.normal(size=(3, 3)) * [[3], [5], [20]]

    def value(k: int, name: str, x: np.ndarray) -> float:
        args = [v, a, j]
        args[k] = x
        return float(getattr(flatness.FlatTerms(*args, VEH), name))

    ft = flatness.FlatTerms(v, a, j, VEH)
    for name, grads in (
        ("thrust", ft.thrust_grad()),
        ("tilt_cos", ft.tilt_cos_grad()),
        ("tilt_rate_sq", ft.tilt_rate_sq_grad()),
    ):
        for k, g in enumerate(grads):
            fd = central_fd(lambda x, k=k, name=name: value(k, name, x), [v, a, j][k], 1e-6)
            assert rel_err(g, fd) < 1e-6, (name, k)
    np.testing.assert_allclose(ft.thrust, flatness.thrust_vector(v, a, VEH)[2], rtol=1e-12)


def test_time_map_is_a_c2_diffeomorphism() -> None:
    tau = np.linspace(-4, 4, 81)
    T = tau_to_T(tau)
    assert np.all(T > 0) and np.all(np.diff(T) > 0)
    np.testing.assert_allclose(T_to_tau(T), tau, atol=1e-12)
    np.testing.assert_allclose(grad_tau(tau), (tau_to_T(tau + 1e-6) - tau_to_T(tau - 1e-6)) / 2e-6)
    # value, slope and curvature all 1 on both sides of tau = 0
    h = 1e-4
    for s in (-1, 1):
        t1, t2 = tau_to_T(s * h), tau_to_T(2 * s * h)
        assert (t1 - 1) / (s * h) == pytest.approx(1, abs=1e-3)
        assert (t2 - 2 * t1 + 1) / h**2 == pytest.approx(1, abs=1e-2)


# ------------------------------------------------------------------------- flatness
def test_flatness_hover_is_mg_level_and_still() -> None:
    z = np.zeros(3)
    fs = flatness.flat_to_state(z, z, z, VEH, psi=0.7)
    assert fs.thrust == pytest.approx(VEH.mass_kg * quad.GRAVITY)
    np.testing.assert_allclose(fs.q, [np.cos(0.35), 0, 0, np.sin(0.35)], atol=1e-12)
    np.testing.assert_allclose(fs.omega, 0, atol=1e-12)


def test_flatness_heading_is_the_zyx_yaw_of_the_attitude() -> None:
    rng = np.random.default_rng(3)
    v, a, j = rng.normal(size=(3, 50, 3)) * [[[2.0]], [[4.0]], [[10.0]]]
    psi = rng.uniform(-3, 3, 50)
    fs = flatness.flat_to_state(v, a, j, VEH, psi)
    np.testing.assert_allclose(quad.wrap_angle(quad.quat_yaw(fs.q) - psi), 0, atol=1e-9)
    _, z, _ = flatness.thrust_vector(v, a, VEH)
    np.testing.assert_allclose(quad.quat_to_rotmat(fs.q)[..., 2], z, atol=1e-12)


def test_rotmat_to_quat_inverts_quat_to_rotmat() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    np.testing.assert_allclose(flatness.rotmat_to_quat(quad.quat_to_rotmat(q)), q, atol=1e-12)


def test_flatness_inputs_through_our_dynamics_reproduce_the_trajectory() -> None:
    """Integrate eq. (2) (p, v, q) under (T, omega) from the map: stays on the MINCO path."""
    head = np.array([[0.0, 0, 1], [1, 0, 0], [0, 0, 0]])
    tail = np.array([[2.0, 1.5, 1.6], [0, 2, 0.5], [1, 0, 0]])
    m = Minco.from_waypoints(head, tail, np.array([[1.2, 0.2, 1.4]]), [0.6, 0.6])
    psi0, psi_rate = 0.2, 0.8

    def inputs(t: float):
        fs = flatness.flat_to_state(
            m.vel(t), m.acc(t), m.jerk(t), VEH, psi0 + psi_rate * t, psi_rate
        )
        return fs

    def deriv(x: np.ndarray, t: float) -> np.ndarray:
        fs = inputs(t)
        x = x.copy()
        x[quad.W] = fs.omega  # the rate is tracked exactly
        xd = quad.f_numpy(x, np.array([fs.thrust, 0, 0, 0]), VEH)
        xd[quad.W] = 0.0
        return xd

    fs0 = inputs(0.0)
    x = np.concatenate([m.pos(0.0), m.vel(0.0), fs0.q, fs0.omega])
    dt, t = 1e-3, 0.0
    err = 0.0
    while t < m.total_time - 1e-9:
        k1 = deriv(x, t)
        k2 = deriv(x + dt / 2 * k1, t + dt / 2)
        k3 = deriv(x + dt / 2 * k2, t + dt / 2)
        k4 = deriv(x + dt * k3, t + dt)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[quad.Q] /= np.linalg.norm(x[quad.Q])
        t += dt
        err = max(err, float(np.linalg.norm(x[quad.P] - m.pos(t))))
    assert err < 1e-3  # m, over 1.2 s
    qe = inputs(t).q
    assert abs(abs(qe @ x[quad.Q]) - 1) < 1e-6  # attitude reproduced too (heading included)


def test_flatness_rejects_unequal_horizontal_drag() -> None:
    veh = quad.Vehicle(**{**VEH.__dict__, "drag_per_s": (0.3, 0.2, 0.1)})
    with pytest.raises(ValueError, match="d_x == d_y"):
        flatness.flat_to_state(np.zeros(3), np.zeros(3), np.zeros(3), veh)


# ------------------------------------------------------------------------- optimisation
def test_transition_segment_optimises_within_limits() -> None:
    """A 3-piece transition from a moving state through two waypoints to a moving state."""
    head = np.array([[0.0, 0, 1], [3, 0, 0], [0, 0, 0]])
    tail = np.array([[2.0, 2, 1], [0, 3, 0], [0, 0, 0]])
    wps = np.array([[1.5, 0.5, 1.2], [2.0, 1.2, 1.0]])
    m, info = optimize_time(head, tail, wps, VEH, PARAMS)
    assert info["success"], info["message"]
    t = np.linspace(0, m.total_time, 2001)
    fs = flatness.flat_to_state(m.vel(t), m.acc(t), m.jerk(t), VEH)
    assert np.max(np.linalg.norm(m.vel(t), axis=1)) < PARAMS.v_max_m_s * 1.02
    assert VEH.thrust_min_N < fs.thrust.min() and fs.thrust.max() < VEH.thrust_max_N
    np.testing.assert_allclose(m.pos(m.junction_times[1:-1]), wps, atol=1e-10)


def test_track7_minimum_time_is_faster_with_a_smaller_time_weight_penalty() -> None:
    head = np.zeros((3, 3))
    tail = np.zeros((3, 3))
    head[0], tail[0] = TRACK7_START, TRACK7_END
    m, info = optimize_time(head, tail, TRACK7_WAYPOINTS, VEH, PARAMS)
    assert info["success"], info["message"]
    np.testing.assert_allclose(m.pos(m.junction_times[1:-1]), TRACK7_WAYPOINTS, atol=1e-10)
    slow, _ = optimize_time(head, tail, TRACK7_WAYPOINTS, VEH, PARAMS.model_copy(update={"rho": 5}))
    assert m.total_time < slow.total_time
    t = np.linspace(0, m.total_time, 4001)
    fs = flatness.flat_to_state(m.vel(t), m.acc(t), m.jerk(t), VEH)
    assert fs.thrust.max() < VEH.thrust_max_N
    # speed reached on the paper's track: paper's MINCO row v_max 5.0 m/s, t_f 8.20 s
    assert 3.0 < np.max(np.linalg.norm(m.vel(t), axis=1)) < PARAMS.v_max_m_s * 1.02


def test_free_inner_points_pass_the_fixed_waypoints_and_lower_the_cost() -> None:
    """Two pieces per segment (one free point each) on track7: same fixed points, lower cost."""
    head = np.zeros((3, 3))
    tail = np.zeros((3, 3))
    head[0], tail[0] = TRACK7_START, TRACK7_END
    stiff = {"w_thrust": 1e6, "w_tilt": 1e6, "w_rate": 1e4}  # penalties that hold at this rho
    p1 = PARAMS.model_copy(update={"rho": 5e4, "v_max_m_s": 12.0, "max_iter": 300, **stiff})
    one, i1 = optimize_time(head, tail, TRACK7_WAYPOINTS, VEH, p1)
    p2 = p1.model_copy(update={"pieces_per_segment": 2})
    two, i2 = optimize_time(head, tail, TRACK7_WAYPOINTS, VEH, p2)
    assert one.n_pieces == 8 and two.n_pieces == 16
    np.testing.assert_allclose(two.pos(two.junction_times[2:-1:2]), TRACK7_WAYPOINTS, atol=1e-10)
    assert len(i2["segment_times_s"]) == 8
    assert np.isclose(np.sum(i2["segment_times_s"]), two.total_time)
    assert i2["cost"] < i1["cost"]
    assert two.total_time < one.total_time
    t = np.linspace(0, two.total_time, 4001)
    fs = flatness.flat_to_state(two.vel(t), two.acc(t), two.jerk(t), VEH)
    assert fs.thrust.max() < VEH.thrust_max_N


def test_optimize_time_refuses_initial_durations_of_the_wrong_length() -> None:
    head, tail = np.zeros((3, 3)), np.zeros((3, 3))
    tail[0] = [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="need 2 durations"):
        optimize_time(head, tail, np.array([[0.5, 0.5, 0.0]]), VEH, PARAMS, durations0=[1.0])


# ------------------------------------------------------------------ CasADi cost backends
TIGHT = PARAMS.model_copy(
    update={"v_max_m_s": 2.0, "tilt_rate_max_rad_s": 1.0, "tilt_max_rad": 0.3,
            "thrust_margin_N": 1.6}
)  # fmt: skip


@pytest.mark.parametrize("params", [PARAMS, TIGHT], ids=["loose", "all-active"])
@pytest.mark.parametrize(
    ("backend", "M"), [("casadi", 1), ("casadi", 2), ("casadi", 3), ("compiled", 2)]
)
def test_casadi_cost_equals_the_numpy_reference(backend: str, M: int, params) -> None:
    """Value and gradients (durations via tau, junction points) to 1e-9 of the NumPy cost."""
    get = symbolic.compiled if backend == "compiled" else symbolic.cost_function
    F = get(M, params.samples_per_piece)
    prm = symbolic.parameters(VEH, params)
    pen = Penalty.make(VEH, params)
    for seed in range(3):
        head, tail, wps, T = random_problem(10 * M + seed, M)
        tau = T_to_tau(T * 0.5)  # short durations: the penalties are violated
        J, gT, gq = total_cost(Minco.from_waypoints(head, tail, wps, tau_to_T(tau)), pen, params)
        Jc, gt_c, gq_c = (o.full() for o in F(tau, head, tail, wps, prm))
        assert abs(Jc.item() - J) <= 1e-9 * abs(J)
        assert rel_err(gt_c.ravel(), gT * grad_tau(tau)) < 1e-9
        if M > 1:
            assert rel_err(gq_c, gq) < 1e-9
    if params is TIGHT:  # the last comparison covered every penalty
        m = Minco.from_waypoints(head, tail, wps, tau_to_T(tau))
        for key in ("w_speed", "w_thrust", "w_tilt", "w_rate"):
            off = Penalty.make(VEH, params.model_copy(update={key: 0.0}))
            assert total_cost(m, off, params)[0] < J, key


@pytest.mark.parametrize(("M", "free"), [(1, []), (2, []), (4, [0, 2])])
def test_buffered_cost_gives_the_bits_of_a_plain_call(M: int, free: list[int]) -> None:
    """The in-place evaluation (column-major buffers) returns exactly what ``F(...)`` does,
    call after call: the cost, the tau gradient and the free points' gradient rows."""
    F = symbolic.cost_function(M, TIGHT.samples_per_piece)
    prm = symbolic.parameters(VEH, TIGHT)
    head, tail, wps, T = random_problem(7 * M, M)
    free = np.array(free, dtype=int)
    cost = BufferedCost(F, head, tail, wps, free, prm)
    rng = np.random.default_rng(M)
    for _ in range(3):
        q = wps + 0.1 * rng.normal(size=wps.shape) * np.isin(np.arange(M - 1), free)[:, None]
        z = np.concatenate([T_to_tau(T * rng.uniform(0.4, 1.2, M)), q[free].ravel()])
        J, g = cost(z)
        Jc, gt, gq = (o.full() for o in F(z[:M], head, tail, q, prm))
        assert Jc.item() == J
        assert np.array_equal(g, np.concatenate([gt.ravel(), gq[free].ravel()]))


def test_compiled_backend_reaches_the_same_optimum() -> None:
    """A transition-like segment through one waypoint: the same plan as numpy."""
    head = np.array([[0.0, 0, 1], [3, 0, -1.0], [-8, 0, 0]])
    tail = np.array([[0.5, 1.0, 1], [-1, 3, 0], [-4, 10, 0]])
    via = np.array([[0.6, 0.1, 1.0]])
    p = PARAMS.model_copy(update={"rho": 5e5, "v_max_m_s": 12.0})
    ref, i_ref = optimize_time(head, tail, via, VEH, p)
    fast, i_fast = optimize_time(head, tail, via, VEH, p.model_copy(update={"backend": "compiled"}))
    assert i_ref["success"] and i_fast["success"], (i_ref["message"], i_fast["message"])
    assert fast.n_pieces == ref.n_pieces == 2
    np.testing.assert_allclose(fast.durations, ref.durations, rtol=1e-5)
    assert abs(i_fast["cost"] - i_ref["cost"]) <= 1e-8 * abs(i_ref["cost"])
    np.testing.assert_allclose(fast.pos(fast.junction_times[1]), via[0], atol=1e-10)


def test_compiled_backend_without_a_compiler_says_so(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("PAPERLIB_CACHE", str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path))  # no gcc on it
    symbolic.compiled.cache_clear()
    try:
        with pytest.raises(RuntimeError, match=r"could not compile.*backend 'casadi'"):
            symbolic.compiled(3, 4)
    finally:
        symbolic.compiled.cache_clear()
