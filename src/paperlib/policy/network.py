"""The WN&CNet: an MLP from the inputs of paper eq. 7 to the 4 outputs, normalisation inside."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from paperlib.policy.layout import N_IN, N_OUT

ACTIVATIONS = {"softplus": nn.Softplus, "relu": nn.ReLU, "tanh": nn.Tanh}


@dataclass(frozen=True)
class NetConfig:
    """Architecture: hidden widths and activation (the paper gives none; the G&CNet family
    uses about three hidden layers of ~120 with softplus)."""

    hidden: tuple[int, ...] = (128, 128, 128)
    activation: str = "softplus"
    n_in: int = N_IN  #: 12, or 14 for the heading layout (paperlib.policy.layout)
    #: trained with the first target switched to wp2 once wp1 was passed within this, m
    #: (:mod:`paperlib.policy.passing`); None: the first target is always wp1 (the paper)
    pass_radius_m: float | None = None

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}"
            )
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden widths must be positive integers, got {self.hidden}")


class WNCNet(nn.Module):
    """MLP with input and output normalisation stored as buffers.

    ``forward`` maps raw inputs (..., 13) in the layout of
    :data:`paperlib.policy.INPUT_NAMES` to raw outputs (..., 4) [omega (rad/s), T (N)];
    :meth:`forward_normalised` is what training fits.
    """

    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        width = cfg.n_in
        for h in cfg.hidden:
            layers += [nn.Linear(width, int(h)), ACTIVATIONS[cfg.activation]()]
            width = int(h)
        layers.append(nn.Linear(width, N_OUT))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("in_mean", torch.zeros(cfg.n_in))
        self.register_buffer("in_std", torch.ones(cfg.n_in))
        self.register_buffer("out_mean", torch.zeros(N_OUT))
        self.register_buffer("out_std", torch.ones(N_OUT))

    def set_normalisation(self, inputs: np.ndarray, targets: np.ndarray) -> None:
        """Mean and standard deviation of the training set (n, 13) and (n, 4)."""
        for name, arr in (("in", inputs), ("out", targets)):
            mean = torch.as_tensor(np.mean(arr, axis=0), dtype=torch.float32)
            std = torch.as_tensor(np.std(arr, axis=0), dtype=torch.float32).clamp_min(1e-6)
            getattr(self, f"{name}_mean").copy_(mean)
            getattr(self, f"{name}_std").copy_(std)

    def forward_normalised(self, z: torch.Tensor) -> torch.Tensor:
        return self.mlp(z)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp((x - self.in_mean) / self.in_std) * self.out_std + self.out_mean

    def describe(self) -> dict:
        d = asdict(self.cfg)
        if d["pass_radius_m"] is None:  # checkpoints of nets without the switch stay as before
            del d["pass_radius_m"]
        return d
