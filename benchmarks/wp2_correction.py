"""The aim correction's idea at wp2: the net's hover target shifted against its own
predicted overshoot (tried, not adopted; docs/results.md, after the aim correction).

    python benchmarks/wp2_correction.py [--model models] [--n 300] [--setting JSON ...]

First measures how the plain net loses its hovers on the ``sim_compare`` held-out tasks
(arrival speed, the overshoot past wp2 and when it peaks, when the speed peaked before
the arrival, the share of the thrust limit before it; held against lost). Then flies the
same tasks with :class:`OvershootCorrected`: after the pass, each control step simulates
the net's own closed loop toward wp2 ``horizon_s`` ahead (``paperlib.sim``, from the
delayed observation), takes the farthest predicted point after the path enters the
arrival ball, and gives the net ``wp2 - gain * (that point - wp2)`` (less a ``dead_m``
dead zone) as both its targets. Under the kernel's numerical pins (it restarts itself
with them), so the plain run gives the stage's own flights. Writes
``results/metrics/wp2_correction.json``.
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from aim_correction import fly_held_out
from control_rate import held_out
from paperlib import config, quad, sim
from paperlib.config import SimParams
from paperlib.control.wncnet import Policy, WNCNetController
from paperlib.evaluation.metrics import FlightMetrics
from planner import provenance, restart_pinned, write_result

ROOT = Path(__file__).resolve().parents[1]


class OvershootCorrected(WNCNetController):
    """The plain controller, its wp2 input moved against the predicted overshoot.

    ``gain``: share of the overshoot the target moves; ``horizon_s``: prediction length;
    ``dead_m``: overshoot ignored; ``window_m``: predict only this near wp2;
    ``until_arrival``: stop correcting once the vehicle was within ``arrival_m``.
    """

    def __init__(
        self,
        policy: Policy,
        vehicle: quad.Vehicle,
        wp1: np.ndarray,
        wp2: np.ndarray,
        sim_params: SimParams,
        gain: float = 1.0,
        horizon_s: float = 0.8,
        dead_m: float = 0.1,
        window_m: float = 3.0,
        until_arrival: bool = True,
        **kwargs,
    ) -> None:
        if not (gain >= 0 and horizon_s > 0 and dead_m >= 0 and window_m > 0):
            raise ValueError(f"bad correction: gain {gain}, horizon {horizon_s}, dead {dead_m}")
        self.sp, self.gain, self.horizon_s = sim_params, gain, horizon_s
        self.dead_m, self.window_m, self.until_arrival = dead_m, window_m, until_arrival
        self.arrival_m = sim_params.arrival_radius_m
        self.arrived = np.zeros(0, dtype=bool)
        super().__init__(policy, vehicle, wp1, wp2, **kwargs)

    def overshoot(self, obs: np.ndarray, wp2: np.ndarray) -> np.ndarray:
        """(n, 3) farthest predicted point after the arrival minus ``wp2``, less the dead
        zone; zero where the prediction does not arrive inside the horizon."""
        inner = WNCNetController(self.policy, self.veh, wp2, wp2, pass_radius_m=None)
        r = sim.simulate(
            obs[:, : quad.NX], inner, self.veh, self.sp, self.horizon_s, thrust0=obs[:, quad.NX]
        )
        p = r.x[:, :, quad.P]
        d = np.linalg.norm(p - wp2[:, None], axis=-1)
        inside = d < self.arrival_m
        after = np.arange(d.shape[1])[None] >= np.argmax(inside, axis=1)[:, None]
        far = np.argmax(np.where(after, d, -1.0), axis=1)
        vec = p[np.arange(len(obs)), far] - wp2
        n = np.linalg.norm(vec, axis=1)
        keep = inside.any(axis=1) & (n > self.dead_m)
        return vec * np.where(keep, (n - self.dead_m) / np.maximum(n, 1e-12), 0.0)[:, None]

    def _targets(
        self, obs: np.ndarray, ok: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        wp1, wp2, hd = super()._targets(obs, ok)
        n = len(obs)
        true2 = np.broadcast_to(self.wp2, (n, 3))
        if len(self.arrived) != n:
            self.arrived = np.zeros(n, dtype=bool)
        with np.errstate(invalid="ignore"):
            dist = np.linalg.norm(obs[:, quad.P] - true2, axis=1)
            self.arrived |= dist < self.arrival_m
            sel = ok & self.passed & (dist < self.window_m)
        if self.until_arrival:
            sel &= ~self.arrived
        act = np.flatnonzero(sel)
        if len(act) == 0 or self.gain == 0:
            return wp1, wp2, hd
        off = np.zeros((n, 3))
        off[act] = -self.gain * self.overshoot(obs[act], true2[act])
        shift, passed = off[ok], self.passed[ok][:, None]
        return np.where(passed, wp1 + shift, wp1), wp2 + shift, hd


def hover_losses(res: sim.SimResult, fm: FlightMetrics, wp2: np.ndarray, P: config.Params) -> dict:
    """How the arrived flights that lose the hover differ from those that hold it
    (medians; the thrust share is the mean share of the control steps at the limit)."""
    t, check = res.t, P.hold.check_s
    held = fm.held(P.hold.check_radius_m)
    thrust_max = P.vehicle.to_vehicle().thrust_max_N
    rows = []
    for b in np.flatnonzero(np.isfinite(fm.tf_s)):
        p, speed = res.x[b, :, quad.P], np.linalg.norm(res.x[b, :, quad.V], axis=1)
        k = int(np.searchsorted(t, fm.tf_s[b]))
        win = np.flatnonzero((t >= fm.tf_s[b]) & (t <= fm.tf_s[b] + check))
        d = np.linalg.norm(p - wp2[b], axis=1)
        kf = win[np.argmax(d[win])]
        approach = (wp2[b] - p[k]) / np.linalg.norm(wp2[b] - p[k])
        pre = (t >= fm.tf_s[b] - 0.5) & (t < fm.tf_s[b])
        rows.append(
            {
                "held": bool(held[b]),
                "arrival_speed_m_s": speed[k],
                "largest_distance_m": d[kf],
                "past_wp2_along_approach_m": (p[kf] - wp2[b]) @ approach,
                "peak_after_arrival_s": t[kf] - fm.tf_s[b],
                "speed_peak_before_arrival_s": fm.tf_s[b] - t[np.argmax(speed[:k])],
                "thrust_at_limit_last_0_5_s": (res.cmd[b, pre, 0] >= thrust_max - 1e-6).mean(),
                "final_distance_m": d[win[-1]],
            }
        )
    df = pd.DataFrame(rows)
    out = {}
    for name, group in (("lost", df[~df.held]), ("held", df[df.held])):
        stats = group.drop(columns="held").median().to_dict()
        stats["thrust_at_limit_last_0_5_s"] = float(group.thrust_at_limit_last_0_5_s.mean())
        out[name] = {"n": len(group), **{k: float(v) for k, v in stats.items()}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--tasks", default=str(ROOT / "results/tables/sim_compare_tasks.csv"))
    ap.add_argument("--n", type=int, default=300, help="the first N tasks only")
    ap.add_argument(
        "--setting",
        nargs="*",
        default=[
            '{"gain": 1, "until_arrival": false}',
            '{"gain": 1}',
            '{"gain": 3}',
            '{"gain": 3, "horizon_s": 0.5, "dead_m": 0}',
        ],
        help="OvershootCorrected keyword arguments, as JSON",
    )
    ap.add_argument("--out", default=str(ROOT / "results/metrics/wp2_correction.json"))
    a = ap.parse_args()
    restart_pinned()
    P = config.load(a.params)
    model = Path(a.model)
    tasks = pd.read_csv(a.tasks).iloc[: a.n]
    plain, res, fm = fly_held_out(P, model, tasks, lambda sp: WNCNetController)
    wp2 = held_out(P, tasks["task"].to_numpy())[2]
    runs = []
    for s in a.setting:
        kw = json.loads(s)

        def controller(sp: SimParams, kw: dict = kw) -> partial:
            return partial(OvershootCorrected, sim_params=sp, **kw)

        runs.append({"setting": kw, **fly_held_out(P, model, tasks, controller)[0]})
    out = {
        "n_tasks": len(tasks),
        "plain": plain,
        "hover_losses_plain": hover_losses(res, fm, wp2, P),
        "corrected": runs,
        **provenance(model),
    }
    write_result(out, a.out)


if __name__ == "__main__":
    main()
