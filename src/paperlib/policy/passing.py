"""Once wp1 is passed, the net's first target is wp2: one definition of "passed" and the switch.

The paper's net sees the two waypoints of its task for the whole flight, so it must tell
from its state alone whether wp1 is still ahead. DAgger's relabels made the cost plain
(README: Network, the switch after the pass): those after the pass, planned to the hover
at wp2 alone, taught the hover and blurred the pass at wp1. With ``train.switch_after_pass``
the first target slot holds wp2 once wp1 is passed, so the two kinds of state differ in
the input: the dataset's pairs (:func:`switch_pairs`), DAgger's relabels and the online
controller (:class:`PassTest`) all use the rule of :func:`passed_along`.

Passed: the closest approach to wp1 so far came within the radius and the vehicle is
farther than that now (DAgger's rule since its first round). The distances are those of
the states the net sees (the delayed observations in flight, the plan's in the pairs).
"""

from __future__ import annotations

import numpy as np

from paperlib.policy.layout import input_names


def passed_along(d: np.ndarray, radius: float, closest0: float = np.inf) -> np.ndarray:
    """(n,) bool: wp1 passed at each instant of one flight, from its distances ``d`` (n,) m.

    ``closest0``: the closest approach before the first instant, m.
    """
    d = np.asarray(d, dtype=float)
    closest = np.minimum.accumulate(np.minimum(d, closest0))
    return (closest <= radius) & (d > closest)


class PassTest:
    """:func:`passed_along` online, for a batch of vehicles one instant at a time."""

    def __init__(self, radius: float) -> None:
        self.radius = float(radius)
        self.closest = np.zeros(0)

    def reset(self, n: int) -> None:
        """Forget every vehicle's approach (a new pair of targets); ``n`` vehicles."""
        self.closest = np.full(n, np.inf)

    def __call__(self, d: np.ndarray) -> np.ndarray:
        """(B,) passed, given the distances ``d`` (B,) to wp1 now (NaN: not passed, kept out)."""
        d = np.asarray(d, dtype=float)
        if len(self.closest) != len(d):
            self.reset(len(d))
        finite = np.isfinite(d)
        self.closest[finite] = np.minimum(self.closest[finite], d[finite])
        return finite & (self.closest <= self.radius) & (np.where(finite, d, 0.0) > self.closest)


def slots(heading: bool) -> tuple[list[int], list[int]]:
    """Input columns of the first and the second target (their relative position, and their
    heading error in the heading layout), in matching order."""
    names = input_names(heading)
    first = [i for i, n in enumerate(names) if "wp1" in n]
    second = [names.index(names[i].replace("wp1", "wp2")) for i in first]
    return first, second


def switch_inputs(inputs: np.ndarray, passed: np.ndarray, heading: bool) -> np.ndarray:
    """A copy of network inputs (n, n_in) whose first target is the second where ``passed``."""
    out = np.array(inputs, copy=True)
    first, second = slots(heading)
    rows = np.flatnonzero(passed)
    out[np.ix_(rows, first)] = out[np.ix_(rows, second)]
    return out


def switch_pairs(
    inputs: np.ndarray, task: np.ndarray, t_s: np.ndarray, radius: float, heading: bool
) -> np.ndarray:
    """The dataset's pair inputs (n, n_in) with the switch, for pairs of several flights.

    ``task`` (n,) names each pair's flight and ``t_s`` (n,) its time in it; the rows may
    come in any order (they keep theirs). The distance to wp1 is that of each input.
    """
    inputs = np.asarray(inputs)
    first, _ = slots(heading)
    d = np.linalg.norm(inputs[:, first[:3]].astype(float), axis=1)
    order = np.lexsort((np.asarray(t_s), np.asarray(task)))
    ts = np.asarray(task)[order]
    starts = np.flatnonzero(np.r_[True, ts[1:] != ts[:-1]])
    passed = np.zeros(len(inputs), dtype=bool)
    for a, b in zip(starts, [*starts[1:], len(order)], strict=True):
        passed[order[a:b]] = passed_along(d[order[a:b]], radius)
    return switch_inputs(inputs, passed, heading)
