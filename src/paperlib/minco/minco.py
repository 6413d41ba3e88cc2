"""Minimum-jerk MINCO trajectories (Wang, Zhou, Xu, Gao, T-RO 2022; GCOPTER ``minco.hpp``).

A MINCO trajectory of order ``s = 3`` is a piecewise quintic ``p(t)`` with ``M`` pieces;
piece ``i`` lives on local time ``[0, T_i]``::

    p_i(t) = c_i^T beta(t),   beta(t) = [1, t, t^2, t^3, t^4, t^5]^T,   c_i (6, 3)

Given the head state ``(p, v, a)`` at ``t = 0``, the tail state at ``t = sum T_i``, the
intermediate waypoints ``q_1..q_{M-1}`` (passed at the piece junctions) and the durations
``T``, the minimum-jerk coefficients solve the linear system ``A(T) c = b(q)`` (paper of
Wang et al., Thm. 2 and eq. (19)): 3 head rows, per junction one waypoint row and five
continuity rows (derivatives 0..4), 3 tail rows. ``A`` is banded (here 8 sub- and 2
super-diagonals), assembled directly in LAPACK band storage and factored once (``dgbtrf``);
the same factors give the coefficients and the adjoint solve (``dgbtrs``).

Gradients (Wang et al., Sec. V-B, eq. (55)-(57)). For a cost ``J(c, T)`` with partials
``dJ/dc`` and ``dJ/dT|_c``, the adjoint ``G = A^{-T} dJ/dc`` (one extra banded solve) gives

* ``dJ/dq_i = G[row of waypoint i]``  (b depends linearly on q),
* ``dJ/dT_i = dJ/dT_i|_c - sum_rows G_r . (dA_r/dT_i c)``; the rows that depend on ``T_i``
  hold ``beta^(d)(T_i)``, so ``dA_r/dT_i c = c_i^T beta^(d+1)(T_i)`` (one derivative up).

Units: positions in m, times in s, world frame (z up).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import factorial

import numpy as np
from scipy.linalg import lapack

NCOEF = 6  #: coefficients per piece and axis (quintic, s = 3)
LOWER, UPPER = 8, 2  #: band widths of A with this row ordering

# beta^(d)_k(t) = k!/(k-d)! t^(k-d) for k >= d, else 0; rows d = 0..6, columns k = 0..5.
_D = np.arange(7)[:, None]
_K = np.arange(NCOEF)[None, :]
_FACT = np.array(
    [[factorial(k) / factorial(k - d) if k >= d else 0.0 for k in range(NCOEF)] for d in range(7)]
)
_EXP = np.maximum(_K - _D, 0)
# Jerk energy of a piece per axis: [c3 c4 c5] (_JERK_GRAM * T**_JERK_POW) [c3 c4 c5]^T, and
# the jerk at its end: (_JERK_END * T**_JERK_END_POW) . [c3 c4 c5].
_JERK_GRAM = np.array([[36.0, 72.0, 120.0], [72.0, 192.0, 360.0], [120.0, 360.0, 720.0]])
_JERK_POW = np.array([[1, 2, 3], [2, 3, 4], [3, 4, 5]])
_JERK_END = np.array([6.0, 24.0, 60.0])
_JERK_END_POW = np.array([0, 1, 2])


def basis(t: np.ndarray | float, nd: int = 6) -> np.ndarray:
    """Derivative basis rows ``beta^(d)(t)`` for d = 0..nd-1.

    Parameters
    ----------
    t : (...) local times, s.
    nd : number of derivative orders (at most 7).

    Returns
    -------
    (..., nd, 6) array: ``p^(d)(t) = basis(t)[..., d, :] @ c``.
    """
    t = np.asarray(t, dtype=float)[..., None, None]
    return _FACT[:nd] * t ** _EXP[:nd]


#: Basis row of each of the six rows of a junction: the waypoint, then derivatives 0..4.
_JUNCTION_ROWS = np.array([0, 0, 1, 2, 3, 4])


@lru_cache(maxsize=128)
def _band_layout(M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LAPACK ``dgbtrf`` band storage of ``A`` for ``M`` pieces, T-dependent slots empty.

    ``A[i, j]`` lives at ``ab[LOWER + UPPER + i - j, j]`` (the first ``LOWER`` rows are
    room for the fill-in of the pivoted LU). Returns the template (read-only) and the band
    (row, column) of every entry that depends on the durations, in the order of
    :meth:`Minco.from_waypoints`: per junction its six rows by six columns, then the
    three tail rows by six columns.
    """
    n = NCOEF * M
    ab = np.zeros((2 * LOWER + UPPER + 1, n))
    off = LOWER + UPPER
    for k, v in enumerate((1.0, 1.0, 2.0)):  # head: p, v, a at t = 0
        ab[off, k] = v
    rows, cols = [], []
    for i in range(M - 1):
        r, c = 3 + 6 * i, 6 * i
        for d, f in enumerate((1.0, 1.0, 2.0, 6.0, 24.0)):  # -beta^(d)(0) of piece i+1
            ab[off + (r + 1 + d) - (c + 6 + d), c + 6 + d] = -f
        rr, cc = np.meshgrid(np.arange(r, r + 6), np.arange(c, c + 6), indexing="ij")
        rows.append(rr.ravel())
        cols.append(cc.ravel())
    rr, cc = np.meshgrid(np.arange(n - 3, n), np.arange(n - 6, n), indexing="ij")
    rows.append(rr.ravel())
    cols.append(cc.ravel())
    i, j = np.concatenate(rows), np.concatenate(cols)
    ab.setflags(write=False)
    return ab, off + i - j, j


def _factor(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Banded LU of ``A(T)`` (LAPACK ``dgbtrf``): factors and pivots."""
    M = len(T)
    template, br, bc = _band_layout(M)
    ab = template.copy()
    Bs = basis(T, 5)  # (M, 5, 6): derivatives 0..4 at the end of each piece
    ab[br, bc] = np.concatenate([Bs[:-1, _JUNCTION_ROWS].ravel(), Bs[-1, :3].ravel()])
    lu, piv, info = lapack.dgbtrf(ab, LOWER, UPPER, overwrite_ab=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"MINCO system is singular for durations {T}")
    return lu, piv


def _solve(lu: tuple[np.ndarray, np.ndarray], rhs: np.ndarray, transpose: bool) -> np.ndarray:
    """``A^{-1} rhs`` or, with ``transpose``, ``A^{-T} rhs`` from the factors of :func:`_factor`."""
    x, info = lapack.dgbtrs(lu[0], LOWER, UPPER, rhs, lu[1], trans=int(transpose))
    if info != 0:
        raise ValueError(f"dgbtrs: illegal argument {-info}")
    return x


@dataclass(frozen=True)
class Minco:
    """A minimum-jerk MINCO trajectory (immutable NumPy arrays).

    Attributes
    ----------
    coeffs : (M, 6, 3) polynomial coefficients per piece, ascending powers of local time.
    durations : (M,) piece durations T_i > 0, s.
    head, tail : (3, 3) boundary states, rows position (m), velocity (m/s),
        acceleration (m/s^2), world frame.
    waypoints : (M-1, 3) intermediate waypoints at the piece junctions, m.
    """

    coeffs: np.ndarray
    durations: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    waypoints: np.ndarray
    _lu: tuple[np.ndarray, np.ndarray]  # banded LU of A(T), kept for the adjoint solve

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_waypoints(
        cls,
        head: np.ndarray,
        tail: np.ndarray,
        waypoints: np.ndarray,
        durations: np.ndarray,
    ) -> Minco:
        """Solve ``A(T) c = b`` for the minimum-jerk coefficients.

        Parameters
        ----------
        head, tail : (3, 3) [p; v; a] at the start and the end, world frame.
        waypoints : (M-1, 3) intermediate waypoints, m (may be empty, shape (0, 3)).
        durations : (M,) positive piece durations, s.
        """
        head = np.asarray(head, dtype=float).reshape(3, 3)
        tail = np.asarray(tail, dtype=float).reshape(3, 3)
        T = np.asarray(durations, dtype=float).reshape(-1)
        M = len(T)
        wps = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        if wps.shape[0] != M - 1:
            raise ValueError(f"{M} durations need {M - 1} waypoints, got {wps.shape[0]}")
        if np.any(~np.isfinite(T)) or np.any(T <= 0):
            raise ValueError(f"durations must be finite and positive, got {T}")
        n = NCOEF * M
        b = np.zeros((n, 3))
        b[:3] = head
        b[3 : n - 3 : 6] = wps
        b[n - 3 :] = tail
        lu = _factor(T)
        c = _solve(lu, b, transpose=False)
        return cls(c.reshape(M, NCOEF, 3), T, head, tail, wps, lu)

    # ------------------------------------------------------------------ evaluation
    @property
    def n_pieces(self) -> int:
        return len(self.durations)

    @property
    def total_time(self) -> float:
        """Sum of the durations, s."""
        return float(np.sum(self.durations))

    @property
    def junction_times(self) -> np.ndarray:
        """(M+1,) global times of the piece boundaries, from 0 to the total time, s."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    def derivative(self, t: np.ndarray | float, order: int) -> np.ndarray:
        """``d^order p / dt^order`` at global times ``t`` (...), clipped to [0, total]: (..., 3)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.total_time)
        tj = self.junction_times
        k = np.clip(np.searchsorted(tj, t, side="right") - 1, 0, self.n_pieces - 1)
        beta = basis(t - tj[k], order + 1)[..., order, :]  # (..., 6)
        return np.einsum("...k,...kx->...x", beta, self.coeffs[k])

    def pos(self, t: np.ndarray | float) -> np.ndarray:
        """Position (..., 3), m."""
        return self.derivative(t, 0)

    def vel(self, t: np.ndarray | float) -> np.ndarray:
        """Velocity (..., 3), m/s."""
        return self.derivative(t, 1)

    def acc(self, t: np.ndarray | float) -> np.ndarray:
        """Acceleration (..., 3), m/s^2."""
        return self.derivative(t, 2)

    def jerk(self, t: np.ndarray | float) -> np.ndarray:
        """Jerk (..., 3), m/s^3."""
        return self.derivative(t, 3)

    def snap(self, t: np.ndarray | float) -> np.ndarray:
        """Snap (..., 3), m/s^4."""
        return self.derivative(t, 4)

    # ------------------------------------------------------------------ cost and gradients
    def energy_and_grad(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Control effort ``sum_i int_0^T_i |p_i'''(t)|^2 dt`` in closed form.

        Returns
        -------
        energy : m^2/s^5.
        grad_c : (M, 6, 3) partial derivative w.r.t. the coefficients.
        grad_T : (M,) partial derivative w.r.t. the durations at fixed coefficients.
        """
        c = self.coeffs[:, 3:]  # (M, 3, 3): c3, c4, c5 per axis
        T = self.durations
        # |j|^2 = (6c3 + 24c4 t + 60c5 t^2)^2 integrated over [0, T]: c^T Q(T) c per axis.
        Qc = (_JERK_GRAM * T[:, None, None] ** _JERK_POW) @ c
        gc = np.zeros_like(self.coeffs)
        gc[:, 3:] = 2.0 * Qc
        jT = ((_JERK_END * T[:, None] ** _JERK_END_POW)[:, None] @ c)[:, 0]  # j(T)
        return float(np.sum(c * Qc)), gc, np.sum(jT * jT, axis=1)  # d e / d T = |j(T)|^2

    def propagate_grad(
        self, grad_c: np.ndarray, grad_T: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Total gradients of a cost ``J(c(q, T), T)`` through ``A(T) c = b(q)``.

        Parameters
        ----------
        grad_c : (M, 6, 3) ``dJ/dc`` (partial).
        grad_T : (M,) ``dJ/dT`` at fixed coefficients (partial).

        Returns
        -------
        grad_T : (M,) total derivative w.r.t. the durations.
        grad_q : (M-1, 3) total derivative w.r.t. the intermediate waypoints.
        grad_head, grad_tail : (3, 3) total derivatives w.r.t. the boundary states.
        """
        M = self.n_pieces
        n = NCOEF * M
        G = _solve(self._lu, np.asarray(grad_c, dtype=float).reshape(n, 3), transpose=True)
        # dA/dT_i c: one derivative up on each T-dependent row of piece i.
        up = basis(self.durations, 7)[:, 1:] @ self.coeffs  # (M, 6, 3)
        gT = np.array(grad_T, dtype=float, copy=True)
        Gj = G[3 : n - 3].reshape(M - 1, 6, 3)
        gT[:-1] -= np.sum(Gj * up[:-1, _JUNCTION_ROWS], axis=(1, 2))
        gT[-1] -= np.sum(G[n - 3 :] * up[-1, :3])
        return gT, G[3 : n - 3 : 6].copy(), G[:3].copy(), G[n - 3 :].copy()


def tau_to_T(tau: np.ndarray) -> np.ndarray:
    """GCOPTER's C2 diffeomorphism R -> R+ from unconstrained ``tau`` to durations (s).

    ``T = tau^2/2 + tau + 1`` for ``tau > 0``, ``T = 2 / (tau^2 - 2 tau + 2)`` otherwise.
    """
    tau = np.asarray(tau, dtype=float)
    return np.where(tau > 0, (0.5 * tau + 1.0) * tau + 1.0, 2.0 / ((tau - 2.0) * tau + 2.0))


def T_to_tau(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tau_to_T` (``T > 0``)."""
    T = np.asarray(T, dtype=float)
    return np.where(
        T > 1,
        np.sqrt(np.maximum(2.0 * T - 1.0, 0)) - 1.0,
        1.0 - np.sqrt(np.maximum(2.0 / T - 1.0, 0)),
    )


def grad_tau(tau: np.ndarray) -> np.ndarray:
    """``dT/dtau`` of :func:`tau_to_T`."""
    tau = np.asarray(tau, dtype=float)
    den = (tau - 2.0) * tau + 2.0
    return np.where(tau > 0, tau + 1.0, 4.0 * (1.0 - tau) / (den * den))
