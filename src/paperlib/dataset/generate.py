"""Parallel generation of the CPC dataset on Dask (paper Sec. II-C).

Task indices ``0 .. n_tasks-1`` are grouped into shards of ``dataset.shard_size``; each
shard is one Dask task, run on a :class:`distributed.LocalCluster` (one single-threaded
worker process per core by default) or on the existing cluster named by
``dataset.scheduler_address``. Workers return the shard's tables; the client writes each
shard atomically (:mod:`paperlib.dataset.store`) as it lands. A rerun skips every shard
that is present and verifies (fingerprint, task set, SHA-256, Parquet, content), deletes
and regenerates any other, so a run killed at any moment and rerun yields every task
exactly once and the same dataset as an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from distributed import Client, LocalCluster, as_completed
from tqdm.auto import tqdm

from paperlib.config import Params
from paperlib.dataset import store
from paperlib.dataset.headings import with_headings
from paperlib.dataset.tasks import sample_task
from paperlib.planning.multiphase import MultiPhasePlanner

_PLANNERS: dict[tuple[str, int], MultiPhasePlanner] = {}
#: The code a shard's content depends on: the model, the multi-phase planner and what it
#: imports, the task sampler and the shard format (not CPC, which the dataset never runs).
_SOURCES = (
    "quad.py",
    "planning/problem.py",
    "planning/transcription.py",
    "planning/trajectory.py",
    "planning/multiphase.py",
    "dataset/tasks.py",
    "dataset/store.py",
)


@dataclass(frozen=True)
class GenerationResult:
    """What a :func:`generate` call did.

    Attributes
    ----------
    out_dir : dataset directory.
    n_shards : shards in the dataset.
    computed : shards computed by this call (the others were present and verified).
    rejected : shards found on disk but invalid (deleted and regenerated), with the reason.
    wall_s : wall time of this call, s.
    n_workers : worker threads of the cluster used (one core each).
    """

    out_dir: Path
    n_shards: int
    computed: list[int] = field(default_factory=list)
    rejected: dict[int, str] = field(default_factory=dict)
    wall_s: float = 0.0
    n_workers: int = 0


def shard_plan(n_tasks: int, shard_size: int) -> list[list[int]]:
    """Task indices of each shard: ``[[0 .. s-1], [s .. 2s-1], ...]``."""
    return [list(range(a, min(a + shard_size, n_tasks))) for a in range(0, n_tasks, shard_size)]


def fingerprint(P: Params) -> str:
    """Hash of everything a shard's content depends on (parameters and the planner's code).

    ``n_tasks`` and the cluster settings are left out: raising ``n_tasks`` keeps every
    finished shard, and the data do not depend on the workers. The heading range and the
    heading sampler's code enter only for heading-constrained datasets.
    """
    keep = {
        "seed": P.seed,
        "d_tol_m": P.dataset.d_tol_m,
        "vehicle": P.vehicle.model_dump(),
        "box": P.box.model_dump(),
        "planner": P.planner.model_dump(),
        "min_leg_m": P.dataset.min_leg_m,
        "shard_size": P.dataset.shard_size,
        "rate_cost_s2": P.dataset.rate_cost_s2,
        "yaw_rate_cost_s2": P.dataset.yaw_rate_cost_s2,
    }
    sources = _SOURCES
    if P.dataset.heading_range_deg > 0:
        keep["heading_range_deg"] = P.dataset.heading_range_deg
        keep["heading_hold"] = heading_hold(P)
        sources = (*_SOURCES, "dataset/headings.py")
    h = hashlib.sha256(json.dumps(keep, sort_keys=True).encode())
    root = Path(__file__).resolve().parents[1]
    for pattern in sources:
        for f in sorted(root.glob(pattern)):
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def rate_cost(P: Params) -> tuple[float, float, float]:
    """The training plans' rate-cost weights per body axis (x, y, z), s^2/rad^2."""
    w = P.dataset.rate_cost_s2
    return (w, w, w + P.dataset.yaw_rate_cost_s2)


#: The training plans' options that benchmark plans leave off (minimum time, the paper's
#: heading constraint): ``dataset`` fields and their values for the benchmarks.
PLAIN_PLANS = {"rate_cost_s2": 0.0, "yaw_rate_cost_s2": 0.0, "heading_hold_nodes": 0}


def heading_hold(P: Params) -> tuple[int, float]:
    """The training plans' heading hold around the passes: (nodes either side, tol rad)."""
    k = P.dataset.heading_hold_nodes
    return (k, float(np.deg2rad(P.dataset.heading_hold_deg)) if k else 0.0)


def _planner(P: Params) -> MultiPhasePlanner:
    """This worker thread's planner for ``P`` (built once, then reused with its solvers)."""
    key = (
        json.dumps([P.vehicle.model_dump(), P.planner.model_dump(), P.dataset.d_tol_m]),
        rate_cost(P),
        heading_hold(P),
        threading.get_ident(),  # a planner's solvers are not shared between threads
    )
    if key not in _PLANNERS:
        _PLANNERS[key] = MultiPhasePlanner(
            P.vehicle.to_vehicle(), P.planner, P.dataset.d_tol_m, rate_cost(P), heading_hold(P)
        )
    return _PLANNERS[key]


def solve_shard(P: Params, task_ids: list[int]) -> dict[str, pd.DataFrame]:
    """Plan every task of a shard (runs on a worker); failures go to the ``failed`` table.

    Returns
    -------
    ``{"nodes", "tasks", "failed"}`` tables (:mod:`paperlib.dataset.store` columns).
    """
    planner = _planner(P)
    parts: dict[str, list[pd.DataFrame]] = {n: [] for n in store.TABLES}
    for i in task_ids:
        task = sample_task(P.seed, i, P.box, P.dataset.min_leg_m)
        if P.dataset.heading_range_deg > 0:
            task = with_headings(task, P.seed, i, P.dataset.heading_range_deg)
        t0 = time.perf_counter()
        try:
            traj = planner.plan(task, strict=False)
        except Exception as err:  # a solver crash is a failed task, not a failed dataset
            wall = time.perf_counter() - t0
            reason = f"{type(err).__name__}: {err}"
            parts["failed"].append(store.failure_row(i, task, "error", "", -1, reason, wall, wall))
            continue
        wall = time.perf_counter() - t0
        st = traj.stats
        if traj.ok:
            for n, df in store.trajectory_rows(i, traj, wall).items():
                parts[n].append(df)
        else:
            reason = "; ".join(st.get("problems", [])) or traj.status.value
            parts["failed"].append(
                store.failure_row(
                    i,
                    task,
                    traj.status.value,
                    str(st.get("return_status", "")),
                    int(st.get("iterations", -1)),
                    reason,
                    float(st.get("solve_s", wall)),
                    wall,
                )
            )
    empty = store.empty_tables()
    return {n: pd.concat([empty[n], *parts[n]], ignore_index=True) for n in store.TABLES}


@contextlib.contextmanager
def open_client(P: Params) -> Iterator[Client]:
    """A Dask client: on ``dataset.scheduler_address`` if set, else on a new LocalCluster.

    The local cluster has ``dataset.n_workers`` processes (0 = one per CPU core), one
    thread each (IPOPT/MUMPS is single-threaded; threads would only contend).
    """
    dp = P.dataset
    if dp.scheduler_address:
        with Client(dp.scheduler_address) as client:
            yield client
        return
    n = dp.n_workers or os.cpu_count() or 1
    with (
        LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_tasks(
    client: Client,
    fn: Callable[[Params, Any], Any],
    P: Params,
    items: dict[int, Any],
    on_result: Callable[[int, Any], None],
    key: str,
    total: int,
    desc: str,
    progress: bool = True,
) -> None:
    """Run ``fn(P, items[i])`` for each ``i`` on ``client``; ``on_result(i, result)`` as each lands.

    The results are handled (written) one by one in the calling process, so what finished
    is kept if the run is killed; a tqdm bar counts ``total`` items, those not in
    ``items`` (done before) included. Dask keys are ``<key>-<i>``.
    """
    futures = {client.submit(fn, P, it, key=f"{key}-{i}", pure=False): i for i, it in items.items()}
    bar = tqdm(
        total=total,
        initial=total - len(items),
        desc=desc,
        disable=not progress,
        smoothing=0.1,
    )
    with bar:
        for fut in as_completed(futures):
            on_result(futures[fut], fut.result())
            fut.release()
            bar.update(1)


def generate(
    P: Params, out_dir: str | Path, client: Client | None = None, progress: bool = True
) -> GenerationResult:
    """Generate (or complete) the dataset of ``P.dataset.n_tasks`` tasks under ``out_dir``.

    Parameters
    ----------
    P : all parameters (seed, box, vehicle, planner, dataset).
    out_dir : dataset directory (created); shards that verify are kept.
    client : Dask client to use; default :func:`open_client` for the run.
    progress : show a tqdm bar over shards (rate and ETA).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    (out / "shards").mkdir(parents=True, exist_ok=True)
    fp = fingerprint(P)
    plan = shard_plan(P.dataset.n_tasks, P.dataset.shard_size)
    expected = {store.shard_dir(out, s).name for s in range(len(plan))}
    for d in (out / "shards").iterdir():  # half-written shards and shards of a larger run
        if d.name not in expected:
            shutil.rmtree(d) if d.is_dir() else d.unlink()
    rejected: dict[int, str] = {}
    todo: list[int] = []
    for s, ids in enumerate(plan):
        if not store.shard_dir(out, s).exists():
            todo.append(s)
            continue
        try:
            store.read_shard(out, s, ids, fp)
        except store.ShardError as err:
            rejected[s] = str(err)
            shutil.rmtree(store.shard_dir(out, s))
            todo.append(s)
    n_workers = 0
    if todo:
        with contextlib.ExitStack() as stack:
            if client is None:
                client = stack.enter_context(open_client(P))
            n_workers = sum(client.nthreads().values())
            run_tasks(
                client,
                solve_shard,
                P,
                {s: plan[s] for s in todo},
                lambda s, tables: store.write_shard(out, s, plan[s], tables, fp),
                key=f"cpc-shard-{fp}",
                total=len(plan),
                desc="cpc dataset",
                progress=progress,
            )
    _rebuild_index(out, P, plan, fp)
    return GenerationResult(
        out, len(plan), sorted(todo), rejected, time.perf_counter() - t0, n_workers
    )


#: Columns that hold wall times, the only ones a replanned shard may change.
_TIMING = {"tasks": ["solve_s", "setup_s", "wall_s"], "failed": ["solve_s", "wall_s"]}


def adopt(P: Params, out_dir: str | Path, n_check: int = 2) -> list[int]:
    """Re-key a dataset planned by earlier code that plans as the current code does.

    Any change to a file the fingerprint hashes (a comment, an option that is off) makes
    every stored shard stale, and :func:`generate` would replan them all. ``adopt``
    verifies every shard under its stored fingerprint, replans ``n_check`` shards spread
    over the dataset in this process, and requires their tables to equal the stored ones
    exactly, wall times aside. Only then it rewrites each manifest and the index with the
    current fingerprint. It checks a sample: a change that alters only other shards'
    plans goes unseen, so use it for changes read to be no-ops.

    Returns
    -------
    The replanned shard ids (empty when the fingerprint already matches).

    Raises
    ------
    ShardError : a stored shard does not verify, the dataset holds another task set, or a
        replanned shard differs (the message names it); nothing is rewritten then.
    """
    out, fp = Path(out_dir), fingerprint(P)
    index = store.read_index(out)
    old = index["fingerprint"]
    if old == fp:
        return []
    plan = shard_plan(P.dataset.n_tasks, P.dataset.shard_size)
    if [s["tasks"] for s in index["shards"]] != plan:
        raise store.ShardError(f"{out}: holds another task set than n_tasks and shard_size give")
    for s, ids in enumerate(plan):
        store.read_shard(out, s, ids, old)
    check = sorted({int(s) for s in np.linspace(0, len(plan) - 1, max(n_check, 1)).round()})
    with tempfile.TemporaryDirectory() as tmp:
        for s in check:
            store.write_shard(tmp, s, plan[s], solve_shard(P, plan[s]), fp)
            new = store.read_shard(tmp, s, plan[s], fp)
            for name, was in store.read_shard(out, s, plan[s], old).items():
                drop = _TIMING.get(name, [])
                if not was.drop(columns=drop).equals(new[name].drop(columns=drop)):
                    raise store.ShardError(
                        f"shard {s}: its {name} table replans differently with the current "
                        "code; run generate to replan the dataset"
                    )
    for s in range(len(plan)):
        store.restamp_shard(out, s, fp)
    _rebuild_index(out, P, plan, fp)
    return check


def _rebuild_index(out: Path, P: Params, plan: list[list[int]], fp: str) -> None:
    shards = []
    for s, ids in enumerate(plan):
        tables = store.read_shard(out, s, ids, fp)
        shards.append(
            {
                "shard": s,
                "tasks": ids,
                "path": str(store.shard_dir(out, s).relative_to(out)),
                "n_solved": len(tables["tasks"]),
                "n_failed": len(tables["failed"]),
                "n_nodes": len(tables["nodes"]),
            }
        )
    index: dict[str, Any] = {
        "fingerprint": fp,
        "n_tasks": P.dataset.n_tasks,
        "shard_size": P.dataset.shard_size,
        "n_solved": sum(s["n_solved"] for s in shards),
        "n_failed": sum(s["n_failed"] for s in shards),
        "n_nodes": sum(s["n_nodes"] for s in shards),
        "shards": shards,
    }
    store.write_index(out, index)
