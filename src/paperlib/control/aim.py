"""Aim correction: the net's first target shifted against its own predicted miss of wp1.

The net passes wp1 a median 0.12 m away, and about 7 % of the held-out flights miss the
0.3 m pass radius on their first approach and loop back (README: where the mean t_f
goes). Before the pass, :class:`AimedWNCNetController` predicts the net's own closed-loop
approach with the model: :func:`paperlib.sim.simulate` from the delayed observation,
the net aiming at wp1, ``horizon_s`` ahead. Where the predicted closest approach falls
inside the horizon, the net is fed ``wp1 - gain * miss`` in place of ``wp1``. After the
pass (the pass test reads the true wp1) nothing changes. Not the paper's controller and
not used by any stage; ``benchmarks/aim_correction.py`` measures it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib import quad, sim
from paperlib.config import SimParams
from paperlib.control.wncnet import Policy, WNCNetController


@dataclass(frozen=True)
class AimParams:
    """gain: share of the predicted miss the aim moves against it; horizon_s: prediction
    length, s; window_m: predict only within this distance of wp1, m."""

    gain: float = 1.0
    horizon_s: float = 0.5
    window_m: float = 3.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and self.gain >= 0):
            raise ValueError(f"aim gain must be finite and >= 0, got {self.gain}")
        if not (self.horizon_s > 0 and self.window_m > 0):
            raise ValueError(
                f"aim horizon_s and window_m must be > 0, got {self.horizon_s}, {self.window_m}"
            )


class AimedWNCNetController(WNCNetController):
    """:class:`~paperlib.control.wncnet.WNCNetController` with the aim correction.

    ``sim_params``: the simulator the prediction runs (the delay the net was trained
    for); the other arguments are those of the plain controller.

    Attributes
    ----------
    offset : (B, 3) the last aim shift of each vehicle, m (zero after the pass).
    """

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        wp1: np.ndarray,
        wp2: np.ndarray,
        sim_params: SimParams,
        aim: AimParams,
        **kwargs,
    ) -> None:
        self.sim_params, self.aim = sim_params, aim
        self.offset = np.zeros((0, 3))
        super().__init__(policy, vehicle, wp1, wp2, **kwargs)

    def predicted_miss(
        self, obs: np.ndarray, wp1: np.ndarray, wp2: np.ndarray, headings: np.ndarray | None
    ) -> np.ndarray:
        """(n, 3) closest predicted approach minus ``wp1`` of the net aiming at ``wp1``
        from the observations ``obs`` (n, 14); NaN where it is not inside the horizon."""
        inner = WNCNetController(
            self.policy, self.veh, wp1, wp2, headings=headings, pass_radius_m=None
        )
        r = sim.simulate(
            obs[:, : quad.NX], inner, self.veh, self.sim_params, self.aim.horizon_s,
            thrust0=obs[:, quad.NX],
        )  # fmt: skip
        d = np.linalg.norm(r.x[:, :, quad.P] - wp1[:, None], axis=-1)
        k = np.argmin(d, axis=1)
        miss = r.x[np.arange(len(obs)), k, quad.P] - wp1
        miss[k == d.shape[1] - 1] = np.nan
        return miss

    def _targets(
        self, obs: np.ndarray, ok: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        wp1, wp2, hd = super()._targets(obs, ok)
        n = len(obs)
        true1 = np.broadcast_to(self.wp1, (n, 3))
        passed = self.passed if self.pass_test is not None else np.zeros(n, dtype=bool)
        self.offset = np.zeros((n, 3))
        with np.errstate(invalid="ignore"):
            near = np.linalg.norm(obs[:, quad.P] - true1, axis=1) < self.aim.window_m
        act = np.flatnonzero(ok & ~passed & near)
        if len(act) == 0 or self.aim.gain == 0:
            return wp1, wp2, hd
        hd_all = None if self.headings is None else np.broadcast_to(self.headings, (n, 2))[act]
        wp2_all = np.broadcast_to(self.wp2, (n, 3))
        miss = self.predicted_miss(obs[act], true1[act], wp2_all[act], hd_all)
        self.offset[act] = np.nan_to_num(-self.aim.gain * miss)
        return wp1 + self.offset[ok], wp2, hd
