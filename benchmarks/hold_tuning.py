"""The overshoot hold's settings chosen on validation tasks, not on the held-out ones.

    python benchmarks/hold_tuning.py [--model models] [--n 2000] [--seed 79]
                                     [--predict-s 0.8 1.0 ...] [--predict-every 5 4 ...]
                                     [--overshoot-m 0.27 ...] [--recover-done-m 0.15 ...]
                                     [--recover-miss-m 1.0 ...] [--recover-exit-m-s 0 ...]
                                     [--no-recover]

``sim_compare``'s 1000 held-out tasks (``sim_compare.task_seed``, 77) measure the
controller; choosing ``hold.predict_s``, ``hold.predict_every`` and ``hold.overshoot_m``
by their success rate would fit the settings to them, and so would choosing those of the
pass recovery (``hold.recover_done_m``, ``hold.recover_miss_m``, ``hold.recover_exit_m_s``;
``--no-recover`` adds the hold without it at the first of each setting). This flies
``--n`` validation tasks drawn as those are but from another seed (``--seed``; the
training tasks use ``params.yaml``'s ``seed`` and the heading tasks ``heading.task_seed``)
with the net alone and with the hold at every combination of the settings given (the rest from
``params.yaml``). No plan is needed: success (wp1 within the stage's radius, arrival, the
hover held for ``hold.check_s``) does not read one; the net's mean t_f over the flights
that arrive stands for the time. The share of a prediction one control step runs, in
control instants (the deploy loop's cost: 3.6 ms for 17 instants here,
``overshoot_hold.json``), is reported beside. Under the kernel's numerical pins (it
restarts itself with them). Writes ``results/metrics/hold_tuning.json``.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

from control_rate import held_out
from paperlib import config
from paperlib.evaluation.metrics import fly_two_waypoint
from paperlib.policy.export import load_policy
from planner import provenance, restart_pinned, write_result

ROOT = Path(__file__).resolve().parents[1]


def validation_tasks(P: config.Params, seed: int, n: int) -> tuple[np.ndarray, ...]:
    """Start, wp1 and wp2 (each (n, 3)) of ``n`` tasks drawn as ``sim_compare``'s, from
    ``seed``."""
    if seed in (P.seed, P.sim_compare.task_seed, P.heading.task_seed):
        raise ValueError(f"seed {seed} draws the tasks of a stage; pick another")
    sc = P.sim_compare.model_copy(update={"task_seed": seed})
    return held_out(P.model_copy(update={"sim_compare": sc}), np.arange(n))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=79)
    ap.add_argument("--predict-s", type=float, nargs="+", default=[0.8, 1.0])
    ap.add_argument("--predict-every", type=int, nargs="+", default=[5, 4])
    ap.add_argument("--overshoot-m", type=float, nargs="+", default=[0.27])
    ap.add_argument("--recover-done-m", type=float, nargs="+", default=None)
    ap.add_argument("--recover-miss-m", type=float, nargs="+", default=None)
    ap.add_argument("--recover-exit-m-s", type=float, nargs="+", default=None)
    ap.add_argument("--no-recover", action="store_true", help="also the hold without recovery")
    ap.add_argument("--out", default=str(ROOT / "results/metrics/hold_tuning.json"))
    a = ap.parse_args()
    restart_pinned()
    P = config.load(a.params)
    starts, wp1, wp2 = validation_tasks(P, a.seed, a.n)
    policy, ck = load_policy(a.model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    veh = P.vehicle.to_vehicle()
    r_wp1, r_hover = P.sim_compare.success_wp1_radius_m, P.hold.check_radius_m

    def flown(**hold: object) -> dict:
        hp = P.hold.model_copy(update=hold)
        t0 = time.perf_counter()
        _, fm, ctrl = fly_two_waypoint(
            policy, starts, wp1, wp2, veh, sp, P.sim_compare.t_max_s, hp.check_s,
            hold=hp, tracking=P.tracking,
        )  # fmt: skip
        wall = time.perf_counter() - t0
        arrived = np.isfinite(fm.tf_s)
        out = {
            **{k: hp.model_dump()[k] for k in hold},
            "success_rate": float(fm.success(r_wp1, r_hover).mean()),
            "arrival_rate": float(arrived.mean()),
            "net_tf_mean_s": float(fm.tf_s[arrived].mean()),
            "handed_over": int(np.sum(getattr(ctrl, "held", 0))),
            "recovered": int(np.sum(getattr(getattr(ctrl, "inner", None), "n_recovered", 0))),
            "rollout_wall_s": wall,
        }
        if hp.enabled:
            steps = int(np.floor(hp.predict_s / sp.control_period_s + 1e-9)) + 1
            out["instants_per_step"] = -(-steps // hp.predict_every)
        print(out, flush=True)
        return out

    done = a.recover_done_m or [P.hold.recover_done_m]
    miss = a.recover_miss_m or [P.hold.recover_miss_m]
    exit_ = a.recover_exit_m_s or [P.hold.recover_exit_m_s]
    grid = itertools.product(a.predict_s, a.predict_every, a.overshoot_m, done, miss, exit_)

    def settings(s: float, k: int, m: float, d: float, r: float, e: float) -> dict:
        """One combination of the grid as hold settings."""
        return dict(
            enabled=True, handover="overshoot", predict_s=s, predict_every=k, overshoot_m=m,
            recover=P.hold.recover, recover_done_m=d, recover_miss_m=r, recover_exit_m_s=e,
        )  # fmt: skip

    first = settings(a.predict_s[0], a.predict_every[0], a.overshoot_m[0], done[0], miss[0], 0.0)
    out = {
        "n_tasks": a.n,
        "task_seed": a.seed,
        "net_alone": flown(enabled=False),
        "hold_no_recovery": flown(**{**first, "recover": False}) if a.no_recover else None,
        "hold": [flown(**settings(*combination)) for combination in grid],
        **provenance(a.model),
    }
    write_result(out, a.out)


if __name__ == "__main__":
    main()
