"""MINCO trajectories (Wang et al., T-RO 2022), the flatness map and time optimisation.

Kept outside :mod:`paperlib.planning` so the CPC solver cache (keyed on that package)
is unaffected.
"""

from paperlib.minco.flatness import FlatState, flat_to_state
from paperlib.minco.minco import Minco, tau_to_T
from paperlib.minco.optimize import optimize_time

__all__ = ["FlatState", "Minco", "flat_to_state", "optimize_time", "tau_to_T"]
