"""The transition thresholds against the trained net: track7 and the flower per setting.

    python benchmarks/transition_sweep.py [--model models] [--no-flower] [--d-in 0 1.0 ...]

The transition's entry and exit thresholds (``transition`` in params.yaml) are tuned to a
net: where it brakes before a waypoint decides whether the MINCO segment still has room
to pass it. For every combination of ``--pass-radius``, ``--v-in`` and ``--v-out`` (the
rest of params.yaml as it is) this flies paper Table II's track with
:func:`paperlib.evaluation.multi_waypoint.fly_transition` (the stage's own flight, terminal
hold included) and records t_f, E_max, the waypoint errors, the entry speeds and T_p; for
the settings that pass every track7 waypoint within ``multi_waypoint.pass_check_m`` it
also flies the 22-waypoint flower (the check the thresholds are not chosen on). Writes
``results/metrics/transition_sweep.json``; the row of the params.yaml setting is marked
``default``.

``--d-in`` adds an entry rule that is not in the library: once ``W_a`` is passed, the
transition through ``W_{a+1}`` also starts when the vehicle comes within ``d_in`` of it,
whatever its speed (a subclass of :class:`TransitionController` put in place of it for
the flights; 0, the default, is the library's rule alone).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from unittest import mock

import numpy as np

from paperlib import config, quad
from paperlib.control.transition import TransitionController
from paperlib.evaluation import multi_waypoint
from paperlib.evaluation.multi_waypoint import fly_transition, run_flower
from paperlib.evaluation.tracks import track7_task
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, shown

ROOT = Path(__file__).resolve().parents[1]


class EntryByDistance(TransitionController):
    """The library's transition, also entered within ``d_in_m`` of ``W_{a+1}``."""

    d_in_m = 0.0

    def _entry_due(self, t: float, xh: np.ndarray, thrust: float) -> bool:
        if super()._entry_due(t, xh, thrust):
            return True
        a = self.pair
        if not self._passed or a + 1 not in self.exits or t - self._t_net < self.tp.min_leg_s:
            return False
        return float(np.linalg.norm(xh[0, quad.P] - self.wps[a + 1])) <= self.d_in_m


@contextmanager
def entry_within(d_in: float) -> Iterator[None]:
    """Fly :mod:`paperlib.evaluation.multi_waypoint`'s transitions with :class:`EntryByDistance`."""
    cls = type("EntryWithin", (EntryByDistance,), {"d_in_m": d_in})
    with mock.patch.object(multi_waypoint, "TransitionController", cls):
        yield


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"), help="model directory")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--pass-radius", type=float, nargs="+", default=[0.5, 0.75, 1.0, 1.25])
    ap.add_argument("--v-in", type=float, nargs="+", default=[4.0, 6.0, 8.0])
    ap.add_argument("--v-out", type=float, nargs="+", default=[3.5, 5.0])
    ap.add_argument("--d-in", type=float, nargs="+", default=[0.0], help="entry distance, m")
    ap.add_argument("--no-flower", action="store_true", help="track7 only")
    ap.add_argument("--out", default=str(ROOT / "results/metrics/transition_sweep.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    mw, tp0 = P.multi_waypoint, P.transition
    task = track7_task()
    rows = []
    grid = list(itertools.product(a.pass_radius, a.v_in, a.v_out, a.d_in))
    for r, v_in, v_out, d_in in grid:
        tr = tp0.model_copy(update={"pass_radius_m": r, "v_in_m_s": v_in, "v_out_m_s": v_out})
        Pk = P.model_copy(update={"transition": tr})
        t0 = time.perf_counter()
        with entry_within(d_in):
            f, tc = fly_transition(policy, task, Pk, sp, mw.t_max_s)
        row = {
            "pass_radius_m": r,
            "v_in_m_s": v_in,
            "v_out_m_s": v_out,
            "d_in_m": d_in,
            "default": (r, v_in, v_out, d_in)
            == (tp0.pass_radius_m, tp0.v_in_m_s, tp0.v_out_m_s, 0.0),
            "track7_tf_s": float(f.tf_s) if np.isfinite(f.tf_s) else None,
            "track7_emax_m": f.emax_m,
            "track7_errors_m": f.errors_m.round(4).tolist(),
            "track7_all_within": bool(np.all(f.errors_m <= mw.pass_check_m)),
            "track7_entry_speeds_m_s": [round(x.v_in, 2) for x in tc.records],
            "track7_tp_ms": (tc.tp_s * 1e3).round(2).tolist(),
        }
        if row["track7_all_within"] and not a.no_flower:
            with entry_within(d_in):
                _, fm = run_flower(policy, Pk, sp, mw.pass_check_m)
            keys = ("flower_completed", "flower_emax_m", "flower_tf_s", "flower_min_speed_m_s")
            row |= {k: fm[k] for k in keys}
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        line = (
            f"r={r:.2f} v_in={v_in:.1f} v_out={v_out:.1f} d_in={d_in:.1f}: "
            f"track7 t_f={row['track7_tf_s']} "
            f"E_max={row['track7_emax_m']:.3f} entries {row['track7_entry_speeds_m_s']}"
        )
        if "flower_emax_m" in row:
            line += f" flower E_max={row['flower_emax_m']:.3f} done={row['flower_completed']}"
        print(line, flush=True)
    out = {
        "model": shown(a.model),
        "model_sha256": hashlib.sha256((Path(a.model) / CHECKPOINT).read_bytes()).hexdigest(),
        "pass_check_m": mw.pass_check_m,
        "rows": rows,
        "machine": machine(),
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
