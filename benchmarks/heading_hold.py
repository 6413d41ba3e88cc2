"""How the heading plans pass wp1, and the time price of holding the heading around the pass.

    python benchmarks/heading_hold.py [-n 16] [--nodes 0 1 2] [--tol-deg 5]

Plans the first ``n`` tasks of the heading dataset (``heading_params``: its tolerance,
yaw-rate bound and node rounding) with ``heading_hold = (K, tol)`` for each K of
``--nodes`` (0: the paper's constraint, at the pass node alone). For each plan: t_f, the
planned heading's rate of change at wp1 (Euler yaw, which tilt couples to the roll and
pitch rates) and the largest heading error within ``--window-ms`` of the pass, i.e. the
heading a flight meets when it passes wp1 that much early or late. Plans only, no net
(README: Headings). Writes ``results/metrics/heading_hold_plans.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad
from paperlib.dataset.generate import rate_cost
from paperlib.dataset.headings import with_headings
from paperlib.dataset.tasks import sample_task
from paperlib.evaluation.heading import heading_params
from paperlib.planning import Trajectory
from paperlib.planning.multiphase import MultiPhasePlanner
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def pass_heading(tr: Trajectory, window_s: float) -> tuple[float, float]:
    """(|d psi/dt| at wp1, rad/s; largest heading error within +-window_s of the pass, deg)."""
    t1, psi1 = tr.wp_times[0], tr.task.headings[0]
    yaw = np.unwrap([quad.quat_yaw(q) for q in tr.x[:, quad.Q]])
    at = lambda t: np.interp(t, tr.t, yaw)  # noqa: E731
    rate = abs(at(t1 + 0.02) - at(t1 - 0.02)) / 0.04
    err = max(abs(quad.wrap_angle(at(t1 + d) - psi1)) for d in (-window_s, 0.0, window_s))
    return float(rate), float(np.rad2deg(err))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=16, help="heading dataset tasks planned")
    ap.add_argument("--nodes", type=int, nargs="+", default=[0, 1, 2], help="K of the hold")
    ap.add_argument("--tol-deg", type=float, default=5.0, help="tolerance of the hold, deg")
    ap.add_argument("--window-ms", type=float, default=30.0, help="pass early or late by")
    ap.add_argument("--codegen", action="store_true", help="compile the NLPs (1 min each)")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--out", default=str(ROOT / "results/metrics/heading_hold_plans.json"))
    a = ap.parse_args()
    P = heading_params(config.load(a.params))
    veh, ds = P.vehicle.to_vehicle(), P.dataset
    pp = P.planner.model_copy(update={"codegen": a.codegen})  # the same optima either way
    tasks = [
        with_headings(sample_task(P.seed, i, P.box, ds.min_leg_m), P.seed, i, ds.heading_range_deg)
        for i in range(a.n)
    ]
    plans: dict[int, list[Trajectory | None]] = {}
    for k in a.nodes:
        hold = (k, float(np.deg2rad(a.tol_deg)) if k else 0.0)
        planner = MultiPhasePlanner(veh, pp, ds.d_tol_m, rate_cost(P), hold)
        plans[k] = [tr if (tr := planner.plan(t, strict=False)).ok else None for t in tasks]
    both = [i for i in range(a.n) if all(plans[k][i] is not None for k in a.nodes)]
    base = a.nodes[0]
    rows = []
    for k in a.nodes:
        m = np.array([pass_heading(plans[k][i], a.window_ms / 1e3) for i in both])
        r = np.array([plans[k][i].t_final / plans[base][i].t_final for i in both])
        rows.append(
            {
                "hold_nodes": k,
                "n_solved": sum(tr is not None for tr in plans[k]),
                "tf_ratio_to_first_median": float(np.median(r)),
                "tf_ratio_to_first_max": float(r.max()),
                "yaw_rate_at_wp1_rad_s_median": float(np.median(m[:, 0])),
                "yaw_rate_at_wp1_rad_s_max": float(m[:, 0].max()),
                "heading_err_within_window_deg_median": float(np.median(m[:, 1])),
                "heading_err_within_window_deg_max": float(m[:, 1].max()),
            }
        )
        print(rows[-1], flush=True)
    out = {
        "n_tasks": a.n,
        "n_solved_by_all": len(both),
        "hold_tol_deg": a.tol_deg,
        "window_ms": a.window_ms,
        "heading_range_deg": ds.heading_range_deg,
        "d_tol_m": ds.d_tol_m,
        "by_hold_nodes": rows,
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
