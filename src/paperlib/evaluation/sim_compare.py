"""The ``sim_compare`` and ``delay_sweep`` stages (paper Sec. III-B, Fig. delay)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from paperlib.config import HoldParams, Params
from paperlib.dataset import generate, read_dataset, trajectories
from paperlib.dataset.generate import PLAIN_PLANS, GenerationResult
from paperlib.evaluation.metrics import FlightMetrics, fly_two_waypoint, planned_metrics
from paperlib.evaluation.tracks import PAPER_SIM, single_task
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy.export import load_policy


def benchmark_params(P: Params) -> Params:
    """``P`` with the held-out task seed and count of ``sim_compare`` (same generator).

    The benchmark plans pass wp1 within the task's tolerance ``d_tol_m``, not the
    (possibly tighter) tolerance of the training plans, and are minimum-time (no
    ``dataset.rate_cost_s2`` or ``yaw_rate_cost_s2``; no ``heading_hold_nodes``).
    """
    ds = P.dataset.model_copy(
        update={"n_tasks": P.sim_compare.n_tasks, "d_tol_m": P.d_tol_m} | PLAIN_PLANS
    )
    return P.model_copy(update={"seed": P.sim_compare.task_seed, "dataset": ds})


def plan_benchmark(P: Params, bench_dir: str | Path, progress: bool = True) -> GenerationResult:
    """Plan the held-out tasks with the dataset generator (Dask, shards, resume)."""
    return generate(benchmark_params(P), bench_dir, progress=progress)


def run_sim_compare(
    P: Params, bench_dir: str | Path, model_dir: str | Path, results_dir: str | Path
) -> dict[str, Any]:
    """Fly every planned held-out task with the net in one batch; compare with the plans."""
    veh = P.vehicle.to_vehicle()
    trajs = trajectories(read_dataset(bench_dir))
    ids = sorted(trajs)
    policy, ck = load_policy(model_dir)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    starts = np.stack([trajs[i].task.start for i in ids])
    wp1 = np.stack([trajs[i].task.waypoints[0] for i in ids])
    wp2 = np.stack([trajs[i].task.waypoints[1] for i in ids])
    hp = P.hold

    def fly(hold: HoldParams):
        return fly_two_waypoint(
            policy,
            starts,
            wp1,
            wp2,
            veh,
            sp,
            P.sim_compare.t_max_s,
            hp.check_s,
            hold=hold,
            tracking=P.tracking,
        )

    t0 = time.perf_counter()
    res, net, ctrl = fly(hp)
    rollout_s = time.perf_counter() - t0
    cpc = [planned_metrics(trajs[i], veh, sp.arrival_radius_m) for i in ids]
    cpc_tf = np.array([m.tf_s[0] for m in cpc])
    cpc_err = np.array([m.wp1_err_m[0] for m in cpc])
    r_wp1 = P.sim_compare.success_wp1_radius_m
    df = pd.DataFrame(
        {
            "task": ids,
            "cpc_tf_s": cpc_tf,
            "net_tf_s": net.tf_s,
            "tf_ratio": net.tf_s / cpc_tf,
            "cpc_wp1_err_m": cpc_err,
            "net_wp1_err_m": net.wp1_err_m,
            "net_vmax_m_s": net.vmax_m_s,
            "hover_err_m": net.hover_err_m,
            "hold_t_s": getattr(ctrl, "t_hold", np.full(len(ids), np.nan)),
            "recover_t_s": getattr(
                getattr(ctrl, "inner", None), "t_recover", np.full(len(ids), np.nan)
            ),
            "success": net.success(r_wp1, hp.check_radius_m),
        }
    )
    m = {
        "n_tasks": len(ids),
        "n_planned_failed": P.sim_compare.n_tasks - len(ids),
        "terminal_hold": hp.enabled,
        **flight_summary(net, cpc_tf, r_wp1, hp.check_radius_m),
        "cpc_tf_mean_all_s": float(cpc_tf.mean()),
        "cpc_tN_mean_s": float(np.mean([trajs[i].t_final for i in ids])),
        "cpc_wp1_err_mean_m": float(cpc_err.mean()),
        "success_wp1_radius_m": r_wp1,
        "hover_check_s": hp.check_s,
        "hover_check_radius_m": hp.check_radius_m,
        "arrival_radius_m": sp.arrival_radius_m,
        "delay_s": sp.delay_s,
        "rollout_wall_s": rollout_s,
        "handed_over": int(np.isfinite(df["hold_t_s"]).sum()),  # to the terminal hold
        "recovered": int(np.isfinite(df["recover_t_s"]).sum()),  # missed passes of wp1
        "rollout_flights": len(ids),
    }
    # the same flights the other way: by the net alone (the paper's controller) when the
    # hold is on, with the hold when it is off
    key, col = ("net_alone", "alone") if hp.enabled else ("with_hold", "hold")
    _, alt, _ = fly(hp.model_copy(update={"enabled": not hp.enabled}))
    m[key] = flight_summary(alt, cpc_tf, r_wp1, hp.check_radius_m)
    df[f"{col}_tf_s"] = alt.tf_s
    df[f"{col}_hover_err_m"] = alt.hover_err_m
    df[f"{col}_success"] = alt.success(r_wp1, hp.check_radius_m)
    ratio = df["tf_ratio"].to_numpy()
    res_dir = Path(results_dir)
    for sub in ("metrics", "tables", "figures"):
        (res_dir / sub).mkdir(parents=True, exist_ok=True)
    (res_dir / "metrics" / "sim_compare.json").write_text(json.dumps(m, indent=2) + "\n")
    df.to_csv(res_dir / "tables" / "sim_compare_tasks.csv", index=False)
    table = _table(m)
    table.to_csv(res_dir / "tables" / "sim_compare.csv", index=False)
    (res_dir / "tables" / "sim_compare.md").write_text(
        table.to_markdown(index=False, floatfmt=".3f") + "\n"
    )
    _figure(res, trajs, ids, veh, P.sim_compare.n_plot, ratio).savefig(
        res_dir / "figures" / "sim_compare.png", dpi=120
    )
    plt.close("all")
    return m


def flight_summary(
    fm: FlightMetrics, cpc_tf: np.ndarray, r_wp1: float, r_hover: float
) -> dict[str, Any]:
    """The sim_compare numbers of one batch of flights against the plans' t_f ``cpc_tf``
    (s, read at the arrival ball); ``r_wp1``, ``r_hover``: the success radii, m."""
    arrived = np.isfinite(fm.tf_s)
    ratio = fm.tf_s / cpc_tf
    any_ = bool(arrived.any())
    return {
        "cpc_tf_mean_s": float(cpc_tf[arrived].mean()) if any_ else None,
        "net_tf_mean_s": float(fm.tf_s[arrived].mean()) if any_ else None,
        "tf_ratio": float(fm.tf_s[arrived].mean() / cpc_tf[arrived].mean()) if any_ else None,
        "tf_ratio_median": float(np.nanmedian(ratio)) if any_ else None,
        "tf_ratio_p90": float(np.nanpercentile(ratio, 90)) if any_ else None,
        "net_wp1_err_mean_m": float(fm.wp1_err_m.mean()),
        "net_wp1_err_p90_m": float(np.percentile(fm.wp1_err_m, 90)),
        "wp1_within_rate": float(np.mean(fm.wp1_err_m <= r_wp1)),
        "arrival_rate": float(arrived.mean()),
        "hover_held_rate": float(fm.held(r_hover).mean()),
        "hover_err_median_m": float(np.nanmedian(fm.hover_err_m)) if any_ else None,
        "success_rate": float(fm.success(r_wp1, r_hover).mean()),
        "success_no_hover_rate": float(fm.success(r_wp1).mean()),
    }


def _table(m: dict[str, Any]) -> pd.DataFrame:
    """Paper Sec. III-B numbers beside ours (the stage's flights, then the other way)."""
    a = m["net_alone"] if m["terminal_hold"] else m["with_hold"]
    rows = [
        ("mean t_f, planner (CPC optimum) [s]", PAPER_SIM["cpc_tf_mean_s"], "cpc_tf_mean_s"),
        ("mean t_f, WN&CNet [s]", PAPER_SIM["net_tf_mean_s"], "net_tf_mean_s"),
        ("t_f ratio net / planner", 1.91 / 1.89, "tf_ratio"),
        ("mean wp1 error, WN&CNet [m]", PAPER_SIM["net_wp1_err_mean_m"], "net_wp1_err_mean_m"),
        (f"wp1 passed within {m['success_wp1_radius_m']} m", None, "wp1_within_rate"),
        (f"arrived within {m['arrival_radius_m']} m of wp2", None, "arrival_rate"),
        (
            f"hover held ({m['hover_check_s']} s within {m['hover_check_radius_m']} m)",
            None,
            "hover_held_rate",
        ),
        ("success (wp1, arrival and hover)", None, "success_rate"),
    ]
    ours = ["ours, net + hold", "ours, net alone"][:: 1 if m["terminal_hold"] else -1]
    table = pd.DataFrame(
        [[name, paper, m[key], a[key]] for name, paper, key in rows],
        columns=["metric", "paper", *ours],
    )
    planner = ["mean wp1 error, planner [m]", PAPER_SIM["cpc_wp1_err_mean_m"]]
    planner += [m["cpc_wp1_err_mean_m"]] * (len(table.columns) - 2)
    table.loc[len(table)] = planner
    return table


def _figure(res, trajs, ids, veh, n_plot, ratio):
    fig = plt.figure(figsize=(10, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for b in range(min(n_plot, len(ids))):
        tr = trajs[ids[b]]
        _, xs, _ = tr.resample(0.01, veh)
        line = ax.plot(*res.x[b, :, :3].T, lw=1.2)[0]
        ax.plot(*xs[:, :3].T, ls="--", lw=1, color=line.get_color())
        ax.scatter(*tr.task.waypoints.T, color=line.get_color(), s=12)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("WN&CNet (solid) vs planner (dashed)")
    ax2 = fig.add_subplot(1, 2, 2)
    r = ratio[np.isfinite(ratio)]
    ax2.hist(r, bins=40, color="tab:blue")
    ax2.axvline(1.0, color="k", lw=1)
    ax2.set_xlabel("t_f net / t_f planner")
    ax2.set_ylabel("tasks")
    fig.tight_layout()
    return fig


def run_delay_sweep(P: Params, model_dir: str | Path, results_dir: str | Path) -> dict[str, Any]:
    """Fly the paper's two-waypoint task with each delay of ``delay_sweep.delays_s``."""
    veh = P.vehicle.to_vehicle()
    task = single_task()
    traj = MultiPhasePlanner(veh, P.planner, P.d_tol_m).plan(task)
    cpc = planned_metrics(traj, veh, P.sim.arrival_radius_m)
    policy, ck = load_policy(model_dir)
    rows, flights = [], []
    for d in P.delay_sweep.delays_s:
        sp = P.sim.with_delay(d)
        res, fm, _ = fly_two_waypoint(
            policy,
            task.start,
            task.waypoints[0],
            task.waypoints[1],
            veh,
            sp,
            P.delay_sweep.t_max_s,
            P.hold.check_s,
            hold=P.hold,
            tracking=P.tracking,
        )
        rows.append(
            {
                "delay_s": d,
                "net_tf_s": fm.tf_s[0],
                "net_wp1_err_m": fm.wp1_err_m[0],
                "hover_err_m": fm.hover_err_m[0],
            }
        )
        flights.append(res)
    df = pd.DataFrame(rows)
    df["cpc_tf_s"] = cpc.tf_s[0]
    df["tf_ratio"] = df.net_tf_s / cpc.tf_s[0]
    gap = np.abs(df.tf_ratio - 1).fillna(np.inf)
    m = {
        "trained_delay_s": ck["meta"]["delay_s"],
        "delays_s": df.delay_s.tolist(),
        "net_tf_s": [None if not np.isfinite(v) else float(v) for v in df.net_tf_s],
        "net_wp1_err_m": df.net_wp1_err_m.astype(float).tolist(),
        "cpc_tf_s": float(cpc.tf_s[0]),
        "cpc_wp1_err_m": float(cpc.wp1_err_m[0]),
        "hover_err_m": [None if not np.isfinite(v) else float(v) for v in df.hover_err_m],
        "terminal_hold": P.hold.enabled,
        "closest_tf_delay_s": float(df.delay_s[int(np.argmin(gap))]),
    }
    res_dir = Path(results_dir)
    for sub in ("metrics", "tables", "figures"):
        (res_dir / sub).mkdir(parents=True, exist_ok=True)
    (res_dir / "metrics" / "delay_sweep.json").write_text(json.dumps(m, indent=2) + "\n")
    df.to_csv(res_dir / "tables" / "delay_sweep.csv", index=False)
    (res_dir / "tables" / "delay_sweep.md").write_text(
        df.to_markdown(index=False, floatfmt=".3f") + "\n"
    )
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6))
    ts, xs, _ = traj.resample(0.01, veh)
    for i in range(3):
        axs[0].plot(ts, xs[:, i], "k--", lw=1.2, label="planner" if i == 0 else None)
    cmap = plt.get_cmap("viridis")
    for j, (d, res) in enumerate(zip(P.delay_sweep.delays_s, flights, strict=True)):
        c = cmap(j / max(len(flights) - 1, 1))
        for i in range(3):
            axs[0].plot(
                res.t,
                res.x[0, :, i],
                color=c,
                lw=0.9,
                label=f"{d * 1e3:.0f} ms" if i == 0 else None,
            )
    axs[0].set_xlabel("t [s]")
    axs[0].set_ylabel("x, y, z [m]")
    axs[0].legend(fontsize=7, ncol=2)
    axs[1].plot(df.delay_s * 1e3, df.net_tf_s, "o-", label="WN&CNet")
    axs[1].axhline(cpc.tf_s[0], color="k", ls="--", label="planner")
    axs[1].axvline(m["trained_delay_s"] * 1e3, color="0.6", ls=":", label="trained delay")
    axs[1].set_xlabel("simulated delay [ms]")
    axs[1].set_ylabel("t_f [s]")
    axs[1].legend(fontsize=8)
    axs[2].plot(df.delay_s * 1e3, df.net_wp1_err_m, "o-")
    axs[2].axhline(P.d_tol_m, color="k", ls="--", lw=1)
    axs[2].set_xlabel("simulated delay [ms]")
    axs[2].set_ylabel("wp1 error [m]")
    fig.tight_layout()
    fig.savefig(res_dir / "figures" / "delay_sweep.png", dpi=120)
    plt.close(fig)
    return m
