"""WN&CNet policy: the shared network I/O layout, the network, training and exports."""

from paperlib.policy.layout import (
    HEADING_INPUT_NAMES,
    INPUT_NAMES,
    N_IN,
    N_OUT,
    OUTPUT_NAMES,
    as_heading_inputs,
    input_names,
    network_input,
    network_target,
)

__all__ = [
    "HEADING_INPUT_NAMES",
    "INPUT_NAMES",
    "N_IN",
    "N_OUT",
    "OUTPUT_NAMES",
    "as_heading_inputs",
    "input_names",
    "network_input",
    "network_target",
]
