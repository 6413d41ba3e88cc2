"""CPC dataset (paper Sec. II-C): task sampling, parallel sharded generation, pairs, report."""

from paperlib.dataset.generate import (
    GenerationResult,
    adopt,
    fingerprint,
    generate,
    open_client,
)
from paperlib.dataset.pairs import Pairs, PairsResult, build_pairs, make_pairs
from paperlib.dataset.store import Dataset, ShardError, read_dataset, trajectories
from paperlib.dataset.tasks import sample_task, sample_tasks, split_tasks

__all__ = [
    "Dataset",
    "GenerationResult",
    "Pairs",
    "PairsResult",
    "ShardError",
    "adopt",
    "build_pairs",
    "fingerprint",
    "generate",
    "make_pairs",
    "open_client",
    "read_dataset",
    "sample_task",
    "sample_tasks",
    "split_tasks",
    "trajectories",
]
