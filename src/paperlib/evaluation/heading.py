"""The ``heading`` stage: WN&CNets with heading constraints (paper Sec. III-E, Fig. exp5).

The same generator, pairs, training, DAgger rounds (``heading.dagger_rounds``, with the
``dagger`` section's settings) and export as the free-heading net, on tasks with
desired headings at wp1 and wp2 (:mod:`paperlib.dataset.headings`) and the 14-input
layout (:data:`paperlib.policy.HEADING_INPUT_NAMES`).

Heading errors (DESIGN: definitions, extended): at wp1 the wrapped difference between the
ZYX yaw and the desired heading at the time of the closest approach to wp1 (before the
arrival at wp2); at wp2 the same, ``heading.settle_s`` after the arrival (the final hover).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from paperlib import quad, sim
from paperlib.config import Params
from paperlib.dagger.stage import run_dagger, stored_pairs
from paperlib.dataset import build_pairs, generate, read_dataset, trajectories
from paperlib.dataset.generate import PLAIN_PLANS
from paperlib.dataset.headings import attach
from paperlib.evaluation.metrics import FlightMetrics, fly_two_waypoint, planned_metrics
from paperlib.planning import Task, Trajectory
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy import as_heading_inputs
from paperlib.policy.export import NumpyPolicy, load_policy
from paperlib.policy.stage import (
    TRAIN_VAL,
    Extra,
    load_pairs,
    run_train,
    switch_radius,
    with_extra,
)


def heading_params(P: Params) -> Params:
    """``P`` for the heading dataset: its task count, heading range and planner bounds."""
    h = P.heading
    pl = P.planner.model_copy(
        update={"yaw_rate_max_rad_s": h.yaw_rate_max_rad_s, "nodes_step": h.nodes_step}
    )
    ds = P.dataset.model_copy(
        update={
            "n_tasks": h.n_tasks,
            "heading_range_deg": h.heading_range_deg,
            "d_tol_m": h.d_tol_m,
            "yaw_rate_cost_s2": h.yaw_rate_cost_s2,
            "heading_hold_nodes": h.heading_hold_nodes,
            "heading_hold_deg": h.heading_hold_deg,
        }
    )
    return P.model_copy(update={"planner": pl, "dataset": ds})


def dagger_params(P: Params) -> Params:
    """:func:`heading_params` with the heading net's DAgger rounds, task count and the
    relabelling plans' iteration cap."""
    Ph, h = heading_params(P), P.heading
    dg = P.dagger.model_copy(update={"rounds": h.dagger_rounds, "n_tasks": h.dagger_n_tasks})
    pl = Ph.planner.model_copy(update={"max_iter": h.dagger_max_iter})
    return Ph.model_copy(update={"dagger": dg, "planner": pl})


def eval_params(P: Params) -> Params:
    """:func:`heading_params` with the held-out seed and count (same generator).

    The held-out plans pass wp1 within the task's tolerance ``d_tol_m``, not the
    (possibly tighter) ``heading.d_tol_m`` of the training plans, and are minimum-time
    (no ``dataset.rate_cost_s2`` or ``yaw_rate_cost_s2``) with the paper's heading
    constraint (no ``heading_hold_nodes``).
    """
    Ph = heading_params(P)
    ds = Ph.dataset.model_copy(
        update={"n_tasks": P.heading.eval_n_tasks, "d_tol_m": P.d_tol_m} | PLAIN_PLANS
    )
    return Ph.model_copy(update={"seed": P.heading.task_seed, "dataset": ds})


def free_heading_pairs(P: Params, pairs_dir: str | Path, dagger_dir: str | Path) -> Extra:
    """(train, val) pairs of the free-heading net in the heading layout (zero heading errors).

    The pairs of the ``cpc_dataset`` stage (``pairs_dir``) and of the ``dagger`` stage's
    rounds (``dagger_dir``), split as those stages split them. Their plans keep the
    vehicle's yaw, so they are heading-net pairs whose desired headings are that yaw
    (:func:`paperlib.policy.as_heading_inputs`); ValueError unless the free-heading
    planner's yaw-rate bound is 0.
    """
    if P.planner.yaw_rate_max_rad_s != 0:
        raise ValueError(
            "heading.free_pairs needs free-heading plans that keep their yaw "
            f"(planner.yaw_rate_max_rad_s 0, got {P.planner.yaw_rate_max_rad_s})"
        )
    xi, yo, xv, yv = (
        a.astype(np.float32)
        for a in with_extra(pairs_dir, False, stored_pairs(P, dagger_dir), switch_radius(P))
    )
    return (as_heading_inputs(xi), yo), (as_heading_inputs(xv), yv)


def extra_pairs(
    P: Params, pairs_dir: str | Path, free_pairs_dir: str | Path, free_dagger_dir: str | Path
) -> Extra | None:
    """What the heading net trains on besides its dataset's pairs (``pairs_dir``).

    With ``heading.free_pairs``: the free-heading net's pairs (:func:`free_heading_pairs`)
    and ``heading.own_pairs_repeat - 1`` more copies of the heading training pairs, which
    weights them against the free ones (each copy draws its own symmetry per epoch).
    """
    h = P.heading
    if not h.free_pairs:
        return None
    (fi, fo), val = free_heading_pairs(P, free_pairs_dir, free_dagger_dir)
    xi, yo = load_pairs(Path(pairs_dir) / TRAIN_VAL[0], True, switch_radius(P))
    k = h.own_pairs_repeat - 1
    return (np.concatenate([fi, *[xi] * k]), np.concatenate([fo, *[yo] * k])), val


@dataclass(frozen=True)
class HeldOut:
    """The held-out heading tasks as flown: sorted ids, their plans, and (B, ...) arrays."""

    ids: list[int]
    trajs: dict[int, Trajectory]
    starts: np.ndarray  #: (B, 3), m
    wp1: np.ndarray  #: (B, 3), m
    wp2: np.ndarray  #: (B, 3), m
    headings: np.ndarray  #: (B, 2) desired at wp1 and wp2, rad
    cpc_tf: np.ndarray  #: (B,) the plans' arrival times (the hover ball), s


def held_out(P: Params, bench_dir: str | Path, progress: bool = True) -> HeldOut:
    """Plan (or resume, or read) the held-out heading tasks under ``bench_dir``
    (:func:`eval_params`; the solved ones)."""
    Pe = eval_params(P)
    generate(Pe, bench_dir, progress=progress)
    trajs = attach(trajectories(read_dataset(bench_dir)), Pe)
    ids = sorted(trajs)
    tasks = [trajs[i].task for i in ids]
    veh = Pe.vehicle.to_vehicle()
    cpc_tf = [planned_metrics(trajs[i], veh, P.sim.arrival_radius_m).tf_s[0] for i in ids]
    return HeldOut(
        ids,
        trajs,
        np.stack([tk.start for tk in tasks]),
        np.stack([tk.waypoints[0] for tk in tasks]),
        np.stack([tk.waypoints[1] for tk in tasks]),
        np.stack([tk.headings for tk in tasks]),
        np.array(cpc_tf),
    )


def paper_task(P: Params) -> Task:
    """The flight of paper Fig. exp5: wp1 passed at -60 deg, hover at wp2 at 0 deg."""
    h = P.heading
    return Task(
        np.array(h.paper_start_m),
        np.array([h.paper_wp1_m, h.paper_wp2_m]),
        headings=np.deg2rad(h.paper_headings_deg),
        name="paper-heading",
    )


def _yaw_at(t: np.ndarray, x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """ZYX yaw (B,) of paths ``x`` (B, K, 13) at times ``at`` (B,) (nearest sample)."""
    k = np.clip(np.searchsorted(t, at), 0, len(t) - 1)
    return quad.quat_yaw(x[np.arange(len(x)), k, quad.Q])


def heading_errors(
    t: np.ndarray,
    x: np.ndarray,
    fm: FlightMetrics,
    headings: np.ndarray,
    settle_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Absolute heading errors (B,) at wp1 and at the final hover, deg (module doc).

    ``fm`` are the flights' metrics (:func:`paperlib.evaluation.metrics.path_metrics`):
    the wp1 error is read at their closest approach to wp1, the final one ``settle_s``
    after their arrival (NaN where the flight never arrived).
    """
    x = np.asarray(x)
    end = np.where(np.isfinite(fm.tf_s), fm.tf_s, t[-1])
    e1 = quad.wrap_angle(_yaw_at(t, x, fm.wp1_t_s) - headings[:, 0])
    e2 = quad.wrap_angle(_yaw_at(t, x, np.minimum(end + settle_s, t[-1])) - headings[:, 1])
    e2 = np.where(np.isfinite(fm.tf_s), e2, np.nan)
    return np.degrees(np.abs(e1)), np.degrees(np.abs(e2))


def planned_heading_errors(traj: Trajectory, veh: quad.Vehicle) -> tuple[float, float]:
    """Heading errors (deg) of a planned trajectory at its wp1 passing time and at its end."""
    hd = traj.task.headings
    x1, _ = traj.at(np.array([traj.wp_times[0]]), veh)
    e1 = quad.wrap_angle(quad.quat_yaw(x1[0, quad.Q]) - hd[0])
    e2 = quad.wrap_angle(quad.quat_yaw(traj.x[-1, quad.Q]) - hd[-1])
    return float(np.degrees(abs(e1))), float(np.degrees(abs(e2)))


def run_heading(
    P: Params,
    data_dir: str | Path,
    results_dir: str | Path,
    progress: bool = True,
    free_pairs_dir: str | Path = "data/cpc_dataset/pairs",
    free_dagger_dir: str | Path = "data/dagger",
) -> dict[str, Any]:
    """Generate, train, export and evaluate the heading WN&CNet; write its results.

    With ``heading.free_pairs`` the net also trains on the free-heading net's pairs
    (:func:`extra_pairs` of ``free_pairs_dir`` and ``free_dagger_dir``).

    Writes under ``data_dir``: ``dataset/`` (shards, pairs), ``model/`` (checkpoint,
    TorchScript, ONNX), ``bench/`` (held-out plans); under ``results_dir``:
    ``metrics/heading.json``, ``metrics/heading_train.json``, ``tables/heading.{md,csv}``,
    ``tables/heading_tasks.csv``, ``figures/heading.png``, ``figures/heading_train_loss.png``.
    """
    data, res_dir = Path(data_dir), Path(results_dir)
    for sub in ("metrics", "tables", "figures"):
        (res_dir / sub).mkdir(parents=True, exist_ok=True)
    Ph = heading_params(P)
    veh = Ph.vehicle.to_vehicle()
    gen = generate(Ph, data / "dataset", progress=progress)
    ds = read_dataset(data / "dataset")
    pairs = build_pairs(Ph, data / "dataset")
    h = P.heading
    extra = extra_pairs(P, data / "dataset" / "pairs", free_pairs_dir, free_dagger_dir)
    result, train_m = run_train(
        Ph,
        data / "dataset" / "pairs",
        data / "model",
        res_dir,
        progress,
        True,
        "heading_train",
        extra,
    )
    policy_bc = NumpyPolicy(result.model)
    run_dagger(  # with dagger_rounds 0 it exports the behaviour-cloned net unchanged
        dagger_params(P),
        data / "dataset",
        data / "model",
        data / "model_dagger",
        data / "dagger",
        res_dir,
        progress,
        heading=True,
        tag="heading_dagger",
        extra=extra,
    )
    policy = load_policy(data / "model_dagger")[0]

    ho = held_out(P, data / "bench", progress)
    ids, hd, cpc_tf = ho.ids, ho.headings, ho.cpc_tf
    cpc_e = np.array([planned_heading_errors(ho.trajs[i], veh) for i in ids])
    flown = fly_batch(P, policy, ho)
    net, e1, e2, ok, rollout_s = flown[:5]
    bc = fly_batch(P, policy_bc, ho) if h.dagger_rounds else flown
    # the same flights the other way: without the hold when it is on, with it when off
    alt = fly_batch(P, policy, ho, hold=not P.hold.enabled)[5]
    arrived = np.isfinite(net.tf_s)
    df = pd.DataFrame(
        {
            "task": ids,
            "psi_wp1_deg": np.degrees(hd[:, 0]),
            "psi_wp2_deg": np.degrees(hd[:, 1]),
            "cpc_tf_s": cpc_tf,
            "net_tf_s": net.tf_s,
            "tf_ratio": net.tf_s / cpc_tf,
            "net_wp1_err_m": net.wp1_err_m,
            "cpc_wp1_heading_err_deg": cpc_e[:, 0],
            "net_wp1_heading_err_deg": e1,
            "net_wp2_heading_err_deg": e2,
            "success": ok,
        }
    )
    df.to_csv(res_dir / "tables" / "heading_tasks.csv", index=False)

    paper = paper_task(P)
    ptraj = MultiPhasePlanner(veh, Ph.planner, P.d_tol_m).plan(paper)
    pr, pnet, _ = fly_two_waypoint(
        policy,
        paper.start,
        paper.waypoints[0],
        paper.waypoints[1],
        veh,
        P.sim,
        h.t_max_s,
        settle_s=h.settle_s,
        headings=paper.headings,
        hold=P.hold,
        tracking=P.tracking,
    )
    pe1, pe2 = heading_errors(pr.t, pr.x, pnet, paper.headings[None], h.settle_s)
    p_cpc = planned_metrics(ptraj, veh, P.sim.arrival_radius_m)

    def mean(a: np.ndarray) -> float | None:
        a = a[np.isfinite(a)]
        return float(a.mean()) if len(a) else None

    m = {
        "n_tasks": len(ids),
        "n_planned_failed": h.eval_n_tasks - len(ids),
        "heading_range_deg": h.heading_range_deg,
        "dataset_n_tasks": h.n_tasks,
        "dataset_n_solved": len(ds.tasks),
        "dataset_tf_mean_s": float(ds.tasks["t_final_s"].mean()),
        "dataset_solve_median_s": float(ds.tasks["solve_s"].median()),
        "dataset_wall_s": gen.wall_s,
        "n_train_pairs": pairs.n_train,
        "n_val_pairs": pairs.n_val,
        "free_pairs": h.free_pairs,
        "own_pairs_repeat": h.own_pairs_repeat if h.free_pairs else 1,
        "n_extra_train_pairs": len(extra[0][0]) if extra else 0,
        "n_free_val_pairs": len(extra[1][0]) if extra else 0,
        "train_val_loss_best": train_m["val_loss_best"],
        "cpc_tf_mean_s": mean(cpc_tf[arrived]),
        "net_tf_mean_s": mean(net.tf_s[arrived]),
        "tf_ratio": float(net.tf_s[arrived].mean() / cpc_tf[arrived].mean())
        if arrived.any()
        else None,
        "tf_ratio_median": float(np.nanmedian(net.tf_s / cpc_tf)) if arrived.any() else None,
        "cpc_wp1_heading_err_deg_mean": float(cpc_e[:, 0].mean()),
        "wp1_heading_err_deg_mean": float(e1.mean()),
        "wp2_heading_err_deg_mean": mean(e2),
        "net_wp1_err_mean_m": float(net.wp1_err_m.mean()),
        "arrival_rate": float(arrived.mean()),
        "success_rate": float(ok.mean()),
        "success_definition": (
            f"arrives within {P.sim.arrival_radius_m} m of wp2, passes wp1 within "
            f"{h.success_wp1_radius_m} m and {h.success_wp1_heading_deg} deg, final heading "
            f"within {h.success_wp2_heading_deg} deg"
        ),
        "rollout_wall_s": rollout_s,
        "dagger_rounds": h.dagger_rounds,
        "bc": bc[5],
        "terminal_hold": P.hold.enabled,
        ("net_alone" if P.hold.enabled else "with_hold"): alt,
        "paper_flight": {
            k: float(v) if np.isfinite(v) else None  # None: never arrived
            for k, v in {
                "cpc_tf_s": p_cpc.tf_s[0],
                "net_tf_s": pnet.tf_s[0],
                "net_wp1_err_m": pnet.wp1_err_m[0],
                "net_wp1_heading_err_deg": pe1[0],
                "net_wp2_heading_err_deg": pe2[0],
                "cpc_wp1_heading_err_deg": planned_heading_errors(ptraj, veh)[0],
            }.items()
        },
    }
    (res_dir / "metrics" / "heading.json").write_text(json.dumps(m, indent=2) + "\n")
    b, a = m["bc"], alt
    rows = [
        ["mean t_f, planner [s]", m["cpc_tf_mean_s"], None, None],
        ["mean t_f, WN&CNet [s]", m["net_tf_mean_s"], None, None],
        ["t_f ratio net / planner (target <= 1.02)", m["tf_ratio"], b["tf_ratio"], a["tf_ratio"]],
        ["mean heading error at wp1, planner [deg]", m["cpc_wp1_heading_err_deg_mean"], None, None],
    ]
    for label, key in (
        ("mean heading error at wp1, WN&CNet [deg] (target <= 10)", "wp1_heading_err_deg_mean"),
        ("mean final heading error, WN&CNet [deg] (target <= 5)", "wp2_heading_err_deg_mean"),
        ("mean wp1 position error, WN&CNet [m]", "net_wp1_err_mean_m"),
        ("arrival", "arrival_rate"),
        ("success (target >= 0.98)", "success_rate"),
    ):
        rows.append([label, m[key], b[key], a[key]])
    mode, other = ("hold", "net alone (no hold)") if P.hold.enabled else ("no hold", "net + hold")
    cols = [
        "metric",
        f"ours ({h.dagger_rounds} DAgger rounds, {mode})",
        "behaviour cloning only",
        other,
    ]
    table = pd.DataFrame(rows, columns=cols)
    if not h.dagger_rounds:  # the same net twice
        table = table.drop(columns=cols[2])
    table.to_csv(res_dir / "tables" / "heading.csv", index=False)
    (res_dir / "tables" / "heading.md").write_text(
        table.to_markdown(index=False, floatfmt=".3f") + "\n"
    )
    _figure(pr, ptraj, paper, veh).savefig(res_dir / "figures" / "heading.png", dpi=120)
    plt.close("all")
    return m


def fly_batch(
    P: Params,
    policy: NumpyPolicy,
    ho: HeldOut,
    hold: bool | None = None,
    steer_gain_per_s: float = 0.0,
) -> tuple[FlightMetrics, np.ndarray, np.ndarray, np.ndarray, float, dict[str, Any]]:
    """Fly the held-out heading tasks ``ho`` with ``policy`` (and the hold, if ``hold``, by
    default ``hold.enabled``: it turns to the final desired heading; with a gain
    ``steer_gain_per_s`` > 0 the heading steer of the controller, measured and not
    adopted: ``benchmarks/heading_steer.py``).

    Returns the flight metrics, the heading errors at wp1 and at the end (deg), the
    success flags, the rollout wall time and a summary dict (for the behaviour-cloned net).
    """
    h = P.heading
    t0 = time.perf_counter()
    fr, net, _ = fly_two_waypoint(
        policy,
        ho.starts,
        ho.wp1,
        ho.wp2,
        P.vehicle.to_vehicle(),
        P.sim,
        h.t_max_s,
        settle_s=h.settle_s,
        headings=ho.headings,
        hold=P.hold.model_copy(update={"enabled": P.hold.enabled if hold is None else hold}),
        tracking=P.tracking,
        yaw_gain_per_s=steer_gain_per_s,
    )
    rollout_s = time.perf_counter() - t0
    e1, e2 = heading_errors(fr.t, fr.x, net, ho.headings, h.settle_s)
    ok = (
        net.success(h.success_wp1_radius_m, P.hold.check_radius_m)
        & (e1 <= h.success_wp1_heading_deg)
        & (np.nan_to_num(e2, nan=np.inf) <= h.success_wp2_heading_deg)
    )
    arrived = np.isfinite(net.tf_s)
    summary = {
        "success_rate": float(ok.mean()),
        "arrival_rate": float(arrived.mean()),
        "net_wp1_err_mean_m": float(net.wp1_err_m.mean()),
        "wp1_heading_err_deg_mean": float(e1.mean()),
        "wp2_heading_err_deg_mean": float(np.nanmean(e2)) if arrived.any() else None,
        "tf_ratio": float(net.tf_s[arrived].mean() / ho.cpc_tf[arrived].mean())
        if arrived.any()
        else None,
    }
    return net, e1, e2, ok, rollout_s, summary


def heading_arrows(x: np.ndarray, length: float) -> np.ndarray:
    """Arrows (3, n) along the heading of states (n, 13): horizontal, at the yaw psi.

    The body x axis also tilts with the pitch, which on a 3-D plot whose z axis is
    stretched hides the heading; the heading is its direction in the horizontal plane.
    """
    psi = quad.quat_yaw(x[:, quad.Q])
    return length * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)])


def _figure(pr: sim.SimResult, traj: Trajectory, task: Task, veh: quad.Vehicle):
    """Paper Fig. exp5: 3-D paths with heading arrows, and the yaw curves."""
    ts, xs, _ = traj.resample(0.01, veh)
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for name, t, x, style in (("WN&CNet", pr.t, pr.x[0], "-"), ("planner", ts, xs, "--")):
        line = ax.plot(*x[:, :3].T, ls=style, lw=1.2, label=name)[0]
        k = np.searchsorted(t, np.arange(0, t[-1], 0.15))
        ax.quiver(*x[k, :3].T, *heading_arrows(x[k], 0.35), color=line.get_color(), lw=0.8)
    ax.scatter(*task.waypoints.T, color="k", s=15)
    span = np.ptp(np.concatenate([pr.x[0, :, :3], xs[:, :3]]), axis=0)
    ax.set_box_aspect((span[0], span[1], max(span[2], 0.3 * span[:2].max())))  # x, y to scale
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("arrows: heading (yaw), every 0.15 s")
    ax.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(pr.t, np.degrees(quad.quat_yaw(pr.x[0, :, quad.Q])), label="WN&CNet")
    ax2.plot(ts, np.degrees(quad.quat_yaw(xs[:, quad.Q])), "--", label="planner")
    hd = np.degrees(task.headings)
    ax2.scatter([traj.wp_times[0], traj.t_final], hd, color="k", zorder=3, label="desired")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("yaw [deg]")
    ax2.legend()
    fig.tight_layout()
    return fig
