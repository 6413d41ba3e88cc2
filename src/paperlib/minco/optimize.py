"""Time-optimal MINCO through fixed waypoints (Wang et al. T-RO 2022, Sec. VI; GCOPTER).

Decision variables: unconstrained ``tau`` (M,) mapped to durations by
:func:`paperlib.minco.minco.tau_to_T`. Cost (GCOPTER ``costFunctional``)::

    J = rho * sum_i T_i  +  sum_i int |p_i'''|^2  +  sum_i (T_i/K) sum_j w_j P(v, a, j)(s_j T_i)

with ``K`` samples per piece, trapezoid weights ``w_j`` (1/2 at the ends), ``s_j = j/K``,
and the penalty ``P`` a sum of weighted cubic violations (``max(0, g)^3``) of

* speed       ``g = |v|^2 - v_max^2``,
* thrust      ``g = T - (T_max - margin)`` and ``(T_min + margin) - T``,
* tilt        ``g = cos(theta_max) - z_b.e3``,
* tilt rate   ``g = omega_x^2 + omega_y^2 - omega_max^2``,

all through the flatness map of :mod:`paperlib.minco.flatness` (drag included).

With ``pieces_per_segment = n > 1`` each segment between two fixed waypoints is split into
``n`` pieces whose ``n - 1`` inner junction points are free decision variables too
(GCOPTER's free intermediate points, without corridors): one quintic per segment cannot
brake, turn and accelerate again within a segment, ``n`` of them can. The gradients
w.r.t. the durations and the free points, by the adjoint of the MINCO system, drive
``scipy.optimize.minimize(method="L-BFGS-B", jac=True)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from paperlib.config import MincoParams
from paperlib.minco import flatness, symbolic
from paperlib.minco.minco import Minco, T_to_tau, basis, grad_tau, tau_to_T
from paperlib.quad import Vehicle


def _cube(g: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray]:
    """``w max(0, g)^3`` and its derivative ``3 w max(0, g)^2``."""
    gp = np.maximum(g, 0.0)
    gp2 = gp * gp
    return w * gp2 * gp, 3.0 * w * gp2


@dataclass(frozen=True)
class Penalty:
    """Pointwise constraint penalty ``P(v, a, j)`` with gradients (forward/backward pair).

    Built from :class:`paperlib.config.MincoParams` and the vehicle by :meth:`make`.
    """

    veh: Vehicle
    v_max: float
    t_lo: float
    t_hi: float
    cos_tilt_max: float
    rate_max: float
    w_speed: float
    w_thrust: float
    w_tilt: float
    w_rate: float

    @classmethod
    def make(cls, veh: Vehicle, p: MincoParams) -> Penalty:
        return cls(
            veh,
            p.v_max_m_s,
            veh.thrust_min_N + p.thrust_margin_N,
            veh.thrust_max_N - p.thrust_margin_N,
            float(np.cos(p.tilt_max_rad)),
            p.tilt_rate_max_rad_s,
            p.w_speed,
            p.w_thrust,
            p.w_tilt,
            p.w_rate,
        )

    def __call__(self, v: np.ndarray, a: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, ...]:
        """Penalty (...) and its gradients w.r.t. v, a, j (..., 3).

        The gradients of a constraint are computed only where it is violated somewhere.
        """
        pen = np.zeros(v.shape[:-1])
        gv, ga, gj = np.zeros_like(v), np.zeros_like(v), np.zeros_like(v)
        if self.w_speed > 0:
            c, d = _cube(np.sum(v * v, axis=-1) - self.v_max**2, self.w_speed)
            pen += c
            if d.any():
                gv += 2.0 * d[..., None] * v
        ft = flatness.FlatTerms(v, a, j, self.veh)
        if self.w_thrust > 0:
            c1, d1 = _cube(ft.thrust - self.t_hi, self.w_thrust)
            c2, d2 = _cube(self.t_lo - ft.thrust, self.w_thrust)
            pen += c1 + c2
            if d1.any() or d2.any():
                tv, ta = ft.thrust_grad()
                dd = (d1 - d2)[..., None]
                gv += dd * tv
                ga += dd * ta
        if self.w_tilt > 0:
            c, d = _cube(self.cos_tilt_max - ft.tilt_cos, self.w_tilt)
            pen += c
            if d.any():
                cv, ca = ft.tilt_cos_grad()
                gv -= d[..., None] * cv
                ga -= d[..., None] * ca
        if self.w_rate > 0:
            c, d = _cube(ft.tilt_rate_sq - self.rate_max**2, self.w_rate)
            pen += c
            if d.any():
                hv, ha, hj = ft.tilt_rate_sq_grad()
                d = d[..., None]
                gv += d * hv
                ga += d * ha
                gj += d * hj
        return pen, gv, ga, gj


@lru_cache(maxsize=8)
def _trapezoid(K: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample points ``j/K`` (j = 0..K) and trapezoid weights (1/2 at the ends), read-only."""
    s, wt = np.arange(K + 1) / K, np.ones(K + 1)
    wt[0] = wt[-1] = 0.5
    s.setflags(write=False)
    wt.setflags(write=False)
    return s, wt


def sampled_penalty(
    traj: Minco, penalty: Penalty, samples: int
) -> tuple[float, np.ndarray, np.ndarray]:
    """Trapezoid-sampled integral of ``penalty`` along every piece.

    Returns
    -------
    cost : float.
    grad_c : (M, 6, 3) partial w.r.t. the coefficients.
    grad_T : (M,) partial w.r.t. the durations (fixed coefficients; the sample times move).
    """
    K = samples
    s, wt = _trapezoid(K)
    T = traj.durations
    B = basis(s[None, :] * T[:, None], 5)  # (M, K+1, 5, 6)
    M = len(T)
    d = (B[:, :, 1:5].reshape(M, 4 * (K + 1), 6) @ traj.coeffs).reshape(M, K + 1, 4, 3)  # v..snap
    v, a, j = d[:, :, 0], d[:, :, 1], d[:, :, 2]
    pen, gv, ga, gj = penalty(v, a, j)
    step = (T / K)[:, None] * wt[None, :]  # (M, K+1) quadrature weights
    cost = float(np.sum(step * pen))
    # dP/dc through v = beta' c etc.
    g = np.stack([gv, ga, gj], axis=2)  # (M, K+1, 3, 3): d P / d (v, a, j)
    gc = np.matmul(  # sum over samples and derivative orders of step * B^T g
        B[:, :, 1:4].reshape(M, 3 * (K + 1), 6).transpose(0, 2, 1),
        (step[..., None, None] * g).reshape(M, 3 * (K + 1), 3),
    )
    dpdt = np.sum(g * d[:, :, 1:4], axis=(2, 3))  # dP/dt = gv.a + ga.j + gj.snap
    gT = np.sum(wt * pen, axis=1) / K + np.sum(step * s[None, :] * dpdt, axis=1)
    return cost, gc, gT


def total_cost(
    traj: Minco, penalty: Penalty, p: MincoParams
) -> tuple[float, np.ndarray, np.ndarray]:
    """``rho sum T + energy + penalties``; total gradients w.r.t. T (M,) and waypoints (M-1, 3)."""
    e, gc, gT = traj.energy_and_grad()
    pc, pgc, pgT = sampled_penalty(traj, penalty, p.samples_per_piece)
    cost = p.rho * traj.total_time + e + pc
    gT_tot, gq, _, _ = traj.propagate_grad(gc + pgc, gT + pgT + p.rho)
    return cost, gT_tot, gq


def cost_backend(n_pieces: int, params: MincoParams) -> ca.Function | None:
    """The CasADi cost function of ``params.backend`` for ``n_pieces`` (None: numpy).

    Built (and, for ``compiled``, compiled or loaded) on the first call per process; a
    caller that must not wait inside a solve (the transition) calls this beforehand.
    """
    if params.backend == "numpy":
        return None
    get = symbolic.compiled if params.backend == "compiled" else symbolic.cost_function
    return get(n_pieces, params.samples_per_piece)


class BufferedCost:
    """``cost(z) -> (J, gradient)`` of a :func:`symbolic.cost_function` ``F`` for L-BFGS.

    ``z`` is ``[tau; the free rows of q]``; ``q`` (M-1, 3) holds the fixed waypoints. ``F``
    reads and writes this object's NumPy arrays in place through a CasADi buffer
    (column-major, hence the transposes), so a call converts nothing to or from ``DM``:
    the same values as ``F(...)``, in about a third of its time for the transition's
    segments (``benchmarks/transition.py``).
    """

    def __init__(
        self,
        F: ca.Function,
        head: np.ndarray,
        tail: np.ndarray,
        q: np.ndarray,
        free: np.ndarray,
        prm: np.ndarray,
    ) -> None:
        M = len(q) + 1
        self.M, self.free = M, free
        col = np.ascontiguousarray  # a C-ordered copy of the transpose: column-major
        self.tau, self.qT = np.zeros(M), col(q.T, dtype=float)
        self.args = [self.tau, col(head.T, dtype=float), col(tail.T, dtype=float), self.qT]
        self.args.append(np.array(prm, dtype=float))
        self.J, self.gt, self.gqT = np.zeros(1), np.zeros(M), np.zeros((3, M - 1))
        self.buf, self._eval = F.buffer()  # it points into the arrays above
        for i, arr in enumerate(self.args):
            if arr.size:  # an input without nonzeros (no waypoint) is left unbound
                self.buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate((self.J, self.gt, self.gqT)):
            if arr.size:
                self.buf.set_res(i, memoryview(arr))

    def __call__(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        self.tau[:] = z[: self.M]
        self.qT[:, self.free] = z[self.M :].reshape(-1, 3).T
        self._eval()
        return float(self.J[0]), np.concatenate([self.gt, self.gqT.T[self.free].ravel()])


def initial_durations(head: np.ndarray, tail: np.ndarray, waypoints: np.ndarray, speed: float):
    """Piece lengths over ``speed`` (at least 0.05 s): (M,) s."""
    pts = np.vstack([np.asarray(head)[0], np.reshape(waypoints, (-1, 3)), np.asarray(tail)[0]])
    return np.maximum(np.linalg.norm(np.diff(pts, axis=0), axis=1) / speed, 0.05)


def _split(
    head: np.ndarray, tail: np.ndarray, wps: np.ndarray, T: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split each of the ``len(T)`` segments into ``n`` pieces of equal duration.

    Returns the (M*n,) durations, the indices of the fixed waypoints among the M*n - 1
    junctions, and the initial free points: the one-piece-per-segment trajectory's
    positions at the inner junction times.
    """
    M = len(T)
    fixed = np.arange(1, M) * n - 1
    if n == 1:
        return T, fixed, np.zeros((0, 3))
    coarse = Minco.from_waypoints(head, tail, wps, T)
    t_in = coarse.junction_times[:-1, None] + T[:, None] * (np.arange(1, n) / n)[None, :]
    return np.repeat(T / n, n), fixed, coarse.pos(t_in.ravel())


def optimize_time(
    head: np.ndarray,
    tail: np.ndarray,
    waypoints: np.ndarray,
    vehicle: Vehicle,
    params: MincoParams,
    durations0: np.ndarray | None = None,
) -> tuple[Minco, dict[str, Any]]:
    """Minimise ``rho T + energy + penalties`` over the durations (and the free points).

    Parameters
    ----------
    head, tail : (3, 3) [p; v; a] boundary states, world frame.
    waypoints : (M-1, 3) fixed intermediate waypoints, m.
    vehicle : mass, drag and thrust range used by the penalties.
    params : weights, limits, ``pieces_per_segment`` and L-BFGS settings.
    durations0 : (M,) initial segment durations, s; default :func:`initial_durations`.

    Returns
    -------
    traj : the optimised :class:`Minco`, ``M * pieces_per_segment`` pieces; the fixed
        waypoints are its junctions ``n - 1, 2n - 1, ...``.
    info : ``solve_s`` (wall time), ``iterations``, ``nfev``, ``cost``, ``success``,
        ``message``, ``total_time_s``, ``segment_times_s`` (M,) (the time spent between
        consecutive fixed points).
    """
    t0 = time.perf_counter()
    head = np.asarray(head, dtype=float).reshape(3, 3)
    tail = np.asarray(tail, dtype=float).reshape(3, 3)
    wps = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    penalty = Penalty.make(vehicle, params)
    if durations0 is None:
        durations0 = initial_durations(head, tail, wps, params.init_speed_m_s)
    T0 = np.asarray(durations0, dtype=float).reshape(-1)
    if len(T0) != len(wps) + 1:
        raise ValueError(f"{len(wps)} waypoints need {len(wps) + 1} durations, got {len(T0)}")
    n = params.pieces_per_segment
    T0, fixed, free0 = _split(head, tail, wps, T0, n)
    m = len(T0)
    free = np.setdiff1d(np.arange(m - 1), fixed)
    q = np.zeros((m - 1, 3))
    q[fixed] = wps

    def build(z: np.ndarray) -> Minco:
        q[free] = z[m:].reshape(-1, 3)
        return Minco.from_waypoints(head, tail, q.copy(), tau_to_T(z[:m]))

    F = cost_backend(m, params)
    if F is not None:  # the same cost as one CasADi function (minco.symbolic)
        fun = BufferedCost(F, head, tail, q, free, symbolic.parameters(vehicle, params))
    else:

        def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
            cost, gT, gq = total_cost(build(z), penalty, params)
            return cost, np.concatenate([gT * grad_tau(z[:m]), gq[free].ravel()])

    res = minimize(
        fun,
        np.concatenate([T_to_tau(T0), free0.ravel()]),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": params.max_iter, "gtol": params.gtol, "ftol": params.ftol},
    )
    traj = build(res.x)
    info = {
        "solve_s": time.perf_counter() - t0,
        "iterations": int(res.nit),
        "nfev": int(res.nfev),
        "cost": float(res.fun),
        "success": bool(res.success),
        "message": str(res.message),
        "total_time_s": traj.total_time,
        "segment_times_s": traj.durations.reshape(-1, n).sum(axis=1),
    }
    return traj, info
