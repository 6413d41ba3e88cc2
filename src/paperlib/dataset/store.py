"""Sharded Parquet storage of the CPC dataset: write atomically, verify, read back.

Layout under the output directory::

    shards/shard-000012/nodes.parquet    one row per node of every solved task
    shards/shard-000012/tasks.parquet    one row per solved task (geometry, t_f, solver stats)
    shards/shard-000012/failed.parquet   one row per failed task (status, IPOPT status, reason)
    shards/shard-000012/manifest.json    shard id, task indices, fingerprint, SHA-256 per file
    index.json                           rebuilt from the verified shards after each run

A shard is written into a temporary directory and renamed into place (``os.replace``),
so a reader (or a rerun after ``kill -9``) sees either the whole shard or none of it.
Failed tasks are never mixed into ``nodes``/``tasks``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from paperlib import quad
from paperlib.planning import Status, Task, Trajectory

STATE_COLS: tuple[str, ...] = (
    "p_x", "p_y", "p_z", "v_x", "v_y", "v_z",
    "q_w", "q_x", "q_y", "q_z", "omega_x", "omega_y", "omega_z",
)  # fmt: skip
#: Input columns; the input of node k acts on [t_k, t_k+1), so the last node's is NaN.
INPUT_COLS: tuple[str, ...] = ("u_T", "u_tau_x", "u_tau_y", "u_tau_z")
GEOM_COLS: tuple[str, ...] = (
    "start_x", "start_y", "start_z", "wp1_x", "wp1_y", "wp1_z", "wp2_x", "wp2_y", "wp2_z",
)  # fmt: skip
TASK_COLS: tuple[str, ...] = (
    "task", *GEOM_COLS, "start_yaw", "t_final_s", "wp1_time_s", "n_nodes", "nodes_leg1",
    "nodes_leg2", "iterations", "return_status", "solve_s", "setup_s", "wall_s",
)  # fmt: skip
FAILED_COLS: tuple[str, ...] = (
    "task", *GEOM_COLS, "status", "return_status", "iterations", "reason", "solve_s", "wall_s",
)  # fmt: skip
TABLES: tuple[str, ...] = ("nodes", "tasks", "failed")
SHARD_GLOB = "shard-*"


class ShardError(ValueError):
    """A shard on disk is unreadable or does not hold what it should; the message says why."""


@dataclass(frozen=True)
class Dataset:
    """The whole dataset in memory (concatenated shards, sorted by task and node).

    Attributes
    ----------
    nodes : one row per node: ``task``, ``k``, ``t`` (s), :data:`STATE_COLS`, :data:`INPUT_COLS`.
    tasks : one row per solved task, :data:`TASK_COLS`.
    failed : one row per failed task, :data:`FAILED_COLS`.
    """

    nodes: pd.DataFrame
    tasks: pd.DataFrame
    failed: pd.DataFrame


def shard_dir(out_dir: str | Path, shard: int) -> Path:
    return Path(out_dir) / "shards" / f"shard-{shard:06d}"


def empty_tables() -> dict[str, pd.DataFrame]:
    """Empty tables with the right columns (so an all-failed shard still has a schema)."""
    nodes = {"task": np.int64, "k": np.int32, "t": float}
    nodes |= {c: float for c in (*STATE_COLS, *INPUT_COLS)}
    str_cols = {"return_status", "status", "reason"}
    int_cols = {"task", "n_nodes", "nodes_leg1", "nodes_leg2", "iterations"}

    def frame(cols: tuple[str, ...]) -> pd.DataFrame:
        dt = {c: (object if c in str_cols else np.int64 if c in int_cols else float) for c in cols}
        return pd.DataFrame({c: pd.Series(dtype=d) for c, d in dt.items()})

    return {
        "nodes": pd.DataFrame({c: pd.Series(dtype=d) for c, d in nodes.items()}),
        "tasks": frame(TASK_COLS),
        "failed": frame(FAILED_COLS),
    }


def trajectory_rows(index: int, traj: Trajectory, wall_s: float) -> dict[str, pd.DataFrame]:
    """Rows of a solved task: its nodes (N+1 rows) and its ``tasks`` row."""
    n = len(traj.t)
    u = np.vstack([traj.u, np.full((1, quad.NU), np.nan)])
    nodes = pd.DataFrame(np.hstack([traj.x, u]), columns=[*STATE_COLS, *INPUT_COLS])
    nodes.insert(0, "t", traj.t)
    nodes.insert(0, "k", np.arange(n, dtype=np.int32))
    nodes.insert(0, "task", np.full(n, index, dtype=np.int64))
    st = traj.stats
    ns = list(st.get("nodes", [0, 0]))
    row = {"task": index, **_geometry(traj.task), "start_yaw": traj.task.start_yaw}
    row |= {
        "t_final_s": traj.t_final,
        "wp1_time_s": float(traj.wp_times[0]),
        "n_nodes": n,
        "nodes_leg1": int(ns[0]),
        "nodes_leg2": int(ns[-1]),
        "iterations": int(st["iterations"]),
        "return_status": str(st["return_status"]),
        "solve_s": float(st["solve_s"]),
        "setup_s": float(st["setup_s"]),
        "wall_s": wall_s,
    }
    return {"nodes": nodes, "tasks": pd.DataFrame([row], columns=list(TASK_COLS))}


def failure_row(
    index: int,
    task: Task,
    status: str,
    return_status: str,
    iterations: int,
    reason: str,
    solve_s: float,
    wall_s: float,
) -> pd.DataFrame:
    """The ``failed`` row of a task that did not give a valid trajectory."""
    row = {"task": index, **_geometry(task), "status": status, "return_status": return_status}
    row |= {"iterations": iterations, "reason": reason, "solve_s": solve_s, "wall_s": wall_s}
    return pd.DataFrame([row], columns=list(FAILED_COLS))


def _geometry(task: Task) -> dict[str, float]:
    vals = np.concatenate([task.start, task.waypoints[0], task.waypoints[-1]])
    return {c: float(v) for c, v in zip(GEOM_COLS, vals, strict=True)}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_shard(
    out_dir: str | Path,
    shard: int,
    task_ids: list[int],
    tables: dict[str, pd.DataFrame],
    fingerprint: str,
) -> Path:
    """Write one shard atomically (temporary directory, then ``os.replace``).

    Raises
    ------
    ShardError : the tables do not account for exactly ``task_ids`` (each task solved or
        failed, never both).
    """
    _check_content(tables, task_ids, f"shard {shard} (before writing)")
    final = shard_dir(out_dir, shard)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".tmp-{final.name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    files = {}
    for name in TABLES:
        path = tmp / f"{name}.parquet"
        tables[name].to_parquet(path, index=False)
        files[path.name] = _sha256(path)
    manifest = {"shard": shard, "tasks": list(task_ids), "fingerprint": fingerprint, "files": files}
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
    for f in tmp.iterdir():  # durable before the rename makes the shard visible
        with open(f, "rb") as fh:
            os.fsync(fh.fileno())
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


def restamp_shard(out_dir: str | Path, shard: int, fingerprint: str) -> None:
    """Rewrite a shard's manifest with another fingerprint (atomically; files untouched)."""
    path = shard_dir(out_dir, shard) / "manifest.json"
    manifest = json.loads(path.read_text()) | {"fingerprint": fingerprint}
    tmp = path.with_suffix(f".json.{os.getpid()}.part")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, path)


def read_shard(
    out_dir: str | Path, shard: int, task_ids: list[int], fingerprint: str
) -> dict[str, pd.DataFrame]:
    """Read and verify one shard.

    Raises
    ------
    ShardError : missing or unparsable manifest, another fingerprint or task set, a file
        whose SHA-256 differs from the manifest (truncated or corrupted), an unreadable
        Parquet file, or tables that do not account for exactly ``task_ids``.
    """
    d = shard_dir(out_dir, shard)
    where = f"shard {shard} ({d})"
    try:
        manifest = json.loads((d / "manifest.json").read_text())
    except (OSError, ValueError) as err:
        raise ShardError(f"{where}: no readable manifest.json ({err})") from None
    if manifest.get("fingerprint") != fingerprint:
        raise ShardError(f"{where}: made with other parameters or code (fingerprint differs)")
    if manifest.get("tasks") != list(task_ids):
        raise ShardError(f"{where}: holds tasks {manifest.get('tasks')}, expected {task_ids}")
    tables = {}
    for name in TABLES:
        path = d / f"{name}.parquet"
        try:
            digest = _sha256(path)
        except OSError as err:
            raise ShardError(f"{where}: cannot read {path.name} ({err})") from None
        if digest != manifest.get("files", {}).get(path.name):
            raise ShardError(f"{where}: {path.name} is corrupted or truncated (SHA-256 differs)")
        try:
            tables[name] = pd.read_parquet(path)
        except Exception as err:  # pyarrow raises several types for damaged files
            raise ShardError(f"{where}: {path.name} is not readable Parquet ({err})") from None
    _check_content(tables, task_ids, where)
    return tables


def _check_content(tables: dict[str, pd.DataFrame], task_ids: list[int], where: str) -> None:
    missing = [n for n in TABLES if n not in tables]
    if missing:
        raise ShardError(f"{where}: tables {missing} missing")
    solved = tables["tasks"]["task"].to_numpy()
    failed = tables["failed"]["task"].to_numpy()
    both = np.intersect1d(solved, failed)
    if len(both):
        raise ShardError(f"{where}: tasks {both.tolist()} are both solved and failed")
    got = np.sort(np.concatenate([solved, failed]))
    if not np.array_equal(got, np.sort(np.asarray(task_ids, dtype=np.int64))):
        raise ShardError(f"{where}: tables hold tasks {got.tolist()}, expected {list(task_ids)}")
    node_tasks = tables["nodes"]["task"].to_numpy()
    if not np.array_equal(np.unique(node_tasks), np.unique(solved)):
        raise ShardError(f"{where}: node table's tasks differ from the solved tasks")
    if len(node_tasks) != int(tables["tasks"]["n_nodes"].sum()):
        raise ShardError(f"{where}: node table has {len(node_tasks)} rows, tasks say otherwise")


def write_index(out_dir: str | Path, index: dict[str, Any]) -> Path:
    """Write ``index.json`` atomically."""
    path = Path(out_dir) / "index.json"
    tmp = path.with_suffix(f".json.{os.getpid()}.part")
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, path)
    return path


def read_index(out_dir: str | Path) -> dict[str, Any]:
    path = Path(out_dir) / "index.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ShardError(f"{path}: no readable dataset index ({err}); run generate first") from None


def read_dataset(out_dir: str | Path) -> Dataset:
    """Read every shard named in ``index.json`` (each verified), concatenated and sorted."""
    index = read_index(out_dir)
    parts: dict[str, list[pd.DataFrame]] = {n: [] for n in TABLES}
    for s in index["shards"]:
        tables = read_shard(out_dir, s["shard"], s["tasks"], index["fingerprint"])
        for n in TABLES:
            parts[n].append(tables[n])
    empty = empty_tables()
    out = {}
    for n in TABLES:
        frames = [f for f in parts[n] if len(f)] or [empty[n]]
        df = pd.concat(frames, ignore_index=True)
        keys = ["task", "k"] if n == "nodes" else ["task"]
        out[n] = df.sort_values(keys, kind="stable").reset_index(drop=True)
    return Dataset(**out)


def trajectories(ds: Dataset) -> dict[int, Trajectory]:
    """Rebuild the solved :class:`Trajectory` objects (task index -> trajectory)."""
    out: dict[int, Trajectory] = {}
    rows = ds.tasks.set_index("task")
    for i, g in ds.nodes.groupby("task", sort=True):
        r = rows.loc[i]
        geo = r[list(GEOM_COLS)].to_numpy(dtype=float).reshape(3, 3)
        task = Task(geo[0], geo[1:], start_yaw=float(r["start_yaw"]), name=f"task-{i}")
        t = g["t"].to_numpy()
        x = g[list(STATE_COLS)].to_numpy()
        u = g[list(INPUT_COLS)].to_numpy()[:-1]
        stats = {k: r[k] for k in ("iterations", "return_status", "solve_s", "setup_s")}
        wp = np.array([r["wp1_time_s"], r["t_final_s"]])
        out[int(i)] = Trajectory(t, x, u, wp, task, Status.SUCCESS, stats)
    return out
