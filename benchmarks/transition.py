"""Planning time T_p of the online MINCO transition segment (paper: <= 0.01 s).

    python benchmarks/transition.py [-n 100]

Random transition problems like those of the transition strategy: the vehicle at
2-4 m/s towards a waypoint 0.5-1.5 m ahead, an exit state 0.5-1.5 m past it at the
exit speed, planned by :func:`paperlib.minco.optimize_time` with the ``transition``
settings of params.yaml. Each problem is solved with the BLAS thread pool left as it
is, limited to one thread for the whole run (what ``TransitionController`` does), and
limited around each solve; and one evaluation of the cost with its gradient (MINCO
build included) at each optimum, against the all-in time per evaluation of a solve
(the rest is L-BFGS-B and the duration map). Writes
``results/metrics/transition_bench.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from paperlib import config
from paperlib.control.transition import guess_durations, segment_params
from paperlib.minco import Minco, optimize_time
from paperlib.minco.optimize import Penalty, total_cost
from planner import machine


def problems(n: int, v_out: float, seed: int = 0) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d_in = rng.normal(size=3) * [1, 1, 0.2]
        d_in /= np.linalg.norm(d_in)
        d_out = rng.normal(size=3) * [1, 1, 0.2]
        d_out /= np.linalg.norm(d_out)
        via = np.array([0.0, 0.0, 1.2])
        p0 = via - rng.uniform(0.5, 1.5) * d_in
        head = np.stack([p0, rng.uniform(2, 4) * d_in, rng.normal(size=3)])
        tail = np.stack([via + rng.uniform(0.5, 1.5) * d_out, v_out * d_out, 4 * d_out])
        out.append((head, tail, via[None]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument("--out", default="results/metrics/transition_bench.json")
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    mp = segment_params(P.minco, P.transition)
    probs = problems(a.n, P.transition.v_out_m_s)

    def solve(head, tail, via) -> float:
        t0 = time.perf_counter()
        optimize_time(head, tail, via, veh, mp, durations0=guess_durations(head, tail, via))
        return time.perf_counter() - t0

    def timed() -> np.ndarray:
        return 1e3 * np.array([solve(*pr) for pr in probs])

    timed()  # warm-up (imports, caches)
    free = timed()
    with threadpool_limits(1, user_api="blas"):  # held, as TransitionController does
        one = timed()
    t0 = time.perf_counter()
    for pr in probs:  # the pool switched around every solve (what it no longer does)
        with threadpool_limits(1, user_api="blas"):
            solve(*pr)
    toggled_ms = 1e3 * (time.perf_counter() - t0) / len(probs)
    pen = Penalty.make(veh, mp)
    eval_us, all_in_us, nfev = [], [], []
    with threadpool_limits(1, user_api="blas"):
        for head, tail, via in probs:
            t0 = time.perf_counter()
            traj, info = optimize_time(
                head, tail, via, veh, mp, durations0=guess_durations(head, tail, via)
            )
            all_in_us.append(1e6 * (time.perf_counter() - t0) / info["nfev"])
            nfev.append(info["nfev"])
            t0 = time.perf_counter()
            for _ in range(50):
                total_cost(Minco.from_waypoints(head, tail, via, traj.durations), pen, mp)
            eval_us.append(1e6 * (time.perf_counter() - t0) / 50)
    blas = [(i["internal_api"], i["num_threads"]) for i in threadpool_info()]
    m = {
        "n_problems": a.n,
        "tp_ms_median_blas_default": float(np.median(free)),
        "tp_ms_p90_blas_default": float(np.percentile(free, 90)),
        "tp_ms_median_blas_1": float(np.median(one)),
        "tp_ms_p90_blas_1": float(np.percentile(one, 90)),
        "speedup_median": float(np.median(free) / np.median(one)),
        "tp_ms_mean_pool_switched_per_solve": toggled_ms,
        "tp_ms_mean_blas_1": float(np.mean(one)),
        "cost_eval_us_median": float(np.median(eval_us)),
        "solve_us_per_eval_median": float(np.median(all_in_us)),
        "nfev_median": float(np.median(nfev)),
        "blas_pools": blas,
        "machine": machine(),
        "load_average_1min": os.getloadavg()[0],
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(m, indent=2) + "\n")
    print(json.dumps(m, indent=2))


if __name__ == "__main__":
    main()
