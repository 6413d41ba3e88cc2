"""The terminal hold handed over on a predicted overshoot (``hold.handover: overshoot``)
against the net alone and the radius rule, on the ``sim_compare`` held-out tasks.

    python benchmarks/overshoot_hold.py [--model models] [--n N] [--overshoot-m 0.27 ...]
                                        [--predict-s 1.2 ...] [--predict-every 3 ...]

Flies the stage's held-out tasks (drawn again from its seed, the planned t_f read from
the committed ``results/tables/sim_compare_tasks.csv``) with the net alone (which must
give the stage's own flights), with the hold's radius rule (the stage's ``with_hold``
flight) and with the overshoot rule at each ``--overshoot-m``, ``--predict-s`` and
``--predict-every`` (the other settings from ``params.yaml``): the stage's numbers and the
vehicles handed over. Then the time of one whole prediction for one vehicle and of the
share of it one control step runs (the deploy loop's case; period 10 ms). Under the
kernel's numerical pins (it restarts itself with them). Writes
``results/metrics/overshoot_hold.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from aim_correction import fly_held_out
from paperlib import config, quad
from paperlib.control.hold import NetOvershoot
from paperlib.control.wncnet import WNCNetController
from paperlib.policy.export import load_policy
from planner import median_s, provenance, restart_pinned, write_result

ROOT = Path(__file__).resolve().parents[1]


def predict_ms(P: config.Params, model: Path, n: int = 30) -> dict[str, float]:
    """Median times of one overshoot prediction for one vehicle 1.5 m before wp2, ms: the
    whole, and the share one control step runs (``hold.predict_every`` shares)."""
    policy, ck = load_policy(model)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    veh = P.vehicle.to_vehicle()
    predict = NetOvershoot(policy, veh, sp, P.hold.predict_s)
    x = quad.hover_state([0.5, 0.0, 1.5])
    x[quad.V] = [5.0, 0.0, 0.0]
    obs, goal = np.r_[x, veh.hover_thrust_N][None], np.array([[2.0, 0.0, 1.5]])
    steps = predict.start(obs, goal, None).steps
    share = -(-steps // P.hold.predict_every)

    def first_share() -> None:
        predict.start(obs, goal, None).advance(share)

    return {
        "whole": median_s(lambda: predict(obs, goal, None), n) * 1e3,
        "share_per_step": median_s(first_share, n) * 1e3,
        "steps": steps,
        "steps_per_share": share,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--tasks", default=str(ROOT / "results/tables/sim_compare_tasks.csv"))
    ap.add_argument("--n", type=int, default=None, help="the first N tasks only")
    ap.add_argument("--overshoot-m", type=float, nargs="*", default=[0.22, 0.27, 0.3])
    ap.add_argument("--predict-s", type=float, nargs="*", default=[1.2, 1.6])
    ap.add_argument("--predict-every", type=int, nargs="*", default=[3])
    ap.add_argument("--out", default=str(ROOT / "results/metrics/overshoot_hold.json"))
    a = ap.parse_args()
    restart_pinned()
    P = config.load(a.params)
    model = Path(a.model)
    tasks = pd.read_csv(a.tasks).iloc[: a.n]

    def flown(**hold: object) -> dict:
        hp = P.hold.model_copy(update={"enabled": True, **hold}) if hold else None
        out = fly_held_out(P, model, tasks, lambda sp: WNCNetController, hp)[0]
        return {"hold": None if hp is None else hp.model_dump(), **out}

    out = {
        "n_tasks": len(tasks),
        "net_alone": flown(),
        "radius_rule": flown(handover="radius"),
        "overshoot_rule": [flown(handover="overshoot", overshoot_m=m) for m in a.overshoot_m],
        "predict_s": [flown(handover="overshoot", predict_s=s) for s in a.predict_s],
        "predict_every": [flown(handover="overshoot", predict_every=k) for k in a.predict_every],
        "predict_ms_one_vehicle": predict_ms(P, model),
        **provenance(model),
    }
    write_result(out, a.out)


if __name__ == "__main__":
    main()
