"""WN&CNet policy: the shared network I/O layout (training and inference come later)."""

from paperlib.policy.layout import (
    INPUT_NAMES,
    N_IN,
    N_OUT,
    OUTPUT_NAMES,
    network_input,
    network_target,
)

__all__ = ["INPUT_NAMES", "N_IN", "N_OUT", "OUTPUT_NAMES", "network_input", "network_target"]
