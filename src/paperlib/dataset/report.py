"""Metrics, solver-statistics table and figure of the CPC dataset stage."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from paperlib.dataset import store
from paperlib.dataset.generate import GenerationResult
from paperlib.dataset.pairs import PairsResult


def metrics(
    ds: store.Dataset, pairs: PairsResult | None = None, gen: GenerationResult | None = None
) -> dict[str, Any]:
    """Flat metrics of the stage (SI units in the key names).

    ``trajectories_per_core_hour`` counts solved trajectories per hour of worker time
    (the per-task wall time on a single-threaded worker, solved and failed tasks alike),
    so it does not depend on the number of workers or on a resumed run.
    """
    solved, failed = ds.tasks, ds.failed
    n_tasks = len(solved) + len(failed)
    solve_s = np.concatenate([solved["solve_s"], failed["solve_s"]]).astype(float)
    core_s = float(solved["wall_s"].sum() + failed["wall_s"].sum())
    m: dict[str, Any] = {
        "n_tasks": n_tasks,
        "n_solved": len(solved),
        "n_failed": len(failed),
        "success_rate": len(solved) / n_tasks if n_tasks else float("nan"),
        "solve_s_median": _q(solve_s, 0.5),
        "solve_s_p90": _q(solve_s, 0.9),
        "solve_s_max": float(solve_s.max()) if len(solve_s) else float("nan"),
        "iterations_median": _q(solved["iterations"].to_numpy(float), 0.5),
        "tf_mean_s": float(solved["t_final_s"].mean()) if len(solved) else float("nan"),
        "nodes_per_trajectory_mean": float(solved["n_nodes"].mean()) if len(solved) else 0.0,
        "trajectories_per_core_hour": len(solved) / (core_s / 3600) if core_s else float("nan"),
    }
    if pairs is not None:
        m |= {"n_pairs": pairs.n_train + pairs.n_val, "n_pairs_train": pairs.n_train}
        m |= {"n_pairs_val": pairs.n_val}
    if gen is not None:  # of this call only: a resumed run's wall time covers its part
        m |= {"generation_wall_s": gen.wall_s, "generation_workers": gen.n_workers}
    return m


def _q(a: np.ndarray, q: float) -> float:
    return float(np.quantile(a, q)) if len(a) else float("nan")


def solver_table(ds: store.Dataset) -> pd.DataFrame:
    """Solver statistics per outcome (status / IPOPT return status): count, share, time."""
    cols = ["status", "return_status", "iterations", "solve_s", "wall_s"]
    solved = ds.tasks.assign(status="success")[[*cols, "t_final_s"]]
    rows = pd.concat([solved, ds.failed[cols]], ignore_index=True)
    n = max(len(rows), 1)
    g = rows.groupby(["status", "return_status"], dropna=False)
    table = g.agg(
        tasks=("solve_s", "size"),
        iterations_median=("iterations", "median"),
        solve_s_median=("solve_s", "median"),
        solve_s_p90=("solve_s", lambda s: s.quantile(0.9)),
        solve_s_max=("solve_s", "max"),
        tf_median_s=("t_final_s", "median"),
    ).reset_index()
    table.insert(3, "share", table["tasks"] / n)
    return table


def figure(ds: store.Dataset, n_show: int = 20, seed: int = 0) -> Figure:
    """A sample of planned 3-D paths (start, wp1, wp2 marked) and the histogram of t_f."""
    fig = Figure(figsize=(11, 4.5))  # no pyplot: no global backend or state
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    tasks = ds.tasks["task"].to_numpy()
    rng = np.random.default_rng(seed)
    show = rng.choice(tasks, size=min(n_show, len(tasks)), replace=False) if len(tasks) else []
    for i in sorted(show):
        g = ds.nodes[ds.nodes["task"] == i]
        (line,) = ax.plot(g["p_x"], g["p_y"], g["p_z"], lw=1)
        r = ds.tasks[ds.tasks["task"] == i].iloc[0]
        ax.scatter(r["start_x"], r["start_y"], r["start_z"], color=line.get_color(), marker="o")
        ax.scatter(r["wp1_x"], r["wp1_y"], r["wp1_z"], color=line.get_color(), marker="x")
        ax.scatter(r["wp2_x"], r["wp2_y"], r["wp2_z"], color=line.get_color(), marker="s")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.set_title(f"{len(show)} of {len(tasks)} trajectories (o start, x wp1, ■ wp2)")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.hist(ds.tasks["t_final_s"], bins=30, color="C0")
    ax2.set(xlabel="optimal time t_f [s]", ylabel="trajectories")
    ax2.set_title(f"t_f: mean {ds.tasks['t_final_s'].mean():.2f} s; {len(ds.failed)} failed")
    fig.tight_layout()
    return fig


def write_report(
    data_dir: str | Path,
    results_dir: str | Path,
    pairs: PairsResult | None = None,
    gen: GenerationResult | None = None,
) -> dict[str, Any]:
    """Write ``metrics/cpc_dataset.json``, ``tables/cpc_dataset_solver.{md,csv}`` and
    ``figures/cpc_dataset.png`` under ``results_dir``; return the metrics."""
    ds = store.read_dataset(data_dir)
    res = Path(results_dir)
    for sub in ("metrics", "tables", "figures"):
        (res / sub).mkdir(parents=True, exist_ok=True)
    m = metrics(ds, pairs, gen)
    (res / "metrics" / "cpc_dataset.json").write_text(json.dumps(m, indent=2) + "\n")
    table = solver_table(ds)
    table.to_csv(res / "tables" / "cpc_dataset_solver.csv", index=False)
    (res / "tables" / "cpc_dataset_solver.md").write_text(
        table.to_markdown(index=False, floatfmt=".3g") + "\n"
    )
    fig = figure(ds)
    fig.savefig(res / "figures" / "cpc_dataset.png", dpi=120)
    return m
