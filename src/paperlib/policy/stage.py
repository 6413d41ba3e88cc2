"""The ``train`` stage: fit the WN&CNet on the dataset's pairs, export it, report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from paperlib.config import Params
from paperlib.dataset.pairs import OUT_COLS, in_cols
from paperlib.dataset.store import read_dataset
from paperlib.policy import passing, symmetry
from paperlib.policy.export import (
    CHECKPOINT,
    ONNX,
    TORCHSCRIPT,
    NumpyPolicy,
    OnnxPolicy,
    TorchPolicy,
    export_onnx,
    export_torchscript,
)
from paperlib.policy.layout import input_names
from paperlib.policy.network import NetConfig, WNCNet
from paperlib.policy.train import TrainConfig, TrainResult, save_checkpoint, train

TRAIN_VAL = ("train.parquet", "val.parquet")  #: the pairs files of a dataset


def load_pairs(
    path: str | Path, heading: bool = False, pass_radius_m: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (n, 12), or (n, 14) with ``heading``, and targets (n, 4) from a pairs file.

    ``pass_radius_m``: the inputs after each plan's pass of wp1 take wp2 as their first
    target (:func:`paperlib.policy.passing.switch_pairs`); None: as stored.
    """
    cols = list(in_cols(heading))
    keys = [] if pass_radius_m is None else ["task", "t_s"]
    df = pd.read_parquet(path, columns=[*keys, *cols, *OUT_COLS])
    inputs = df[cols].to_numpy(np.float32)
    if pass_radius_m is not None:
        inputs = passing.switch_pairs(inputs, df["task"], df["t_s"], pass_radius_m, heading)
    return inputs, df[list(OUT_COLS)].to_numpy(np.float32)


def switch_radius(P: Params) -> float | None:
    """The pass radius of the net's target switch (``train.switch_after_pass``), else None."""
    return P.train.pass_radius_m if P.train.switch_after_pass else None


#: (train, val) pairs, each (inputs (n, n_in), targets (n, 4)).
Extra = tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def with_extra(
    pairs_dir: str | Path, heading: bool, extra: Extra | None, pass_radius_m: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Train and val inputs and targets of a pairs directory (``pass_radius_m`` as in
    :func:`load_pairs`), ``extra`` appended to each."""
    pairs_dir = Path(pairs_dir)
    (xi, yo), (xv, yv) = (load_pairs(pairs_dir / f, heading, pass_radius_m) for f in TRAIN_VAL)
    if extra is None:
        return xi, yo, xv, yv
    (ei, eo), (evi, evo) = extra
    return tuple(np.concatenate([a, b]) for a, b in ((xi, ei), (yo, eo), (xv, evi), (yv, evo)))


def near_waypoints(pairs_file: str | Path, dataset_dir: str | Path, window_s: float) -> np.ndarray:
    """(n,) bool: the pairs of ``pairs_file`` whose time lies in the last ``window_s``
    seconds before their plan's wp1 time or its final time (the plans of ``dataset_dir``)."""
    df = pd.read_parquet(pairs_file, columns=["task", "t_s"])
    tasks = read_dataset(dataset_dir).tasks.set_index("task")
    t1 = tasks["wp1_time_s"].reindex(df["task"]).to_numpy()
    tf = tasks["t_final_s"].reindex(df["task"]).to_numpy()
    t = df["t_s"].to_numpy()
    return ((t >= t1 - window_s) & (t < t1)) | ((t >= tf - window_s) & (t < tf))


def waypoint_copies(P: Params, heading: bool = False) -> int:
    """How many more times each training pair near a waypoint enters (:func:`training_pairs`):
    ``train.waypoint_weight - 1``, times ``heading.own_pairs_repeat`` for the heading net
    with ``heading.free_pairs`` (its own pairs already enter that many times)."""
    repeat = P.heading.own_pairs_repeat if heading and P.heading.free_pairs else 1
    return (P.train.waypoint_weight - 1) * repeat


def training_pairs(
    P: Params, pairs_dir: str | Path, heading: bool = False, extra: Extra | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Train and val inputs and targets of the net: :func:`with_extra`, then the training
    pairs of ``pairs_dir`` near a waypoint (:func:`near_waypoints`,
    ``train.waypoint_window_s``) :func:`waypoint_copies` more times, so that they weigh
    ``train.waypoint_weight`` times as much as the others in the MSE (the validation pairs
    are not weighted). The dataset's plans are read from the parent of ``pairs_dir``.
    """
    pairs_dir = Path(pairs_dir)
    xi, yo, xv, yv = with_extra(pairs_dir, heading, extra, switch_radius(P))
    copies = waypoint_copies(P, heading)
    if copies == 0:
        return xi, yo, xv, yv
    near = near_waypoints(pairs_dir / TRAIN_VAL[0], pairs_dir.parent, P.train.waypoint_window_s)
    own_i, own_o = xi[: len(near)][near], yo[: len(near)][near]
    return np.concatenate([xi, *[own_i] * copies]), np.concatenate([yo, *[own_o] * copies]), xv, yv


def configs(P: Params, heading: bool = False) -> tuple[NetConfig, TrainConfig]:
    t = P.train
    n_in = len(input_names(heading))
    net = NetConfig(
        hidden=tuple(t.hidden), activation=t.activation, n_in=n_in, pass_radius_m=switch_radius(P)
    )
    cfg = TrainConfig(
        epochs=t.epochs,
        batch_size=t.batch_size,
        lr=t.lr,
        lr_factor=t.lr_factor,
        lr_patience=t.lr_patience,
        patience=t.patience,
        weight_decay=t.weight_decay,
        input_noise=t.input_noise,
        symmetry_augment=t.symmetry_augment,
        device=t.device,
        seed=P.seed,
    )
    return net, cfg


def export_model(
    model: WNCNet, model_dir: str | Path, meta: dict[str, Any], check_inputs: np.ndarray
) -> dict[str, float]:
    """Write checkpoint, TorchScript and ONNX to ``model_dir``; each export's largest deviation.

    Every export (and the NumPy runtime) must reproduce the model to 1e-5 on
    ``check_inputs`` (n, n_in); the stages report the returned deviations.
    """
    model_dir = Path(model_dir)
    model_dir.mkdir(parents=True, exist_ok=True)
    save_checkpoint(model_dir / CHECKPOINT, model, meta)
    export_torchscript(model, model_dir / TORCHSCRIPT)
    export_onnx(model, model_dir / ONNX)
    ref = TorchPolicy(model)(check_inputs)
    return {
        name: float(np.max(np.abs(rt(check_inputs) - ref)))
        for name, rt in {
            "torchscript": TorchPolicy.load_torchscript(model_dir / TORCHSCRIPT),
            "onnx": OnnxPolicy(model_dir / ONNX),
            "numpy": NumpyPolicy(model),
        }.items()
    }


def loss_figure(history: pd.DataFrame, best_epoch: int, path: str | Path) -> None:
    """Training and validation loss per epoch (log scale), the kept epoch dotted."""
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.semilogy(history.epoch, history.train_loss, label="train")
    ax.semilogy(history.epoch, history.val_loss, label="validation")
    ax.axvline(best_epoch, color="0.6", ls=":", lw=1)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_train(
    P: Params,
    pairs_dir: str | Path,
    model_dir: str | Path,
    results_dir: str | Path,
    progress: bool = True,
    heading: bool = False,
    tag: str = "train",
    extra: Extra | None = None,
) -> tuple[TrainResult, dict[str, Any]]:
    """Train, export (checkpoint, TorchScript, ONNX), check the exports, write metrics/figure.

    Writes ``model_dir/{wncnet.ckpt, wncnet.pt, wncnet.onnx}``,
    ``results_dir/metrics/<tag>.json``, ``results_dir/tables/<tag>_history.csv`` and
    ``results_dir/figures/<tag>_loss.png``. ``heading`` trains the net of the heading
    layout on pairs of a heading-constrained dataset (the ``heading`` stage). ``extra``:
    more (train, val) pairs of the same layout, added to the dataset's; the pairs near a
    waypoint are weighted as :func:`training_pairs` says.
    """
    pairs_dir, model_dir, res = Path(pairs_dir), Path(model_dir), Path(results_dir)
    xi, yo, xv, yv = training_pairs(P, pairs_dir, heading, extra)
    net, cfg = configs(P, heading)
    if cfg.symmetry_augment:
        symmetry.check_vehicle(P.vehicle.to_vehicle())
    result = train(xi, yo, xv, yv, net, cfg, progress=progress)
    meta = {
        "delay_s": P.dataset.delay_s,
        "control_period_s": P.sim.control_period_s,
        "train": P.train.model_dump(),
        "n_train_pairs": len(xi),
        "n_val_pairs": len(xv),
    }
    dev = export_model(result.model, model_dir, meta, xv[:2000])
    pred = TorchPolicy(result.model)(xv[:2000])
    rmse = np.sqrt(np.mean((pred - yv[:2000]) ** 2, axis=0))
    h = result.history
    metrics = {
        "n_train_pairs": len(xi),
        "n_val_pairs": len(xv),
        "epochs_run": len(h),
        "best_epoch": result.best_epoch,
        "train_loss_final": float(h.train_loss.iloc[-1]),
        "val_loss_best": result.best_val_loss,
        "val_rmse_omega_rad_s": float(np.sqrt(np.mean(rmse[:3] ** 2))),
        "val_rmse_thrust_N": float(rmse[3]),
        "train_wall_s": float(h.wall_s.iloc[-1]),
        "device": result.device,
        **{f"export_max_abs_err_{k}": v for k, v in dev.items()},
    }
    for sub in ("metrics", "tables", "figures"):
        (res / sub).mkdir(parents=True, exist_ok=True)
    (res / "metrics" / f"{tag}.json").write_text(json.dumps(metrics, indent=2) + "\n")
    h.to_csv(res / "tables" / f"{tag}_history.csv", index=False)
    loss_figure(h, result.best_epoch, res / "figures" / f"{tag}_loss.png")
    return result, metrics
