"""Planning time T_p of the online MINCO transition segment (paper: <= 0.01 s), per backend.

    python benchmarks/transition.py [-n 100] [--v-out 3.5]

Two families of transition problems through a waypoint, planned as the controller plans
them (:func:`paperlib.control.transition.plan_segment`: :func:`paperlib.minco.optimize_time`
from :func:`~paperlib.control.transition.guess_durations`, solved again from twice it when
penalty-bound) with the ``transition`` settings of params.yaml:

* ``random``: the vehicle at 2-4 m/s towards a waypoint 0.5-1.5 m ahead, a small
  acceleration, an exit state 0.5-1.5 m past it at the exit speed, any direction;
* ``braking``: what the strategy's entries look like: 3-4 m/s, 0.3-1.0 m before the
  waypoint, braking at 8-15 m/s^2; the exit 0.4-1.0 m past it, at the exit speed and
  accelerating at 8-15 m/s^2, half of them turned back ('opposite direction').

The exit speed is ``--v-out`` (3.5 m/s, the families as first measured; the controller's
``transition.v_out_m_s`` now puts its exits farther out, README: transition exit).

Each problem is solved with every cost backend in turn (``numpy``: the banded reference;
``casadi``: one SX function on CasADi's virtual machine; ``compiled``: that function
in C), BLAS limited to one thread as in ``TransitionController``. Reported per family
and backend: T_p median and p90, cost evaluations, wall time per evaluation, and the
largest difference of the planned total time to the numpy backend's, and the share of
problems solved twice. Writes
``results/metrics/transition_bench.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from paperlib import config
from paperlib.control.transition import plan_segment, segment_params
from paperlib.minco import optimize_time
from planner import machine

BACKENDS = ("numpy", "casadi", "compiled")


def _unit(rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=3) * [1, 1, 0.2]
    return d / np.linalg.norm(d)


def problems(n: int, v_out: float, family: str, seed: int = 0) -> list[tuple[np.ndarray, ...]]:
    """``n`` (head, tail, via) transition problems of ``family`` (module docstring)."""
    rng = np.random.default_rng(seed)
    via = np.array([0.0, 0.0, 1.2])
    out = []
    for k in range(n):
        d_in, d_out = _unit(rng), _unit(rng)
        if family == "random":
            p0 = via - rng.uniform(0.5, 1.5) * d_in
            head = np.stack([p0, rng.uniform(2, 4) * d_in, rng.normal(size=3)])
            tail = np.stack([via + rng.uniform(0.5, 1.5) * d_out, v_out * d_out, 4 * d_out])
        elif family == "braking":
            if (k % 2 == 1) == (d_in @ d_out > 0):  # every other one an opposite turn
                d_out = -d_out
            p0 = via - rng.uniform(0.3, 1.0) * d_in
            head = np.stack([p0, rng.uniform(3, 4) * d_in, -rng.uniform(8, 15) * d_in])
            a_out = rng.uniform(8, 15) * d_out
            tail = np.stack([via + rng.uniform(0.4, 1.0) * d_out, v_out * d_out, a_out])
        else:
            raise ValueError(f"unknown problem family {family!r}")
        out.append((head, tail, via[None]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument(
        "--v-out", type=float, default=3.5, help="the problems' exit speed, m/s (3.5: as first)"
    )
    ap.add_argument("--out", default="results/metrics/transition_bench.json")
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    base = segment_params(P.minco, P.transition)
    m: dict = {"n_problems": a.n, "v_out_m_s": a.v_out, "configured_backend": base.backend}
    m["families"] = {}
    threadpool_limits(1, user_api="blas")
    for family in ("random", "braking"):
        probs = problems(a.n, a.v_out, family)
        mps = {b: base.model_copy(update={"backend": b}) for b in BACKENDS}
        for mp in mps.values():
            optimize_time(*probs[0], veh, mp)  # build / compile / load once
        tp, nfev, total, twice = ({b: [] for b in BACKENDS} for _ in range(4))
        for head, tail, via in probs:  # backends interleaved: the same load for each
            for b, mp in mps.items():
                t0 = time.perf_counter()
                traj, info = plan_segment(head, tail, via, veh, mp)
                tp[b].append(1e3 * (time.perf_counter() - t0))
                nfev[b].append(info["nfev"])
                total[b].append(traj.total_time)
                twice[b].append(info["restarts"])
        res = {}
        for b in BACKENDS:
            t, n = np.array(tp[b]), np.array(nfev[b])
            res[b] = {
                "tp_ms_median": float(np.median(t)),
                "tp_ms_p90": float(np.percentile(t, 90)),
                "nfev_median": float(np.median(n)),
                "us_per_eval_median": float(np.median(1e3 * t / n)),
                "solved_twice_share": float(np.mean(twice[b])),
                "total_time": np.array(total[b]),
            }
        ref = res["numpy"]["total_time"]
        for r in res.values():
            r["max_total_time_diff_to_numpy_s"] = float(np.max(np.abs(r.pop("total_time") - ref)))
        res["speedup_median_compiled"] = (
            res["numpy"]["tp_ms_median"] / res["compiled"]["tp_ms_median"]
        )
        m["families"][family] = res
    m["machine"] = machine()
    m["load_average_1min"] = os.getloadavg()[0]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(m, indent=2) + "\n")
    print(json.dumps(m, indent=2))


if __name__ == "__main__":
    main()
