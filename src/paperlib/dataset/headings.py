"""Desired headings of heading-constrained dataset tasks (paper eq. cpc:yaw, Sec. III-E).

Task ``i`` keeps the start and waypoints that :func:`~paperlib.dataset.tasks.sample_task`
draws for it; its desired headings come from their own generator
``np.random.default_rng([seed, STREAM_HEADINGS, i])``, uniform in ``+-range``. The shards
store positions only, so readers re-attach the headings with :func:`attach`, from the same
parameters that the shard fingerprint pins.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from paperlib.config import Params
from paperlib.planning import Task, Trajectory

#: RNG stream of the desired headings (tasks.py uses 1 and 2).
STREAM_HEADINGS = 3


def with_headings(task: Task, seed: int, index: int, range_deg: float) -> Task:
    """``task`` with desired headings at its waypoints, uniform in +-``range_deg``, rad."""
    r = np.deg2rad(range_deg)
    hd = np.random.default_rng([seed, STREAM_HEADINGS, index]).uniform(-r, r, task.n_waypoints)
    return dataclasses.replace(task, headings=hd)


def attach(trajs: dict[int, Trajectory], P: Params) -> dict[int, Trajectory]:
    """Trajectories read from a dataset of ``P``, with their tasks' headings (if it has any)."""
    if P.dataset.heading_range_deg <= 0:
        return trajs
    return {
        i: dataclasses.replace(
            tr, task=with_headings(tr.task, P.seed, i, P.dataset.heading_range_deg)
        )
        for i, tr in trajs.items()
    }
