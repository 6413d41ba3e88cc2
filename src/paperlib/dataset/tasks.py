"""Two-waypoint dataset tasks (paper Sec. II-C): hover at start -> pass wp1 -> hover at wp2.

Task ``i`` of a stream is drawn from ``np.random.default_rng([seed, stream, i])`` alone,
so a dataset does not depend on how many workers produced it or in which order.
"""

from __future__ import annotations

import numpy as np

from paperlib.config import BoxParams
from paperlib.planning import Task

#: RNG stream of the training dataset's tasks (other stages use other streams).
STREAM_DATASET = 1
#: RNG stream of the train/validation split.
STREAM_SPLIT = 2
#: Resampling cap: a box/min-leg combination that needs more draws is considered infeasible.
MAX_DRAWS = 10_000


def sample_task(
    seed: int, index: int, box: BoxParams, min_leg_m: float, stream: int = STREAM_DATASET
) -> Task:
    """Task ``index``: start, wp1 and wp2 uniform in the box, both legs >= ``min_leg_m``.

    Parameters
    ----------
    seed : master seed (params.yaml ``seed``).
    index : task index, >= 0.
    box : flight box, m, world.
    min_leg_m : minimum straight-line length of each leg, m; the three points are drawn
        again (from the same generator) until both legs are long enough.
    stream : RNG stream, so different stages draw independent tasks.

    Returns
    -------
    :class:`~paperlib.planning.Task` hovering at ``start`` with yaw 0, ``waypoints``
    (2, 3) = [wp1, wp2], ``end_hover=True``, named ``task-<index>``.
    """
    if index < 0:
        raise ValueError(f"task index must be >= 0, got {index}")
    lo, hi = np.asarray(box.min_m, dtype=float), np.asarray(box.max_m, dtype=float)
    rng = np.random.default_rng([seed, stream, index])
    for _ in range(MAX_DRAWS):
        pts = rng.uniform(lo, hi, size=(3, 3))
        legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.all(legs >= min_leg_m):
            return Task(pts[0], pts[1:], start_yaw=0.0, end_hover=True, name=f"task-{index}")
    raise ValueError(
        f"dataset.min_leg_m ({min_leg_m} m) is not reachable in the box {lo} .. {hi}: "
        f"no task {index} found in {MAX_DRAWS} draws"
    )


def sample_tasks(
    seed: int,
    indices: np.ndarray | range | list[int],
    box: BoxParams,
    min_leg_m: float,
    stream: int = STREAM_DATASET,
) -> list[Task]:
    """:func:`sample_task` for each index (same tasks in any order or subset)."""
    return [sample_task(seed, int(i), box, min_leg_m, stream) for i in indices]


def split_tasks(seed: int, n_tasks: int, val_fraction: float) -> np.ndarray:
    """Validation mask (n_tasks,) over task indices, by trajectory (never by pair).

    ``round(val_fraction * n_tasks)`` tasks (at least one if ``val_fraction > 0`` and
    there are two or more tasks) chosen by a permutation from ``(seed, STREAM_SPLIT)``.
    """
    n_val = round(val_fraction * n_tasks)
    if val_fraction > 0 and n_tasks >= 2:
        n_val = min(max(n_val, 1), n_tasks - 1)
    perm = np.random.default_rng([seed, STREAM_SPLIT]).permutation(n_tasks)
    mask = np.zeros(n_tasks, dtype=bool)
    mask[perm[:n_val]] = True
    return mask
