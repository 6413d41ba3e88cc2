"""The cost of :mod:`paperlib.minco.optimize` as one CasADi function, for the online solves.

:func:`paperlib.minco.optimize.total_cost` evaluates ``rho T + energy + penalties`` and its
gradient in NumPy: a banded solve, its adjoint and the sampled flatness penalties take
about 60 small array operations, 0.2-0.4 ms per evaluation whatever the size, most of it
interpreter overhead. The transition segments of :mod:`paperlib.control.transition` have
two pieces, so their T_p (paper: <= 10 ms) is that overhead times the 30-80 evaluations
of L-BFGS. Here the same cost, for a fixed number of pieces ``M`` and samples ``K``, is
one CasADi SX expression with its gradient by reverse-mode AD, evaluated by CasADi's
virtual machine (no compiler needed, so it runs on a companion computer too): about
0.1 ms for ``M = 2, K = 16``.

It is the same formula as the NumPy reference (same MINCO system, closed-form jerk
energy, trapezoid samples, cubic penalties through the flatness map with drag), and
``tests/test_minco.py`` holds the two to 1e-9 in value and gradient; the NumPy one stays
the reference and serves whole tracks (many pieces, where its banded algebra scales).
Select it with ``backend: casadi`` (``minco``, ``transition.minco_backend``).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from functools import lru_cache

import casadi as ca
import numpy as np

from paperlib.config import MincoParams
from paperlib.minco.flatness import check_drag
from paperlib.minco.minco import _FACT, _JUNCTION_ROWS, NCOEF
from paperlib.planning.transcription import cache_dir
from paperlib.quad import GRAVITY, Vehicle

#: C compiler flags of :func:`compiled` (the planner's default; -O2/-O3 were not faster).
CFLAGS = ("-O1",)

#: Order of the entries of the parameter vector of :func:`cost_function`.
PARAMETERS = (
    "rho", "v_max", "t_lo", "t_hi", "cos_tilt_max", "rate_max",
    "w_speed", "w_thrust", "w_tilt", "w_rate", "mass", "d_h", "d_dz",
)  # fmt: skip


def parameters(veh: Vehicle, p: MincoParams) -> np.ndarray:
    """The parameter vector (len(PARAMETERS),) of :func:`cost_function` for ``veh`` and ``p``."""
    dh, dd = check_drag(veh)
    return np.array(
        [
            p.rho,
            p.v_max_m_s,
            veh.thrust_min_N + p.thrust_margin_N,
            veh.thrust_max_N - p.thrust_margin_N,
            np.cos(p.tilt_max_rad),
            p.tilt_rate_max_rad_s,
            p.w_speed,
            p.w_thrust,
            p.w_tilt,
            p.w_rate,
            veh.mass_kg,
            dh,
            dd,
        ]
    )


def _row(t: ca.SX, d: int) -> ca.SX:
    """Basis row ``beta^(d)(t)`` (1, 6) of :func:`paperlib.minco.minco.basis`."""
    return ca.horzcat(*[_FACT[d, k] * t ** (k - d) if k >= d else ca.SX(0) for k in range(NCOEF)])


def _cube(g: ca.SX, w: ca.SX) -> ca.SX:
    return w * ca.fmax(g, 0) ** 3


@lru_cache(maxsize=8)
def cost_function(M: int, K: int) -> ca.Function:
    """``(tau (M,), head (3,3), tail (3,3), q (M-1,3), prm) -> (J, dJ/dtau, dJ/dq)``.

    ``tau`` are the unconstrained variables of :func:`paperlib.minco.minco.tau_to_T`, ``q``
    the junction points, ``prm`` the vector of :func:`parameters`; ``K`` trapezoid
    intervals per piece. Built once per ``(M, K)`` and process.
    """
    if M < 1 or K < 1:
        raise ValueError(f"need M >= 1 pieces and K >= 1 samples, got M={M}, K={K}")
    tau = ca.SX.sym("tau", M)
    head, tail = ca.SX.sym("head", 3, 3), ca.SX.sym("tail", 3, 3)
    q = ca.SX.sym("q", M - 1, 3)
    prm = ca.SX.sym("prm", len(PARAMETERS))
    P = dict(zip(PARAMETERS, ca.vertsplit(prm), strict=True))
    T = ca.if_else(tau > 0, (0.5 * tau + 1.0) * tau + 1.0, 2.0 / ((tau - 2.0) * tau + 2.0))
    # A(T) c = b(q), row ordering of paperlib.minco.minco (head, junctions, tail).
    n = NCOEF * M
    A, b = ca.SX(n, n), ca.SX(n, 3)
    for d in range(3):
        A[d, d] = _FACT[d, d]
        b[d, :] = head[d, :]
    for i in range(M - 1):
        r, c = 3 + 6 * i, 6 * i
        for k, d in enumerate(_JUNCTION_ROWS):
            A[r + k, c : c + 6] = _row(T[i], int(d))
            if k > 0:
                A[r + k, c + 6 + d] = -_FACT[d, d]
        b[r, :] = q[i, :]
    for d in range(3):
        A[n - 3 + d, n - 6 :] = _row(T[M - 1], d)
        b[n - 3 + d, :] = tail[d, :]
    C = ca.solve(A, b)
    e3 = ca.DM([0.0, 0.0, 1.0])
    J = P["rho"] * ca.sum1(T)
    for i in range(M):
        ci, Ti = C[6 * i : 6 * i + 6, :], T[i]
        c3, c4, c5 = ci[3, :], ci[4, :], ci[5, :]
        J += (  # closed-form jerk energy (minco.Minco.energy_and_grad)
            36 * Ti * ca.dot(c3, c3)
            + 144 * Ti**2 * ca.dot(c3, c4)
            + 240 * Ti**3 * ca.dot(c3, c5)
            + 192 * Ti**3 * ca.dot(c4, c4)
            + 720 * Ti**4 * ca.dot(c4, c5)
            + 720 * Ti**5 * ca.dot(c5, c5)
        )
        pen = 0
        for j in range(K + 1):
            t = Ti * (j / K)
            v, a, jk = ((_row(t, d) @ ci).T for d in (1, 2, 3))
            f = a + GRAVITY * e3 + P["d_h"] * v  # flatness map (minco.flatness)
            nf = ca.norm_2(f)
            z = f / nf
            thrust = P["mass"] * (nf + P["d_dz"] * ca.dot(z, v))
            fd = jk + P["d_h"] * a
            nn = nf * nf
            s = ca.dot(f, fd)
            rate_sq = ca.dot(fd, fd) / nn - s * s / (nn * nn)
            pj = (
                _cube(ca.dot(v, v) - P["v_max"] ** 2, P["w_speed"])
                + _cube(thrust - P["t_hi"], P["w_thrust"])
                + _cube(P["t_lo"] - thrust, P["w_thrust"])
                + _cube(P["cos_tilt_max"] - z[2], P["w_tilt"])
                + _cube(rate_sq - P["rate_max"] ** 2, P["w_rate"])
            )
            pen += (0.5 if j in (0, K) else 1.0) * pj
        J += Ti / K * pen
    gt, gq = ca.gradient(J, tau), ca.jacobian(J, ca.vec(q))
    return ca.Function(
        f"minco_cost_{M}_{K}",
        [tau, head, tail, q, prm],
        [J, gt, ca.reshape(gq, M - 1, 3)],
        ["tau", "head", "tail", "q", "prm"],
        ["J", "grad_tau", "grad_q"],
    )


@lru_cache(maxsize=8)
def compiled(M: int, K: int) -> ca.Function:
    """:func:`cost_function` compiled to C (gcc), cached on disk under a hash of its code.

    About twice as fast as the virtual machine; the first call in a fresh cache compiles
    for about 5 s (``$PAPERLIB_CACHE`` or ``~/.cache/paperlib``, as the planner's NLPs).
    """
    f = cost_function(M, K)
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, f"{f.name()}.c")
        gen = ca.CodeGenerator(f"{f.name()}.c")
        gen.add(f)
        gen.generate(tmp + os.sep)
        with open(src, "rb") as fh:
            code = fh.read()
        digest = hashlib.sha256(code + " ".join(CFLAGS).encode()).hexdigest()[:16]
        lib = cache_dir() / f"{f.name()}-{digest}.so"
        if not lib.exists():
            lib.parent.mkdir(parents=True, exist_ok=True)
            part = lib.with_suffix(f".{os.getpid()}.part")
            cmd = ["gcc", "-fPIC", "-shared", *CFLAGS, src, "-o", str(part)]
            try:
                subprocess.run(cmd, check=True, capture_output=True)
            except (OSError, subprocess.CalledProcessError) as e:
                err = getattr(e, "stderr", b"") or b""
                raise RuntimeError(
                    f"MINCO backend 'compiled' could not compile {f.name()} with gcc ({e}; "
                    f"{err.decode(errors='replace')[-300:]}); use backend 'casadi' (no compiler)"
                ) from e
            os.replace(part, lib)  # atomic: concurrent processes never load half a library
    return ca.external(f.name(), str(lib))
