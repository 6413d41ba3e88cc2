"""Loops back to wp1: held-out flights whose first approach misses the pass radius.

    python benchmarks/wp1_loops.py [--model models]   # ~1 min

With ``train.switch_after_pass`` the net's first target is wp2 only once wp1 counts as
passed (closest approach within ``train.pass_radius_m``). A flight whose first approach
misses that radius keeps wp1 as its target and, DAgger having taught it to, turns back
for a second pass: it may still succeed, late. This flies the ``sim_compare`` tasks
(drawn again from the stage's seed, their planned t_f read from the committed
``results/tables/sim_compare_tasks.csv``, so no plan is needed) with the net alone, as
the stage does, under the kernel's numerical pins (it restarts itself with them: the
plain run gives the stage's flights to the last digit), and splits them by their first
approach to wp1 (the first local minimum of the distance below 1.5 m): how many miss the
radius, how many of those come back closer, and the t_f ratio (the stage's: mean net t_f
over mean planned t_f, arrived flights) and success with and without those loops.
``--online-radius`` flies the same net again with the controller's pass radius widened
(``pass_radius_m`` of the policy, the net's training unchanged): a first approach within
it no longer loops. Writes
``results/metrics/wp1_loops.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

from control_rate import held_out, stage_alone_tf
from paperlib import config, quad
from paperlib.evaluation.metrics import fly_two_waypoint
from paperlib.policy.export import CHECKPOINT, load_policy
from planner import machine, pinned, restart_pinned

ROOT = Path(__file__).resolve().parents[1]
NEAR_M = 1.5  #: a local minimum of the distance to wp1 below this is an approach, m


def first_approach(d1: np.ndarray) -> int:
    """Index of a flight's first closest approach to wp1: the first local minimum of the
    distances ``d1`` (n,) below :data:`NEAR_M` (the last instant if there is none)."""
    k = np.nonzero((d1[1:-1] <= d1[:-2]) & (d1[1:-1] < d1[2:]) & (d1[1:-1] < NEAR_M))[0]
    return int(k[0]) + 1 if len(k) else len(d1) - 1


def loop_stats(
    P: config.Params,
    stage_tasks: pd.DataFrame,
    model_dir: Path,
    online_radius_m: float | None = None,
) -> dict:
    """First-approach misses and loops of the net alone on the stage's held-out tasks
    (``stage_tasks``: its table); ``online_radius_m``: the controller's pass radius
    (None: the net's own)."""
    ids = stage_tasks["task"].to_numpy()
    policy, ck = load_policy(model_dir)
    if online_radius_m is not None:
        policy.pass_radius_m = online_radius_m
    starts, wp1, wp2 = held_out(P, ids)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    veh = P.vehicle.to_vehicle()
    res, fm, _ = fly_two_waypoint(
        policy, starts, wp1, wp2, veh, sp, P.sim_compare.t_max_s, settle_s=P.hold.check_s
    )
    cpc_tf = stage_tasks["cpc_tf_s"].to_numpy()
    r = P.sim_compare.success_wp1_radius_m
    first = np.empty(len(ids))
    for b in range(len(ids)):
        d1 = np.linalg.norm(res.x[b, :, quad.P] - wp1[b], axis=-1)
        first[b] = d1[first_approach(d1)]
    miss = first > P.train.pass_radius_m
    loop = miss & (fm.wp1_err_m < first - 0.02)
    ok = fm.success(r, P.hold.check_radius_m)
    arrived = np.isfinite(fm.tf_s)

    def ratio(sel: np.ndarray) -> float:
        """The stage's t_f ratio (mean net t_f / mean planned t_f) over arrived ``sel``."""
        sel = sel & arrived
        return float(fm.tf_s[sel].mean() / cpc_tf[sel].mean()) if sel.any() else float("nan")

    excess = np.nan_to_num(fm.tf_s - cpc_tf)
    out = {
        "n_tasks": len(ids),
        "first_approach_m_median": float(np.median(first)),
        "first_approach_m_p95": float(np.percentile(first, 95)),
        "first_approach_miss_rate": float(miss.mean()),
        "loop_rate": float(loop.mean()),
        "loops_succeeding": int((loop & ok).sum()),
        "tf_ratio": ratio(np.ones(len(ids), bool)),
        "tf_ratio_without_loops": ratio(~loop),
        "tf_ratio_of_loops": ratio(loop),
        "excess_tf_s_share_of_loops": float(excess[loop].sum() / excess.sum()),
        "success_rate": float(ok.mean()),
        "success_rate_without_loops": float(ok[~loop].mean()),
        "wp1_within_rate": float((fm.wp1_err_m <= r).mean()),
        "arrival_rate": float(arrived.mean()),
        "controller_pass_radius_m": policy.pass_radius_m,
        "model_sha256": hashlib.sha256((model_dir / CHECKPOINT).read_bytes()).hexdigest(),
    }
    if online_radius_m is None:  # the stage's flights, if ``model_dir`` is its net
        out["max_abs_diff_to_stage_net_tf_s"] = float(
            np.nanmax(np.abs(fm.tf_s - stage_alone_tf(stage_tasks)))
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--tasks", default=str(ROOT / "results/tables/sim_compare_tasks.csv"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--online-radius", type=float, nargs="*", default=[0.5, 0.75, 1.0])
    ap.add_argument("--out", default=str(ROOT / "results/metrics/wp1_loops.json"))
    a = ap.parse_args()
    restart_pinned()
    P = config.load(a.params)
    tasks, model = pd.read_csv(a.tasks), Path(a.model)
    out = {
        **loop_stats(P, tasks, model),
        "online_radius": [loop_stats(P, tasks, model, r) for r in a.online_radius],
        "pinned": pinned(),
        "machine": machine(),
    }
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
