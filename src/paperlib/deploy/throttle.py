"""Calibrated map between collective thrust (N) and the normalised throttle (0..1) of MAVLink.

SET_ATTITUDE_TARGET carries a normalised thrust; the net commands newtons. The map is
the quadratic ``u(T) = a T + b T^2`` through three calibration points: ``(0, 0)``,
``(m g, hover_throttle)`` (read off a hover log) and ``(T_max, 1)`` (bench-measured full
thrust). It must be increasing on ``[0, T_max]``; a calibration that is not is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ThrottleCurve:
    """Thrust <-> throttle map.

    Parameters
    ----------
    hover_thrust_N : thrust that holds hover, m g, N (> 0).
    hover_throttle : normalised throttle measured at hover, in (0, 1).
    max_thrust_N : thrust at full throttle, N (> hover_thrust_N).
    """

    hover_thrust_N: float
    hover_throttle: float
    max_thrust_N: float
    a: float = field(init=False)  #: linear coefficient, 1/N
    b: float = field(init=False)  #: quadratic coefficient, 1/N^2

    def __post_init__(self) -> None:
        th, h, tm = self.hover_thrust_N, self.hover_throttle, self.max_thrust_N
        if not (th > 0 and tm > th):
            raise ValueError(f"need 0 < hover_thrust_N ({th}) < max_thrust_N ({tm})")
        if not 0 < h < 1:
            raise ValueError(f"hover_throttle must lie in (0, 1), got {h}")
        a, b = np.linalg.solve([[th, th * th], [tm, tm * tm]], [h, 1.0])
        if a <= 0 or a + 2 * b * tm <= 0:
            r = th / tm
            lo, hi = r * r, 2 * r - r * r
            raise ValueError(
                f"hover_throttle {h} gives a non-monotone thrust curve for hover {th} N and "
                f"max {tm} N; it must lie in ({lo:.3f}, {hi:.3f})"
            )
        object.__setattr__(self, "a", float(a))
        object.__setattr__(self, "b", float(b))

    def throttle(self, thrust_N: np.ndarray | float) -> np.ndarray | float:
        """Normalised throttle for a thrust (N), clipped to [0, 1]."""
        t = np.clip(np.asarray(thrust_N, dtype=float), 0.0, self.max_thrust_N)
        return np.clip(self.a * t + self.b * t * t, 0.0, 1.0)[()]

    def thrust(self, throttle: np.ndarray | float) -> np.ndarray | float:
        """Thrust (N) for a normalised throttle (clipped to [0, 1]); inverse of :meth:`throttle`."""
        u = np.clip(np.asarray(throttle, dtype=float), 0.0, 1.0)
        # root of b T^2 + a T - u = 0 on [0, T_max], written without cancellation
        return (2 * u / (self.a + np.sqrt(np.maximum(self.a**2 + 4 * self.b * u, 0.0))))[()]
