"""The aim correction (paperlib.control.aim) on the sim_compare held-out tasks.

    python benchmarks/aim_correction.py [--model models] [--aim GAIN,HORIZON_S ...]

Flies the stage's 1000 held-out tasks with the net alone, as ``sim_compare`` does, first
plainly (which must give the stage's own flights: checked against
``results/tables/sim_compare_tasks.csv``, whose planned t_f this reads, so no plan is
needed), then with each aim setting. Reports the stage's numbers (``flight_summary``),
the first approaches to wp1 and the loops (``wp1_loops.py``'s definitions), the wall time
of each batch, and the controller's time per tick for one vehicle near wp1 (the deploy
loop's case; its period is 10 ms). Runs under the kernel's numerical pins, as the stage
does (``paperlib.numerics``; it restarts itself with them). Writes
``results/metrics/aim_correction.json``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from control_rate import held_out, stage_alone_tf
from paperlib import config, quad
from paperlib.config import HoldParams, SimParams
from paperlib.control.aim import AimedWNCNetController, AimParams
from paperlib.control.hold import TerminalHold
from paperlib.control.wncnet import WNCNetController
from paperlib.evaluation.metrics import FlightMetrics, fly_two_waypoint
from paperlib.evaluation.sim_compare import flight_summary
from paperlib.policy.export import load_policy
from paperlib.sim import SimResult
from planner import median_s, provenance, restart_pinned, write_result
from wp1_loops import first_approach

ROOT = Path(__file__).resolve().parents[1]


def run(P: config.Params, model: Path, stage_tasks: pd.DataFrame, aim: AimParams | None) -> dict:
    """The held-out flights with ``aim`` (None: the plain controller) and their numbers."""

    def controller(sp: SimParams) -> Callable[..., WNCNetController]:
        if aim is None:
            return WNCNetController
        return partial(AimedWNCNetController, aim=aim, sim_params=sp)

    out, _, _ = fly_held_out(P, model, stage_tasks, controller)
    return {"aim": None if aim is None else aim.__dict__, **out}


def fly_held_out(
    P: config.Params,
    model: Path,
    stage_tasks: pd.DataFrame,
    controller: Callable[[SimParams], Callable[..., WNCNetController]],
    hold: HoldParams | None = None,
) -> tuple[dict, SimResult, FlightMetrics]:
    """Fly ``stage_tasks`` with the controller class ``controller(sim_params)`` gives
    (wrapped in the terminal hold, given an enabled ``hold``): the stage's numbers, the
    first approaches and loops, the wall time, the vehicles the hold took (and, for the
    plain controller, the largest t_f difference to the stage's own flights); the flights
    and their metrics."""
    ids = stage_tasks["task"].to_numpy()
    starts, wp1, wp2 = held_out(P, ids)
    policy, ck = load_policy(model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    veh = P.vehicle.to_vehicle()
    ctrl = controller(sp)
    t0 = time.perf_counter()
    res, fm, flown = fly_two_waypoint(
        policy,
        starts,
        wp1,
        wp2,
        veh,
        sp,
        P.sim_compare.t_max_s,
        P.hold.check_s,
        hold=hold,
        tracking=P.tracking,
        controller=ctrl,
    )
    wall = time.perf_counter() - t0
    cpc_tf = stage_tasks["cpc_tf_s"].to_numpy()
    r = P.sim_compare.success_wp1_radius_m
    first = np.array(
        [
            (lambda d: d[first_approach(d)])(np.linalg.norm(res.x[b, :, quad.P] - wp1[b], axis=1))
            for b in range(len(ids))
        ]
    )
    miss = first > P.train.pass_radius_m
    out = {
        **flight_summary(fm, cpc_tf, r, P.hold.check_radius_m),
        "first_approach_m_median": float(np.median(first)),
        "first_approach_miss_rate": float(miss.mean()),
        "loop_rate": float((miss & (fm.wp1_err_m < first - 0.02)).mean()),
        "rollout_wall_s": wall,
    }
    if isinstance(flown, TerminalHold):
        out["handed_over"] = int(flown.held.sum())
    if ctrl is WNCNetController and not (hold is not None and hold.enabled):
        out["max_abs_diff_to_stage_net_tf_s"] = float(
            np.nanmax(np.abs(fm.tf_s - stage_alone_tf(stage_tasks)))
        )
    return out, res, fm


def tick_us(P: config.Params, model: Path, aim: AimParams, n: int = 50) -> float:
    """Median time of one call of the aimed controller for one vehicle 1 m before wp1, us."""
    policy, ck = load_policy(model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    veh = P.vehicle.to_vehicle()
    wp1, wp2 = np.array([2.0, 0.0, 1.5]), np.array([0.0, 2.0, 1.5])
    x = quad.hover_state([1.0, 0.0, 1.5])
    x[quad.V] = [4.0, 0.0, 0.0]
    obs = np.r_[x, veh.hover_thrust_N][None]
    ctrl = AimedWNCNetController(policy, veh, wp1, wp2, sp, aim)
    return median_s(lambda: ctrl(0.0, obs), n) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--tasks", default=str(ROOT / "results/tables/sim_compare_tasks.csv"))
    ap.add_argument("--n", type=int, default=None, help="the first N tasks only")
    ap.add_argument("--aim", nargs="*", default=["1.0,0.5"], help="GAIN,HORIZON_S settings")
    ap.add_argument("--out", default=str(ROOT / "results/metrics/aim_correction.json"))
    a = ap.parse_args()
    restart_pinned()
    P = config.load(a.params)
    model = Path(a.model)
    stage_tasks = pd.read_csv(a.tasks).iloc[: a.n]
    aims = [AimParams(*map(float, s.split(","))) for s in a.aim]
    out = {
        "n_tasks": len(stage_tasks),
        "plain": run(P, model, stage_tasks, None),
        "aimed": [
            {**run(P, model, stage_tasks, aim), "tick_us_one_vehicle": tick_us(P, model, aim)}
            for aim in aims
        ],
        **provenance(model),
    }
    write_result(out, a.out)


if __name__ == "__main__":
    main()
