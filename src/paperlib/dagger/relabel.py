"""DAgger relabelling (Ross, Gordon and Bagnell 2011): the planner's answer where the net flies.

Behaviour cloning learns from the planner's own trajectories only. Flown by the net, small
errors take the vehicle to states that no pair covers, where its errors grow (covariate
shift). A DAgger round flies the net on dataset tasks, picks states it visited, plans the
time-optimal rest of each task from that state (a :class:`~paperlib.planning.Task` with a
``start_state``) and turns the first ``horizon_s`` of each plan into pairs (paper eq. 7).
A state after wp1 was passed is relabelled by a plan to the hover at wp2 alone. Passed
means (:func:`paperlib.policy.passing.passed_along`): the flight's closest approach so far
came within ``pass_radius_m`` and the state is past it (moving away). A state still
closing in on wp1 is planned through wp1, however near: marking it passed on entering the
radius would teach the net to turn for wp2 there, before wp1. The network input keeps
the task's two waypoints, as in the dataset; with ``train.switch_after_pass`` its first
target is wp2 wherever wp1 counts as passed, by the same rule.
With desired headings (the heading net, paper Sec. III-E) the plans keep the task's
headings at the waypoints they still pass, and the pairs take the heading layout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from paperlib import quad
from paperlib.config import Params, SimParams
from paperlib.dataset.generate import _planner
from paperlib.dataset.pairs import command_targets, delay_steps, replay_sim, states_at
from paperlib.evaluation.metrics import FlightMetrics
from paperlib.planning import Task, Trajectory
from paperlib.policy.layout import input_names, network_input
from paperlib.policy.passing import passed_along, switch_inputs
from paperlib.policy.stage import switch_radius
from paperlib.sim import SimResult

STREAM_DAGGER = 5  #: RNG stream of the visited-state draws (tasks use streams 0-4)


@dataclass(frozen=True)
class Visit:
    """A state the net visited on dataset task ``task``, ``t_s`` into the flight.

    ``x`` (13,) is the true state (quaternion renormalised, body rates within the
    planner's bounds); ``wp1``, ``wp2`` (3,) the task's waypoints; ``passed``: the flight's
    closest approach to wp1 so far was within the pass radius, and is behind it;
    ``headings`` (2,) the task's desired headings at wp1 and wp2, rad (None: free heading);
    ``closest_m``: that closest approach, m.
    """

    task: int
    t_s: float
    x: np.ndarray
    wp1: np.ndarray
    wp2: np.ndarray
    passed: bool
    headings: np.ndarray | None = None
    closest_m: float = np.inf

    def planning_task(self) -> Task:
        """The rest of the task from this state: through wp1 (unless passed) to hover at wp2."""
        wps = self.wp2[None] if self.passed else np.stack([self.wp1, self.wp2])
        hd = self.headings
        if hd is not None and self.passed:
            hd = hd[1:]
        yaw = float(quad.quat_to_euler(self.x[quad.Q])[2])
        return Task(
            self.x[quad.P],
            wps,
            headings=hd,
            start_yaw=yaw,
            end_hover=True,
            name=f"dagger-{self.task}-{self.t_s:.2f}",
            start_state=self.x,
        )


def planner_rate_bound(P: Params) -> np.ndarray:
    """(3,) the planner's body-rate bound (the vehicle's, yaw rate capped by the planner's)."""
    w = np.asarray(P.vehicle.omega_max_rad_s, dtype=float).copy()
    w[2] = min(w[2], P.planner.yaw_rate_max_rad_s)
    return w


def visited_states(
    res: SimResult,
    fm: FlightMetrics,
    tasks: np.ndarray,
    wp1: np.ndarray,
    wp2: np.ndarray,
    n_per_flight: int,
    pass_radius_m: float,
    rate_bound: np.ndarray,
    seed: int,
    round_: int,
    headings: np.ndarray | None = None,
) -> list[Visit]:
    """``n_per_flight`` states of each flight, uniform over its control instants until arrival.

    Parameters
    ----------
    res, fm : the flights (B vehicles) and their metrics (arrival time ``fm.tf_s``).
    tasks : (B,) dataset task index of each flight (seeds the draw with ``seed``, ``round_``).
    wp1, wp2 : (B, 3) the waypoints of each flight, m.
    pass_radius_m : wp1 counts as passed after a closest approach this close, m.
    rate_bound : (3,) body rates are clipped to this (the planner's start must be feasible).
    headings : (B, 2) desired headings of each flight at wp1 and wp2, rad (None: free).
    """
    out = []
    for b, task in enumerate(np.asarray(tasks, dtype=int)):
        t_end = fm.tf_s[b] if np.isfinite(fm.tf_s[b]) else res.t[-1]
        last = int(np.searchsorted(res.t, t_end, side="right"))  # instants 0 .. last-1
        rng = np.random.default_rng([seed, STREAM_DAGGER, round_, int(task)])
        d1 = np.linalg.norm(res.x[b, :last, quad.P] - wp1[b], axis=-1)
        passed = passed_along(d1, pass_radius_m)
        for k in np.sort(rng.integers(0, max(last, 1), n_per_flight)):
            x = res.x[b, k].copy()
            if not np.all(np.isfinite(x)):
                continue
            x[quad.Q] /= np.linalg.norm(x[quad.Q])
            x[quad.W] = np.clip(x[quad.W], -rate_bound, rate_bound)
            hd = None if headings is None else np.asarray(headings[b], dtype=float).copy()
            w1, w2 = wp1[b].copy(), wp2[b].copy()
            closest = float(d1[: k + 1].min())
            out.append(Visit(int(task), float(res.t[k]), x, w1, w2, bool(passed[k]), hd, closest))
    return out


def tail_pairs(
    traj: Trajectory,
    visit: Visit,
    veh: quad.Vehicle,
    period_s: float,
    delay_s: float,
    horizon_s: float,
    replay: SimParams | None = None,
    pass_radius_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (inputs (S, 12 or 14), targets (S, 4)) of the first ``horizon_s`` of a visit's plan.

    As :func:`paperlib.dataset.pairs.make_pairs`, with the visit's two waypoints in the
    input; the first ``d`` controller steps are skipped (their delayed observation would
    precede the plan), so the first pair's input is the visited state itself; ``replay``
    as there. ``pass_radius_m``: the first target is wp2 where wp1 counts as passed
    (:mod:`paperlib.policy.passing`, the flight's approach before the visit included).
    """
    d = delay_steps(delay_s, period_s)
    j = np.arange(d, d + max(1, round(horizon_s / period_s)))
    x_in, T_in = states_at(traj, (j - d) * period_s, veh)
    xi = network_input(x_in, T_in, visit.wp1, visit.wp2, visit.headings)
    if pass_radius_m is not None:
        d1 = np.linalg.norm(x_in[:, quad.P] - visit.wp1, axis=-1)
        passed = passed_along(d1, pass_radius_m, visit.closest_m)
        xi = switch_inputs(xi, passed, visit.headings is not None)
    return xi, command_targets(traj, j * period_s, veh, period_s, replay)


def relabel_visits(P: Params, visits: list[Visit]) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """Plan from each visit (runs on a Dask worker); pairs of the plans that succeed.

    Returns
    -------
    inputs (S, 13) (14 with headings), targets (S, 4), and a log with one row per visit:
    ``task``, ``t_s``, ``passed``, ``status``, ``solve_s``, ``t_final_s`` (NaN if failed), ``row0``,
    ``n_pairs`` (the visit's pairs are rows ``row0 .. row0 + n_pairs - 1``).
    """
    planner = _planner(P)
    veh = P.vehicle.to_vehicle()
    n_in = len(input_names(bool(visits) and visits[0].headings is not None))
    ins, outs, log = [np.zeros((0, n_in))], [np.zeros((0, 4))], []
    row0 = 0
    for v in visits:
        t0 = time.perf_counter()
        try:
            traj = planner.plan(v.planning_task(), strict=False)
            status = traj.status.value
        except Exception as err:  # a solver crash drops this state, not the round
            traj, status = None, f"error: {type(err).__name__}: {err}"
        n = 0
        if traj is not None and traj.ok:
            xi, yo = tail_pairs(
                traj,
                v,
                veh,
                P.sim.control_period_s,
                P.dataset.delay_s,
                P.dagger.horizon_s,
                replay_sim(P),
                switch_radius(P),
            )
            ins.append(xi)
            outs.append(yo)
            n = len(xi)
        log.append(
            {
                "task": v.task,
                "t_s": v.t_s,
                "passed": v.passed,
                "status": status,
                "solve_s": time.perf_counter() - t0,
                "t_final_s": traj.t_final if n else np.nan,
                "row0": row0,
                "n_pairs": n,
            }
        )
        row0 += n
    return np.concatenate(ins), np.concatenate(outs), pd.DataFrame(log)
