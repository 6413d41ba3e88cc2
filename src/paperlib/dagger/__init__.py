"""DAgger for the WN&CNet: the planner relabels the states the net visits (README: DAgger)."""

from paperlib.dagger.relabel import Visit, relabel_visits, tail_pairs, visited_states
from paperlib.dagger.stage import plan_visits, run_dagger, stored_pairs

__all__ = [
    "Visit",
    "plan_visits",
    "relabel_visits",
    "run_dagger",
    "stored_pairs",
    "tail_pairs",
    "visited_states",
]
