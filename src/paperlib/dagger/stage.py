"""The ``dagger`` stage: rounds of fly, relabel with the planner, aggregate, fine-tune.

Round ``r`` flies the current net (alone, no terminal hold) from hover on the first
``dagger.n_tasks`` dataset tasks, draws ``states_per_task`` visited states per flight,
plans from each on Dask (:func:`~paperlib.dagger.relabel.relabel_visits`), adds the new pairs
to those of every earlier round and of the dataset, and fine-tunes the net from its
weights. New pairs of validation tasks go to the validation split. The plans of a round
are written in chunks under ``work_dir`` as they land: a killed run resumes (chunks whose
fingerprint, i.e. the planner's and the visits', matches are kept). With ``heading`` the
same rounds relabel the heading net (paper Sec. III-E) on tasks of a heading-constrained
dataset (``P`` from :func:`paperlib.evaluation.heading.heading_params`): the flights and
plans keep each task's desired headings and the pairs take the heading layout.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from paperlib.config import Params
from paperlib.dagger import relabel as rl
from paperlib.dataset import read_dataset
from paperlib.dataset.generate import fingerprint, open_client, run_tasks
from paperlib.dataset.headings import with_headings
from paperlib.dataset.tasks import sample_task, split_tasks
from paperlib.evaluation.metrics import fly_two_waypoint
from paperlib.policy import N_IN, N_OUT
from paperlib.policy.export import NumpyPolicy
from paperlib.policy.network import WNCNet
from paperlib.policy.stage import (
    CHECKPOINT,
    Extra,
    configs,
    export_model,
    switch_radius,
    training_pairs,
)
from paperlib.policy.train import load_checkpoint, train

CHUNK = 25  #: visits per Dask task and per file


def _tasks(P: Params, data_dir: str | Path) -> list[int]:
    """The first ``dagger.n_tasks`` dataset tasks that the planner solved."""
    solved = set(read_dataset(data_dir).tasks["task"].astype(int))
    return [i for i in range(min(P.dagger.n_tasks, P.dataset.n_tasks)) if i in solved]


def fly(
    P: Params, model: WNCNet, ids: list[int], heading: bool = False
) -> tuple[Any, Any, np.ndarray, np.ndarray, np.ndarray | None]:
    """Fly dataset tasks ``ids`` with the net alone; (SimResult, FlightMetrics, wp1, wp2,
    desired headings (B, 2) or None)."""
    tasks = [sample_task(P.seed, i, P.box, P.dataset.min_leg_m) for i in ids]
    if heading:
        r = P.dataset.heading_range_deg
        tasks = [with_headings(t, P.seed, i, r) for t, i in zip(tasks, ids, strict=True)]
    starts = np.stack([t.start for t in tasks])
    wp1 = np.stack([t.waypoints[0] for t in tasks])
    wp2 = np.stack([t.waypoints[1] for t in tasks])
    hd = np.stack([t.headings for t in tasks]) if heading else None
    sp = P.sim.with_delay(P.dataset.delay_s)
    res, fm, _ = fly_two_waypoint(
        NumpyPolicy(model),
        starts,
        wp1,
        wp2,
        P.vehicle.to_vehicle(),
        sp,
        P.dagger.t_max_s,
        headings=hd,
    )
    return res, fm, wp1, wp2, hd


def visits_fingerprint(P: Params, visits: list[rl.Visit]) -> str:
    """Hash of what the plans of ``visits`` depend on: planner, pair settings, code, visits."""
    h = hashlib.sha256(fingerprint(P).encode())
    keep = [P.sim.control_period_s, P.dataset.delay_s, P.dagger.horizon_s, P.dataset.targets]
    keep += [P.sim.dt_s, list(P.sim.rate_gain_per_s)]  # the rate_loop targets' loop
    keep += [switch_radius(P)]
    h.update(json.dumps(keep).encode())
    h.update(inspect.getsource(rl).encode())
    for v in visits:
        hd = [] if v.headings is None else v.headings
        head = [v.task, v.t_s, v.passed, v.closest_m]
        h.update(np.concatenate([head, v.x, v.wp1, v.wp2, hd]).tobytes())
    return h.hexdigest()[:16]


def plan_visits(
    P: Params, visits: list[rl.Visit], work_dir: str | Path, progress: bool = True
) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """Relabel ``visits`` in chunks on Dask; chunks already under ``work_dir`` are reused.

    Returns the pairs (inputs, targets) and the per-visit log of
    :func:`~paperlib.dagger.relabel.relabel_visits` (``row0`` indexes the returned pairs).
    """
    work = Path(work_dir)
    fp = visits_fingerprint(P, visits)
    here = work / fp
    if work.exists():  # plans of other visits (an older net or other settings)
        for d in work.iterdir():
            if d != here:
                shutil.rmtree(d) if d.is_dir() else d.unlink()
    here.mkdir(parents=True, exist_ok=True)
    chunks = [visits[a : a + CHUNK] for a in range(0, len(visits), CHUNK)]
    path = [here / f"chunk_{c:05d}.npz" for c in range(len(chunks))]
    todo = [c for c in range(len(chunks)) if not path[c].exists()]
    if todo:
        with open_client(P) as client:
            run_tasks(
                client,
                rl.relabel_visits,
                P,
                {c: chunks[c] for c in todo},
                lambda c, out: _write_chunk(path[c], *out),
                key=f"dagger-{fp}",
                total=len(chunks),
                desc="dagger plans",
                progress=progress,
            )
    return _read_chunks(path)


def _read_chunks(paths: list[Path]) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """Pairs and per-visit log of chunk files, in order (``row0`` indexes the pairs)."""
    ins, outs, logs, row0 = [], [], [], 0
    for p in paths:
        with np.load(p) as z:
            ins.append(z["inputs"])
            outs.append(z["targets"])
            log = pd.DataFrame({k.removeprefix("log_"): z[k] for k in z.files if k[:4] == "log_"})
        log["row0"] += row0
        row0 += len(ins[-1])
        logs.append(log)
    return np.concatenate(ins), np.concatenate(outs), pd.concat(logs, ignore_index=True)


def _split(
    is_val: np.ndarray, inputs: np.ndarray, targets: np.ndarray, log: pd.DataFrame
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(train, val) pairs of relabelled visits: validation tasks' pairs go to val."""
    val = np.repeat(is_val[log["task"].to_numpy()], log["n_pairs"].to_numpy())
    return (inputs[~val], targets[~val]), (inputs[val], targets[val])


def stored_pairs(
    P: Params, work_dir: str | Path
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(train, val) pairs of the ``dagger.rounds`` rounds a finished run left in ``work_dir``.

    The relabelled pairs that :func:`run_dagger` added to the dataset's, split the same
    way; ValueError if a round's plans are missing or not those of one set of visits.
    """
    is_val = split_tasks(P.seed, P.dataset.n_tasks, P.dataset.val_fraction)
    parts = []
    for r in range(P.dagger.rounds):
        here = [d for d in (Path(work_dir) / f"round_{r}").glob("*") if d.is_dir()]
        if len(here) != 1:
            raise ValueError(
                f"{work_dir}: round {r} must hold the plans of one set of visits, found "
                f"{len(here)} (run the dagger stage first)"
            )
        parts.append(_split(is_val, *_read_chunks(sorted(here[0].glob("chunk_*.npz")))))

    def cat(k: int) -> tuple[np.ndarray, np.ndarray]:
        if not parts:  # no rounds: no pairs (plain layout)
            return np.zeros((0, N_IN), np.float32), np.zeros((0, N_OUT), np.float32)
        return np.concatenate([p[k][0] for p in parts]), np.concatenate([p[k][1] for p in parts])

    return cat(0), cat(1)


def _write_chunk(path: Path, inputs: np.ndarray, targets: np.ndarray, log: pd.DataFrame) -> None:
    tmp = path.with_suffix(f".{os.getpid()}.part")
    cols = {f"log_{k}": log[k].to_numpy() for k in log.columns}
    cols["log_status"] = log["status"].to_numpy().astype(str)
    with open(tmp, "wb") as f:
        np.savez(f, inputs=inputs, targets=targets, **cols)
    os.replace(tmp, path)


def _success(P: Params, fm: Any) -> dict[str, float]:
    arrived = np.isfinite(fm.tf_s)
    return {
        "arrived": float(arrived.mean()),
        "wp1_err_mean_m": float(fm.wp1_err_m.mean()),
        "success": float(fm.success(P.sim_compare.success_wp1_radius_m).mean()),
    }


def run_dagger(
    P: Params,
    data_dir: str | Path,
    bc_dir: str | Path,
    model_dir: str | Path,
    work_dir: str | Path,
    results_dir: str | Path,
    progress: bool = True,
    heading: bool = False,
    tag: str = "dagger",
    extra: Extra | None = None,
) -> dict[str, Any]:
    """Run ``dagger.rounds`` rounds from the net in ``bc_dir``; export the result to ``model_dir``.

    Writes ``results_dir/metrics/<tag>.json``, ``tables/<tag>_rounds.csv``,
    ``tables/<tag>_history.csv`` and ``figures/<tag>.png``. With ``rounds: 0`` the net
    of ``bc_dir`` is exported unchanged. ``heading``: the heading net and its dataset
    (module doc).
    """
    data_dir, res = Path(data_dir), Path(results_dir)
    model, ck = load_checkpoint(Path(bc_dir) / CHECKPOINT)
    net, cfg = configs(P, heading)
    cfg = replace(cfg, epochs=P.dagger.epochs, lr=P.dagger.lr)
    xi, yo, xv, yv = training_pairs(P, data_dir / "pairs", heading, extra)
    is_val = split_tasks(P.seed, P.dataset.n_tasks, P.dataset.val_fraction)
    ids = _tasks(P, data_dir)
    rate_bound = rl.planner_rate_bound(P)
    new_tr: list[tuple[np.ndarray, np.ndarray]] = []
    new_va: list[tuple[np.ndarray, np.ndarray]] = []
    rounds, histories = [], []
    for r in range(P.dagger.rounds):
        sim_res, fm, wp1, wp2, hd = fly(P, model, ids, heading)
        visits = rl.visited_states(
            sim_res,
            fm,
            np.array(ids),
            wp1,
            wp2,
            P.dagger.states_per_task,
            P.train.pass_radius_m,
            rate_bound,
            P.seed,
            r,
            hd,
        )
        di, do, log = plan_visits(P, visits, Path(work_dir) / f"round_{r}", progress)
        tr, va = _split(is_val, di, do, log)
        new_tr.append(tr)
        new_va.append(va)
        ti = np.concatenate([xi, *(a for a, _ in new_tr)]).astype(np.float32)
        to = np.concatenate([yo, *(b for _, b in new_tr)]).astype(np.float32)
        vi = np.concatenate([xv, *(a for a, _ in new_va)]).astype(np.float32)
        vo = np.concatenate([yv, *(b for _, b in new_va)]).astype(np.float32)
        result = train(ti, to, vi, vo, net, cfg, progress=progress, init=model)
        model = result.model
        ok = log["n_pairs"].to_numpy() > 0
        rounds.append(
            {
                "round": r,
                "flown": len(ids),
                **{f"flown_{k}": v for k, v in _success(P, fm).items()},
                "visits": len(log),
                "visits_passed_wp1": float(log["passed"].mean()),
                "plans_ok": float(ok.mean()),
                "plan_s_median": float(log["solve_s"].median()),
                "new_pairs": len(di),
                "train_pairs": len(ti),
                "val_pairs": len(vi),
                "val_loss_best": result.best_val_loss,
                "best_epoch": result.best_epoch,
            }
        )
        histories.append(result.history.assign(round=r))
    final = {}
    if P.dagger.rounds:  # the final net flown on the same tasks
        _, fm, *_ = fly(P, model, ids, heading)
        final = {f"final_flown_{k}": v for k, v in _success(P, fm).items()}
    meta = {**ck["meta"], "dagger": P.dagger.model_dump(), "dagger_rounds": rounds}
    dev = export_model(model, model_dir, meta, xv[:2000])
    tab = pd.DataFrame(rounds)
    metrics = {
        "rounds": P.dagger.rounds,
        "tasks_flown": len(ids),
        **final,
        "per_round": rounds,
        **{f"export_max_abs_err_{k}": v for k, v in dev.items()},
    }
    for sub in ("metrics", "tables", "figures"):
        (res / sub).mkdir(parents=True, exist_ok=True)
    (res / "metrics" / f"{tag}.json").write_text(json.dumps(metrics, indent=2) + "\n")
    tab.to_csv(res / "tables" / f"{tag}_rounds.csv", index=False)
    hist = pd.concat(histories, ignore_index=True) if histories else pd.DataFrame()
    hist.to_csv(res / "tables" / f"{tag}_history.csv", index=False)
    _figure(tab, final, hist, res / "figures" / f"{tag}.png")
    return metrics


def _figure(tab: pd.DataFrame, final: dict[str, float], hist: pd.DataFrame, path: Path) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
    if len(tab):
        succ = [*tab["flown_success"], final["final_flown_success"]]
        a.plot(range(len(succ)), succ, "o-")
        a.set_xticks(range(len(succ)))
        for r, g in hist.groupby("round"):
            b.semilogy(g["epoch"], g["val_loss"], label=f"round {r} validation")
            b.semilogy(g["epoch"], g["train_loss"], ls=":", label=f"round {r} train")
        b.legend(fontsize=7)
    a.set_xlabel("net after round")
    a.set_ylabel("success on the flown tasks (net alone)")
    b.set_xlabel("fine-tuning epoch")
    b.set_ylabel("MSE (normalised)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
