"""Planner benchmark: speed and optimality of the multi-phase planner and of CPC.

Writes ``results/metrics/planner_bench.json`` (and a per-task CSV beside the tables).

    python benchmarks/planner.py                  # defaults below, ~25 min on 2 cores
    python benchmarks/planner.py --n-fast 20 --n-cpc 5 --n-mean 0   # quick look

Timing runs in this process on one core (the per-task wall time includes any per-task
set-up; NLPs compiled to C are cached on disk, and the one-off compile time is reported
apart). The mean optimal time over ``--n-mean`` tasks runs on a Dask LocalCluster.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pandas as pd

from paperlib import config
from paperlib.dataset.tasks import sample_task
from paperlib.evaluation.tracks import PAPER_TASKS_MEAN_TF_S, PAPER_TRACK7, track7_task
from paperlib.planning.cpc import CPCPlanner
from paperlib.planning.multiphase import MultiPhasePlanner

ROOT = Path(__file__).resolve().parents[1]

STREAM_BENCH = 11  # RNG stream of the benchmark tasks (not the training tasks)


def shown(path: str | Path) -> str:
    """``path`` relative to the repository when inside it, else its name (no machine paths
    in results)."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else path.name


def restart_pinned() -> None:
    """Restart this script under the kernel's numerical pins (``paperlib.numerics``), as
    the stages run, unless they are off or already set."""
    from paperlib.numerics import PINS, pins_apply

    if pins_apply() and any(os.environ.get(k) != v for k, v in PINS.items()):
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **PINS})


def pinned() -> bool:
    """Whether this process runs under the kernel's numerical pins."""
    from paperlib.numerics import PINS

    return all(os.environ.get(k) == v for k, v in PINS.items())


def median_s(fn: Callable[[], object], n: int) -> float:
    """Median wall time of ``n`` calls of ``fn``, s."""
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}"


def provenance(model: str | Path) -> dict[str, object]:
    """What a net benchmark's result is of: the pins, the net's checkpoint hash, the machine."""
    import hashlib

    from paperlib.policy.export import CHECKPOINT

    digest = hashlib.sha256((Path(model) / CHECKPOINT).read_bytes()).hexdigest()
    return {"pinned": pinned(), "model_sha256": digest, "machine": machine()}


def write_result(out: dict, path: str | Path) -> None:
    """Write a benchmark's result ``out`` as JSON to ``path`` and print it."""
    Path(path).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


def _optimal_times(args: tuple[str, list[int], float]) -> list[float]:
    params_path, indices, min_leg = args
    P = config.load(params_path)
    mp = MultiPhasePlanner(P.vehicle.to_vehicle(), P.planner, P.d_tol_m)
    out = []
    for i in indices:
        tr = mp.plan(sample_task(P.seed, i, P.box, min_leg, STREAM_BENCH), strict=False)
        out.append(tr.t_final if tr.ok else float("nan"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--n-fast", type=int, default=100, help="tasks timed with the fast planner")
    ap.add_argument("--n-cpc", type=int, default=20, help="of those, also solved by CPC")
    ap.add_argument("--n-mean", type=int, default=1000, help="tasks for the mean optimal time")
    ap.add_argument("--min-leg", type=float, default=1.0, help="minimum leg length, m")
    ap.add_argument(
        "--cpc-tol",
        type=float,
        default=None,
        help="IPOPT tol of the CPC solves (default: params.yaml's planner.tol, as the pipeline)",
    )
    ap.add_argument("--workers", type=int, default=0, help="Dask workers (0: one per core)")
    ap.add_argument("--out", default="results")
    ap.add_argument("--note", default="", help="free text stored with the results (machine load)")
    a = ap.parse_args()
    P = config.load(a.params)
    veh = P.vehicle.to_vehicle()
    mp = MultiPhasePlanner(veh, P.planner, P.d_tol_m)
    cpc_tol = a.cpc_tol or P.planner.tol
    cpc = CPCPlanner(veh, P.planner.model_copy(update={"tol": cpc_tol}), P.d_tol_m)
    rows = []
    compile_s = 0.0
    for i in range(a.n_fast):
        task = sample_task(P.seed, i, P.box, a.min_leg, STREAM_BENCH)
        t0 = time.perf_counter()
        fast = mp.plan(task, strict=False)
        wall = time.perf_counter() - t0
        compiled = fast.stats["setup_s"] > 1.0  # first use of this node count: C compiled
        compile_s += fast.stats["setup_s"] if compiled else 0.0
        row = {
            "task": i,
            "nodes": "-".join(map(str, fast.stats["nodes"])),
            "fast_ok": fast.ok,
            "fast_tf_s": fast.t_final,
            "fast_iter": fast.stats["iterations"],
            "fast_wall_s": wall - (fast.stats["setup_s"] if compiled else 0.0),
            "fast_compiled": compiled,
        }
        if i < a.n_cpc:
            cold = cpc.plan(task, strict=False)
            row |= {
                "cpc_cold_ok": cold.ok,
                "cpc_cold_tf_s": cold.t_final,
                "cpc_cold_wall_s": cold.stats["solve_s"],
                "cpc_cold_iter": cold.stats["iterations"],
            }
            if fast.ok:
                warm = cpc.plan(task, warm_start=fast, strict=False)
                row |= {
                    "cpc_warm_ok": warm.ok,
                    "cpc_warm_tf_s": warm.t_final,
                    "cpc_warm_wall_s": warm.stats["solve_s"],
                }
        rows.append(row)
        print(row, flush=True)
    df = pd.DataFrame(rows)
    both = df.dropna(subset=["cpc_warm_ok"]) if "cpc_warm_ok" in df else df.iloc[:0]
    both = both[both.cpc_warm_ok.astype(bool) & both.fast_ok]
    gap = (both.cpc_warm_tf_s / both.fast_tf_s - 1).to_numpy()
    cold = df.dropna(subset=["cpc_cold_ok"]) if "cpc_cold_ok" in df else df.iloc[:0]
    cold_gap = (cold.cpc_cold_tf_s / cold.fast_tf_s - 1)[cold.cpc_cold_ok.astype(bool)]

    task7 = track7_task()
    t0 = time.perf_counter()
    fast7 = mp.plan(task7, strict=False)
    fast7_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    fast7 = mp.plan(task7, strict=False)
    fast7_solve_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cpc7 = cpc.plan(task7, warm_start=fast7, strict=False)
    cpc7_s = time.perf_counter() - t0

    mean_tf = None  # with --n-mean 0: see cpc_tN_mean_s in results/metrics/sim_compare.json
    n_mean_ok = 0
    if a.n_mean:
        from distributed import Client, LocalCluster

        n_workers = a.workers or os.cpu_count() or 1
        chunks = np.array_split(np.arange(a.n_mean), 10 * n_workers)
        with LocalCluster(n_workers=n_workers, threads_per_worker=1) as lc, Client(lc) as cl:
            jobs = [(a.params, [int(i) for i in c], a.min_leg) for c in chunks if len(c)]
            tfs = np.concatenate(cl.gather(cl.map(_optimal_times, jobs)))
        mean_tf = float(np.nanmean(tfs))
        n_mean_ok = int(np.isfinite(tfs).sum())

    metrics = {
        "machine": machine(),
        "load_note": a.note,
        "n_fast": a.n_fast,
        "fast_median_s": float(df.fast_wall_s.median()),
        "fast_p90_s": float(df.fast_wall_s.quantile(0.9)),
        "fast_iter_median": float(df.fast_iter.median()),
        "fast_success_rate": float(df.fast_ok.mean()),
        "fast_compile_total_s": compile_s,
        "fast_compiled_node_counts": int(df.fast_compiled.sum()),
        "n_cpc": len(cold),
        "cpc_tol": cpc_tol,
        "cpc_relax": list(cpc.relax),
        "cpc_cold_median_s": float(cold.cpc_cold_wall_s.median()) if len(cold) else None,
        "cpc_cold_success_rate": float(cold.cpc_cold_ok.mean()) if len(cold) else None,
        "cpc_cold_gap_median": float(np.median(cold_gap)) if len(cold_gap) else None,
        "cpc_cold_gap_max": float(np.max(cold_gap)) if len(cold_gap) else None,
        "cpc_cold_worse_1pct": int((cold_gap > 0.01).sum()),
        "cpc_warm_gap_median": float(np.median(gap)) if len(gap) else None,
        "cpc_warm_gap_max": float(np.max(np.abs(gap))) if len(gap) else None,
        "cpc_warm_median_s": float(both.cpc_warm_wall_s.median()) if len(both) else None,
        "cpc_warm_success_rate": (
            float(df.cpc_warm_ok.dropna().astype(bool).mean()) if "cpc_warm_ok" in df else None
        ),
        "track7_solve_s": fast7_solve_s,
        "track7_first_solve_s": fast7_s,
        "track7_tf_s": fast7.t_final,
        "track7_ok": fast7.ok,
        "track7_cpc_tf_s": cpc7.t_final,
        "track7_cpc_ok": cpc7.ok,
        "track7_cpc_warm_s": cpc7_s,
        "paper_track7_cpc_tf_s": PAPER_TRACK7["cpc"]["tf_s"],
        "tasks_mean_tf_s": mean_tf,
        "n_mean": a.n_mean,
        "n_mean_solved": n_mean_ok,
        "paper_tasks_mean_tf_s": PAPER_TASKS_MEAN_TF_S,
    }
    out = Path(a.out)
    (out / "metrics").mkdir(parents=True, exist_ok=True)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    (out / "metrics" / "planner_bench.json").write_text(json.dumps(metrics, indent=2) + "\n")
    df.to_csv(out / "tables" / "planner_bench_tasks.csv", index=False)
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
