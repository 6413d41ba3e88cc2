"""Training of the WN&CNet: MSE on normalised targets, Adam, plateau LR schedule, early stop."""

from __future__ import annotations

import copy
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from paperlib.policy import symmetry
from paperlib.policy.layout import HEADING_INPUT_NAMES, OUTPUT_NAMES, input_names, layout_of
from paperlib.policy.network import NetConfig, WNCNet


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (see ``params.yaml`` section ``train``)."""

    epochs: int = 60  #: at most this many passes over the training pairs
    batch_size: int = 1024
    lr: float = 1e-3  #: Adam learning rate at the start
    lr_factor: float = 0.5  #: LR multiplied by this when validation loss plateaus
    lr_patience: int = 3  #: epochs without improvement before the LR drops
    patience: int = 10  #: early stop after this many epochs without improvement
    weight_decay: float = 0.0
    input_noise: float = 0.0  #: std of Gaussian noise added to normalised inputs in training
    symmetry_augment: bool = False  #: draw one of the 8 x-y symmetries per pair and epoch
    device: str = "auto"  #: "auto" (CUDA when present), "cpu" or "cuda"
    seed: int = 0


@dataclass
class TrainResult:
    model: WNCNet  #: best model on the validation split (on the CPU)
    history: pd.DataFrame  #: per epoch: train_loss, val_loss, lr, wall_s
    best_epoch: int
    best_val_loss: float
    device: str


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("train.device is 'cuda' but no CUDA device is available")
    return torch.device(name)


def train(
    train_in: np.ndarray,
    train_out: np.ndarray,
    val_in: np.ndarray,
    val_out: np.ndarray,
    net: NetConfig,
    cfg: TrainConfig,
    progress: bool = True,
    init: WNCNet | None = None,
) -> TrainResult:
    """Fit a :class:`WNCNet` on pairs (n, n_in) -> (n, 4); normalisation from the training set.

    ``n_in`` is ``net.n_in`` (12, or 14 for the heading layout). ``init``: start from this
    model's weights and keep its normalisation (fine-tuning, e.g. a DAgger round); it is
    not modified.
    """
    for name, a, w in (
        ("train_in", train_in, net.n_in),
        ("train_out", train_out, 4),
        ("val_in", val_in, net.n_in),
        ("val_out", val_out, 4),
    ):
        if a.ndim != 2 or a.shape[1] != w or len(a) == 0:
            raise ValueError(f"{name} must have shape (n>0, {w}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains non-finite values")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    dev = pick_device(cfg.device)
    if init is not None and init.cfg != net:
        raise ValueError(f"init model {init.cfg} does not match the network config {net}")
    model = WNCNet(net) if init is None else copy.deepcopy(init).to("cpu")
    if cfg.symmetry_augment:  # (8, n, .): every pair under every x-y symmetry
        train_in, train_out = symmetry.augment(train_in, train_out)
    else:
        train_in, train_out = train_in[None], train_out[None]
    if init is None:
        model.set_normalisation(train_in.reshape(-1, net.n_in), train_out.reshape(-1, 4))
    model.to(dev)

    def norm(x: np.ndarray, y: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        # copies: pandas hands out read-only arrays, which torch will not wrap silently
        xt = torch.tensor(x, dtype=torch.float32, device=dev)
        yt = torch.tensor(y, dtype=torch.float32, device=dev)
        return (xt - model.in_mean) / model.in_std, (yt - model.out_mean) / model.out_std

    xtr, ytr = norm(train_in, train_out)
    xva, yva = norm(val_in, val_out)
    n_train = xtr.shape[1]
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, factor=cfg.lr_factor, patience=cfg.lr_patience
    )
    loss_fn = torch.nn.MSELoss()
    best, best_state, best_epoch, stale = float("inf"), None, -1, 0
    rows = []
    t0 = time.perf_counter()
    bar = tqdm(range(cfg.epochs), desc="train", disable=not progress)
    for epoch in bar:
        model.train()
        perm = torch.randperm(n_train, generator=gen).to(dev)
        elem = torch.randint(len(xtr), (n_train,), generator=gen).to(dev)
        total = 0.0
        for i in range(0, len(perm), cfg.batch_size):
            idx, g = perm[i : i + cfg.batch_size], elem[i : i + cfg.batch_size]
            opt.zero_grad(set_to_none=True)
            xb, yb = xtr[g, idx], ytr[g, idx]
            if cfg.input_noise > 0:  # robustness to states off the optimal trajectories
                xb = xb + cfg.input_noise * torch.randn(xb.shape, generator=gen).to(dev)
            loss = loss_fn(model.forward_normalised(xb), yb)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        model.eval()
        with torch.no_grad():
            val = float(
                sum(
                    loss_fn(model.forward_normalised(xva[i : i + 65536]), yva[i : i + 65536])
                    * len(xva[i : i + 65536])
                    for i in range(0, len(xva), 65536)
                )
                / len(xva)
            )
        sched.step(val)
        rows.append(
            {
                "epoch": epoch,
                "train_loss": total / n_train,
                "val_loss": val,
                "lr": opt.param_groups[0]["lr"],
                "wall_s": time.perf_counter() - t0,
            }
        )
        bar.set_postfix(train=f"{total / n_train:.4f}", val=f"{val:.4f}")
        if val < best - 1e-7:
            best, best_epoch, stale = val, epoch, 0
            best_state = copy.deepcopy(model.state_dict())
        else:
            stale += 1
            if stale >= cfg.patience:
                break
    model.load_state_dict(best_state)
    model.to("cpu").eval()
    return TrainResult(model, pd.DataFrame(rows), best_epoch, best, str(dev))


def git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_checkpoint(path: str | Path, model: WNCNet, meta: dict[str, Any]) -> None:
    """Self-describing checkpoint: weights + normalisation, architecture, layout, ``meta``."""
    torch.save(
        {
            "state_dict": model.state_dict(),
            "net": model.describe(),
            "inputs": list(input_names(model.cfg.n_in == len(HEADING_INPUT_NAMES))),
            "outputs": list(OUTPUT_NAMES),
            "revision": git_revision(),
            "meta": meta,
        },
        path,
    )


def load_checkpoint(path: str | Path) -> tuple[WNCNet, dict[str, Any]]:
    """Rebuild the model from a checkpoint alone (no training code or config needed)."""
    ck = torch.load(path, map_location="cpu", weights_only=True)
    try:
        heading = layout_of(ck["inputs"])
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    if tuple(ck["outputs"]) != OUTPUT_NAMES:
        raise ValueError(f"{path}: network outputs {ck['outputs']} do not match {OUTPUT_NAMES}")
    net = ck["net"]
    cfg = NetConfig(
        hidden=tuple(net["hidden"]),
        activation=net["activation"],
        n_in=len(input_names(heading)),
        pass_radius_m=net.get("pass_radius_m"),
    )
    model = WNCNet(cfg)
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, ck
